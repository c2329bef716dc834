"""SVM inference from arrays, per-context classifiers and the weighted combination."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_dataset
from sklearn.svm import SVC

from ikt_ros.dataset import labeled_rows
from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.recognition import CombinedRecognizer, ContextClassifier, ContextData
from ikt_ros.svm import SvmState, ovr_scores


@pytest.mark.parametrize("n_classes", [2, 3, 5])
def test_numpy_svm_matches_sklearn(n_classes: int) -> None:
    rng = np.random.default_rng(n_classes)
    X = rng.normal(size=(120, 6))
    y = rng.integers(0, n_classes, 120)
    X[:, 0] += y
    svc = SVC(gamma="scale").fit(X, y)
    Xt = rng.normal(size=(40, 6))
    scores = ovr_scores(SvmState.from_svc(svc), Xt)
    if n_classes > 2:
        np.testing.assert_allclose(scores, svc.decision_function(Xt), atol=1e-10)
    agree = np.mean(np.argmax(scores, axis=1) == svc.predict(Xt))
    assert agree >= 0.95


def _separable(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    groups = np.repeat([f"o{i}" for i in range(12)], 5)
    y = np.array([["a", "b", "c"][i % 3] for i in range(12)]).repeat(5)
    X = rng.normal(size=(60, 4)) + 4.0 * (np.searchsorted(["a", "b", "c"], y))[:, None]
    return X, y, groups


def test_default_classifier_learns_calibrates_and_weights_by_grouped_cv() -> None:
    X, y, groups = _separable()
    clf = ContextClassifier().fit(X, y, groups)
    assert clf.classes_ == ("a", "b", "c")
    p = clf.predict_proba(X)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert np.mean(clf.predict(X) == y) == 1.0
    assert clf.cv_accuracy_ == pytest.approx(1.0)
    assert clf.weight_ == clf.cv_accuracy_
    assert clf.temperature_ > 1.0  # separable: confident probabilities are well calibrated


def test_cv_weight_of_a_noise_context_is_low_but_resubstitution_is_high() -> None:
    rng = np.random.default_rng(1)
    X, y, groups = _separable()
    noise = rng.normal(size=X.shape) * 5
    clf = ContextClassifier().fit(noise, y, groups)
    assert clf.cv_accuracy_ < 0.6
    assert clf.train_accuracy_ > clf.cv_accuracy_ + 0.2


def test_grouped_cv_never_sees_the_held_out_object() -> None:
    # Each object has a unique offset that identifies its label: a per-trial CV would learn it,
    # a CV grouped by object cannot.
    rng = np.random.default_rng(2)
    groups = np.repeat([f"o{i}" for i in range(10)], 5)
    y = np.array(["a", "b"] * 5).repeat(5)
    X = rng.normal(size=(50, 3)) * 0.01 + rng.normal(size=(10, 3)).repeat(5, axis=0) * 10
    clf = ContextClassifier().fit(X, y, groups)
    assert clf.cv_accuracy_ <= 0.7
    assert clf.train_accuracy_ == 1.0


def test_upstream_configuration_uses_resubstitution_weights_and_no_scaling() -> None:
    X, y, groups = _separable()
    clf = ContextClassifier(kind="upstream").fit(X, y, groups)
    assert clf.scaler_ is not None and np.all(clf.scaler_.scale == 1.0)
    assert clf.weight_ == clf.train_accuracy_
    assert clf.platt_a_ is not None and clf.platt_a_.shape == (3,)
    np.testing.assert_allclose(clf.predict_proba(X).sum(axis=1), 1.0)


def test_combined_recognizer_prefers_the_informative_context() -> None:
    X, y, groups = _separable()
    rng = np.random.default_rng(3)
    data = {
        "good": ContextData(X, y, groups),
        "noise": ContextData(rng.normal(size=X.shape), y, groups),
    }
    rec = CombinedRecognizer().fit(data)
    assert rec.weights_["good"] > rec.weights_["noise"]
    assert sum(rec.weights_.values()) == pytest.approx(1.0)
    Xt, yt, _ = _separable(seed=9)
    pred = rec.predict({"good": Xt, "noise": rng.normal(size=Xt.shape)})
    assert np.mean(pred == yt) > 0.9
    # a subset of contexts renormalises the weights
    p = rec.predict_proba({"good": Xt})
    np.testing.assert_allclose(p.sum(axis=1), 1.0)


def test_misuse_raises_clear_errors() -> None:
    with pytest.raises(ConfigError, match="classifier 'svm'"):
        ContextClassifier(kind="svm")
    with pytest.raises(ModelError, match="before fit"):
        ContextClassifier().predict(np.zeros((1, 3)))
    X, y, groups = _separable()
    clf = ContextClassifier().fit(X, y, groups)
    with pytest.raises(ModelError, match=r"expected \(n, 4\)"):
        clf.predict(np.zeros((2, 5)))
    rec = CombinedRecognizer().fit({"a": ContextData(X, y, groups)})
    with pytest.raises(ModelError, match="not in the model"):
        rec.predict({"b": X})


def test_scaled_default_beats_unscaled_upstream_on_mixed_units() -> None:
    # Features in very different units (dB-like and Newton-like): the upstream gamma=1/D
    # kernel degenerates, standardisation does not.
    ds = synthetic_dataset(objects=40, trials=5, behaviors=("hold",), noise=2.0)
    from ikt_ros.records import Context

    names = ds.objects("toy")
    train, test = names[:30], names[30:]
    tr = labeled_rows(ds, "toy", Context("hold", "force"), train, "weight")
    te = labeled_rows(ds, "toy", Context("hold", "force"), test, "weight")
    Xtr, Xte = tr.X.copy(), te.X.copy()
    Xtr[:, :10] *= 40.0
    Xte[:, :10] *= 40.0
    default = ContextClassifier().fit(Xtr, tr.y, tr.groups)
    upstream = ContextClassifier(kind="upstream").fit(Xtr, tr.y, tr.groups)
    acc_default = np.mean(default.predict(Xte) == te.y)
    acc_upstream = np.mean(upstream.predict(Xte) == te.y)
    assert acc_default > acc_upstream


def test_grouped_folds_are_computed_once_per_labelling_and_equal_a_fresh_split() -> None:
    from sklearn.model_selection import StratifiedGroupKFold

    from ikt_ros import recognition

    rng = np.random.default_rng(3)
    groups = np.repeat(np.array([f"obj{i}" for i in range(12)], dtype=np.str_), 4)
    y = np.repeat(np.arange(12) % 3, 4).astype(np.intp)
    recognition._FOLDS_CACHE.clear()
    first = recognition._grouped_folds(y, groups, 4, seed=7)
    fresh = list(StratifiedGroupKFold(n_splits=4, shuffle=True, random_state=7).split(
        np.zeros((len(y), 1)), y, groups))
    assert all(np.array_equal(a, c) and np.array_equal(b, d)
               for (a, b), (c, d) in zip(first, fresh, strict=True))
    again = recognition._grouped_folds(y.copy(), groups.copy(), 4, seed=7)  # equal values
    assert again is first and len(recognition._FOLDS_CACHE) == 1
    with pytest.raises(ValueError, match="read-only"):
        first[0][0][0] = 99  # shared between callers, so never written
    shuffled = rng.permutation(y)  # another labelling, another seed: other folds
    assert recognition._grouped_folds(shuffled, groups, 4, seed=7) is not first
    assert recognition._grouped_folds(y, groups, 4, seed=8) is not first
    as_objects = groups.astype(object)  # bytes of an object array are pointers: not cached
    recognition._grouped_folds(y, as_objects, 4, seed=7)
    assert len(recognition._FOLDS_CACHE) == 3


def test_a_fit_without_the_training_score_is_the_same_classifier() -> None:
    """``score_training=False`` only leaves ``train_accuracy_`` NaN: the SVM, the scaler, the
    temperature, the weight and every probability are bit for bit the full fit's."""
    X, y, groups = _separable(5)
    X = X + np.random.default_rng(6).normal(0.0, 3.0, X.shape)  # overlapping classes
    full = ContextClassifier(seed=3).fit(X, y, groups)
    lean = ContextClassifier(seed=3).fit(X, y, groups, score_training=False)
    assert np.isfinite(full.train_accuracy_) and np.isnan(lean.train_accuracy_)
    assert full.svm_ is not None and lean.svm_ is not None
    for name in ("support_vectors", "dual_coef", "intercept", "n_support"):
        assert getattr(full.svm_, name).tobytes() == getattr(lean.svm_, name).tobytes()
    assert (full.temperature_, full.weight_, full.cv_accuracy_) == (
        lean.temperature_, lean.weight_, lean.cv_accuracy_)
    assert full.oof_proba_ is not None and lean.oof_proba_ is not None
    assert full.oof_proba_.tobytes() == lean.oof_proba_.tobytes()
    assert full.predict_proba(X).tobytes() == lean.predict_proba(X).tobytes()
