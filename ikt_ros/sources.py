"""The source side of ``ikt train`` / ``ikt evaluate``: one source dataset, or several robots.

Several ``--source`` datasets (one robot each) are merged into one :class:`FeatureDataset`
holding every source robot, and each pair's source side names its robots' contexts
(:class:`~ikt_ros.transfer.RobotContext`), so :func:`ikt_ros.transfer.train_transfer` aligns
all of them with the target in one KEMA latent space (one domain per source context) and trains
the target's recogniser on the pooled projected rows; EDN trains one network per source context.

``--source-context`` is given once (every source uses those contexts) or once per ``--source``,
in the same order (each source its own contexts, e.g. a robot without usable joint effort pairs
its wrench with the target's effort). Refused with a one-line error: the same dataset twice (by
checksum), two datasets of the same robot, a context a source lacks, and sources whose objects
do not hold the same classes of the task (:func:`check_source_classes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ikt_ros.catalogue import task_labels
from ikt_ros.dataset import FeatureDataset, merge
from ikt_ros.errors import ConfigError, EvaluationError
from ikt_ros.records import Context
from ikt_ros.transfer import (
    RobotContext,
    SourceSide,
    resolve_item,
    source_contexts,
)


@dataclass(frozen=True)
class SourceInfo:
    """One source dataset: where it came from and which robot of it is the source."""

    path: str
    robot: str
    arrays_sha256: str | None
    feature_config_hash: str


@dataclass(frozen=True)
class Sources:
    """The resolved source side: the (merged) dataset, its robots and the context pairs.

    ``dataset`` is ``None`` without ``--source``; ``robot`` is the first source robot (the one a
    plain :class:`~ikt_ros.records.Context` of a pair belongs to).
    """

    dataset: FeatureDataset | None
    infos: tuple[SourceInfo, ...]
    pairs: tuple[tuple[SourceSide, Context], ...]

    @property
    def robot(self) -> str | None:
        """The first source robot, or ``None``."""
        return self.infos[0].robot if self.infos else None

    @property
    def label(self) -> str | None:
        """``baxter`` or, with several sources, ``baxter+fetch`` (for reports)."""
        return "+".join(i.robot for i in self.infos) if self.infos else None

    def manifest(self, objects: Sequence[str] | None) -> list[dict[str, Any]]:
        """Per source: robot, dataset path and checksum, feature configuration, the objects of
        ``objects`` it explored (the ids used; ``None``: only how many objects it holds) and,
        per target context, its source contexts."""
        out = []
        for info in self.infos:
            assert self.dataset is not None
            own = set(self.dataset.objects(info.robot))
            contexts: dict[str, list[str]] = {}
            for side, t_ctx in self.pairs:
                for item in source_contexts(side):
                    robot, ctx = resolve_item(item, self.infos[0].robot)
                    if robot == info.robot:
                        contexts.setdefault(t_ctx.key, []).append(ctx.key)
            entry: dict[str, Any] = {
                "robot": info.robot, "dataset": info.path,
                "dataset_sha256": info.arrays_sha256,
                "feature_config_hash": info.feature_config_hash,
            }
            if objects is None:
                entry["n_objects"] = len(own)
            else:
                entry["objects"] = [o for o in objects if o in own]
            entry["contexts"] = contexts
            out.append(entry)
        return out


def _load_one(path: str, robot: str | None) -> tuple[FeatureDataset, SourceInfo]:
    dataset = FeatureDataset.load(path)
    name = robot or dataset.single_robot()
    config = dataset.feature_config(name)
    if len(dataset.robots) > 1:  # keep only the named robot: the others are not sources
        only = FeatureDataset()
        only.add_robot(name, config)
        for c in dataset.contexts(name):
            b = dataset.block(name, c)
            only.add(name, c, b.X, list(b.objects), b.trials)
        only.arrays_sha256 = dataset.arrays_sha256
        dataset = only
    return dataset, SourceInfo(str(path), name, dataset.arrays_sha256, config.config_hash())


def _per_source(values: Sequence[str] | None, n: int, flag: str) -> list[str | None]:
    """A flag given never, once (for every source) or once per source, in order."""
    if not values:
        return [None] * n
    if len(values) == 1:
        return [values[0]] * n
    if len(values) != n:
        raise ConfigError(f"{flag} given {len(values)} times for {n} --source datasets: give "
                          "it once (for every source) or once per --source, in the same order")
    return list(values)


def _parse_contexts(text: str, flag: str) -> tuple[Context, ...]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names or len(set(names)) != len(names):
        raise EvaluationError(f"{flag} {text!r}: expected one or more distinct B-M contexts, "
                              "comma-separated")
    return tuple(Context.parse(n) for n in names)


def resolve_sources(
    target: FeatureDataset,
    target_robot: str,
    paths: Sequence[str] | None,
    robots: Sequence[str] | None,
    contexts: Sequence[str] | None,
    target_context: str | None,
) -> Sources:
    """Load the ``--source`` datasets and resolve the context pairs (see the module docstring).

    One source: the pairs of :func:`ikt_ros.evaluation.setup.resolve_pairs` (plain contexts).
    Several: every source's contexts, named by robot, on the source side of each pair; without
    ``--source-context`` / ``--target-context`` every target context that all sources have.
    """
    from ikt_ros.evaluation.setup import resolve_pairs

    paths = list(paths or [])
    if len(robots or []) > max(len(paths), 1) or (robots and not paths):
        raise ConfigError(f"--source-robot given {len(robots or [])} times for {len(paths)} "
                          "--source datasets")
    if len(paths) <= 1:
        if contexts is not None and len(contexts) > 1:
            raise ConfigError(f"--source-context given {len(contexts)} times for one source; "
                              "name several contexts of one source comma-separated")
        context = contexts[0] if contexts else None
        if not paths:
            pairs = resolve_pairs(target, target_robot, None, None, context, target_context)
            return Sources(None, (), pairs)
        dataset, info = _load_one(paths[0], robots[0] if robots else None)
        pairs = resolve_pairs(target, target_robot, dataset, info.robot, context,
                              target_context)
        return Sources(dataset, (info,), pairs)

    names = _per_source(robots, len(paths), "--source-robot")
    loaded = [_load_one(p, r) for p, r in zip(paths, names, strict=True)]
    for i, (_, info_i) in enumerate(loaded):
        for _, info_j in loaded[:i]:
            if info_i.arrays_sha256 is not None and info_i.arrays_sha256 == info_j.arrays_sha256:
                raise ConfigError(f"--source {info_i.path} and --source {info_j.path}: the same "
                                  f"dataset (arrays sha256 {info_i.arrays_sha256[:12]}); give "
                                  "each source once")
            if info_i.robot == info_j.robot:
                raise ConfigError(f"--source {info_i.path} and --source {info_j.path}: both are "
                                  f"robot {info_i.robot!r}; several sources must be different "
                                  "robots (extract one robot's sessions into one dataset)")
    dataset = merge(ds for ds, _ in loaded)
    infos = tuple(info for _, info in loaded)
    target_contexts = target.contexts(target_robot)
    if (contexts is None) != (target_context is None):
        raise EvaluationError("give both --source-context and --target-context, or neither")
    if contexts is None or target_context is None:
        shared = [c for c in target_contexts
                  if all(c in dataset.contexts(i.robot) for i in infos)]
        if not shared:
            raise EvaluationError(f"the target and the sources {'+'.join(i.robot for i in infos)}"
                                  " share no context; name a pair")
        pairs = tuple((tuple(RobotContext(i.robot, c) for i in infos), c) for c in shared)
        return Sources(dataset, infos, pairs)
    t = Context.parse(target_context)
    if t not in target_contexts:
        raise EvaluationError(f"target has no {t.key} features")
    items: list[RobotContext] = []
    per_source = _per_source(contexts, len(infos), "--source-context")
    for k, (info, text) in enumerate(zip(infos, per_source, strict=True), 1):
        assert text is not None
        have = dataset.contexts(info.robot)
        for c in _parse_contexts(text, "--source-context"):
            if c not in have:
                raise EvaluationError(
                    f"--source-context: source {k} ({info.path}, robot {info.robot}) has no "
                    f"{c.key} features (it has {', '.join(h.key for h in have) or 'none'})")
            items.append(RobotContext(info.robot, c))
    return Sources(dataset, infos, ((tuple(items), t),))


def check_source_classes(sources: Sources, task: str, objects: Sequence[str] = ()) -> None:
    """:class:`ConfigError` when several sources do not hold the same classes of ``task``.

    ``objects``: the target's training objects, whose classes every source must hold too.
    Pooling a source that never saw a class would teach the shared recogniser that the class
    looks like nothing that source recorded. The ``object`` task (identity) is not checked:
    its classes are the objects themselves.
    """
    if len(sources.infos) < 2 or task == "object" or sources.dataset is None:
        return
    wanted = set(task_labels(list(objects), task))
    held = {i.robot: set(task_labels(sources.dataset.objects(i.robot), task))
            for i in sources.infos}
    for have in held.values():
        wanted |= have
    for info in sources.infos:
        missing = sorted(wanted - held[info.robot])
        if missing:
            raise ConfigError(f"--source {info.path} (robot {info.robot}): no objects of {task} "
                              f"class(es) {', '.join(missing)}; every source must hold the "
                              "classes the other sources and the target have")

