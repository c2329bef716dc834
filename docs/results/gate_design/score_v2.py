"""Second round of gate variants (issue 14: the floor per seed), scored offline on collect.py's
seed-0 output like score.py. Usage: python score_v2.py SEED DIR > score_seed0_v2.txt

Families (docs/results.md, section 2d, "Second design round"):
- the shipped linear gate of round one and fixed mixes, linear and log-pooled;
- shrinking the transfer share by the evidence's uncertainty: a lower confidence bound on the
  per-object log-likelihood gain over the baseline (keep share = t-distribution CDF of the
  gain's t statistic, or all-or-nothing at z = 0 / z = 1), with no evidence -> prior or baseline;
- asymmetric shrinkage (evidence towards the baseline taken unshrunk);
- temperature recalibration of every candidate on the target's out-of-fold rows;
- a prior that leans to the baseline at class-unbalanced counts (objects per class unequal);
- the log-pooled gate (ikt_ros.gating.gate.decide + pool) with its parameters varied.
"""
import collections
import glob
import json
import sys

import numpy as np
from scipy import stats

from ikt_ros.gating.gate import GateEvidence, decide, pool


def acc(p, y):
    return float(np.mean(np.argmax(p, axis=1) == y))


def load(seed, d):
    out = {}
    for path in sorted(glob.glob(f"{d}/seed{seed}_*.json")):
        units = json.load(open(path))
        for u in units:
            u["y_test"] = np.asarray(u["y_test"])
            u["test_p"] = {m: np.asarray(p) for m, p in u["test_p"].items()}
            u["ev"] = GateEvidence(proba={m: np.asarray(p) for m, p in u["ev_proba"].items()},
                                   y=np.asarray(u["ev_y"]), groups=np.asarray(u["ev_groups"]),
                                   source_accuracy=u["ev_src"], chance=1 / len(u["classes"]))
        out[path.split(f"seed{seed}_")[1][:-5]] = units
    return out


OLD = {"log_pool": 0.0, "prior_kema": 2.0, "shrink": 16.0, "alpha": 0.0}


def fixed(wb, rule):
    return lambda u: ({"baseline": wb, "kema": 1 - wb}, rule)


def gate(params):
    def f(u):
        d = decide(u["ev"], params)
        return d.weights, d.pool
    return f


def object_gain(u, w, rule):
    ev = u["ev"]
    valid = ev.valid()
    if not valid.any():
        return np.array([])
    rows = np.arange(len(ev.y))
    d = (np.log(np.clip(pool(w, ev.proba, rule)[rows, ev.y], 1e-6, None))
         - np.log(np.clip(ev.proba["baseline"][rows, ev.y], 1e-6, None)))
    return np.array([d[valid & (ev.groups == o)].mean() for o in np.unique(ev.groups[valid])])


def lcb(z=None, none_keep=1.0, params=OLD):
    def f(u):
        d0 = decide(u["ev"], params)
        g = object_gain(u, d0.weights, d0.pool)
        if len(g) == 0:
            k = none_keep
        elif len(g) == 1:
            k = 0.5
        else:
            se = max(g.std(ddof=1) / np.sqrt(len(g)), 1e-9)
            k = float(stats.t.cdf(g.mean() / se, len(g) - 1)) if z is None else float(g.mean() - z * se > 0)
        return {m: k * w + (1 - k) * (m == "baseline") for m, w in d0.weights.items()}, d0.pool
    return f


def asym(u):
    d = decide(u["ev"], OLD)
    best = d.evidence.get("best_grid")
    if best is not None and best["baseline"] > 1 / 3:
        return best, "linear"
    return d.weights, "linear"


def imbalance(u):
    objs = dict(zip(u["ev"].groups, u["ev"].y))
    cnt = collections.Counter(objs.values())
    return max(cnt.values()) / min(cnt.values())


def imb(power, rule_log):
    def f(u):
        params = {**OLD, "prior_kema": 2.0 / imbalance(u) ** power, "log_pool": float(rule_log)}
        d = decide(u["ev"], params)
        return d.weights, d.pool
    return f


def fit_t(p, y):
    lp = np.log(np.clip(p, 1e-6, None))
    best = (1.0, np.inf)
    for t in np.exp(np.linspace(np.log(0.2), np.log(10), 41)):
        q = lp / t
        q = np.exp(q - q.max(1, keepdims=True))
        q /= q.sum(1, keepdims=True)
        nll = -np.log(np.clip(q[np.arange(len(y)), y], 1e-9, None)).mean()
        if nll < best[1]:
            best = (t, nll)
    return best[0]


def tcal_probs(u):
    ev = u["ev"]
    valid = ev.valid()
    out = {}
    for m, p in u["test_p"].items():
        t = fit_t(ev.proba[m][valid], ev.y[valid]) if valid.sum() >= 10 else 1.0
        q = np.log(np.clip(p, 1e-6, None)) / t
        q = np.exp(q - q.max(1, keepdims=True))
        out[m] = q / q.sum(1, keepdims=True)
    return out


def accuracy_fallback(beta, delta=0.0, min_objects=2):
    """The shipped gate, but when the pooled recogniser's out-of-fold accuracy on the valid rows
    is not above the baseline's by more than ``delta``, weights ``beta`` baseline (log pool)."""
    def f(u):
        d = decide(u["ev"])
        ev = u["ev"]
        v = ev.valid()
        if len(np.unique(ev.groups[v])) < min_objects:
            return d.weights, d.pool
        hit_pool = np.argmax(pool(d.weights, ev.proba, d.pool), 1) == ev.y
        hit_base = np.argmax(ev.proba["baseline"], 1) == ev.y
        if hit_pool[v].mean() - hit_base[v].mean() <= delta:
            return {"baseline": beta, "kema": 1 - beta}, d.pool
        return d.weights, d.pool
    return f


VARIANTS = {
    "baseline": (fixed(1.0, "linear"), False),
    "kema": (fixed(0.0, "linear"), False),
    "round 1 shipped (linear, 1/3:2/3, shrink 16)": (gate(OLD), False),
    "fixed 1/2:1/2 linear": (fixed(0.5, "linear"), False),
    "fixed 1/2:1/2 log": (fixed(0.5, "log"), False),
    "fixed 0.4 baseline log": (fixed(0.4, "log"), False),
    "fixed 0.6 baseline log": (fixed(0.6, "log"), False),
    "round 1 weights, log pool": (lambda u: (decide(u["ev"], OLD).weights, "log"), False),
    "round 1 + temperature recalibration": (gate(OLD), True),
    "asymmetric shrink": (asym, False),
    "LCB keep = t-CDF, no evidence -> prior": (lcb(None), False),
    "LCB keep = t-CDF, no evidence -> baseline": (lcb(None, none_keep=0.0), False),
    "LCB z=0 all-or-nothing": (lcb(0.0), False),
    "LCB z=1 all-or-nothing": (lcb(1.0), False),
    "LCB t-CDF on the log gate": (lcb(None, params={"alpha": 0.0}), False),
    "unbalanced prior 2/r (linear)": (imb(1, False), False),
    "unbalanced prior 2/r^2 (linear)": (imb(2, False), False),
    "unbalanced prior 2/r^2 (log)": (imb(2, True), False),
    "unbalanced: baseline only": (lambda u: ({"baseline": 1.0, "kema": 0.0} if imbalance(u) > 1
                                             else decide(u["ev"], OLD).weights, "linear"), False),
    "log gate 1:1 shrink 16": (gate({"shrink": 16.0, "alpha": 0.0}), False),
    "log gate 1:1 shrink 4": (gate({"shrink": 4.0, "alpha": 0.0}), False),
    "log gate 1.5:1 shrink 64 guard": (gate({"prior_kema": 1.5}), False),
    "log gate 1:1 shrink 64, no guard": (gate({"alpha": 0.0}), False),
    "log gate 1:1 shrink 64, guard alpha 0.2": (gate({"alpha": 0.2}), False),
    "accuracy fallback to 1.0 baseline": (accuracy_fallback(1.0), False),
    "accuracy fallback to 0.75 baseline": (accuracy_fallback(0.75), False),
    "accuracy fallback 0.75, margin 0.05": (accuracy_fallback(0.75, 0.05), False),
    "accuracy fallback 1.0, from 4 valid objects": (accuracy_fallback(1.0, 0.0, 4), False),
    "SHIPPED: log gate 1:1 shrink 64, guard alpha 0.05": (gate({}), False),
}


def main(seed, d):
    for name, units in load(seed, d).items():
        counts = sorted({u["count"] for u in units})
        res = {}
        for vname, (fn, tcal) in VARIANTS.items():
            per = {c: [] for c in counts}
            for u in units:
                w, rule = fn(u)
                probs = tcal_probs(u) if tcal else u["test_p"]
                per[u["count"]].append(acc(pool(w, probs, rule), u["y_test"]) * 100)
            res[vname] = np.array([np.mean(per[c]) for c in counts])
        base = res["baseline"]
        print(f"== {name} (seed {seed}); baseline avg {base.mean():.1f}; counts {counts}")
        for vname, r in res.items():
            g = r - base
            print(f"  {vname:<50} gain {g.mean():+5.2f} 4-10 {g[:7].mean():+5.2f} worst {g.min():+5.1f} | "
                  + " ".join(f"{x:+.1f}" for x in g), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2])
