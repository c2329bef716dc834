"""The ``gated`` target model: per context a weighted pool of baseline / KEMA / EDN recognisers.

:func:`train_gated` trains every candidate on the same (augmented) target and source rows,
reads each candidate's out-of-fold evidence on the target's rows (:mod:`ikt_ros.gating.gate`)
and stores per context the gate's weights. :class:`GatedModel` answers like a
:class:`~ikt_ros.transfer.TransferModel`: one context's probabilities pool the
candidates' calibrated probabilities (each read through its own projection) by the gate's rule
(a weighted product of experts by default, :func:`ikt_ros.gating.gate.pool`), and the
contexts are combined with the candidates' context weights mixed by the same gate weights.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.dataset import FeatureDataset, LabeledRows, labeled_rows
from ikt_ros.errors import ModelError
from ikt_ros.gating.gate import GateDecision, GateEvidence, decide, pool
from ikt_ros.recognition import CombinedRecognizer, ContextClassifier, ContextData, OutOfFold
from ikt_ros.records import Context, F64Array
from ikt_ros.transfer import (
    SourceSide,
    TransferModel,
    TransferOptions,
    _augmented,
    _fit_edn,
    _fit_kema,
    fit_recognizer,
    source_contexts,
    source_key,
    source_rows,
)

GATE_CANDIDATES: tuple[str, ...] = ("baseline", "kema")
"""Default candidates. EDN is allowed (``gate_methods``) but off by default: it costs ~10x a
KEMA fit per context on the 2-core development machine and trailed the baseline on two of the
four real pairs (docs/results.md)."""


@dataclass
class GatedModel(TransferModel):
    """``components[m]``: candidate ``m``'s model; ``gates[key]``: the gate of target context
    ``key``; ``context_weights[key]``: normalised weight of the context in the combination."""

    components: dict[str, TransferModel] = field(default_factory=dict)
    gates: dict[str, GateDecision] = field(default_factory=dict)
    context_weights: dict[str, float] = field(default_factory=dict)
    held_out: dict[str, dict[str, OutOfFold]] = field(default_factory=dict, repr=False)
    """``held_out[m][key]``: candidate ``m``'s view of the target's training rows held out
    from its projection too (:func:`held_out_kema_proba`; every context, the gate's evidence),
    in :attr:`classes`' order; set by :func:`train_gated`, not saved in bundles. The ``kema``
    bundle trained beside the gated one fits its belief on it (:func:`held_out_view`)."""

    @property
    def classes(self) -> tuple[str, ...]:
        """Union of the candidates' class labels, sorted."""
        labels: set[str] = set()
        for comp in self.components.values():
            labels.update(comp.classes)
        return tuple(sorted(labels))

    def _mapped(self, comp: TransferModel, key: str, X: npt.ArrayLike) -> F64Array:
        p = comp.context_proba(key, X)
        out = np.zeros((p.shape[0], len(self.classes)))
        out[:, np.searchsorted(np.asarray(self.classes), np.asarray(comp.classes))] = p
        return out

    def context_proba(self, key: str, X: npt.ArrayLike) -> F64Array:
        """One context's gated probabilities ``(n, n_classes)`` (rows sum to 1): the candidates
        pooled by the gate's rule (:func:`ikt_ros.gating.gate.pool`)."""
        gate = self.gates.get(key)
        if gate is None:
            raise ModelError(f"context {key!r} is not in the model "
                             f"(contexts: {', '.join(self.gates)})")
        proba = {m: self._mapped(self.components[m], key, X)
                 for m, w in gate.weights.items() if w > 0}
        return pool(gate.weights, proba, gate.pool)

    def predict_proba(self, Xs: Mapping[str, npt.ArrayLike]) -> F64Array:
        """Context-weighted, renormalised sum over the given contexts ``(n, n_classes)``."""
        unknown = [k for k in Xs if k not in self.gates]
        if unknown:
            raise ModelError(f"contexts not in the model: {', '.join(unknown)}")
        if not Xs:
            raise ModelError("predict: no contexts given")
        total: F64Array | None = None
        for k, X in Xs.items():
            part = self.context_weights.get(k, 0.0) * self.context_proba(k, X)
            total = part if total is None else total + part
        assert total is not None
        sums = total.sum(axis=1, keepdims=True)
        if np.any(sums <= 0):  # every given context has weight 0: equal weights
            total = sum((self.context_proba(k, X) for k, X in Xs.items()),
                        np.zeros_like(total))
            sums = total.sum(axis=1, keepdims=True)
        return total / sums  # type: ignore[no-any-return]


def _class_columns(classes: Sequence[str], clf_classes: Sequence[str]) -> npt.NDArray[np.intp]:
    return np.searchsorted(np.asarray(classes), np.asarray(clf_classes))


def train_gated(
    options: TransferOptions,
    target: FeatureDataset,
    target_robot: str,
    target_objects: Sequence[str],
    pairs: Sequence[tuple[SourceSide, Context]],
    *,
    source: FeatureDataset | None = None,
    source_robot: str | None = None,
    source_objects: Sequence[str] = (),
    target_trials: Sequence[int] | None = None,
    projection_cache: dict[tuple[Any, ...], Any] | None = None,
) -> GatedModel:
    """Train the candidates of ``options.gate_methods`` and gate them per context.

    Same arguments as :func:`ikt_ros.transfer.train_transfer`. Every candidate sees the same
    augmented rows (one random stream, drawn target then source per pair, as KEMA's is).
    """
    methods = tuple(options.gate_methods)
    if not methods:
        raise ModelError("gated: no candidate methods")
    transfer = [m for m in methods if m != "baseline"]
    if transfer and (source is None or source_robot is None or not source_objects):
        raise ModelError(f"gated with {', '.join(transfer)} needs source data and objects")
    rng = np.random.default_rng(options.seed)
    data: dict[str, dict[str, ContextData]] = {m: {} for m in methods}
    projections: dict[str, dict[str, Any]] = {m: {} for m in methods}
    target_slices: dict[str, dict[str, slice]] = {m: {} for m in methods}
    source_slices: dict[str, dict[str, slice]] = {m: {} for m in methods}
    # Every pair's rows first, in the order they were always drawn (one random stream: the
    # target's rows, then the source's, pair by pair), so that the union of the candidates'
    # classes is known before any fit ...
    rows: list[tuple[SourceSide, Context, LabeledRows, list[LabeledRows]]] = []
    for s_ctx, t_ctx in pairs:
        t_rows = labeled_rows(target, target_robot, t_ctx, target_objects, options.task,
                              trial_subset=target_trials)
        t_rows = _augmented(t_rows, options.augment, options.task, rng)
        s_rows: list[LabeledRows] = []
        if transfer:
            assert source is not None and source_robot is not None
            s_rows = [_augmented(source_rows(source, source_robot, c, source_objects,
                                             options.task), options.augment, options.task, rng)
                      for c in source_contexts(s_ctx)]
        rows.append((s_ctx, t_ctx, t_rows, s_rows))
    classes = _candidate_classes(rows, bool(transfer))
    # ... and each context's held-out KEMA folds (the gate's honest evidence for KEMA, round
    # 5; where KEMA keeps weight, what the belief is fitted on) are fitted right after that
    # context's full KEMA fit, while KEMA's per-process memo still holds the context's source
    # kernel factors (fitted after every context's full fit, each context's source factor
    # was computed twice: a 950-row eigh, 0.4-1 s loaded, 21 times in the demo's unit)
    held_out: dict[str, F64Array] = {}
    for s_ctx, t_ctx, t_rows, s_rows in rows:
        n_t = len(t_rows.y)
        if "baseline" in methods:
            data["baseline"][t_ctx.key] = ContextData(t_rows.X, t_rows.y, t_rows.groups,
                                                      t_rows.trials)
            target_slices["baseline"][t_ctx.key] = slice(0, n_t)
        if not transfer:
            continue
        n_s = sum(len(r.y) for r in s_rows)
        for m in transfer:
            sub = dataclasses.replace(options, method=m)
            cache_key: tuple[Any, ...] | None = None
            if projection_cache is not None and options.correspondence == "object":
                # the key train_transfer gives the same fit (same rows, same options), so a
                # KEMA fitted for the ``kema`` bundle is reused by the ``gated`` one
                cache_key = (
                    m, s_ctx, t_ctx, tuple(target_objects), tuple(source_objects),
                    options.augment, options.seed, options.kema_preset, options.edn_epochs,
                    tuple(sorted(options.kema_params.items())),
                    tuple(sorted((k, str(v)) for k, v in options.edn_params.items())))
            cached = (projection_cache.get(cache_key)
                      if projection_cache is not None and cache_key else None)
            if m == "kema":
                fitted, ctx_data = _fit_kema(sub, s_rows, t_rows, cached)
                target_slices[m][t_ctx.key] = slice(n_s, n_s + n_t)
                source_slices[m][t_ctx.key] = slice(0, n_s)
            else:
                fitted, ctx_data = _fit_edn(sub, s_rows, t_rows, cached)
                target_slices[m][t_ctx.key] = slice(0, n_t)
                source_slices[m][t_ctx.key] = slice(n_t, n_t + n_s)
            if projection_cache is not None and cache_key is not None:
                projection_cache[cache_key] = fitted
            projections[m][t_ctx.key] = fitted
            data[m][t_ctx.key] = ctx_data
            if m == "kema" and options.correspondence == "object":
                held_out[t_ctx.key] = held_out_kema_proba(
                    options, s_rows, t_rows, classes, projection_cache,
                    (s_ctx, t_ctx.key, tuple(target_objects), tuple(source_objects)))
    components: dict[str, TransferModel] = {}
    for m in methods:
        recognizer = fit_recognizer(options.classifier, options.seed, m == "baseline", data[m],
                                    projection_cache)
        components[m] = TransferModel(
            options=dataclasses.replace(options, method=m),
            pairs={t.key: source_key(s) for s, t in pairs},
            recognizer=recognizer,
            projections=projections[m] if m == "kema" else {},
            generators=projections[m] if m == "edn" else {},
        )
    model = GatedModel(options=options, pairs={t.key: source_key(s) for s, t in pairs},
                       recognizer=components[methods[0]].recognizer, components=components)
    if model.classes != classes:  # the candidates' classes are their rows' labels
        raise ModelError(f"gated: candidates' classes {model.classes} are not their rows' "
                         f"labels {classes}")
    for _, t_ctx in pairs:
        key = t_ctx.key
        model.gates[key] = decide(
            _evidence(components, data, target_slices, source_slices, key, classes,
                      {"kema": held_out[key]} if key in held_out else {}),
            options.gate_params)
    raw = {key: sum(w * components[m].recognizer.weights_[key]
                    for m, w in model.gates[key].weights.items()) for key in model.gates}
    total = sum(raw.values())
    model.context_weights = ({k: v / total for k, v in raw.items()} if total > 0 else
                             {k: 1.0 / len(raw) for k in raw})
    model.recognizer = facade(model, pooled_oof(
        model, data, target_slices,
        {"kema": {k: p for k, p in held_out.items()
                  if model.gates[k].weights.get("kema", 0.0) > 0}}))
    if held_out:
        ref = data["kema"]
        model.held_out = {"kema": {
            key: OutOfFold(p, np.asarray(ref[key].y[target_slices["kema"][key]], dtype=np.str_),
                           np.asarray(ref[key].groups[target_slices["kema"][key]],
                                      dtype=np.str_),
                           _trials(ref[key], target_slices["kema"][key], len(p)),
                           _true_class_seen(p, ref[key].y[target_slices["kema"][key]], classes))
            for key, p in held_out.items()}}
    return model


def _candidate_classes(rows: Sequence[tuple[Any, Any, LabeledRows, Sequence[LabeledRows]]],
                       transfer: bool) -> tuple[str, ...]:
    """The union of the labels of every pair's target rows (and, with a transfer candidate,
    source rows), sorted: :attr:`GatedModel.classes` of the candidates trained on them (each
    recogniser's classes are the labels of its rows; EDN's generated rows carry source
    labels)."""
    labels: set[str] = set()
    for _, _, t_rows, s_rows in rows:
        labels.update(str(v) for v in t_rows.y.tolist())
        if transfer:
            for r in s_rows:
                labels.update(str(v) for v in r.y.tolist())
    return tuple(sorted(labels))


def _trials(d: ContextData, rows: slice, n: int) -> npt.NDArray[np.int64]:
    """``(n,)`` trial indices of ``d``'s rows ``rows`` (all ``-1`` when unknown)."""
    t = d.trials
    return np.full(n, -1, dtype=np.int64) if t is None else np.asarray(t[rows], dtype=np.int64)


def _true_class_seen(proba: F64Array, y: npt.ArrayLike, classes: Sequence[str]
                     ) -> npt.NDArray[np.bool_]:
    """``(n,)``: the row's true class has a probability above 0 (its fold knew the class)."""
    idx = np.searchsorted(np.asarray(classes), np.asarray(y, dtype=np.str_))
    idx = np.clip(idx, 0, len(classes) - 1)
    return np.asarray((np.asarray(classes)[idx] == np.asarray(y, dtype=np.str_))
                      & (proba[np.arange(len(idx)), idx] > 0))


HELD_OUT_FOLDS = 5
"""Folds of the target's objects for :func:`held_out_kema_proba`."""


def held_out_kema_proba(options: TransferOptions, s_rows: Sequence[LabeledRows],
                        t_rows: LabeledRows, classes: Sequence[str],
                        cache: dict[tuple[Any, ...], Any] | None = None,
                        cache_key: tuple[Any, ...] = ()) -> F64Array:
    """KEMA's probabilities of the target's rows ``(n_t, len(classes))``, each row from a
    KEMA *and* a recogniser fitted without its object (:data:`HELD_OUT_FOLDS` folds of the
    target's objects).

    The recogniser's own out-of-fold probabilities are not held out from the projection: with
    object correspondence KEMA aligns a held-out object's target rows with its source rows, so
    they look far better than a novel object's (whose source rows it has, as here, but whose
    target rows it never aligned) (simulated demo, seed 1: mean per-context
    accuracy 63.5 % out of fold, 51.9 % on the novel objects). A belief calibrated on them is
    overconfident. The fold fits do not depend on the property: ``cache`` keeps them.
    """
    objects = list(dict.fromkeys(str(g) for g in t_rows.groups))
    out = np.zeros((len(t_rows.y), len(classes)))
    folds = [objects[i::HELD_OUT_FOLDS] for i in range(min(HELD_OUT_FOLDS, len(objects)))]
    sub = dataclasses.replace(options, method="kema")
    for fold in folds:
        held = np.isin(t_rows.groups, fold)
        fit = LabeledRows(t_rows.X[~held], t_rows.y[~held], t_rows.groups[~held],
                          t_rows.trials[~held])
        key = ("kema-held-out", *cache_key, tuple(fold), options.augment, options.seed,
               options.kema_preset, tuple(sorted(options.kema_params.items())))
        cached = cache.get(key) if cache is not None else None
        kema, ctx_data = _fit_kema(sub, s_rows, fit, cached)
        if cache is not None:
            cache[key] = kema
        # only its probabilities are read: no resubstitution accuracy (the fold's SVM
        # predicting every one of its training rows again)
        clf = ContextClassifier(options.classifier, seed=options.seed, balanced=False).fit(
            ctx_data.X, ctx_data.y, ctx_data.groups, score_training=False)
        Z = kema.transform(t_rows.X[held], domain=len(s_rows))
        out[np.ix_(np.flatnonzero(held), _class_columns(classes, clf.classes_))] = \
            clf.predict_proba(Z)
    return out


def facade(model: GatedModel, oof: Mapping[str, OutOfFold] | None = None) -> CombinedRecognizer:
    """A recogniser view of a gated model for code that reads ``model.recognizer``: the
    context keys (first candidate's classifiers), the gated context weights and the union of
    classes. Probabilities come from :meth:`GatedModel.context_proba`, not from it.

    ``oof``: the gated out-of-fold view of the target's rows (:func:`pooled_oof`; what the
    belief is fitted and calibrated on); without it (a loaded bundle) there is none."""
    first = next(iter(model.components.values())).recognizer
    return dataclasses.replace(first, weights_=dict(model.context_weights),
                               classes_=model.classes, oof_=dict(oof or {}))


def pooled_oof(model: GatedModel, data: Mapping[str, Mapping[str, ContextData]],
               target_slices: Mapping[str, Mapping[str, slice]],
               held_out: Mapping[str, Mapping[str, F64Array]] | None = None,
               ) -> dict[str, OutOfFold]:
    """Per context, the candidates' out-of-fold probabilities of the target's rows pooled by
    the context's gate, as :meth:`GatedModel.context_proba` pools them at test time.

    ``held_out[m][key]`` ``(n_t, n_classes)``: candidate ``m``'s probabilities held out from
    its projection too (:func:`held_out_kema_proba`), used instead of its recogniser's.

    Without it the belief of a gated bundle would be fitted on (or, with no trial index, fall
    back from) one candidate's probabilities, not on the product of experts it answers with
    (the fallback's posterior was nearly uniform: demo weight ECE 0.40). A row is valid when
    its true class has a probability above 0 (a class the fold's target-only recogniser did
    not know is named by the transfer candidate, as for a novel object's class at test time).
    The gate's weights were chosen on these rows (shrunk towards a prior), so this view is
    slightly optimistic.
    """
    classes = model.classes
    out: dict[str, OutOfFold] = {}
    for key, gate in model.gates.items():
        proba: dict[str, F64Array] = {}
        ref: ContextData | None = None
        rows = slice(0, 0)
        for m, w in gate.weights.items():
            if w <= 0:
                continue
            clf = model.components[m].recognizer.classifiers_[key]
            if clf.oof_proba_ is None:
                break
            rows = target_slices[m][key]
            honest = (held_out or {}).get(m, {}).get(key)
            if honest is not None:
                proba[m] = honest
                ref = data[m][key]
                continue
            p = np.zeros((rows.stop - rows.start, len(classes)))
            p[:, _class_columns(classes, clf.classes_)] = clf.oof_proba_[rows]
            proba[m] = p
            ref = data[m][key]
        else:
            if ref is None or ref.trials is None:
                continue
            pooled = pool(gate.weights, proba, gate.pool)
            y = np.asarray(ref.y[rows], dtype=np.str_)
            idx = np.searchsorted(np.asarray(classes), y)
            valid = pooled[np.arange(len(y)), idx] > 0
            out[key] = OutOfFold(pooled, y, np.asarray(ref.groups[rows], dtype=np.str_),
                                 np.asarray(ref.trials[rows], dtype=np.int64), valid)
    return out


def _evidence(components: Mapping[str, TransferModel],
              data: Mapping[str, Mapping[str, ContextData]],
              target_slices: Mapping[str, Mapping[str, slice]],
              source_slices: Mapping[str, Mapping[str, slice]],
              key: str, classes: Sequence[str],
              held_out: Mapping[str, F64Array] | None = None) -> GateEvidence:
    """The gate's evidence for context ``key``: every candidate's out-of-fold probabilities
    of the target's rows, ``held_out[m]`` ``(n_t, len(classes))`` candidate ``m``'s view held
    out from its projection too (:func:`held_out_kema_proba`), the source accuracies."""
    proba: dict[str, F64Array] = {}
    source_accuracy: dict[str, float] = {}
    y_ref: npt.NDArray[np.str_] | None = None
    groups_ref: npt.NDArray[np.str_] | None = None
    for m, comp in components.items():
        clf = comp.recognizer.classifiers_[key]
        rows = target_slices[m][key]
        oof = clf.oof_proba_
        n = rows.stop - rows.start
        p = np.zeros((n, len(classes)))
        if oof is not None:
            p[:, _class_columns(classes, clf.classes_)] = oof[rows]
        # else: fewer than two objects, no out-of-fold evidence: all-zero rows are never valid
        proba[m] = p
        y = data[m][key].y[rows]
        groups = data[m][key].groups[rows]
        if y_ref is None:
            y_ref, groups_ref = y, groups
        elif not (np.array_equal(y, y_ref) and np.array_equal(groups, np.asarray(groups_ref))):
            raise ModelError(f"gated {key}: candidates' target rows do not line up")
        src = source_slices[m].get(key)
        if src is not None and oof is not None:
            y_src = np.searchsorted(np.asarray(clf.classes_), data[m][key].y[src])
            source_accuracy[m] = float(np.mean(np.argmax(oof[src], axis=1) == y_src))
    assert y_ref is not None and groups_ref is not None
    return GateEvidence(proba=proba, y=np.searchsorted(np.asarray(classes), y_ref),
                        groups=groups_ref, source_accuracy=source_accuracy,
                        chance=1.0 / max(len(classes), 1), held_out=dict(held_out or {}))


def held_out_view(recognizer: CombinedRecognizer, gated: GatedModel, method: str = "kema",
                  ) -> tuple[dict[str, OutOfFold], list[str]]:
    """``recognizer``'s out-of-fold view (``oof_``) with every context that ``gated`` held out
    from ``method``'s projection too (:attr:`GatedModel.held_out`) replaced by that view, in
    ``recognizer.classes_``' order; and the keys replaced.

    ``recognizer`` is the ``method`` bundle's own (trained on the same augmented rows as the
    gated model's candidate, which :func:`train_gated` checks row by row here: a mismatch
    raises). Every context ``gated`` holds out is replaced (since gate round 5's evidence,
    every context of the target, whatever weight the gate gives ``method``).
    """
    held = gated.held_out.get(method, {})
    out = dict(recognizer.oof_)
    replaced: list[str] = []
    if held and not set(gated.classes) <= set(recognizer.classes_):
        raise ModelError(f"held-out view: classes {gated.classes} not all in "
                         f"{recognizer.classes_}")
    cols = _class_columns(recognizer.classes_, gated.classes)
    for key, own in recognizer.oof_.items():
        h = held.get(key)
        if h is None:
            continue
        mine, theirs = own.trials >= 0, h.trials >= 0  # the target's recorded trials
        if (mine.sum() != theirs.sum() or not np.array_equal(own.y[mine], h.y[theirs])
                or not np.array_equal(own.groups[mine], h.groups[theirs])
                or not np.array_equal(own.trials[mine], h.trials[theirs])):
            raise ModelError(f"held-out view {key}: the {method} recogniser's target rows do "
                             "not line up with the gated model's")
        proba = np.zeros((int(theirs.sum()), len(recognizer.classes_)))
        proba[:, cols] = h.proba[theirs]
        out[key] = OutOfFold(proba, h.y[theirs], h.groups[theirs], h.trials[theirs],
                             h.valid[theirs])
        replaced.append(key)
    return out, replaced


HELD_OUT_VIEW = "held out from the projection (the gated model's KEMA fold fits)"
"""``manifest["belief"]["fitted_on"]`` of a KEMA bundle fitted on :func:`held_out_view`."""


def with_held_out_view(models: Mapping[str, TransferModel], gated: Mapping[str, GatedModel],
                       method: str = "kema") -> tuple[dict[str, TransferModel], dict[str, Any]]:
    """``method``'s task models with their recognisers' out-of-fold view replaced by the gated
    models' held-out view of the same task (:func:`held_out_view`; no new fit), and what to
    record in ``manifest["belief"]`` (``fitted_on``; ``held_out_contexts`` per task).

    A task whose gated model held nothing out keeps its recogniser's view (listed with 0)."""
    out: dict[str, TransferModel] = {}
    counts: dict[str, int] = {}
    for task, model in models.items():
        g = gated.get(task)
        if g is None or not g.held_out.get(method):
            out[task], counts[task] = model, 0
            continue
        oof, keys = held_out_view(model.recognizer, g, method)
        out[task] = dataclasses.replace(
            model, recognizer=dataclasses.replace(model.recognizer, oof_=oof))
        counts[task] = len(keys)
    fitted_on = HELD_OUT_VIEW if any(counts.values()) else "recogniser out of fold"
    return out, {"fitted_on": fitted_on, "held_out_contexts": counts}
