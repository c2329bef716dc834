"""The anytime protocol on the published UR5 features (skipped when ../shared is absent).

One fold per task keeps it fast; the 10-fold numbers and their command are in docs/belief.md.
The floors here are the issue's, loosened for a single fold of 19 test objects (95 episodes,
one episode = 1.05 points).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ikt_ros.config import load_profile
from ikt_ros.dataset import FeatureDataset
from ikt_ros.evaluation.anytime import run_anytime_protocol
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs
from ikt_ros.io.upstream import import_upstream

pytestmark = pytest.mark.real_data


@pytest.fixture(scope="module")
def ur5(ur5_upstream_files: tuple[Path, Path]) -> FeatureDataset:
    data, meta = ur5_upstream_files
    return import_upstream(data, meta, "ur5", load_profile("ur5").features)


# one fold (19 objects, one object = 5.3 points) is noisier than the 10-fold numbers in
# docs/belief.md (weight within 1 point after 2 trials, contents after 4; stops after 1.27 /
# 3.17 trials losing 0.8 / 0.1 points); fold 0 needs 3 / 4 trials, its contents stop loses 4.2
@pytest.mark.parametrize("task,by_k,max_behaviors", [("weight", 3, 3.0), ("content", 4, 4.5)])
def test_object_belief_on_real_ur5(ur5: FeatureDataset, task: str, by_k: int,
                                   max_behaviors: float) -> None:
    pairs = resolve_pairs(ur5, "ur5", None, None, None, None)
    setup = EvalSetup(target=ur5, target_robot="ur5", task=task, pairs=pairs)
    folds = make_folds(ur5.objects("ur5"), task, n_folds=1, seed=0)
    entry = run_anytime_protocol(setup, ["baseline"], folds, [76],
                                 progress=False)["methods"]["baseline"]["76"]
    full = entry["all_behaviors_accuracy"]  # every behavior once
    learned = entry["orders"]["learned"]
    fixed = entry["orders"]["fixed"]["accuracy_by_k"]
    # fusing more never loses (much): every behavior once vs any prefix of them and the
    # 21-context sum; the learned order (with repeats: more trials) ends near its best
    assert full >= max(fixed) - 2.2
    assert full >= entry["property_accuracy"] - 2.2
    assert entry["learned_end_accuracy"] >= max(learned["accuracy_by_k"]) - 3.2
    assert entry["learned_end_accuracy"] >= full
    # every recorded trial fused (each behavior 5 times) is the most evidence: no prefix of
    # the learned order beats it by more than an episode (10 folds: docs/belief.md)
    assert entry["all_recorded_accuracy"] >= entry["all_trials_accuracy"] - 1.1
    assert entry["all_recorded_accuracy"] >= max(learned["accuracy_by_k"]) - 1.1
    assert entry["all_trials_accuracy"] >= full
    # the learned order gets there early, the paper's fixed order does not
    assert learned["accuracy_by_k"][by_k - 1] >= full - 3.2
    assert learned["accuracy_by_k"][0] >= fixed[0] + 15
    assert learned["accuracy_by_k"][1] >= fixed[1] + 15
    stop = learned["stopping"]
    assert stop["mean_behaviors"] <= max_behaviors
    assert stop["accuracy"] >= full - 4.5
    # 95 episodes in 15 bins make a noisy ECE (fold 0, contents: 0.087; 10 folds: 0.038)
    assert entry["ece"] <= 0.10
