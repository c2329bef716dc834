"""Which behavior to do next on an object, and when to stop.

Policies: ``fixed`` and ``learned`` walk ``order`` (the paper's order, or one learned greedily
from the training objects' out-of-fold evidence, :mod:`ikt_ros.belief.learn`); ``active``
ranks the behaviors not yet done by expected information gain per robot second. The gain of a
behavior ``b`` on a property with posterior ``pi`` uses ``b``'s confusion matrix ``C_b[c, j]``
(how often ``b`` alone says ``j`` when the truth is ``c``, out of fold)::

    gain_b = H(pi) - sum_j P(j) H(pi * C_b[:, j] / P(j)),   P(j) = sum_c pi_c C_b[c, j]

in bits, summed over properties. Stop when every property's posterior maximum reaches its
threshold (``thresholds_by_k[task][m - 1]`` after ``m`` trials, else
``thresholds[task]``, else ``threshold``), when no behavior is left, or (``active``)
when the best gain per second is below ``min_gain_per_s``. A behavior is proposed again only
where ``order`` lists it twice (a learned repeat: the fusion averages its trials per
context, so a repeat refines that behavior's evidence but is not counted as new).
Bundles without a stored plan get the fixed order over their behaviors.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ikt_ros.belief.object_belief import ObjectBelief
from ikt_ros.errors import ModelError
from ikt_ros.records import BEHAVIORS


@dataclass(frozen=True)
class PlanStep:
    """The suggested next behavior (``None``: stop) and its expected gain (unit of the plan's
    ``gain`` metric, e.g. expected accuracy points or bits)."""

    behavior: str | None
    expected_gain: float
    done: bool


@dataclass(frozen=True)
class ExplorationPlan:
    """An exploration policy over ``behaviors``.

    ``order``: behaviors in the order to try; ``durations_s``: typical robot seconds per
    behavior (from the data); ``threshold``: posterior maximum at which a property is settled;
    ``policy``: ``"fixed"``, ``"learned"`` or ``"active"``; ``statistics``: ``"target"`` or
    ``"source"`` (whose per-context estimates chose the order); ``gain``: unit of
    ``expected_gain`` (``"bits"`` with confusions, else ``"none"``: gain NaN);
    ``thresholds``: per-property thresholds (learned), overriding ``threshold``;
    ``confusions[task][behavior]``: ``(n_classes, n_classes)`` rows = true class, in the
    fusion's class order; ``min_gain_per_s``: the ``active`` policy stops below it;
    ``thresholds_by_k[task]``: thresholds after 1, 2, ... trials (learned per
    number of behaviors done; beyond the list, ``thresholds[task]``).
    """

    order: Sequence[str] = BEHAVIORS
    durations_s: Mapping[str, float] = field(default_factory=dict)
    threshold: float = 0.9
    policy: str = "fixed"
    statistics: str = "target"
    gain: str = "none"
    thresholds: Mapping[str, float] = field(default_factory=dict)
    confusions: Mapping[str, Mapping[str, Sequence[Sequence[float]]]] = field(
        default_factory=dict)
    min_gain_per_s: float = 0.0
    thresholds_by_k: Mapping[str, Sequence[float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        by_k = [(f"{task}[{i}]", t) for task, ts in self.thresholds_by_k.items()
                for i, t in enumerate(ts)]
        for name, t in [("threshold", self.threshold), *self.thresholds.items(), *by_k]:
            if not 0.0 < t <= 1.0:
                raise ModelError(f"plan: threshold {name} must be in (0, 1], got {t}")
        if self.policy not in POLICIES:
            raise ModelError(f"plan: policy {self.policy!r}: expected one of "
                             f"{', '.join(POLICIES)}")

    def threshold_of(self, task: str, done: int = 0) -> float:
        """The posterior maximum at which ``task`` is settled after ``done`` trials
        (0: the per-property threshold)."""
        by_k = self.thresholds_by_k.get(task, ())
        if 1 <= done <= len(by_k):
            return float(by_k[done - 1])
        return float(self.thresholds.get(task, self.threshold))

    def settled(self, belief: ObjectBelief) -> bool:
        """Every property's posterior maximum is at least its threshold."""
        done = len(belief.behaviors)
        return bool(belief.evidence) and all(
            e.probability >= self.threshold_of(task, done)
            for task, e in belief.estimates().items())

    def expected_gain(self, belief: ObjectBelief, behavior: str) -> float:
        """Expected information gain (bits, summed over properties) of doing ``behavior``;
        NaN when the plan carries no confusions for it."""
        total, known = 0.0, False
        for task in belief.fusion.tasks:
            matrix = self.confusions.get(task, {}).get(behavior)
            if matrix is None:
                continue
            C = np.asarray(matrix, dtype=np.float64)
            pi = np.asarray(belief.posterior(task).probabilities)
            if C.shape != (len(pi), len(pi)):
                continue
            known = True
            total += _information_gain(pi, C)
        return total if known else float("nan")

    def ranked(self, belief: ObjectBelief) -> list[PlanStep]:
        """The behaviors still to do, best first (``done`` False on every step).

        ``fixed`` / ``learned``: the entries of ``order`` not yet covered by the trials done,
        in order; a behavior listed twice is proposed again once done (a repeat: another
        trial). ``active``: the behaviors not yet done, by expected gain per second."""
        done = Counter(belief.behaviors)
        if self.policy == "active":
            names = [b for b in dict.fromkeys(self.order) if not done[b]]
        else:
            seen: Counter[str] = Counter()
            names = []
            for b in self.order:
                seen[b] += 1
                if seen[b] > done[b] and b not in names:
                    names.append(b)
        steps = [PlanStep(b, self.expected_gain(belief, b), False) for b in names]
        if self.policy == "active":
            def rate(step: PlanStep) -> float:
                g = step.expected_gain
                return -1.0 if np.isnan(g) else g / self._duration(str(step.behavior))
            steps.sort(key=rate, reverse=True)  # stable: ties keep ``order``
        return steps

    def _duration(self, behavior: str) -> float:
        return max(float(self.durations_s.get(behavior, 1.0)), 1e-3)

    def next_step(self, belief: ObjectBelief) -> PlanStep:
        """The next behavior to do on this object, or ``done`` (settled or nothing left)."""
        if self.settled(belief):
            return PlanStep(behavior=None, expected_gain=0.0, done=True)
        steps = self.ranked(belief)
        if not steps:
            return PlanStep(behavior=None, expected_gain=0.0, done=True)
        best = steps[0]
        if (self.policy == "active" and self.min_gain_per_s > 0 and belief.evidence
                and not np.isnan(best.expected_gain)
                and best.expected_gain / self._duration(str(best.behavior))
                < self.min_gain_per_s):
            return PlanStep(behavior=None, expected_gain=0.0, done=True)
        return best

    @classmethod
    def from_bundle(cls, bundle: Any) -> ExplorationPlan:
        """The plan stored in ``bundle.manifest["belief"]["plan"]``, else the fixed order over
        the behaviors the bundle knows."""
        stored = bundle.manifest.get("belief")
        if isinstance(stored, dict) and "plan" in stored:
            return cls.from_dict(stored["plan"])
        known = {key.split("-", 1)[0] for key in bundle.contexts()}
        return cls(order=tuple(b for b in BEHAVIORS if b in known))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (inverse of :meth:`from_dict`)."""
        return {"order": list(self.order), "durations_s": dict(self.durations_s),
                "threshold": self.threshold, "policy": self.policy,
                "statistics": self.statistics, "gain": self.gain,
                "thresholds": dict(self.thresholds),
                "confusions": {t: {b: [[round(float(v), 6) for v in row] for row in m]
                                   for b, m in per.items()}
                               for t, per in self.confusions.items()},
                "min_gain_per_s": self.min_gain_per_s,
                "thresholds_by_k": {t: [float(v) for v in ts]
                                    for t, ts in self.thresholds_by_k.items()}}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> ExplorationPlan:
        """Parse :meth:`to_dict` output; :class:`ModelError` if malformed."""
        try:
            return cls(order=tuple(str(b) for b in doc["order"]),
                       durations_s={str(k): float(v) for k, v in
                                    dict(doc.get("durations_s") or {}).items()},
                       threshold=float(doc.get("threshold", 0.9)),
                       policy=str(doc.get("policy", "fixed")),
                       statistics=str(doc.get("statistics", "target")),
                       gain=str(doc.get("gain", "none")),
                       thresholds={str(k): float(v) for k, v in
                                   dict(doc.get("thresholds") or {}).items()},
                       confusions={str(t): {str(b): tuple(tuple(float(v) for v in row)
                                                          for row in m)
                                            for b, m in dict(per).items()}
                                   for t, per in dict(doc.get("confusions") or {}).items()},
                       min_gain_per_s=float(doc.get("min_gain_per_s", 0.0)),
                       thresholds_by_k={str(t): tuple(float(v) for v in ts) for t, ts in
                                        dict(doc.get("thresholds_by_k") or {}).items()})
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ModelError(f"belief plan: malformed parameters ({err!r})") from err


POLICIES: tuple[str, ...] = ("fixed", "learned", "active")


def with_policy(plan: ExplorationPlan, policy: str) -> ExplorationPlan:
    """The same plan under another policy (``fixed`` also resets the order to the paper's).
    ``active`` without confusions (gain unit ``"none"``) follows the plan's order."""
    if policy not in POLICIES:
        raise ModelError(f"plan: policy {policy!r}: expected one of {', '.join(POLICIES)}")
    if policy == "fixed":
        return replace(plan, policy="fixed",
                       order=tuple(b for b in BEHAVIORS if b in set(plan.order)))
    return replace(plan, policy=policy)


def with_stop_confidence(plan: ExplorationPlan, confidence: float) -> ExplorationPlan:
    """The same plan, every property settled once its posterior maximum reaches
    ``confidence`` (in (0, 1]; 1: only a certain posterior stops early) after any number of
    trials: the learned per-property and per-k thresholds are dropped. An operator's trade of
    accuracy for robot time; the learned thresholds are the ones measured (docs/belief.md)."""
    if not 0.0 < confidence <= 1.0:
        raise ModelError(f"plan: stop confidence {confidence}: expected in (0, 1]")
    return replace(plan, threshold=float(confidence), thresholds={}, thresholds_by_k={})


def _entropy_bits(p: Any) -> Any:
    q = np.clip(p, 1e-300, None)
    return -np.sum(p * np.log2(q), axis=-1)


def _information_gain(pi: Any, C: Any) -> float:
    """``H(pi) - E_j H(pi | j)`` in bits for an observation with confusion ``C[c, j]``."""
    joint = pi[:, None] * C  # (true, said)
    said = joint.sum(axis=0)
    keep = said > 0
    post = (joint[:, keep] / said[keep]).T
    return float(_entropy_bits(pi) - np.sum(said[keep] * _entropy_bits(post)))
