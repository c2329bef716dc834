"""Third gate design round: variants scored offline on the seed-0 design data of BOTH the real
UR5 pairs (collect.py, 10 folds) and the simulated Baxter -> UR5 pairs (collect_sim.py, 5 folds).
Usage: python score_v3.py REAL_DIR SIM_DIR > score_seed0_v3.txt
Per variant: per pair the mean gain over the baseline (real: counts 4..20; sim: 4..10) and the
worst count, then the issue's floors read on seed 0."""
import glob
import json
import sys

import numpy as np

from ikt_ros.gating.gate import GateEvidence, decide, pool


def acc(p, y):
    return float(np.mean(np.argmax(p, axis=1) == y))


def load(pattern):
    out = {}
    for path in sorted(glob.glob(pattern)):
        units = json.load(open(path))
        for u in units:
            u["y_test"] = np.asarray(u["y_test"])
            u["test_p"] = {m: np.asarray(p) for m, p in u["test_p"].items()}
            u["ev"] = GateEvidence(proba={m: np.asarray(p) for m, p in u["ev_proba"].items()},
                                   y=np.asarray(u["ev_y"]), groups=np.asarray(u["ev_groups"]),
                                   source_accuracy=u["ev_src"], chance=1 / len(u["classes"]))
        out[path.split("seed0_")[1][:-5]] = units
    return out


def gate(params):
    def f(u):
        d = decide(u["ev"], params)
        return d.weights, d.pool
    return f


def fixed(wb, rule):
    return lambda u: ({"baseline": wb, "kema": 1 - wb}, rule)


def skill_prior(scale, params):
    """Prior odds KEMA : baseline = 1 + scale * (KEMA's out-of-fold accuracy on ALL the
    target's rows, above chance, as a share of the way to 1): what the source-aligned
    recogniser does on the target's own objects, known even with one object per class."""
    def f(u):
        ev = u["ev"]
        k = float(np.mean(np.argmax(ev.proba["kema"], 1) == ev.y))
        skill = max(0.0, (k - ev.chance) / (1 - ev.chance))
        d = decide(ev, {**params, "prior_kema": 1.0 + scale * skill})
        return d.weights, d.pool
    return f


def one_sided(shrink_to_base, params):
    """The round-2 gate, but evidence that leans further to the baseline than the prior is
    shrunk only by n / (n + shrink_to_base) (evidence towards KEMA keeps the heavy shrinkage)."""
    def f(u):
        d = decide(u["ev"], params)
        best = d.evidence.get("best_grid")
        if best is None or "p_worse_than_baseline" in d.evidence and d.weights["baseline"] == 1.0:
            return d.weights, d.pool
        if best["baseline"] > 0.5:
            n = d.evidence["valid_objects"]
            lam = n / (n + shrink_to_base)
            return {m: lam * best[m] + (1 - lam) * 0.5 for m in best}, d.pool
        return d.weights, d.pool
    return f


VARIANTS = {
    "baseline": fixed(1.0, "linear"),
    "kema": fixed(0.0, "linear"),
    "round 1 (linear 1/3:2/3, shrink 16)": gate({"log_pool": 0.0, "prior_kema": 2.0, "shrink": 16.0, "alpha": 0.0}),
    "round 2 (log 1:1, shrink 64, guard)": gate({}),
    "log 1:1 shrink 16 guard": gate({"shrink": 16.0}),
    "log 1:1 shrink 32 guard": gate({"shrink": 32.0}),
    "log 1:2 shrink 64 guard": gate({"prior_kema": 2.0}),
    "log 1:2 shrink 16 guard": gate({"prior_kema": 2.0, "shrink": 16.0}),
    "linear 1:1 shrink 64 guard": gate({"log_pool": 0.0}),
    "linear 1:2 shrink 64 guard": gate({"log_pool": 0.0, "prior_kema": 2.0}),
    "log one-sided: towards baseline shrink 0": one_sided(1e-9, {}),
    "log one-sided: towards baseline shrink 4": one_sided(4.0, {}),
    "log one-sided: towards baseline shrink 8": one_sided(8.0, {}),
    "log, skill prior x2, shrink 64 guard": skill_prior(2.0, {}),
    "log, skill prior x4, shrink 64 guard": skill_prior(4.0, {}),
    "log, skill prior x4, shrink 16 guard": skill_prior(4.0, {"shrink": 16.0}),
    "log, skill prior x8, shrink 64 guard": skill_prior(8.0, {}),
}
AUDIO = ["content_shake-audio_shake-audio", "content_drop-audio_drop-audio",
         "content_lower-audio_lower-audio", "content_pick-audio_pick-audio",
         "content_shake-audio_drop-audio"]


def score(units, fn):
    counts = sorted({u["count"] for u in units})
    per = {c: [] for c in counts}
    for u in units:
        w, rule = fn(u)
        per[u["count"]].append(acc(pool(w, u["test_p"], rule), u["y_test"]) * 100)
    return counts, np.array([np.mean(per[c]) for c in counts])


def main(real_dir, sim_dir):
    data = {"real " + k: v for k, v in load(f"{real_dir}/seed0_*.json").items()}
    data.update({"sim " + k: v for k, v in load(f"{sim_dir}/seed0_*.json").items()})
    base = {k: score(v, VARIANTS["baseline"])[1] for k, v in data.items()}
    for vname, fn in VARIANTS.items():
        print(f"== {vname}")
        real_gain, real_worst, sim_gain = [], [], {}
        for k, units in data.items():
            counts, r = score(units, fn)
            g = r - base[k]
            print(f"  {k:<42} gain {g.mean():+5.2f} worst {g.min():+5.1f} | " + " ".join(f"{x:+.1f}" for x in g))
            if k.startswith("real"):
                real_gain.append(g.mean())
                real_worst.append(g.min())
            else:
                sim_gain[k[4:]] = g.mean()
        audio = [sim_gain[a] for a in AUDIO if a in sim_gain]
        print(f"  FLOORS real: pairs with gain >= 3: {sum(x >= 3 for x in real_gain)}/4, worst count "
              f"{min(real_worst):+.1f}; sim: lowest pair gain 4-10 {min(sim_gain.values()) if sim_gain else float('nan'):+.1f}, "
              f"audio content pairs >= 4: {sum(x >= 4 for x in audio)}/{len(audio)} (lowest {min(audio) if audio else float('nan'):+.1f})",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
