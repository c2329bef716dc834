"""Object-level results of the demo: what the robot believes about each novel object.

Two views of the same novel-object session, per bundle:

- **live** (:func:`live_curve`): the ``ObjectBelief`` messages transfer_node published while
  the bag was replayed, trial after trial in the order the robot did them. The belief after the
  last trial is the *all behaviors fused* result; the belief after ``k`` trials gives the
  accuracy curve.
- **plan-following** (:func:`follow_plan`): the robot does what the plan suggests, one trial
  at a time, drawn from the object's recorded trials (each recorded trial used at most once),
  and stops when the plan says ``done`` (or when the suggested behavior has no recorded trial
  left). This is the *early stopping* result: accuracy at the stop and the behaviors it took.

Accuracies are fractions over objects (each object counts once).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ikt_ros.belief import BeliefReport, ExplorationPlan, FusionModel, ObjectBelief, TrialEvidence
from ikt_ros.catalogue import task_label
from ikt_ros.records import Context

__all__ = ["ObjectLevel", "follow_plan", "live_calibration", "live_curve", "object_level",
           "trial_evidence"]


@dataclass
class ObjectLevel:
    """Object-level results of one method on the novel objects.

    ``all_fused[task]``: accuracy with every recorded trial fused (live, final belief);
    ``curve[task][k - 1]``: live accuracy after ``k`` trials (robot's order);
    ``stopped[task]``: accuracy at the plan's stop; ``once[task]``: accuracy with every behavior
    fused once (one recorded trial each: the all-behaviors mark the stop is compared with);
    ``used[object]``: behaviors done until the stop, in order;
    ``context_accuracy[task][context]``: each context alone, per trial (why a property is hard:
    the best single context bounds what one behavior can say).
    """

    method: str
    objects: int
    all_fused: dict[str, float]
    curve: dict[str, list[float]]
    stopped: dict[str, float]
    used: dict[str, list[str]]
    trials_per_object: float
    once: dict[str, float] = field(default_factory=dict)
    context_accuracy: dict[str, dict[str, float]] = field(default_factory=dict)
    live_agrees: int = 0
    ece: dict[str, float] = field(default_factory=dict)
    """Expected calibration error (fraction, :data:`~ikt_ros.evaluation.anytime.ECE_BINS`
    bins) of the published beliefs' top probability, every trial of every object."""
    overconfidence: dict[str, float] = field(default_factory=dict)
    """Mean top probability minus accuracy over the same beliefs (> 0: over-confident)."""
    right: dict[str, dict[str, dict[str, bool]]] = field(default_factory=dict)
    """Per object label: ``{"all": {task: right}, "stop": {task: right}}`` (live final belief,
    and the belief at the plan's stop)."""

    @property
    def mean_behaviors(self) -> float:
        """Mean trials done until the plan's stop."""
        return float(np.mean([len(v) for v in self.used.values()])) if self.used else 0.0

    @property
    def mean_distinct(self) -> float:
        """Mean distinct behaviors done until the plan's stop."""
        return float(np.mean([len(set(v)) for v in self.used.values()])) if self.used else 0.0

    def on(self, objects: Sequence[str]) -> dict[str, Any]:
        """Accuracy fused and at the stop, and trials used, over ``objects`` only (those of
        them this level has); JSON form, percentages rounded to 0.1."""
        keep = [o for o in objects if o in self.right and o in self.used]
        if not keep:
            return {"objects": 0}

        def pct(view: str) -> dict[str, float]:
            tasks = self.right[keep[0]][view]
            return {t: round(100 * float(np.mean([self.right[o][view][t] for o in keep])), 1)
                    for t in tasks}
        return {"objects": len(keep), "all_behaviors_accuracy": pct("all"),
                "stopping": {"accuracy": pct("stop"), "mean_behaviors": round(float(
                    np.mean([len(self.used[o]) for o in keep])), 2)}}

    def to_dict(self) -> dict[str, Any]:
        """JSON form (percentages rounded to 0.1)."""
        pct = {t: round(100 * v, 1) for t, v in self.all_fused.items()}
        return {
            "objects": self.objects,
            "trials_per_object": self.trials_per_object,
            "all_behaviors_accuracy": pct,
            "each_behavior_once_accuracy": {t: round(100 * v, 1) for t, v in self.once.items()},
            "accuracy_by_trials": {t: [round(100 * v, 1) for v in c]
                                   for t, c in self.curve.items()},
            "stopping": {"accuracy": {t: round(100 * v, 1) for t, v in self.stopped.items()},
                         "mean_behaviors": round(self.mean_behaviors, 2),
                         "mean_distinct_behaviors": round(self.mean_distinct, 2)},
            "behaviors_used": self.used,
            "context_accuracy": {t: {k: round(100 * v, 1) for k, v in c.items()}
                                 for t, c in self.context_accuracy.items()},
            "live_agrees_with_core": self.live_agrees,
            "ece": {t: round(v, 4) for t, v in self.ece.items()},
            "overconfidence": {t: round(v, 4) for t, v in self.overconfidence.items()},
            "right": self.right,
        }


def live_curve(beliefs: Sequence[BeliefReport], tasks: Sequence[str]
               ) -> tuple[dict[str, BeliefReport], dict[str, list[float]]]:
    """The final belief per object key, and the accuracy after ``k`` trials (``k = 1..K``,
    ``K`` the fewest trials any object had) from the published beliefs."""
    by_key: dict[str, list[BeliefReport]] = {}
    for b in beliefs:
        by_key.setdefault(b.object_key, []).append(b)
    final = {k: v[-1] for k, v in by_key.items()}
    depth = min((len(v) for v in by_key.values()), default=0)
    curve = {task: [float(np.mean([_right(v[k], task) for v in by_key.values()]))
                    for k in range(depth)] for task in tasks}
    return final, curve


def live_calibration(beliefs: Sequence[BeliefReport], tasks: Sequence[str]
                     ) -> tuple[dict[str, float], dict[str, float]]:
    """ECE and mean confidence minus accuracy, per task, of every published belief."""
    from ikt_ros.evaluation.anytime import expected_calibration_error

    ece, gap = {}, {}
    for task in tasks:
        conf = np.array([b.properties[task].probability for b in beliefs], dtype=np.float64)
        right = np.array([_right(b, task) for b in beliefs], dtype=np.float64)
        if len(conf):
            ece[task] = expected_calibration_error(conf, right)[0]
            gap[task] = float(conf.mean() - right.mean())
    return ece, gap


def _right(belief: BeliefReport, task: str) -> bool:
    return belief.properties[task].label == task_label(belief.object_label, task)


def trial_evidence(bundle: Any, dataset: Any, robot: str
                   ) -> dict[str, dict[str, list[TrialEvidence]]]:
    """``evidence[object][behavior]``: every recorded trial's per-context distributions
    (trial order), from a feature dataset of the session (:meth:`Bundle.context_probabilities`).
    """
    rows: dict[tuple[str, str, int], dict[str, Any]] = {}
    for context in dataset.contexts(robot):
        if str(context) not in bundle.contexts(context.behavior):
            continue
        block = dataset.block(robot, context)
        for x, obj, trial in zip(block.X, block.objects, block.trials, strict=True):
            rows.setdefault((str(obj), context.behavior, int(trial)), {})[context.modality] = x
    out: dict[str, dict[str, list[TrialEvidence]]] = {}
    for (obj, behavior, trial), features in sorted(rows.items()):
        probabilities = bundle.context_probabilities(behavior, features)
        out.setdefault(obj, {}).setdefault(behavior, []).append(
            TrialEvidence(behavior=behavior, t_ns=trial, probabilities=probabilities,
                          trial=trial))
    return out


def follow_plan(evidence: Mapping[str, Sequence[TrialEvidence]], fusion: FusionModel,
                plan: ExplorationPlan, key: str = "", label: str = "") -> ObjectBelief:
    """Explore one object as the plan says, with its recorded trials (module docstring)."""
    left = {b: list(v) for b, v in evidence.items()}
    belief = ObjectBelief(key, fusion, label=label)
    while True:
        step = plan.next_step(belief)
        if step.done or step.behavior is None or not left.get(step.behavior):
            return belief
        belief.update(left[step.behavior].pop(0))


def _context_accuracy(evidence: Mapping[str, Mapping[str, Sequence[TrialEvidence]]],
                      fusion: FusionModel, tasks: Sequence[str]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for task in tasks:
        classes = fusion.tasks[task].classes
        hits: dict[str, list[bool]] = {}
        for obj, per_behavior in evidence.items():
            truth = task_label(obj, task)
            for trials in per_behavior.values():
                for ev in trials:
                    for key, p in ev.probabilities.get(task, {}).items():
                        hits.setdefault(key, []).append(classes[int(np.argmax(p))] == truth)
        out[task] = {k: float(np.mean(v)) for k, v in sorted(hits.items(),
                                                             key=lambda kv: Context.parse(kv[0]))}
    return out


def object_level(method: str, beliefs: Sequence[BeliefReport], bundle: Any, dataset: Any,
                 robot: str, tasks: Sequence[str]) -> ObjectLevel:
    """Both views (module docstring) of one bundle on a labeled novel-object session."""
    final, curve = live_curve(beliefs, tasks)
    fusion, plan = FusionModel.from_bundle(bundle), ExplorationPlan.from_bundle(bundle)
    evidence = trial_evidence(bundle, dataset, robot)
    used: dict[str, list[str]] = {}
    stopped_right: dict[str, list[bool]] = {t: [] for t in tasks}
    once_right: dict[str, list[bool]] = {t: [] for t in tasks}
    agrees = 0
    labels = {b.object_label: b for b in final.values()}
    right: dict[str, dict[str, dict[str, bool]]] = {}
    for obj, per_behavior in sorted(evidence.items()):
        belief = follow_plan(per_behavior, fusion, plan, obj, obj)
        used[obj] = belief.behaviors
        stop = {t: belief.posterior(t).label == task_label(obj, t) for t in tasks}
        for task in tasks:
            stopped_right[task].append(stop[task])
        if obj in labels:
            right[obj] = {"all": {t: _right(labels[obj], t) for t in tasks}, "stop": stop}
        everything = ObjectBelief(obj, fusion, label=obj)
        once = ObjectBelief(obj, fusion, label=obj)
        for recorded in per_behavior.values():
            once.update(recorded[0])
            for ev in recorded:
                everything.update(ev)
        for task in tasks:
            once_right[task].append(once.posterior(task).label == task_label(obj, task))
        live = labels.get(obj)
        if live is not None and all(live.properties[t].label == everything.posterior(t).label
                                    for t in tasks):
            agrees += 1
    depths = [len(b.behaviors) for b in final.values()]
    ece, gap = live_calibration(beliefs, tasks)
    return ObjectLevel(
        method=method, objects=len(final),
        all_fused={t: float(np.mean([_right(b, t) for b in final.values()])) for t in tasks},
        curve=curve,
        stopped={t: float(np.mean(v)) for t, v in stopped_right.items()},
        once={t: float(np.mean(v)) for t, v in once_right.items()},
        used=used, trials_per_object=float(np.mean(depths)) if depths else 0.0,
        context_accuracy=_context_accuracy(evidence, fusion, tasks), live_agrees=agrees,
        ece=ece, overconfidence=gap, right=right,
    )
