"""The gate: convex weights over recognisers of one context from training-time evidence only.

For one target context, every candidate recogniser (``baseline``, ``kema``, ``edn``) gives
calibrated out-of-fold probabilities on the target's own training rows, from a cross-validation
grouped by object (each held-out object is novel to that fold's recogniser, as the test objects
will be). The gate scores every convex combination ``sum_m w_m p_m`` on a grid over the simplex
by the mean log-likelihood of the true class on the rows *every* candidate could get right
(rows whose class another of the target's objects has: a target object that is alone in its
class can never be right for the target-only recogniser out of fold, but would be at test time),
and shrinks the best weights towards a prior as ``lambda = n / (n + shrink)``, ``n`` = the number
of target objects that have such rows. With no such object the prior decides alone.

The candidates are pooled in log space by default (``pool``: a weighted product of experts,
``p ~ prod_m p_m ** w_m``, see :func:`pool`): a weight is then an influence, and the baseline
keeps a veto a linear mix does not give it (in a linear mix a sharp transfer recogniser's argmax
wins even at half weight against a soft target-only one). One guard moves all the way to the
baseline: when the target's own objects show the pooled recogniser *significantly* worse than
the baseline (one-sided t-test over objects of the per-object mean log-likelihood gain,
``p < alpha``, at least ``min_objects`` objects), the weights are the baseline's alone.

Only the baseline's out-of-fold evidence is honest: a transfer candidate's alignment (KEMA with
object correspondence) was fitted with *every* target object's labels, the held-out one's too,
so its out-of-fold accuracy on the target's rows is optimistic by construction (on the simulated
effort pairs KEMA looks up to 40 points better than the baseline out of fold and is up to 22 points
worse on the test objects; docs/simulator.md, "Gate round 4"). The baseline therefore earns
weight by its own out-of-fold skill: with 1..``skill_objects`` target objects that have a
class-mate (the thin-evidence counts where the alignment dips), its share is raised to at least
``min(skill_max, prior + skill_slope * skill)``, ``skill = (acc - chance) / (1 - chance)``
with ``acc`` its out-of-fold accuracy averaged over those objects less ``skill_z`` standard
errors over objects (the other weights scaled down in proportion); a baseline at or below
chance by that measure leaves the weights as they are.

Where the evidence has a held-out view of a candidate (KEMA with object correspondence: its
projection *and* recogniser fitted without the row's object), ``held_out`` 1 reads it instead of
the in-projection one; the decision's evidence reports both views' accuracies either way
(``held_out_accuracy_kema``, ``in_projection_accuracy_kema``, ``evidence_view_kema``).

The prior weighs the candidates as ``GATE_DEFAULTS`` says, except that a transfer candidate
whose recogniser does not beat chance on the *source's* held-out objects in the shared space
(what the source knows) is dropped from it, and that the baseline's share is scaled by its
*class coverage* (``coverage_prior`` 1): the share of the task's ``C`` classes that the
target's own objects hold, ``m / C``. A target-only recogniser can never name a class it has
no object of, so on a novel object of such a class its vote is worth nothing; ``m / C`` is
the chance that a novel object's class is one it knows (test objects cover the classes about
evenly), and the other candidates share the rest in their prior proportions. It acts where
the evidence is thinnest, below ``C`` objects (the folds order objects round-robin over the
classes, so the first ``C`` objects cover every class and none has a class-mate: contents
with 4-6 objects), and leaves the weights as they were once every class is covered.
Nothing here sees a test object: the evidence is computed inside the training call.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from ikt_ros.errors import ModelError
from ikt_ros.records import F64Array

GATE_DEFAULTS: dict[str, float] = {"step": 0.1, "shrink": 64.0, "prior_kema": 1.0,
                                   "log_pool": 1.0, "alpha": 0.05, "min_objects": 4.0,
                                   "skill_slope": 4.0, "skill_max": 0.7, "skill_objects": 8.0,
                                   "skill_z": 1.0, "held_out": 0.0, "coverage_prior": 1.0,
                                   "skill_by_total": 0.0}
"""Grid step over the simplex, the shrinkage constant (objects) towards the prior,
``prior_<method>`` (1 unless given) the prior's unnormalised weight of a candidate, ``log_pool``
(1: product of experts, 0: linear mix of probabilities), the significance guard (``alpha``,
0 disables it; ``min_objects``), and the baseline's skill rule (``skill_slope``, 0 disables
it; ``skill_max``; ``skill_objects``: the most target objects with a class-mate it applies to),
and ``held_out`` (1: a transfer candidate's evidence is its held-out view,
``GateEvidence.held_out``, where there is one; 0, the default: its in-projection view, as round 4),
and ``coverage_prior`` (1: the baseline's prior share times its class coverage, see the module
docstring; 0: round 4's prior whatever the coverage), and ``skill_by_total`` (1: the skill rule's
``skill_objects`` bound counts every target object, 0: those with a class-mate).
Round 2 (docs/results.md, section 2d) chose the first six on seed-0 folds of the four real UR5
pairs: the prior is 1/2 baseline, 1/2 KEMA in log space, and 20 target objects of evidence move
the weights 5/21 of the way to the out-of-fold optimum. Round 4 (issue 14, gate floors) chose
the skill rule on seed-0 folds of the real pairs and the 12 simulated Baxter -> UR5 pairs
together (docs/simulator.md). Round 5 (KEMA's held-out view as its evidence, ``held_out`` 1)
was measured on seed-0 folds and not adopted: the held-out view is pessimistic for KEMA on the
real pairs and on the audio pairs too, so it took gain from the real pairs for a smaller gain on
the simulated effort pairs (docs/results.md 2d, round 5). Round 6 (the coverage prior) was
designed from round 4's diagnosis of the audio content pairs (below 7 objects no content has
a class-mate, so the 1:1 prior decided alone and gave back half of KEMA's gain) and checked on
seed-0 folds of the simulated content pairs; it cannot move a weight pair (4 classes, every
count from 4 covers them) (docs/simulator.md, "Gate round 6"). Bundles store the decided weights,
so a bundle keeps the rule it was trained with; bundles written before ``log_pool`` existed stay
linear."""



@dataclass(frozen=True)
class GateEvidence:
    """What one context's gate decides from, for ``n`` target training rows and ``C`` classes.

    ``proba[m]``: candidate ``m``'s calibrated out-of-fold probabilities ``(n, C)`` (columns in
    one class order, 0 for a class the fold's recogniser did not know); ``y``: ``(n,)`` index of
    the true class; ``groups``: ``(n,)`` object names; ``source_accuracy[m]``: out-of-fold
    accuracy of a transfer candidate on the source's rows (NaN: unknown); ``chance``: 1 / C;
    ``held_out[m]``: ``(n, C)`` candidate ``m``'s probabilities from a projection *and* a
    recogniser fitted without the row's object (KEMA with object correspondence:
    :func:`ikt_ros.gating.model.held_out_kema_proba`), absent where there is none.
    """

    proba: Mapping[str, F64Array]
    y: npt.NDArray[np.intp]
    groups: npt.NDArray[np.str_]
    source_accuracy: Mapping[str, float] = field(default_factory=dict)
    chance: float = 0.25
    held_out: Mapping[str, F64Array] = field(default_factory=dict)

    def honest(self) -> GateEvidence:
        """The same evidence with each candidate's ``held_out`` view ``(n, C)`` (held out from
        its projection too) in place of its out-of-fold probabilities."""
        if not self.held_out:
            return self
        return dataclasses.replace(self, proba={m: self.held_out.get(m, p)
                                                for m, p in self.proba.items()})

    def valid(self) -> npt.NDArray[np.bool_]:
        """Rows whose true class every candidate knew out of fold ``(n,)``."""
        ok = np.ones(len(self.y), dtype=bool)
        rows = np.arange(len(self.y))
        for p in self.proba.values():
            ok &= p[rows, self.y] > 0
        return ok


@dataclass(frozen=True)
class GateDecision:
    """Weights per candidate (summing to 1), how they pool (``"log"`` or ``"linear"``), the
    dominant method and the reason, in words."""

    weights: dict[str, float]
    why: str
    evidence: dict[str, Any]
    pool: str = "linear"

    @property
    def method(self) -> str:
        """The candidate with the largest weight, or ``"mix"`` when none has 0.75 or more."""
        best = max(self.weights, key=lambda m: self.weights[m])
        return best if self.weights[best] >= 0.75 else "mix"

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``method``, ``weights``, ``pool``, ``why``, ``evidence``."""
        return {"method": self.method,
                "weights": {m: float(w) for m, w in self.weights.items()},
                "pool": self.pool, "why": self.why, "evidence": self.evidence}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> GateDecision:
        """Inverse of :meth:`to_dict` (no ``pool``: a decision of a linear-only version)."""
        pool_rule = str(d.get("pool", "linear"))
        if pool_rule not in POOLS:
            raise ModelError(f"gate: pool {pool_rule!r} is not one of {', '.join(POOLS)}")
        return cls(weights={str(m): float(w) for m, w in d["weights"].items()},
                   why=str(d.get("why", "")), evidence=dict(d.get("evidence", {})),
                   pool=pool_rule)


POOLS: tuple[str, ...] = ("log", "linear")


def pool(weights: Mapping[str, float], proba: Mapping[str, F64Array], rule: str) -> F64Array:
    """Pool candidates' probabilities ``(n, C)`` with ``weights``; rows sum to 1.

    ``"linear"``: ``sum_m w_m p_m``. ``"log"``: ``softmax(sum_m w_m log p_m)``, where a class
    a candidate does not know (probability exactly 0, e.g. a target-only recogniser that has
    seen no object of it) gets that candidate's row mean of its known classes' log
    probabilities: no opinion rather than a veto, so a transfer candidate can still name it.
    """
    used = [(m, float(w)) for m, w in weights.items() if w > 0]
    if not used:
        raise ModelError("gate: every weight is 0")
    if rule == "linear":
        total = np.zeros_like(np.asarray(proba[used[0][0]], dtype=np.float64))
        for m, w in used:
            total = total + w * proba[m]
        return total / total.sum(axis=1, keepdims=True)  # type: ignore[no-any-return]
    if rule != "log":
        raise ModelError(f"gate: pool {rule!r} is not one of {', '.join(POOLS)}")
    score: F64Array | None = None
    for m, w in used:
        p = np.asarray(proba[m], dtype=np.float64)
        known = p > 0
        logp = np.log(np.where(known, p, 1.0))
        n_known = np.maximum(known.sum(axis=1, keepdims=True), 1)
        neutral = np.where(known, logp, 0.0).sum(axis=1, keepdims=True) / n_known
        part = w * np.where(known, logp, neutral)
        score = part if score is None else score + part
    assert score is not None
    score = score - score.max(axis=1, keepdims=True)
    e = np.exp(score)
    return e / e.sum(axis=1, keepdims=True)  # type: ignore[no-any-return]


def simplex_grid(n: int, step: float) -> F64Array:
    """Every weight vector of ``n`` non-negative multiples of ``step`` summing to 1 ``(k, n)``."""
    m = round(1.0 / step)
    rows = [c for c in itertools.product(range(m + 1), repeat=n) if sum(c) == m]
    return np.asarray(rows, dtype=np.float64) / m


def _prior(evidence: GateEvidence, methods: Sequence[str],
           cfg: Mapping[str, float]) -> tuple[F64Array, list[str]]:
    dropped = [m for m in methods
               if np.isfinite(evidence.source_accuracy.get(m, np.nan))
               and evidence.source_accuracy[m] <= evidence.chance]
    keep = [m for m in methods if m not in dropped] or list(methods)
    prior = np.array([float(cfg.get(f"prior_{m}", 1.0)) if m in keep else 0.0
                      for m in methods])
    if prior.sum() <= 0:
        prior = np.array([1.0 if m in keep else 0.0 for m in methods])
    return prior / prior.sum(), dropped


def with_share(weights: F64Array, index: int, share: float) -> F64Array:
    """``weights`` ``(M,)`` with entry ``index`` set to ``share`` and the others scaled in
    proportion to fill the rest (all 0 when they were)."""
    others = 1.0 - float(weights[index])
    rest = weights * (1.0 - share) / others if others > 0 else np.zeros_like(weights)
    return np.where(np.arange(len(weights)) == index, share, rest)


def classes_held(evidence: GateEvidence) -> tuple[int, int]:
    """How many of the task's classes (the probability columns) the target's own training
    rows hold, and how many there are."""
    return len(np.unique(evidence.y)), next(iter(evidence.proba.values())).shape[1]


def class_coverage(evidence: GateEvidence) -> float:
    """Share of the task's classes that the target's own training rows hold, in (0, 1]."""
    held, n_classes = classes_held(evidence)
    return held / max(n_classes, 1)


def _coverage_prior(prior: F64Array, methods: Sequence[str], evidence: GateEvidence,
                    cfg: Mapping[str, float], info: dict[str, Any],
                    notes: list[str]) -> F64Array:
    """The baseline's prior share times its class coverage, the others scaled to the rest
    ``(M,)`` (module docstring)."""
    held, n_classes = classes_held(evidence)
    coverage = held / max(n_classes, 1)
    info["class_coverage"] = round(coverage, 4)
    if (float(cfg["coverage_prior"]) <= 0 or "baseline" not in methods or coverage >= 1.0
            or len(methods) < 2):
        return prior
    b = methods.index("baseline")
    if float(prior[b]) >= 1.0:  # every transfer candidate was dropped: nothing to lean on
        return prior
    share = float(prior[b]) * coverage
    out = with_share(prior, b, share)
    info["coverage_prior_baseline"] = round(share, 4)
    notes.append(f"the target's objects hold {held} of {n_classes} classes: the baseline "
                 f"cannot name the others, so its prior share is {float(prior[b]):.2f} x "
                 f"{coverage:.2f} = {share:.2f}")
    return out


def _per_object_gain(evidence: GateEvidence, weights: Mapping[str, float], rule: str,
                     valid: npt.NDArray[np.bool_]) -> F64Array:
    """Per valid target object, the mean log-likelihood gain of the pooled recogniser over the
    baseline on its out-of-fold rows ``(n_objects,)``."""
    rows = np.arange(len(evidence.y))
    mixed = pool(weights, evidence.proba, rule)[rows, evidence.y]
    base = evidence.proba["baseline"][rows, evidence.y]
    gain = np.log(np.clip(mixed, 1e-6, None)) - np.log(np.clip(base, 1e-6, None))
    groups = evidence.groups
    return np.array([gain[valid & (groups == o)].mean() for o in np.unique(groups[valid])])


def _significantly_worse(gain: F64Array, alpha: float, min_objects: int) -> float | None:
    """One-sided t-test p-value that the mean per-object gain is below 0, or None when there
    are too few objects or no spread to test."""
    if alpha <= 0 or len(gain) < max(min_objects, 2):
        return None
    sd = float(np.std(gain, ddof=1))
    if not np.isfinite(sd) or sd <= 0:
        return None
    t = float(np.mean(gain)) / (sd / np.sqrt(len(gain)))
    return float(stats.t.cdf(t, len(gain) - 1))


def _baseline_skill(evidence: GateEvidence, methods: Sequence[str], weights: F64Array,
                    prior: F64Array, valid: npt.NDArray[np.bool_], n_objects: int,
                    cfg: Mapping[str, float], info: dict[str, Any],
                    notes: list[str]) -> F64Array:
    """The skill rule (module docstring): the baseline's share raised to its floor ``(M,)``."""
    slope, cap = float(cfg["skill_slope"]), float(cfg["skill_max"])
    counted = (len(np.unique(evidence.groups)) if float(cfg["skill_by_total"]) > 0
               else n_objects)
    if (slope <= 0 or "baseline" not in methods or len(methods) < 2 or n_objects == 0
            or not 0 < counted <= float(cfg["skill_objects"])):
        return weights
    b = methods.index("baseline")
    hit = np.argmax(evidence.proba["baseline"], axis=1) == evidence.y
    per_object = np.array([hit[valid & (evidence.groups == o)].mean()
                           for o in np.unique(evidence.groups[valid])])
    spread = float(np.std(per_object, ddof=1)) / np.sqrt(len(per_object)) if n_objects > 1 else 0.0
    acc = float(np.mean(per_object)) - float(cfg["skill_z"]) * spread
    skill = (acc - evidence.chance) / (1.0 - evidence.chance)
    info["baseline_oof_skill"] = round(skill, 4)
    floor = min(cap, float(prior[b]) + slope * skill)
    if skill <= 0 or weights[b] >= floor:
        return weights
    out = with_share(weights, b, floor)
    info["skill_floor"] = round(floor, 4)
    notes.append(f"the baseline's own out-of-fold skill on {n_objects} target object(s) "
                 f"({skill:.2f} of the way from chance to perfect, one standard error "
                 f"down; transfer's out-of-fold evidence is optimistic, its alignment saw "
                 f"every target object's labels) raises its weight to {floor:.2f}")
    return out


def decide(evidence: GateEvidence, params: Mapping[str, float] | None = None) -> GateDecision:
    """The gate's weights for one context (see the module docstring)."""
    cfg = {**GATE_DEFAULTS, **(params or {})}
    given = evidence
    if float(cfg["held_out"]) > 0:
        evidence = evidence.honest()
    rule = "log" if float(cfg["log_pool"]) > 0 else "linear"
    methods = list(evidence.proba)
    if not methods:
        raise ModelError("gate: no candidate recognisers")
    prior, dropped = _prior(evidence, methods, cfg)
    valid = evidence.valid()
    n_objects = len(np.unique(evidence.groups[valid]))
    info: dict[str, Any] = {"valid_objects": n_objects, "valid_rows": int(valid.sum())}
    rows = np.arange(len(evidence.y))
    for m in methods:
        hit = np.argmax(evidence.proba[m], axis=1) == evidence.y
        info[f"oof_accuracy_{m}"] = round(float(np.mean(hit[valid])), 4) if valid.any() else None
        if m in evidence.source_accuracy and np.isfinite(evidence.source_accuracy[m]):
            info[f"source_accuracy_{m}"] = round(float(evidence.source_accuracy[m]), 4)
    for m in (m for m in methods if m in given.held_out):
        # both views of a transfer candidate, on the rows the decision reads
        for view, p in (("held_out", given.held_out[m]), ("in_projection", given.proba[m])):
            hit = np.argmax(p, axis=1) == evidence.y
            info[f"{view}_accuracy_{m}"] = (round(float(np.mean(hit[valid])), 4)
                                            if valid.any() else None)
        info[f"evidence_view_{m}"] = "held-out" if evidence is not given else "in-projection"
    notes = [f"{m} dropped from the prior (source held-out accuracy at or below chance)"
             for m in dropped]
    prior = _coverage_prior(prior, methods, evidence, cfg, info, notes)
    if n_objects == 0:
        weights = prior
        notes.insert(0, "no target object with a class-mate: prior only")
    else:
        grid = simplex_grid(len(methods), float(cfg["step"]))
        truth = np.stack([pool(dict(zip(methods, g, strict=True)), evidence.proba, rule)
                          [rows, evidence.y][valid] for g in grid], axis=1)
        loglik = np.log(np.clip(truth, 1e-6, None)).mean(axis=0)
        # ties (flat likelihoods) go to the grid point nearest the prior
        order = np.lexsort((np.abs(grid - prior).sum(axis=1), -np.round(loglik, 9)))
        best = grid[order[0]]
        lam = n_objects / (n_objects + float(cfg["shrink"]))
        weights = lam * best + (1.0 - lam) * prior
        info["best_grid"] = {m: round(float(w), 3) for m, w in zip(methods, best, strict=True)}
        info["shrink_lambda"] = round(lam, 4)
        notes.insert(0, f"out-of-fold log-likelihood on {n_objects} target object(s) prefers "
                     + ", ".join(f"{m} {w:.1f}" for m, w in zip(methods, best, strict=True))
                     + f"; shrunk towards the prior by {1 - lam:.2f}")
        weights = _baseline_skill(evidence, methods, weights, prior, valid, n_objects, cfg,
                                  info, notes)
        if "baseline" in methods and weights[methods.index("baseline")] < 1.0:
            gain = _per_object_gain(evidence, dict(zip(methods, weights, strict=True)), rule,
                                    valid)
            p_worse = _significantly_worse(gain, float(cfg["alpha"]),
                                           int(cfg["min_objects"]))
            info["gain_per_object_mean"] = round(float(np.mean(gain)), 4)
            if p_worse is not None:
                info["p_worse_than_baseline"] = round(p_worse, 4)
                if p_worse < float(cfg["alpha"]):
                    weights = np.array([1.0 if m == "baseline" else 0.0 for m in methods])
                    notes.append(f"the pooled recogniser is worse than the baseline on the "
                                 f"target's own objects (one-sided p = {p_worse:.3f} < "
                                 f"{float(cfg['alpha']):g}): baseline only")
    return GateDecision(weights={m: float(w) for m, w in zip(methods, weights, strict=True)},
                        why="; ".join(notes), evidence=info, pool=rule)
