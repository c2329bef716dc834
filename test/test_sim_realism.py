"""Realism check of the simulator: per-context recognition is above chance, not trivially perfect.

Features of the paper's kind (10 temporal bins per joint/axis; log-mel 10 x 10 histogram) from
:mod:`ikt_ros.features`, a standardised RBF SVM, cross-validation grouped by object (no object in
both training and test folds). Run as a script for the full report::

    python test/test_sim_realism.py --robot ur5 --objects 30 --behaviors hold shake
    python test/test_sim_realism.py --dataset out/ds/fetch     # an extracted session
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
import pytest

from ikt_ros.catalogue import task_labels
from ikt_ros.config import load_profile
from ikt_ros.features.extractor import extract_features
from ikt_ros.records import BEHAVIORS
from ikt_ros.sim.session import select_objects, simulate

sklearn = pytest.importorskip("sklearn")
from sklearn.model_selection import GroupKFold, cross_val_predict  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402
from sklearn.svm import SVC  # noqa: E402


def context_features(
    robot: str, objects: Sequence[str], behaviors: Sequence[str], trials: int, seed: int
) -> dict[str, tuple[np.ndarray, list[str]]]:
    """Feature matrix ``(n_trials, D)`` and object labels per context key."""
    config = load_profile(robot).features
    rows: dict[str, list[np.ndarray]] = {}
    labels: dict[str, list[str]] = {}
    for segment in simulate(robot, objects, behaviors, trials, seed):
        feats = extract_features(segment.to_trial(), config)
        for modality, vector in feats.features.items():
            key = f"{segment.behavior}-{modality}"
            rows.setdefault(key, []).append(vector)
            labels.setdefault(key, []).append(segment.object_label)
    return {k: (np.vstack(rows[k]), labels[k]) for k in rows}


def grouped_accuracy(x: np.ndarray, objects: list[str], task: str, folds: int = 5) -> float:
    """Object-grouped cross-validated accuracy of a standardised RBF SVM on ``task``."""
    y = np.array(task_labels(objects, task))
    groups = np.array(objects)
    model = make_pipeline(StandardScaler(), SVC(kernel="rbf", C=10.0, gamma="scale"))
    pred = cross_val_predict(model, x, y, groups=groups, cv=GroupKFold(n_splits=folds))
    return float(np.mean(pred == y))


def realism_report(
    robot: str, n_objects: int, behaviors: Sequence[str], trials: int = 5, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Per context: weight and content accuracy (object-grouped CV)."""
    objects = select_objects(n_objects, seed)
    data = context_features(robot, objects, behaviors, trials, seed)
    report: dict[str, dict[str, float]] = {}
    for key in sorted(data, key=lambda k: (BEHAVIORS.index(k.rsplit("-", 1)[0]), k)):
        x, labels = data[key]
        report[key] = {task: grouped_accuracy(x, labels, task) for task in ("weight", "content")}
    return report


def dataset_report(path: str) -> dict[str, dict[str, float]]:
    """:func:`realism_report` of an extracted feature dataset (its only robot, every context)."""
    from ikt_ros.dataset import FeatureDataset

    dataset = FeatureDataset.load(path)
    robot = dataset.single_robot()
    report: dict[str, dict[str, float]] = {}
    for context in dataset.contexts(robot):
        block = dataset.block(robot, context)
        labels = [str(o) for o in block.objects]
        report[context.key] = {task: grouped_accuracy(block.X, labels, task)
                               for task in ("weight", "content")}
    return report


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5", "baxter"])
def test_recognition_is_above_chance_but_not_perfect(robot: str) -> None:
    """38 objects (2 per content-weight pair) x 3 trials; chance: weight ~0.32, content ~0.16."""
    report = realism_report(robot, 38, ["pick", "hold", "shake"], trials=3, seed=1)
    assert report["hold-effort"]["weight"] > 0.55
    assert report["hold-force"]["weight"] > 0.40
    assert report["shake-audio"]["content"] > 0.40
    assert report["hold-audio"]["content"] < 0.30  # nothing rattles while holding still
    assert report["hold-effort"]["content"] < 0.30  # contents are not weighed
    # Moved, contents settle audibly: picking tells more about them than holding still.
    assert report["pick-audio"]["content"] > report["hold-audio"]["content"] + 0.05
    for key, accs in report.items():
        assert max(accs.values()) < 0.97, key


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robot", default="ur5")
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--behaviors", nargs="+", default=list(BEHAVIORS))
    parser.add_argument("--dataset", default=None,
                        help="score an extracted dataset (ikt simulate + ikt extract) instead")
    args = parser.parse_args(argv)
    if args.dataset:
        report = dataset_report(args.dataset)
        print(f"{args.dataset}: object-grouped 5-fold CV")
    else:
        report = realism_report(args.robot, args.objects, args.behaviors, args.trials,
                                args.seed)
        print(f"{args.robot}: {args.objects} objects x {args.trials} trials, "
              "object-grouped 5-fold CV")
    print(f"{'context':16s} {'weight':>7s} {'content':>8s}")
    for key, accs in report.items():
        print(f"{key:16s} {accs['weight']:7.2f} {accs['content']:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
