"""Transfer training (baseline, KEMA, EDN) across two synthetic robots with different bodies."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.property import run_property_protocol
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs
from ikt_ros.records import Context
from ikt_ros.transfer import TransferOptions, train_transfer


@pytest.fixture(scope="module")
def robots() -> tuple[FeatureDataset, FeatureDataset]:
    source = synthetic_dataset("src", behaviors=("hold",), joints=4, noise=1.0, seed=1,
                               mixing_seed=11)
    target = synthetic_dataset("tgt", behaviors=("hold",), joints=3, noise=1.0, seed=2,
                               mixing_seed=22)
    return source, target


def test_options_are_validated() -> None:
    with pytest.raises(ConfigError, match="method 'svm'"):
        TransferOptions(method="svm")
    with pytest.raises(ConfigError, match="correspondence"):
        TransferOptions(correspondence="pose")


def test_transfer_needs_source_data(robots: tuple[FeatureDataset, FeatureDataset]) -> None:
    _, target = robots
    pair = [(Context("hold", "force"), Context("hold", "force"))]
    with pytest.raises(ModelError, match="needs source data"):
        train_transfer(TransferOptions(method="kema"), target, "tgt", target.objects("tgt")[:5],
                       pair)


def test_kema_transfer_helps_at_few_target_objects(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    correspondence = "object"
    source, target = robots
    pairs = resolve_pairs(target, "tgt", source, "src", "hold-force", "hold-force")
    setup = EvalSetup(target=target, target_robot="tgt", task="weight", pairs=pairs,
                      source=source, source_robot="src", correspondence=correspondence)
    folds = make_folds(target.objects("tgt"), "weight", n_folds=3, seed=0)
    report = run_property_protocol(setup, ["baseline", "kema"], folds, [4, 6], progress=False)
    base = np.mean([report["methods"]["baseline"][c]["mean"] for c in ("4", "6")])
    kema = np.mean([report["methods"]["kema"][c]["mean"] for c in ("4", "6")])
    assert kema > base + 5, (kema, base)


def test_edn_generates_target_rows_and_trains_a_recogniser(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    source, target = robots
    pair = [(Context("hold", "force"), Context("hold", "force"))]
    options = TransferOptions(method="edn", task="weight", edn_epochs=30,
                              edn_params={"encoder": (64,), "code_size": 16, "decoder": (64,),
                                          "lr": 1e-3})
    objects = target.objects("tgt")[:8]
    model = train_transfer(options, target, "tgt", objects, pair, source=source,
                           source_robot="src", source_objects=source.objects("src"))
    assert "hold-force" in model.generators
    clf = model.recognizer.classifiers_["hold-force"]
    # the recogniser saw generated rows of every weight class, not only the 8 real objects
    assert set(clf.classes_) == {"22g", "50g", "100g", "150g"}
    X = target.block("tgt", Context("hold", "force")).X[:5]
    assert model.predict({"hold-force": X}).shape == (5,)


def test_property_correspondence_learns_with_enough_target_objects(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    # Property correspondence is weak at a handful of target objects (novel target objects
    # extrapolate in latent space, see docs/results.md); with 30 it must clearly beat chance.
    source, target = robots
    pairs = resolve_pairs(target, "tgt", source, "src", "hold-force", "hold-force")
    setup = EvalSetup(target=target, target_robot="tgt", task="weight", pairs=pairs,
                      source=source, source_robot="src", correspondence="property")
    folds = make_folds(target.objects("tgt"), "weight", n_folds=2, seed=0)
    report = run_property_protocol(setup, ["kema"], folds, [30], progress=False)
    assert report["methods"]["kema"]["30"]["mean"] > 50


@pytest.mark.parametrize("method", ["edn", "kema"])
def test_projections_fitted_in_worker_processes_equal_the_sequential_fits(
    robots: tuple[FeatureDataset, FeatureDataset], method: str
) -> None:
    source, target = robots
    pairs = resolve_pairs(target, "tgt", source, "src", None, None)  # every shared context
    options = TransferOptions(method=method, task="weight", edn_epochs=20, augment=2,
                              torch_threads=1, edn_params={"encoder": (32,), "code_size": 8,
                                                           "decoder": (32,), "lr": 1e-3})
    objects = target.objects("tgt")[:8]
    kwargs = {"source": source, "source_robot": "src", "source_objects": source.objects("src")}
    one = train_transfer(options, target, "tgt", objects, pairs, **kwargs)
    cache: dict = {}
    two = train_transfer(options, target, "tgt", objects, pairs, jobs=2, projection_cache=cache,
                         **kwargs)
    fits = [k for k in cache if k[0] != "recognizer"]  # the cache keeps the recogniser too
    assert len(pairs) > 1 and len(fits) == len(pairs)  # every fit came back from a worker
    X = {t.key: target.block("tgt", t).X for _, t in pairs}
    np.testing.assert_array_equal(one.predict_proba(X), two.predict_proba(X))
