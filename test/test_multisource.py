"""Several source contexts at once: one KEMA over all domains, one EDN per source, pooled rows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.bundle import build_bundle, load_bundle
from ikt_ros.dataset import FeatureDataset, labeled_rows
from ikt_ros.errors import EvaluationError
from ikt_ros.evaluation.setup import resolve_pairs
from ikt_ros.records import Context
from ikt_ros.transfer import TransferOptions, train_transfer

FORCE, AUDIO, EFFORT = (Context("hold", m) for m in ("force", "audio", "effort"))


@pytest.fixture(scope="module")
def robots() -> tuple[FeatureDataset, FeatureDataset]:
    source = synthetic_dataset("src", objects=50, behaviors=("hold",), joints=4, seed=1,
                               mixing_seed=11)
    target = synthetic_dataset("tgt", objects=50, behaviors=("hold",), joints=3, seed=2,
                               mixing_seed=22)
    return source, target


TRAIN, SOURCE_OBJECTS = slice(0, 8), slice(0, 40)  # objects 40.. are the novel ones


def _train(method: str, robots: tuple[FeatureDataset, FeatureDataset],
           sources: tuple[Context, ...], **kw: Any) -> Any:
    source, target = robots
    return train_transfer(TransferOptions(method=method, **kw), target, "tgt",
                          target.objects("tgt")[TRAIN], [(sources, EFFORT)], source=source,
                          source_robot="src", source_objects=source.objects("src")[SOURCE_OBJECTS])


def test_kema_aligns_every_source_with_the_target(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    source, target = robots
    model = _train("kema", robots, (FORCE, AUDIO))
    kema = model.projections["hold-effort"]
    assert kema.kema.n_domains_ == 3 and kema.target_domain == 2
    assert model.pairs == {"hold-effort": "hold-force+hold-audio"}
    # in the shared space a target row lies nearest its own object's rows of each source
    t_rows = labeled_rows(target, "tgt", EFFORT, target.objects("tgt")[TRAIN], "weight")
    z_t = kema.transform(t_rows.X, 2)
    for domain, ctx in enumerate((FORCE, AUDIO)):
        s_rows = labeled_rows(source, "src", ctx, source.objects("src")[SOURCE_OBJECTS], "weight")
        z_s = kema.transform(s_rows.X, domain)
        names = sorted(set(s_rows.groups.tolist()))
        centres = np.stack([z_s[s_rows.groups == o].mean(axis=0) for o in names])
        nearest = np.asarray(names)[np.argmin(((z_t[:, None] - centres[None]) ** 2).sum(-1), 1)]
        assert np.mean(nearest == t_rows.groups) > 0.3, ctx  # chance 1/40
    # the recogniser learnt from the pooled rows of both sources and the target
    n_pooled = sum(len(labeled_rows(source, "src", c, source.objects("src")[SOURCE_OBJECTS],
                                    "weight").y) for c in (FORCE, AUDIO)) + len(t_rows.y)
    clf = model.recognizer.classifiers_["hold-effort"]
    assert clf.oof_proba_ is not None and len(clf.oof_proba_) == n_pooled


def test_edn_trains_one_network_per_source(robots: tuple[FeatureDataset, FeatureDataset]) -> None:
    model = _train("edn", robots, (FORCE, AUDIO), edn_epochs=5)
    edns = model.generators["hold-effort"]
    assert isinstance(edns, list) and len(edns) == 2


def test_gated_and_its_bundle_take_several_sources(
    robots: tuple[FeatureDataset, FeatureDataset], tmp_path: Path
) -> None:
    source, target = robots
    model = _train("gated", robots, (FORCE, AUDIO))
    bundle = build_bundle({"weight": model}, target_robot="tgt",
                          target_config=target.feature_config("tgt"), source_robot="src",
                          source_config=source.feature_config("src"),
                          target_objects=target.objects("tgt")[TRAIN])
    loaded = load_bundle(bundle.save(tmp_path / "b"))
    ctx = loaded.manifest["tasks"]["weight"]["contexts"]["hold-effort"]
    assert ctx["source_context"] == "hold-force+hold-audio"
    X = target.block("tgt", EFFORT).X[:20]
    assert np.allclose(loaded.models["weight"].predict_proba({"hold-effort": X}),
                       model.predict_proba({"hold-effort": X}))


def test_resolve_pairs_parses_several_source_contexts(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    source, target = robots
    pairs = resolve_pairs(target, "tgt", source, "src", "hold-force,hold-audio", "hold-effort")
    assert pairs == (((FORCE, AUDIO), EFFORT),)
    with pytest.raises(EvaluationError, match="distinct"):
        resolve_pairs(target, "tgt", source, "src", "hold-force,hold-force", "hold-effort")
    with pytest.raises(EvaluationError, match="source has no shake-force"):
        resolve_pairs(target, "tgt", source, "src", "hold-force,shake-force", "hold-effort")


def test_train_cli_writes_a_two_source_bundle(
    robots: tuple[FeatureDataset, FeatureDataset], tmp_path: Path
) -> None:
    from ikt_ros.cli import main

    source, target = robots
    source.save(tmp_path / "src")
    target.save(tmp_path / "tgt")
    rc = main(["train", "--target", str(tmp_path / "tgt"), "--source", str(tmp_path / "src"),
               "--method", "kema", "--task", "weight", "--source-context",
               "hold-force,hold-audio", "--target-context", "hold-effort", "--target-objects",
               "8", "-o", str(tmp_path / "b")])
    assert rc == 0
    bundle = load_bundle(tmp_path / "b")
    assert bundle.manifest["tasks"]["weight"]["contexts"]["hold-effort"]["source_context"] == \
        "hold-force+hold-audio"
    x = {"effort": target.block("tgt", EFFORT).X[0]}
    assert bundle.predict("hold", x)["weight"].label in bundle.models["weight"].classes
