"""What one evaluation compares: target (and source) data, task, context pairs, options."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import EvaluationError
from ikt_ros.records import Context
from ikt_ros.transfer import SourceSide, available_source_objects, source_robots

METHODS: tuple[str, ...] = ("baseline", "kema", "edn", "gated")
CORRESPONDENCES: tuple[str, ...] = ("object", "property")


@dataclass(frozen=True)
class EvalSetup:
    """Everything a protocol unit needs besides the fold and the object/trial count.

    ``pairs`` lists ``(source context, target context)``; the baseline only uses the target
    side. ``augment`` is the number of Gaussian trials added per training object (0 = off).
    With several source robots (:mod:`ikt_ros.sources`) ``source`` holds them all,
    ``source_robot`` is the first and ``sources`` describes each (for the report).
    """

    target: FeatureDataset
    target_robot: str
    task: str
    pairs: tuple[tuple[SourceSide, Context], ...]
    classifier: str = "default"
    augment: int = 0
    seed: int = 0
    source: FeatureDataset | None = None
    source_robot: str | None = None
    correspondence: str = "object"
    source_sees_test_objects: bool = False
    edn_epochs: int = 1000
    device: str = "cpu"
    torch_threads: int = 0
    kema_preset: str = "scaled"
    gate_methods: tuple[str, ...] = ("baseline", "kema")
    sources: tuple[dict[str, Any], ...] = field(default=(), compare=False)

    @property
    def source_label(self) -> str | None:
        """The source robot, or ``baxter+fetch`` for several."""
        robots = source_robots(self.source_robot, self.pairs)
        return "+".join(robots) if robots else self.source_robot

    def source_objects(self, test: Sequence[str]) -> list[str]:
        """The source objects a unit may use: every source robot's, less ``test`` in the
        strict setting."""
        assert self.source is not None
        forbidden = set() if self.source_sees_test_objects else set(test)
        return [o for o in available_source_objects(self.source, self.source_robot, self.pairs)
                if o not in forbidden]

    def check(self, methods: tuple[str, ...]) -> None:
        """Raise :class:`EvaluationError` when the methods need data the setup lacks."""
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise EvaluationError(
                f"unknown method(s) {', '.join(unknown)}; expected {', '.join(METHODS)}"
            )
        bad = [m for m in self.gate_methods if m not in METHODS[:3]]
        if "gated" in methods and (bad or not self.gate_methods):
            raise EvaluationError(
                f"--gate-methods {','.join(self.gate_methods)!r}: expected names among "
                "baseline, kema, edn")
        needs_source = [m for m in methods if m != "baseline"]
        if "gated" in methods and self.gate_methods == ("baseline",):
            needs_source.remove("gated")
        if needs_source and self.source is None:
            raise EvaluationError("transfer methods need --source DATASET")
        if self.correspondence not in CORRESPONDENCES:
            raise EvaluationError(
                f"correspondence {self.correspondence!r}: expected one of "
                f"{', '.join(CORRESPONDENCES)}"
            )


def resolve_pairs(
    target: FeatureDataset,
    target_robot: str,
    source: FeatureDataset | None,
    source_robot: str | None,
    source_context: str | None,
    target_context: str | None,
) -> tuple[tuple[SourceSide, Context], ...]:
    """The context pairs to evaluate: the one given, or every context both robots share.

    ``source_context`` may name several contexts, comma-separated (``shake-force,shake-audio``):
    one pair whose source side pools them all.
    """
    target_contexts = target.contexts(target_robot)
    if (source_context is None) != (target_context is None):
        raise EvaluationError("give both --source-context and --target-context, or neither")
    if source_context is not None and target_context is not None:
        names = [n.strip() for n in source_context.split(",") if n.strip()]
        if not names or len(set(names)) != len(names):
            raise EvaluationError(f"--source-context {source_context!r}: expected one or more "
                                  "distinct B-M contexts, comma-separated")
        sources = tuple(Context.parse(n) for n in names)
        t = Context.parse(target_context)
        if t not in target_contexts:
            raise EvaluationError(f"target has no {t.key} features")
        if source is not None and source_robot is not None:
            for s in sources:
                if s not in source.contexts(source_robot):
                    raise EvaluationError(f"source has no {s.key} features")
        return ((sources[0] if len(sources) == 1 else sources, t),)
    if source is None or source_robot is None:
        return tuple((c, c) for c in target_contexts)
    shared = [c for c in target_contexts if c in set(source.contexts(source_robot))]
    if not shared:
        raise EvaluationError("source and target share no context; name a pair")
    return tuple((c, c) for c in shared)
