"""Property recognition: one classifier per context, combined by a weighted sum of probabilities.

Two classifier configurations share one harness:

``default``
    Features standardised with training statistics; RBF SVM (``C=1``, ``gamma=1/D`` on unit
    variance features; ``balanced=True`` weighs classes inversely to their row counts, so a
    target that explored two objects of one class and one of every other does not vote for
    that class everywhere); probabilities calibrated by temperature scaling of the SVM's
    one-vs-rest scores, fitted on out-of-fold scores of a cross-validation grouped by object;
    context weight = that same out-of-fold accuracy (never resubstitution, never test data).
``upstream``
    The original paper's configuration, kept to show the harness is faithful: unscaled
    features, ``gamma = 1/n_features``, Platt-scaled probabilities, prediction =
    ``argmax(predict_proba)``, context weight = resubstitution accuracy, and a context with
    0 % accuracy gets weight 1 (as the original code does).

Labels are strings; ``classes_`` are sorted. ``groups`` are object names (for grouped CV).
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize_scalar
from sklearn.calibration import CalibratedClassifierCV
from sklearn.model_selection import GroupKFold, StratifiedGroupKFold, StratifiedKFold
from sklearn.svm import SVC

from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.records import F64Array
from ikt_ros.svm import SvmState, ovo_decision, ovr_scores

CLASSIFIERS: tuple[str, ...] = ("default", "upstream")

StrArray = npt.NDArray[np.str_]
IntArray = npt.NDArray[np.intp]


@dataclass
class ScalerState:
    """Per-feature standardisation ``(x - mean) / scale``; shapes ``(D,)``."""

    mean: F64Array
    scale: F64Array

    @classmethod
    def fit(cls, X: F64Array) -> ScalerState:
        """Training mean and population std (std 0 -> scale 1)."""
        mean = X.mean(axis=0)
        scale = X.std(axis=0)
        scale[scale < 1e-12] = 1.0
        return cls(mean=mean, scale=scale)

    @classmethod
    def identity(cls, dim: int) -> ScalerState:
        """No scaling (the upstream configuration)."""
        return cls(mean=np.zeros(dim), scale=np.ones(dim))

    def transform(self, X: F64Array) -> F64Array:
        """Standardised copy of ``X`` ``(n, D)``."""
        return (X - self.mean) / self.scale


@dataclass
class ContextClassifier:
    """RBF SVM for one context; see the module docstring for the two ``kind`` values.

    After :meth:`fit`: ``classes_`` (sorted labels), ``cv_accuracy_`` (out-of-fold, grouped by
    object; ``default`` only), ``train_accuracy_`` (resubstitution), ``weight_`` (what the
    combination uses), ``temperature_`` (``default``) or the per-class Platt sigmoid
    ``platt_a_``, ``platt_b_`` (``upstream``: ``p_k ~ 1 / (1 + exp(a_k s_k + b_k))`` on the
    one-vs-rest score ``s_k``, normalised over classes, as scikit-learn's calibration does).
    ``oof_proba_`` ``(n, len(classes_))``: the calibrated out-of-fold probabilities of the
    training rows (``default`` only; what the object belief fits its fusion on) and
    ``oof_valid_`` ``(n,)``: whether the row's class was among its fold's training rows.
    Neither is stored in a bundle.
    """

    kind: str = "default"
    C: float = 1.0
    n_splits: int = 5
    seed: int = 0
    balanced: bool = True
    classes_: tuple[str, ...] = ()
    scaler_: ScalerState | None = None
    svm_: SvmState | None = None
    temperature_: float = 1.0
    platt_a_: F64Array | None = None
    platt_b_: F64Array | None = None
    cv_accuracy_: float = float("nan")
    train_accuracy_: float = float("nan")
    weight_: float = 1.0
    oof_proba_: F64Array | None = field(default=None, repr=False)
    """Calibrated out-of-fold probabilities ``(n, len(classes_))`` of the training rows
    (``default`` only; a class absent from a row's fold gets 0); not saved in bundles. The
    evidence the ``gated`` method weighs recognisers with (:mod:`ikt_ros.gating`) and the
    object belief is fitted on (:mod:`ikt_ros.belief.fit`)."""
    oof_valid_: npt.NDArray[np.bool_] | None = field(default=None, repr=False)
    """Rows whose true class was among their fold's training classes (scored rows)."""

    def __post_init__(self) -> None:
        if self.kind not in CLASSIFIERS:
            raise ConfigError(
                f"classifier {self.kind!r}: expected one of {', '.join(CLASSIFIERS)}"
            )

    # -- fitting ----------------------------------------------------------------------------
    def fit(
        self, X: npt.ArrayLike, y: Sequence[str] | StrArray, groups: Sequence[str] | StrArray,
        *, score_training: bool = True,
    ) -> ContextClassifier:
        """Fit on rows ``X`` ``(n, D)`` with labels ``y`` and object names ``groups``.

        ``score_training=False`` leaves ``train_accuracy_`` NaN instead of predicting every
        training row again (``default`` only; for a classifier that is only asked for
        probabilities and never stored, e.g. :func:`ikt_ros.gating.model.held_out_kema_proba`'s
        fold fits); nothing else changes."""
        x = np.asarray(X, dtype=np.float64)
        labels = np.asarray(y, dtype=np.str_)
        objs = np.asarray(groups, dtype=np.str_)
        if x.ndim != 2 or len(labels) != len(x) or len(objs) != len(x) or len(x) == 0:
            raise ModelError(
                f"classifier fit: X {x.shape}, y {labels.shape}, groups {objs.shape} do not match"
            )
        self.classes_ = tuple(sorted(set(labels.tolist())))
        y_idx = np.searchsorted(np.asarray(self.classes_), labels)
        if self.kind == "default":
            self._fit_default(x, y_idx, objs, score_training)
        else:
            self._fit_upstream(x, y_idx)
        return self

    def _fit_default(self, x: F64Array, y: npt.NDArray[np.intp], groups: StrArray,
                     score_training: bool = True) -> None:
        n_classes = len(self.classes_)
        weight = "balanced" if self.balanced else None
        oof = _grouped_oof_scores(x, y, groups, n_classes, self.C, self.n_splits, self.seed,
                                  weight)
        self.scaler_ = ScalerState.fit(x)
        self.svm_ = _fit_svm(self.scaler_.transform(x), y, self.C, "scale", weight)
        self.oof_proba_ = self.oof_valid_ = None
        if oof is None:
            self.cv_accuracy_ = float("nan")
            self.temperature_ = 1.0
            self.weight_ = 0.0
        else:
            # Score only rows whose class was among the fold's training rows: a held-out object
            # of a class no other training object has can never be right, and counting it would
            # make the weights noise while a class has a single object.
            valid = np.isfinite(oof[np.arange(len(y)), y])
            if np.any(valid):
                self.cv_accuracy_ = float(np.mean(np.argmax(oof[valid], axis=1) == y[valid]))
                self.temperature_ = _fit_temperature(oof[valid], y[valid])
            else:
                self.cv_accuracy_ = float("nan")
                self.temperature_ = 1.0
            self.weight_ = 0.0 if np.isnan(self.cv_accuracy_) else self.cv_accuracy_
            self.oof_proba_ = _softmax(self.temperature_ * np.where(np.isfinite(oof), oof, -1e9))
            self.oof_proba_[~np.isfinite(oof)] = 0.0
            self.oof_valid_ = valid
        self.train_accuracy_ = (float(np.mean(self.predict_index(x) == y)) if score_training
                                else float("nan"))

    def _fit_upstream(self, x: F64Array, y: npt.NDArray[np.intp]) -> None:
        self.scaler_ = ScalerState.identity(x.shape[1])
        self.svm_ = _fit_svm(x, y, self.C, "auto")
        self.platt_a_ = self.platt_b_ = None
        folds = min(5, int(np.min(np.bincount(y)))) if len(self.classes_) > 1 else 0
        if folds >= 2:
            # Platt scaling fitted on out-of-fold scores of a trial-level CV, then applied to
            # the SVM fitted on all rows: what CalibratedClassifierCV(ensemble=False) does.
            cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=self.seed)
            platt = CalibratedClassifierCV(
                SVC(kernel="rbf", C=self.C, gamma="auto"), method="sigmoid", cv=cv,
                ensemble=False,
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                platt.fit(x, y)
            calibrators = platt.calibrated_classifiers_[0].calibrators
            self.platt_a_ = np.array([float(c.a_) for c in calibrators])
            self.platt_b_ = np.array([float(c.b_) for c in calibrators])
        train_acc = float(np.mean(self.predict_index(x) == y))
        self.train_accuracy_ = train_acc
        self.weight_ = train_acc if train_acc > 0 else 1.0

    # -- prediction -------------------------------------------------------------------------
    def _check(self, X: npt.ArrayLike) -> F64Array:
        if self.scaler_ is None:
            raise ModelError("classifier used before fit()")
        x = np.asarray(X, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.scaler_.mean.shape[0]:
            raise ModelError(
                f"classifier input: expected (n, {self.scaler_.mean.shape[0]}), got {x.shape}"
            )
        return x

    def predict_proba(self, X: npt.ArrayLike) -> F64Array:
        """Class probabilities ``(n, len(classes_))``; rows sum to 1."""
        x = self._check(X)
        n_classes = len(self.classes_)
        if n_classes == 1:
            return np.ones((x.shape[0], 1))
        scores = ovr_scores(self._svm(), self.scaler_.transform(x))  # type: ignore[union-attr]
        if self.kind == "default":
            return _softmax(self.temperature_ * scores)
        if self.platt_a_ is None or self.platt_b_ is None:
            return _softmax(scores)
        if n_classes == 2:  # one calibrator on the binary decision value (> 0: second class)
            d = ovo_decision(self._svm(), x)[:, 0]
            p1 = _sigmoid(-(self.platt_a_[0] * d + self.platt_b_[0]))
            return np.column_stack([1.0 - p1, p1])
        p = _sigmoid(-(scores * self.platt_a_ + self.platt_b_))
        sums = p.sum(axis=1, keepdims=True)
        uniform = sums[:, 0] <= 0
        p[uniform] = 1.0
        sums[uniform] = n_classes
        return p / sums  # type: ignore[no-any-return]

    def predict_index(self, X: npt.ArrayLike) -> npt.NDArray[np.intp]:
        """Index into ``classes_`` of the prediction for each row."""
        if self.kind == "upstream":
            index: npt.NDArray[np.intp] = np.argmax(self.predict_proba(X), axis=1)
            return index
        x = self._check(X)
        if len(self.classes_) == 1:
            return np.zeros(x.shape[0], dtype=np.intp)
        assert self.scaler_ is not None
        best: npt.NDArray[np.intp] = np.argmax(
            ovr_scores(self._svm(), self.scaler_.transform(x)), axis=1
        )
        return best

    def predict(self, X: npt.ArrayLike) -> StrArray:
        """Predicted labels ``(n,)``."""
        labels: StrArray = np.asarray(self.classes_, dtype=np.str_)[self.predict_index(X)]
        return labels

    def _svm(self) -> SvmState:
        if self.svm_ is None:
            raise ModelError("classifier has no SVM (fewer than two classes)")
        return self.svm_


def _fit_svm(x: F64Array, y: npt.NDArray[np.intp], C: float, gamma: str,
             class_weight: str | None = None) -> SvmState | None:
    if len(np.unique(y)) < 2:
        return None
    return SvmState.from_svc(
        SVC(kernel="rbf", C=C, gamma=gamma, class_weight=class_weight).fit(x, y)
    )


_FOLDS_CACHE: OrderedDict[tuple[Any, ...], list[tuple[IntArray, IntArray]]] = OrderedDict()
_FOLDS_CACHE_SIZE = 256


def _grouped_folds(y: npt.NDArray[np.intp], groups: StrArray, splits: int,
                   seed: int) -> list[tuple[IntArray, IntArray]]:
    """The object-grouped folds ``[(train, test)]`` of ``(y, groups)``: stratified when every
    class has ``splits`` objects, else plain grouped.

    The folds depend only on the labels, the groups, ``splits`` and ``seed``, and every
    context of a robot has the same rows, so one training asks for the same folds dozens of
    times; ``StratifiedGroupKFold`` takes about 50 ms a split in Python (a gated demo bundle:
    16 of its 140 profiled seconds). Kept per process, the last
    :data:`_FOLDS_CACHE_SIZE`; the folds handed out are read-only.
    """
    cacheable = y.dtype.kind in "iu" and groups.dtype.kind in "US"  # bytes are the values
    key = (splits, seed, y.dtype.str, y.tobytes(), groups.dtype.str, groups.tobytes())
    cached = _FOLDS_CACHE.get(key) if cacheable else None
    if cached is not None:
        _FOLDS_CACHE.move_to_end(key)
        return cached
    per_class_groups = [len(np.unique(groups[y == c])) for c in np.unique(y)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if min(per_class_groups) >= splits:
            cv: GroupKFold | StratifiedGroupKFold = StratifiedGroupKFold(
                n_splits=splits, shuffle=True, random_state=seed
            )
        else:
            cv = GroupKFold(n_splits=splits)
        folds = list(cv.split(np.zeros((len(y), 1)), y, groups))
    for train, test in folds:
        train.setflags(write=False)
        test.setflags(write=False)
    if not cacheable:
        return folds
    _FOLDS_CACHE[key] = folds
    if len(_FOLDS_CACHE) > _FOLDS_CACHE_SIZE:
        _FOLDS_CACHE.popitem(last=False)
    return folds


def _grouped_oof_scores(
    x: F64Array,
    y: npt.NDArray[np.intp],
    groups: StrArray,
    n_classes: int,
    C: float,
    n_splits: int,
    seed: int,
    class_weight: str | None = None,
) -> F64Array | None:
    """Out-of-fold one-vs-rest scores ``(n, n_classes)`` from a CV grouped by object.

    Each fold standardises with its own training rows. A class absent from a fold's training
    rows gets score ``-inf`` there. ``None`` when there are fewer than two objects.
    """
    n_groups = len(np.unique(groups))
    splits = min(n_splits, n_groups)
    if splits < 2:
        return None
    folds = _grouped_folds(y, groups, splits, seed)
    oof = np.full((len(y), n_classes), -np.inf)
    for train, test in folds:
        present = np.unique(y[train])
        if len(present) == 1:
            oof[np.ix_(test, present)] = 0.0
            continue
        scaler = ScalerState.fit(x[train])
        remap = np.searchsorted(present, y[train])
        svm = _fit_svm(scaler.transform(x[train]), remap, C, "scale", class_weight)
        assert svm is not None  # two or more classes are present
        oof[np.ix_(test, present)] = ovr_scores(svm, scaler.transform(x[test]))
    return oof


def _sigmoid(z: F64Array) -> F64Array:
    out: F64Array = 0.5 * (1.0 + np.tanh(0.5 * z))
    return out


def _softmax(z: F64Array) -> F64Array:
    z = z - np.max(z, axis=1, keepdims=True)
    e = np.exp(z)
    return e / np.sum(e, axis=1, keepdims=True)  # type: ignore[no-any-return]


def _fit_temperature(scores: F64Array, y: npt.NDArray[np.intp]) -> float:
    """Temperature ``t`` minimising the negative log-likelihood of ``softmax(t * scores)``."""
    if len(y) == 0:
        return 1.0
    finite = np.where(np.isfinite(scores), scores, -1e9)

    def nll(log_t: float) -> float:
        p = _softmax(np.exp(log_t) * finite)
        return float(-np.mean(np.log(np.clip(p[np.arange(len(y)), y], 1e-12, None))))

    result = minimize_scalar(nll, bounds=(np.log(0.05), np.log(50.0)), method="bounded")
    return float(np.exp(result.x))


@dataclass
class ContextData:
    """Training rows of one context: ``X`` ``(n, D)``, labels ``y`` and object names ``groups``.

    ``trials`` ``(n,)``: the target robot's trial index of each row, ``-1`` for rows that are
    not one of its real trials (source rows, generated rows); ``None``: not known.
    """

    X: F64Array
    y: StrArray
    groups: StrArray
    trials: npt.NDArray[np.int64] | None = None


@dataclass(frozen=True)
class OutOfFold:
    """One context's out-of-fold view of its training rows (grouped CV by object).

    ``proba`` ``(n, n_classes)`` in the recogniser's class order; ``y``, ``groups`` ``(n,)``;
    ``trials`` ``(n,)`` as in :class:`ContextData` (all ``-1`` when unknown); ``valid`` ``(n,)``:
    the row's class was among its fold's training rows.
    """

    proba: F64Array
    y: StrArray
    groups: StrArray
    trials: npt.NDArray[np.int64]
    valid: npt.NDArray[np.bool_]


@dataclass
class CombinedRecognizer:
    """One :class:`ContextClassifier` per context and their weighted probability combination.

    ``weights_[key]`` is each context's normalised weight; ``classes_`` the union of labels.
    """

    kind: str = "default"
    C: float = 1.0
    n_splits: int = 5
    seed: int = 0
    balanced: bool = True
    classifiers_: dict[str, ContextClassifier] = field(default_factory=dict)
    classes_: tuple[str, ...] = ()
    weights_: dict[str, float] = field(default_factory=dict)
    oof_: dict[str, OutOfFold] = field(default_factory=dict)

    def fit(self, data: Mapping[str, ContextData]) -> CombinedRecognizer:
        """Fit one classifier per context key."""
        if not data:
            raise ModelError("recognizer fit: no contexts given")
        self.classifiers_ = {
            key: ContextClassifier(self.kind, self.C, self.n_splits, self.seed,
                                   self.balanced).fit(
                d.X, d.y, d.groups
            )
            for key, d in data.items()
        }
        labels: set[str] = set()
        for clf in self.classifiers_.values():
            labels.update(clf.classes_)
        self.classes_ = tuple(sorted(labels))
        raw = {k: max(c.weight_, 0.0) for k, c in self.classifiers_.items()}
        total = sum(raw.values())
        if total <= 0:  # no context beat zero out of fold: fall back to equal weights
            raw = dict.fromkeys(raw, 1.0)
            total = float(len(raw))
        self.weights_ = {k: w / total for k, w in raw.items()}
        self.oof_ = {}
        for key, d in data.items():
            clf = self.classifiers_[key]
            if clf.oof_proba_ is None or clf.oof_valid_ is None:
                continue
            proba = np.zeros((len(d.y), len(self.classes_)))
            proba[:, np.searchsorted(np.asarray(self.classes_),
                                     np.asarray(clf.classes_))] = clf.oof_proba_
            trials = (np.full(len(d.y), -1, dtype=np.int64) if d.trials is None
                      else np.asarray(d.trials, dtype=np.int64))
            self.oof_[key] = OutOfFold(proba, np.asarray(d.y, dtype=np.str_),
                                       np.asarray(d.groups, dtype=np.str_), trials,
                                       clf.oof_valid_)
        return self

    def context_proba(self, key: str, X: npt.ArrayLike) -> F64Array:
        """Probabilities of one context mapped onto ``classes_`` ``(n, n_classes)``."""
        try:
            clf = self.classifiers_[key]
        except KeyError:
            raise ModelError(
                f"context {key!r} is not in the model (contexts: {', '.join(self.classifiers_)})"
            ) from None
        p = clf.predict_proba(X)
        columns = self._columns(key, clf)
        if columns is None:  # the classifier knows every class, in this order: p as it is
            return p
        out = np.zeros((p.shape[0], len(self.classes_)))
        out[:, columns] = p
        return out

    def _columns(self, key: str, clf: ContextClassifier) -> npt.NDArray[np.intp] | None:
        """Where ``clf``'s classes sit in ``classes_`` (None: the same tuple), kept per
        context for as long as neither class tuple is replaced (a refit)."""
        cache: dict[str, tuple[Any, Any, npt.NDArray[np.intp] | None]] = \
            self.__dict__.setdefault("_columns_cache", {})
        known = cache.get(key)
        if known is not None and known[0] is self.classes_ and known[1] is clf.classes_:
            return known[2]
        columns: npt.NDArray[np.intp] | None = None
        if tuple(clf.classes_) != tuple(self.classes_):
            columns = np.searchsorted(np.asarray(self.classes_), np.asarray(clf.classes_))
        cache[key] = (self.classes_, clf.classes_, columns)
        return columns

    def predict_proba(self, Xs: Mapping[str, npt.ArrayLike]) -> F64Array:
        """Weighted, renormalised sum over the given contexts ``(n, n_classes)``.

        Contexts missing from ``Xs`` are left out and the remaining weights renormalised.
        """
        keys = [k for k in Xs if k in self.classifiers_]
        unknown = [k for k in Xs if k not in self.classifiers_]
        if unknown:
            raise ModelError(f"contexts not in the model: {', '.join(unknown)}")
        if not keys:
            raise ModelError("predict: no contexts given")
        return self.combine({k: self.context_proba(k, Xs[k]) for k in keys})

    def combine(self, per_context: Mapping[str, F64Array]) -> F64Array:
        """:meth:`predict_proba` from the contexts' :meth:`context_proba` ``(n, n_classes)``
        (computed once by a caller that needs them too, e.g. the belief fusion)."""
        total = None
        for k, p in per_context.items():
            contribution = self.weights_[k] * p
            total = contribution if total is None else total + contribution
        if total is None:
            raise ModelError("predict: no contexts given")
        sums = total.sum(axis=1, keepdims=True)
        sums[sums <= 0] = 1.0
        return total / sums  # type: ignore[no-any-return]

    def predict(self, Xs: Mapping[str, npt.ArrayLike]) -> StrArray:
        """Labels ``(n,)`` = argmax of :meth:`predict_proba`."""
        labels: StrArray = np.asarray(self.classes_, dtype=np.str_)[
            np.argmax(self.predict_proba(Xs), axis=1)
        ]
        return labels
