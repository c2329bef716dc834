"""Score gate variants offline on collect.py's output (no retraining).
Usage: python score.py SEED DIR. Prints, per pair, each variant's mean accuracy over the counts,
gain over the baseline, gain over 4-10 objects, worst count and the gain per count."""
import sys, json, glob
import numpy as np
from ikt_ros.gating.gate import GateEvidence, decide

def acc(p, y): return float(np.mean(np.argmax(p, axis=1) == y))

def run(seed, variants):
    for path in sorted(glob.glob(f"{sys.argv[2]}/seed{seed}_*.json")):
        units = json.load(open(path))
        for u in units:
            u["y_test"] = np.asarray(u["y_test"])
            u["test_p"] = {m: np.asarray(p) for m, p in u["test_p"].items()}
            u["ev_proba"] = {m: np.asarray(p) for m, p in u["ev_proba"].items()}
            u["ev_y"] = np.asarray(u["ev_y"])
            u["ev_groups"] = np.asarray(u["ev_groups"])
        name = path.split(f"seed{seed}_")[1][:-5]
        counts = sorted({u["count"] for u in units})
        res = {}
        for vname, fn in variants.items():
            per = {c: [] for c in counts}
            for u in units:
                ev = GateEvidence(proba=u["ev_proba"], y=u["ev_y"], groups=u["ev_groups"], source_accuracy=u["ev_src"], chance=1/len(u["classes"]))
                w = fn(ev, u)
                p = sum(wm * u["test_p"][m] for m, wm in w.items())
                per[u["count"]].append(acc(p, u["y_test"]) * 100)
            res[vname] = np.array([np.mean(per[c]) for c in counts])
        base = res["baseline"]
        print(f"== {name} (seed {seed}); baseline avg {base.mean():.1f}")
        for vname, r in res.items():
            g = r - base
            print(f"  {vname:<22} avg {r.mean():5.1f} gain {g.mean():+5.1f} gain4-10 {g[:7].mean():+5.1f} min {g.min():+5.1f}  " + " ".join(f"{x:+.1f}" for x in g))

def dec(params):
    return lambda ev, u: decide(ev, params).weights
variants = {
    "baseline": lambda ev, u: {"baseline": 1.0},
    "kema": lambda ev, u: {"kema": 1.0},
    "mix50": lambda ev, u: {"baseline": .5, "kema": .5},
    "mix30b": lambda ev, u: {"baseline": .3, "kema": .7},
    "gate_s4": dec({"shrink": 4.0, "prior_kema": 1.0}),
    "gate_s0": dec({"shrink": 1e-9, "prior_kema": 1.0}),
    "gate_s1": dec({"shrink": 1.0, "prior_kema": 1.0}),
    "gate_s16": dec({"shrink": 16.0, "prior_kema": 1.0}),
    "gate_s4_pk2": dec({"prior_kema": 2.0, "shrink": 4.0}),
    "gate_s16_pk2 (shipped)": dec({"prior_kema": 2.0, "shrink": 16.0}),
    "gate_s8_pk2": dec({"prior_kema": 2.0, "shrink": 8.0}),
    "gate_s8_pk3": dec({"prior_kema": 3.0, "shrink": 8.0}),
    "gate_s4_pk3": dec({"prior_kema": 3.0, "shrink": 4.0}),
    "gate_s8_pk2_st25": dec({"prior_kema": 2.0, "shrink": 8.0, "step": 0.25}),
    "shipped defaults": dec({}),
}
run(int(sys.argv[1]), variants)
