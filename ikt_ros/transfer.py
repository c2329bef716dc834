"""Source + target data -> a trained target model (target-only baseline, KEMA or EDN).

One code path trains the models that ``ikt evaluate`` scores and that ``ikt train`` writes to a
bundle. For every context pair ``(source context, target context)``:

``baseline``
    the target's own (augmented) rows train its recogniser.
``kema``
    KEMA aligns the source and target rows in a shared latent space, with labels given by the
    correspondence (object names for ``object``, property classes for ``property``); the
    recogniser is trained on ``[Z_source; Z_target]`` and new target trials are projected with
    the target's projection (METHOD.md, KEMA step 5-6).
``gated``
    the candidates of ``gate_methods`` trained on the same rows, mixed per context by weights
    chosen from training-time evidence only (:mod:`ikt_ros.gating`).
``edn``
    an encoder-decoder network maps source rows to the target's feature space, trained on
    pairs with equal correspondence label; the recogniser is trained on the target's real rows
    plus rows generated from the source's rows of every source object.

Several sources at once: the source side of a pair may be a tuple of source contexts (several
contexts of the source robot, ``shake-force+shake-audio -> shake-effort``), and its contexts may
belong to several source robots (:class:`RobotContext`, ``baxter/shake-audio+fetch/shake-audio
-> shake-audio``; the source dataset then holds every source robot, see
:mod:`ikt_ros.sources`). KEMA then aligns all of them and the target in one latent space
(domains ``0..S-1`` the sources, ``S`` the target) and the recogniser is trained on the pooled
projected rows; EDN trains one network per source context (each maps its own feature space into
the target's) and pools the generated rows.

Which source objects may be used is the caller's decision (``source_objects``): the strict
setting excludes the target's test objects; the original paper's setting includes them.
Augmentation (``augment`` trials per object) is applied to source and target training rows
separately, before any pairing.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.augment import augment_trials
from ikt_ros.catalogue import task_labels
from ikt_ros.dataset import FeatureDataset, LabeledRows, labeled_rows
from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.recognition import CombinedRecognizer, ContextData, ScalerState
from ikt_ros.records import Context, F64Array


@dataclass(frozen=True)
class RobotContext:
    """A context of a named source robot, when a pair pools the data of several robots."""

    robot: str
    context: Context

    @property
    def key(self) -> str:
        """``<robot>/<behavior>-<modality>``, e.g. ``fetch/shake-audio``."""
        return f"{self.robot}/{self.context.key}"


SourceItem = Context | RobotContext
"""A context of the (default) source robot, or of a named one."""

SourceSide = SourceItem | tuple[SourceItem, ...]
"""One source context, or several whose rows are pooled for one target context."""


def source_contexts(side: SourceSide) -> tuple[SourceItem, ...]:
    """The source contexts of a pair's source side."""
    return side if isinstance(side, tuple) else (side,)


def source_key(side: SourceSide) -> str:
    """``shake-force``; for several source contexts ``shake-force+shake-audio``; with named
    robots ``baxter/shake-audio+fetch/shake-audio``."""
    return "+".join(c.key for c in source_contexts(side))


def resolve_item(item: SourceItem, source_robot: str) -> tuple[str, Context]:
    """``(robot, context)`` of a source item (a plain context belongs to ``source_robot``)."""
    if isinstance(item, RobotContext):
        return item.robot, item.context
    return source_robot, item


def source_robots(source_robot: str | None,
                  pairs: Sequence[tuple[SourceSide, Context]]) -> list[str]:
    """Every source robot the pairs read, in order of first use."""
    out: list[str] = []
    for side, _ in pairs:
        for item in source_contexts(side):
            if isinstance(item, RobotContext):
                robot: str | None = item.robot
            else:
                robot = source_robot
            if robot is not None and robot not in out:
                out.append(robot)
    return out


def available_source_objects(source: FeatureDataset, source_robot: str | None,
                             pairs: Sequence[tuple[SourceSide, Context]]) -> list[str]:
    """Objects any source robot of the pairs explored (sorted); each robot uses its own."""
    names: set[str] = set()
    for robot in source_robots(source_robot, pairs):
        names.update(source.objects(robot))
    return sorted(names)


def source_rows(source: FeatureDataset, source_robot: str, item: SourceItem,
                objects: Sequence[str], task: str) -> LabeledRows:
    """The rows of one source item for the usable ``objects``.

    A plain context needs every object (a missing one is a :class:`DatasetError`); a named
    robot's context takes those of ``objects`` that robot explored (with several source robots
    ``objects`` is the union of theirs).
    """
    robot, context = resolve_item(item, source_robot)
    if isinstance(item, RobotContext):
        own = set(source.objects(robot))
        objects = [o for o in objects if o in own]
    return labeled_rows(source, robot, context, objects, task)


TRANSFER_METHODS: tuple[str, ...] = ("baseline", "kema", "edn", "gated")

KEMA_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"standardize": False, "max_components": 100, "latent_scaling": "domain"},
    "scaled": {"standardize": True, "max_components": 10, "latent_scaling": "domain"},
    "joint": {"standardize": True, "max_components": 10, "latent_scaling": "joint"},
}
"""KEMA configurations: ``paper`` is METHOD.md's (raw features, up to 100 components);
``scaled`` (the default) standardises each domain's features with its training statistics and
keeps the 10 components with the smallest eigenvalues. On the real UR5 cross-context pairs
``scaled`` gains 2-8 points over ``paper`` at 4-20 target objects (docs/results.md)."""


@dataclass(frozen=True)
class TransferOptions:
    """Options shared by training and evaluation (see the module docstring)."""

    method: str = "baseline"
    task: str = "weight"
    correspondence: str = "object"
    classifier: str = "default"
    augment: int = 0
    seed: int = 0
    edn_epochs: int = 1000
    device: str = "cpu"
    torch_threads: int = 0
    kema_preset: str = "scaled"
    kema_params: Mapping[str, Any] = field(default_factory=dict)
    edn_params: Mapping[str, Any] = field(default_factory=dict)
    gate_methods: tuple[str, ...] = ("baseline", "kema")
    gate_params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in TRANSFER_METHODS:
            raise ConfigError(
                f"method {self.method!r}: expected one of {', '.join(TRANSFER_METHODS)}"
            )
        if self.kema_preset not in KEMA_PRESETS:
            raise ConfigError(
                f"KEMA preset {self.kema_preset!r}: expected one of {', '.join(KEMA_PRESETS)}"
            )
        if self.correspondence not in ("object", "property"):
            raise ConfigError(
                f"correspondence {self.correspondence!r}: expected 'object' or 'property'"
            )
        bad = [m for m in self.gate_methods if m not in TRANSFER_METHODS[:3]]
        if bad or not self.gate_methods or len(set(self.gate_methods)) != len(self.gate_methods):
            raise ConfigError(
                f"gate methods {','.join(self.gate_methods)!r}: expected distinct names "
                "among baseline, kema, edn"
            )


@dataclass
class TransferModel:
    """A trained target model: per target context a projection (or none) and the recogniser.

    ``projections[target_key]`` is ``None`` (baseline and EDN: the recogniser reads the target's
    own features) or a fitted KEMA whose domain 1 is the target. ``pairs`` maps each target
    context key to its source context key.
    """

    options: TransferOptions
    pairs: dict[str, str]
    recognizer: CombinedRecognizer
    projections: dict[str, Any] = field(default_factory=dict)
    generators: dict[str, Any] = field(default_factory=dict)

    @property
    def classes(self) -> tuple[str, ...]:
        """Class labels of the recognised property."""
        return self.recognizer.classes_

    def latent(self, key: str, X: npt.ArrayLike) -> F64Array:
        """What the recogniser of target context ``key`` reads for target rows ``X``."""
        x = np.asarray(X, dtype=np.float64)
        projection = self.projections.get(key)
        if projection is None:
            return x
        return np.asarray(projection.transform(x, domain=projection.target_domain),
                          dtype=np.float64)

    def predict_proba(self, Xs: Mapping[str, npt.ArrayLike]) -> F64Array:
        """Combined class probabilities ``(n, n_classes)`` for target rows keyed by context."""
        return self.recognizer.predict_proba({k: self.latent(k, X) for k, X in Xs.items()})

    def context_proba(self, key: str, X: npt.ArrayLike) -> F64Array:
        """One context's probabilities ``(n, n_classes)``."""
        return self.recognizer.context_proba(key, self.latent(key, X))

    def predict(self, Xs: Mapping[str, npt.ArrayLike]) -> npt.NDArray[np.str_]:
        """Predicted labels ``(n,)``."""
        labels: npt.NDArray[np.str_] = np.asarray(self.classes, dtype=np.str_)[
            np.argmax(self.predict_proba(Xs), axis=1)
        ]
        return labels


def context_notes(target: Sequence[Context], source: Sequence[Context]) -> list[str]:
    """What a transfer between these contexts leaves out, one note per kind.

    Contexts are matched by name (``<behavior>-<modality>``), so a target robot the simulator
    does not know shares with a source every context both explored. Source behaviors or
    modalities the target lacks are skipped; target contexts the source lacks are not trained
    by a transfer method (``--method baseline`` trains them target-only).
    """
    t_set, s_set = set(target), set(source)
    notes = []
    for kind, attr in (("behavior", "behavior"), ("modality", "modality")):
        t_names = {getattr(c, attr) for c in t_set}
        missing = sorted({getattr(c, attr) for c in s_set} - t_names)
        if missing:
            notes.append(f"source {kind}(s) {', '.join(missing)} not in the target: skipped")
    t_names_b, t_names_m = {c.behavior for c in t_set}, {c.modality for c in t_set}
    rest = sorted(c.key for c in s_set - t_set
                  if c.behavior in t_names_b and c.modality in t_names_m)
    if rest:
        notes.append(f"source context(s) {', '.join(rest)} not in the target: skipped")
    untrained = sorted(c.key for c in t_set - s_set)
    if untrained:
        notes.append(f"target context(s) {', '.join(untrained)} not in the source: not trained "
                     "(--method baseline trains them from the target alone)")
    return notes


def _augmented(rows: LabeledRows, k: int, task: str, rng: np.random.Generator) -> LabeledRows:
    if k <= 0:
        return rows
    aug = augment_trials(rows.X, rows.groups, k=k, rng=rng)
    groups = rows.groups[aug.origin]
    return LabeledRows(
        X=aug.X,
        y=rows.y[aug.origin],
        groups=groups,
        trials=np.where(aug.generated, -1, rows.trials[aug.origin]),
    )


def _correspondence_labels(rows: LabeledRows, correspondence: str, task: str) -> npt.NDArray[Any]:
    if correspondence == "object":
        return rows.groups
    return np.asarray(task_labels([str(g) for g in rows.groups], task), dtype=np.str_)


MAX_FEATURE_MAGNITUDE = 1e12
"""Largest feature magnitude trained on: far above any real log-mel or effort feature, far below
where squaring in the kernels and scalers overflows (float64 overflows past about 1e154)."""


def _check_trainable(X: F64Array, y: npt.NDArray[Any], where: str, task: str) -> None:
    """:class:`ModelError` for rows a model cannot be trained on (issue 13, classes 7 and 9).

    Non-finite or absurd features would overflow and give a meaningless model; one class
    would give a model that always answers that class with probability 1.
    """
    finite = np.isfinite(X)
    if not finite.all():
        raise ModelError(f"{where}: {int((~finite).sum())} non-finite feature values in "
                         f"{X.shape[0]} rows; refusing to train (re-extract the data)")
    peak = float(np.abs(X).max()) if X.size else 0.0
    if peak > MAX_FEATURE_MAGNITUDE:
        raise ModelError(f"{where}: a feature value of magnitude {peak:.3g} (more than "
                         f"{MAX_FEATURE_MAGNITUDE:g}); refusing to train on implausible data")
    classes = np.unique(y)
    if classes.size < 2:
        raise ModelError(f"{where}: the training objects hold {classes.size} {task} class"
                         f"{'es' if classes.size != 1 else ''}; a recogniser needs at least two "
                         "(it would answer that class with probability 1.0); give objects of "
                         "more classes")


def train_transfer(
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
    jobs: int = 1,
) -> TransferModel:
    """Train the target model of ``options.method`` for every ``(source, target)`` context pair.

    ``target_objects``: the objects the target robot explored (its training objects);
    ``source_objects``: the source robot's objects that may be used (transfer methods only);
    ``target_trials``: restrict the target's trials (identity protocol).
    ``projection_cache``: pass the same dict when training several tasks on the same data.
    With object correspondence the projection (KEMA or EDN) does not depend on the task, so it
    is fitted once per context pair and reused; only the recognisers are trained per task (a
    recogniser is kept there too, :func:`fit_recognizer`: the ``gated`` model's KEMA
    candidate and the ``kema`` model trained on the same rows share one).
    ``jobs``: worker processes for the projection fits (KEMA, EDN; one torch thread each); the
    same model as ``jobs=1`` with ``torch_threads=1`` (each fit is deterministic in its rows,
    seed and thread count; with ``torch_threads=1`` a KEMA fit also runs BLAS on one thread).
    """
    if options.method == "gated":
        from ikt_ros.gating.model import train_gated  # gating builds on this module

        return train_gated(options, target, target_robot, target_objects, pairs, source=source,
                           source_robot=source_robot, source_objects=source_objects,
                           target_trials=target_trials, projection_cache=projection_cache)
    rng = np.random.default_rng(options.seed)
    needs_source = options.method != "baseline"
    if needs_source and (source is None or source_robot is None or not source_objects):
        raise ModelError(f"method {options.method!r} needs source data and source objects")
    data: dict[str, ContextData] = {}
    projections: dict[str, Any] = {}
    generators: dict[str, Any] = {}
    # The rows of every pair first, in order (one random stream for the augmentation), then
    # the projections: the fits are independent, so with ``jobs > 1`` they run in parallel.
    if not needs_source:
        for t_ctx, t_rows in _target_rows(options, target, target_robot, target_objects, pairs,
                                          target_trials, rng):
            data[t_ctx.key] = ContextData(t_rows.X, t_rows.y, t_rows.groups, t_rows.trials)
        work: list[tuple[Context, LabeledRows, list[LabeledRows], tuple[Any, ...] | None,
                         Any]] = []
    else:
        assert source is not None and source_robot is not None
        work = [
            (w.target_context, w.t_rows, w.s_rows, w.key,
             projection_cache.get(w.key) if projection_cache is not None and w.key else None)
            for w in projection_work(options, target, target_robot, target_objects, pairs,
                                     source=source, source_robot=source_robot,
                                     source_objects=source_objects, target_trials=target_trials)
        ]
    fresh = [i for i, w in enumerate(work) if w[4] is None]
    fitted: dict[int, tuple[Any, ContextData]] = {}
    if jobs > 1 and len(fresh) > 1:
        from ikt_ros.evaluation.runner import run_units

        worker = dataclasses.replace(options, torch_threads=1)  # one thread per worker
        results = run_units(fit_projection, [(worker, work[i][2], work[i][1]) for i in fresh],
                            jobs=jobs, desc=f"fitting {options.method}", progress=False)
        fitted = dict(zip(fresh, results, strict=True))
    for i, (t_ctx, t_rows, s_rows, key, cached) in enumerate(work):
        projection, ctx_data = fitted.get(i) or fit_projection(options, s_rows, t_rows, cached)
        if options.method == "kema":
            projections[t_ctx.key] = projection
        else:
            generators[t_ctx.key] = projection
        if projection_cache is not None and key is not None:
            projection_cache[key] = projection
        data[t_ctx.key] = ctx_data
    # Class balancing helps a target-only recogniser trained on a few, unevenly drawn objects;
    # the transfer recognisers learn mostly from the source's rows of every object, where it
    # cost 3-7 points on the real UR5 pairs (docs/results.md), so they keep natural weights.
    recognizer = fit_recognizer(options.classifier, options.seed, options.method == "baseline",
                                data, projection_cache)
    return TransferModel(
        options=options,
        pairs={t.key: source_key(s) for s, t in pairs},
        recognizer=recognizer,
        projections=projections,
        generators=generators,
    )


def _data_digest(data: Mapping[str, ContextData]) -> bytes:
    """A hash of every context's rows (key, X, y, groups, trials: shapes, dtypes, bytes)."""
    h = hashlib.blake2b(digest_size=16)
    for key, d in data.items():
        h.update(repr(key).encode())
        for a in (d.X, d.y, d.groups, d.trials):
            if a is None:
                h.update(b"none")
                continue
            arr = np.ascontiguousarray(a)
            if arr.dtype.kind == "O":  # hash the values, not the objects' addresses
                arr = np.ascontiguousarray(arr.astype(np.str_))
            h.update(repr((arr.shape, arr.dtype.str)).encode())
            h.update(arr.data)
    return h.digest()


def fit_recognizer(kind: str, seed: int, balanced: bool, data: Mapping[str, ContextData],
                   cache: dict[tuple[Any, ...], Any] | None = None) -> CombinedRecognizer:
    """``CombinedRecognizer(kind, seed, balanced).fit(data)``, or the recogniser fitted earlier
    on the same rows with the same options, from ``cache`` (a training's projection cache).

    The ``gated`` model's KEMA candidate is trained on the rows the ``kema`` model's
    recogniser is (same projections, same augmented rows): trained beside it, it reuses that
    fit (the same object; a fit is deterministic in its rows and options) instead of fitting
    its 6 SVMs per context again. Callers must not modify the recogniser it returns.
    """
    key = ("recognizer", kind, seed, balanced, _data_digest(data)) if cache is not None else None
    if cache is not None and key in cache:
        cached: CombinedRecognizer = cache[key]
        return cached
    recognizer = CombinedRecognizer(kind=kind, seed=seed, balanced=balanced).fit(data)
    if cache is not None and key is not None:
        cache[key] = recognizer
    return recognizer


@dataclass(frozen=True)
class ProjectionWork:
    """The rows one context pair's projection is fitted on (:func:`projection_work`).

    ``key``: the projection cache key (``None`` with property correspondence, never cached).
    """

    target_context: Context
    t_rows: LabeledRows
    s_rows: list[LabeledRows]
    key: tuple[Any, ...] | None


def _target_rows(
    options: TransferOptions, target: FeatureDataset, target_robot: str,
    target_objects: Sequence[str], pairs: Sequence[tuple[SourceSide, Context]],
    target_trials: Sequence[int] | None, rng: np.random.Generator,
) -> Iterator[tuple[Context, LabeledRows]]:
    for _, t_ctx in pairs:
        t_rows = labeled_rows(
            target, target_robot, t_ctx, target_objects, options.task, trial_subset=target_trials
        )
        _check_trainable(t_rows.X, t_rows.y, f"target {target_robot} {t_ctx.key}", options.task)
        yield t_ctx, _augmented(t_rows, options.augment, options.task, rng)


def projection_work(
    options: TransferOptions,
    target: FeatureDataset,
    target_robot: str,
    target_objects: Sequence[str],
    pairs: Sequence[tuple[SourceSide, Context]],
    *,
    source: FeatureDataset,
    source_robot: str,
    source_objects: Sequence[str],
    target_trials: Sequence[int] | None = None,
) -> list[ProjectionWork]:
    """The rows (augmented: target, then source, pair by pair, from one seeded stream) that
    :func:`train_transfer` fits each pair's projection on, with the cache key it uses; a caller
    may fit them elsewhere (:func:`fit_projection`) and hand them in through the cache."""
    rng = np.random.default_rng(options.seed)
    out = []
    for (s_ctx, _), (t_ctx, t_rows) in zip(
        pairs, _target_rows(options, target, target_robot, target_objects, pairs,
                            target_trials, rng), strict=True):
        s_rows = []
        for c in source_contexts(s_ctx):
            rows = source_rows(source, source_robot, c, source_objects, options.task)
            robot, context = resolve_item(c, source_robot)
            _check_trainable(rows.X, rows.y, f"source {robot} {context.key}", options.task)
            s_rows.append(_augmented(rows, options.augment, options.task, rng))
        key: tuple[Any, ...] | None = None
        if options.correspondence == "object":
            key = (options.method, s_ctx, t_ctx, tuple(target_objects), tuple(source_objects),
                   options.augment, options.seed, options.kema_preset, options.edn_epochs,
                   tuple(sorted(options.kema_params.items())),
                   tuple(sorted((k, str(v)) for k, v in options.edn_params.items())))
        out.append(ProjectionWork(t_ctx, t_rows, s_rows, key))
    return out


class ScaledKEMA:
    """KEMA with optional input standardisation and joint latent z-scoring.

    ``scalers[d]`` standardises domain ``d``'s raw features with its training statistics
    before the kernel (raw features mix units within a domain: force x/y/z, joints with
    different loads, so the RBF distance would follow the largest-range channels).
    ``latent`` = ``(mean, std)`` re-scales every domain's latent rows with statistics pooled
    over all domains' training rows instead of KEMA's per-domain z-scoring, which shifts a
    domain whose training objects have another class balance (a target that explored one
    object per class against a source that explored all) away from the other domains.
    Stored as KEMA's arrays plus ``in_mean_<d>``, ``in_scale_<d>``, ``latent_mean``,
    ``latent_std``.
    """

    def __init__(self, kema: Any, scalers: list[ScalerState],
                 latent: tuple[F64Array, F64Array] | None = None) -> None:
        self.kema = kema
        self.scalers = scalers
        self.latent = latent

    @property
    def target_domain(self) -> int:
        """Index of the target's domain: the last (1 with one source)."""
        return len(self.scalers) - 1

    def raw_latent(self, X: npt.ArrayLike, domain: int) -> F64Array:
        """``K_d(X_d, x) E_d`` before any z-scoring ``(n, n_components)``."""
        x = self.scalers[domain].transform(np.asarray(X, dtype=np.float64))
        z = np.asarray(self.kema.transform(x, domain=domain), dtype=np.float64)
        return z * self.kema.std_[domain] + self.kema.mean_[domain]  # type: ignore[no-any-return]

    def transform(self, X: npt.ArrayLike, domain: int) -> F64Array:
        """Latent rows of domain ``domain`` ``(n, n_components)``, scaled as configured."""
        if self.latent is None:
            x = self.scalers[domain].transform(np.asarray(X, dtype=np.float64))
            return np.asarray(self.kema.transform(x, domain=domain), dtype=np.float64)
        mean, std = self.latent
        return (self.raw_latent(X, domain) - mean) / std

    def to_arrays(self) -> dict[str, npt.NDArray[Any]]:
        """KEMA's arrays plus the input scalers and the joint latent statistics."""
        out: dict[str, npt.NDArray[Any]] = dict(self.kema.to_arrays())
        for d, scaler in enumerate(self.scalers):
            out[f"in_mean_{d}"] = scaler.mean
            out[f"in_scale_{d}"] = scaler.scale
        if self.latent is not None:
            out["latent_mean"], out["latent_std"] = self.latent
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, npt.NDArray[Any]]) -> ScaledKEMA:
        """Inverse of :meth:`to_arrays`."""
        from ikt_ros.projection.kema import KEMA

        extra = ("in_", "latent_")
        kema = KEMA.from_arrays({k: v for k, v in arrays.items() if not k.startswith(extra)})
        scalers = []
        for d in range(int(arrays["n_domains"])):
            if f"in_mean_{d}" in arrays:
                scalers.append(ScalerState(mean=arrays[f"in_mean_{d}"],
                                           scale=arrays[f"in_scale_{d}"]))
            else:
                scalers.append(ScalerState.identity(kema.n_features_in_[d]))
        latent = None
        if "latent_mean" in arrays:
            latent = (arrays["latent_mean"], arrays["latent_std"])
        return cls(kema, scalers, latent)


def fit_projection(
    options: TransferOptions, s_rows: Sequence[LabeledRows], t_rows: LabeledRows,
    fitted: Any = None,
) -> tuple[Any, ContextData]:
    """KEMA or EDN (``options.method``) for one context pair and the recogniser's rows; a
    module-level function, so :func:`ikt_ros.evaluation.runner.run_units` can send it to a
    worker process (``fitted``: a projection to reuse instead)."""
    if options.method == "kema":
        if options.torch_threads == 1 and fitted is None:
            # one thread for BLAS too: a loky worker limits BLAS to one thread, and eigh's
            # result differs in the last digits between thread counts
            from threadpoolctl import threadpool_limits

            with threadpool_limits(limits=1):
                return _fit_kema(options, s_rows, t_rows, fitted)
        return _fit_kema(options, s_rows, t_rows, fitted)
    return _fit_edn(options, s_rows, t_rows, fitted)


def _fit_kema(
    options: TransferOptions, s_rows: LabeledRows | Sequence[LabeledRows], t_rows: LabeledRows,
    fitted: Any = None,
) -> tuple[Any, ContextData]:
    """KEMA over the source rows (one or several domains) and the target's (the last domain);
    the recogniser's rows are ``[Z_source_0; ...; Z_target]``."""
    from ikt_ros.projection.kema import KEMA

    domains = [s_rows] if isinstance(s_rows, LabeledRows) else list(s_rows)
    domains.append(t_rows)
    y = np.concatenate([r.y for r in domains])
    groups = np.concatenate([r.groups for r in domains])
    if fitted is not None:
        Z = np.vstack([fitted.transform(r.X, domain=d) for d, r in enumerate(domains)])
        return fitted, ContextData(Z, y, groups, _target_trials(domains))

    params = {**KEMA_PRESETS[options.kema_preset], **options.kema_params}
    params.setdefault("random_state", options.seed)
    standardize = bool(params.pop("standardize"))
    joint_latent = params.pop("latent_scaling") == "joint"
    kema = ScaledKEMA(KEMA(**params), [
        ScalerState.fit(r.X) if standardize else ScalerState.identity(r.X.shape[1])
        for r in domains
    ])
    ys = [_correspondence_labels(r, options.correspondence, options.task) for r in domains]
    kema.kema.fit([kema.scalers[d].transform(r.X) for d, r in enumerate(domains)], ys)
    if joint_latent:
        raw = np.vstack([kema.raw_latent(r.X, d) for d, r in enumerate(domains)])
        std = raw.std(axis=0)
        std[std < 1e-12] = 1.0
        kema.latent = (raw.mean(axis=0), std)
    Z = np.vstack([kema.transform(r.X, domain=d) for d, r in enumerate(domains)])
    return kema, ContextData(Z, y, groups, _target_trials(domains))


def _fit_edn(
    options: TransferOptions, s_rows: LabeledRows | Sequence[LabeledRows], t_rows: LabeledRows,
    fitted: Any = None,
) -> tuple[Any, ContextData]:
    """One EDN per source domain; the recogniser's rows are ``[X_target; generated_0; ...]``.

    Returns the EDN for one source, else the list of EDNs (one per source, in order).
    """
    if not isinstance(s_rows, LabeledRows):
        sources = list(s_rows)
        if len(sources) == 1:
            return _fit_edn(options, sources[0], t_rows, fitted)
        edns, parts = [], []
        for i, rows in enumerate(sources):
            edn, part = _fit_edn(options, rows, t_rows, None if fitted is None else fitted[i])
            edns.append(edn)
            parts.append(part)
        n_t = len(t_rows.y)
        return edns, ContextData(
            np.vstack([t_rows.X] + [p.X[n_t:] for p in parts]),
            np.concatenate([t_rows.y] + [p.y[n_t:] for p in parts]),
            np.concatenate([t_rows.groups] + [p.groups[n_t:] for p in parts]),
            np.concatenate([np.asarray(t_rows.trials, dtype=np.int64)]
                           + [np.full(len(p.y) - n_t, -1, dtype=np.int64) for p in parts]),
        )
    from ikt_ros.projection.edn import EDN, set_torch_threads

    if options.torch_threads:
        set_torch_threads(options.torch_threads)
    params = dict(options.edn_params)
    params.setdefault("epochs", options.edn_epochs)
    params.setdefault("seed", options.seed)
    params.setdefault("device", options.device)
    edn = fitted
    if edn is None:
        edn = EDN(**params)
        edn.fit(
            s_rows.X,
            _correspondence_labels(s_rows, options.correspondence, options.task),
            t_rows.X,
            _correspondence_labels(t_rows, options.correspondence, options.task),
        )
    generated = np.asarray(edn.transform(s_rows.X), dtype=np.float64)
    X = np.vstack([t_rows.X, generated])
    y = np.concatenate([t_rows.y, s_rows.y])
    groups = np.concatenate([t_rows.groups, s_rows.groups])
    trials = np.concatenate([t_rows.trials, np.full(len(s_rows.y), -1, dtype=np.int64)])
    return edn, ContextData(X, y, groups, trials)


def _target_trials(domains: Sequence[LabeledRows]) -> npt.NDArray[np.int64]:
    """Trial index of each ``[source_0; ...; target]`` row for the belief fit: -1 on source
    rows (the target is the last domain)."""
    *sources, target = domains
    return np.concatenate([np.full(len(r.y), -1, dtype=np.int64) for r in sources]
                          + [np.asarray(target.trials, dtype=np.int64)])
