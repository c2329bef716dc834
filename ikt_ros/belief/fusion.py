"""How the trials' per-context distributions become one posterior per property.

Rule: a weighted product of the calibrated per-context probabilities (log-linear pooling),
tempered::

    log p(c | trials) = (1 / T) * sum_contexts w_ctx * mean_{trials of ctx} log(eps + p_ctx(c))
                        + const

``w_ctx`` >= 0 are the per-context weights and ``T`` a temperature. Bundles trained by ikt
carry weights fitted by maximising the fused out-of-fold log-likelihood of the training objects
(:mod:`ikt_ros.belief.fit`), with an L1 penalty that sets uninformative contexts to exactly 0
(context pruning), so the fused posterior is calibrated and a weak context cannot dilute it.
Repeated trials of one context are averaged in log space: a repeat refines that context's
estimate but does not count as new, independent evidence (trials of one object in one context
are strongly correlated), so a repeated behavior cannot make the belief overconfident.
With one trial of one context and ``w = T = 1`` it is that context's own distribution.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ikt_ros.belief.evidence import TrialEvidence
from ikt_ros.errors import ModelError
from ikt_ros.records import F64Array

EPS = 0.01
"""Floor added to every probability before the log, so a 0 from one context is not a veto.

On the real UR5 features (folds 0-3, all behaviors) floors of 1e-6, 1e-4, 1e-3, 0.01 and 0.03
gave 93.2 / 93.2 / 93.4 / 93.4 / 94.2 % weight and 85.0 / 85.0 / 85.0 / 85.3 / 84.7 % contents:
a floor keeps one confidently wrong context from vetoing the truth (docs/belief.md)."""


@dataclass(frozen=True)
class TaskFusion:
    """Fusion parameters of one property.

    ``classes``: labels (the bundle's order); ``context_weights``: context key -> weight >= 0
    (a context not listed gets weight 0, i.e. is ignored); ``temperature`` > 0;
    ``temperatures``: optional temperature after ``m`` distinct behaviors (index ``m - 1``;
    the last one beyond), fitted so the belief is calibrated after one behavior as after all
    of them; empty: ``temperature`` always; ``repeat_gain``: how much repeated trials
    sharpen it (:meth:`temperature_after`).
    """

    classes: tuple[str, ...]
    context_weights: Mapping[str, float]
    temperature: float = 1.0
    temperatures: tuple[float, ...] = ()
    repeat_gain: float = 0.0

    def __post_init__(self) -> None:
        if not self.classes:
            raise ModelError("fusion: a task needs at least one class")
        if not self.temperature > 0 or not all(t > 0 for t in self.temperatures):
            raise ModelError(f"fusion: temperatures must be > 0, got {self.temperature}, "
                             f"{self.temperatures}")
        if not self.repeat_gain >= 0:
            raise ModelError(f"fusion: repeat_gain must be >= 0, got {self.repeat_gain}")

    def temperature_after(self, behaviors: int, repeats: int = 0) -> float:
        """The temperature used once ``behaviors`` distinct behaviors were fused, ``repeats``
        of their trials being repeats: ``T_m / (1 + repeat_gain * repeats / m)``. Averaging a
        repeat in makes the evidence no larger but more often right, so the belief is sharpened
        by a fitted amount (without it, an order with repeats is underconfident)."""
        if not self.temperatures or behaviors < 1:
            base = self.temperature
        else:
            base = self.temperatures[min(behaviors, len(self.temperatures)) - 1]
        if repeats > 0 and behaviors > 0:
            return base / (1.0 + self.repeat_gain * repeats / behaviors)
        return base

    def log_scores(self, evidence: Sequence[TrialEvidence], task: str) -> F64Array:
        """Unnormalised log posterior ``(n_classes,)`` of ``task`` from every trial seen."""
        sums: dict[str, F64Array] = {}
        counts: dict[str, int] = {}
        n_classes = len(self.classes)
        for trial in evidence:
            logs = _log_terms(trial, task, n_classes)
            for key, p in trial.probabilities.get(task, {}).items():
                if float(self.context_weights.get(key, 0.0)) <= 0:
                    continue
                log_p = logs.get(key)
                if log_p is None:
                    arr = np.asarray(p, dtype=np.float64)
                    if arr.shape != (n_classes,):
                        raise ModelError(f"evidence {task}/{key}: {arr.shape[0]} classes, the "
                                         f"fusion expects {n_classes}")
                    log_p = logs[key] = np.log(EPS + arr)
                sums[key] = sums.get(key, 0.0) + log_p
                counts[key] = counts.get(key, 0) + 1
        total = np.zeros(len(self.classes))
        for key, s in sums.items():
            total += float(self.context_weights[key]) * s / counts[key]
        done = {trial.behavior for trial in evidence}
        # the same trial fed twice (same behavior, index and stamp) is no news: not a repeat
        trials = {(trial.behavior, trial.trial, trial.t_ns) for trial in evidence}
        return total / self.temperature_after(len(done), len(trials) - len(done))

    def pooled_log_scores(self, log_p: Mapping[str, F64Array]) -> F64Array:
        """Vectorised :meth:`log_scores` for one trial per context.

        ``log_p[key]`` ``(n, n_classes)`` holds ``log(eps + p)`` of ``n`` episodes; returns
        ``(n, n_classes)`` unnormalised log posteriors (contexts without weight ignored).
        Context keys are ``behavior-modality``; the temperature follows the behaviors given.
        """
        total: F64Array | None = None
        for key, lp in log_p.items():
            w = float(self.context_weights.get(key, 0.0))
            if w > 0:
                total = w * lp if total is None else total + w * lp
        if total is None:
            n = next(iter(log_p.values())).shape[0] if log_p else 0
            return np.zeros((n, len(self.classes)))
        done = {key.split("-", 1)[0] for key in log_p}
        return total / self.temperature_after(len(done))

    def posterior(self, evidence: Sequence[TrialEvidence], task: str) -> F64Array:
        """Normalised posterior ``(n_classes,)``; uniform before any informative trial."""
        z = self.log_scores(evidence, task)
        z = z - z.max()
        p = np.exp(z)
        return p / p.sum()  # type: ignore[no-any-return]


def _log_terms(trial: TrialEvidence, task: str, n_classes: int) -> dict[str, F64Array]:
    """``log(EPS + p)`` of ``trial``'s ``(n_classes,)`` distributions of ``task`` computed so
    far, by context (kept on the frozen trial: a session fuses all its trials again after
    every new one, and the same numbers come out)."""
    kept: dict[tuple[str, int], dict[str, F64Array]] = trial.__dict__.setdefault(
        "_log_terms", {})
    return kept.setdefault((task, n_classes), {})


def softmax_rows(z: F64Array) -> F64Array:
    """Row-wise softmax of ``(n, n_classes)`` log scores."""
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)  # type: ignore[no-any-return]


@dataclass(frozen=True)
class FusionModel:
    """Fusion parameters of every property a bundle recognises (``tasks[task]``).

    ``statistics``: where the context weights came from (``"target"``: the target's own
    grouped CV; ``"source"``: borrowed from the source robot), reported in beliefs and bundles.
    """

    tasks: Mapping[str, TaskFusion]
    rule: str = "log-linear"
    statistics: str = "target"
    meta: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_bundle(cls, bundle: Any) -> FusionModel:
        """The fusion stored in ``bundle.manifest["belief"]``, else one from its context weights.

        The fallback uses the recognisers' normalised combination weights and ``T = 1``.
        """
        stored = bundle.manifest.get("belief")
        if isinstance(stored, dict) and "fusion" in stored:
            return cls.from_dict(stored["fusion"])
        tasks = {
            task: TaskFusion(classes=tuple(model.classes),
                             context_weights=dict(model.recognizer.weights_))
            for task, model in bundle.models.items()
        }
        return cls(tasks=tasks)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (inverse of :meth:`from_dict`)."""
        return {
            "rule": self.rule, "statistics": self.statistics, "meta": dict(self.meta),
            "tasks": {t: {"classes": list(f.classes),
                          "context_weights": {k: float(w) for k, w in f.context_weights.items()},
                          "temperature": float(f.temperature),
                          "temperatures": [float(t) for t in f.temperatures],
                          "repeat_gain": float(f.repeat_gain)}
                      for t, f in self.tasks.items()},
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> FusionModel:
        """Parse :meth:`to_dict` output; :class:`ModelError` if malformed."""
        try:
            tasks = {
                str(t): TaskFusion(classes=tuple(str(c) for c in f["classes"]),
                                   context_weights={str(k): float(w) for k, w in
                                                    f["context_weights"].items()},
                                   temperature=float(f.get("temperature", 1.0)),
                                   temperatures=tuple(float(t) for t in
                                                      f.get("temperatures") or ()),
                                   repeat_gain=float(f.get("repeat_gain", 0.0)))
                for t, f in doc["tasks"].items()
            }
            return cls(tasks=tasks, rule=str(doc.get("rule", "log-linear")),
                       statistics=str(doc.get("statistics", "target")),
                       meta=dict(doc.get("meta") or {}))
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ModelError(f"belief fusion: malformed parameters ({err!r})") from err
