"""Round-4 gate variants (issue 14, gate floors) scored offline on collect_v4.py data.

Usage: python score_v4.py SEED REAL_DIR SIM_DIR [VARIANT ...]
Per variant: per pair the mean gain over the baseline (real: counts 4..20; sim: 4..10), the worst
count, then the issue's floors read on that seed: real pairs with gain >= 3, real worst count,
sim lowest pair gain, audio content pairs >= +4. Design was done on SEED 0 only."""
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
        with open(path) as fh:
            units = json.load(fh)
        for u in units:
            u["y_test"] = np.asarray(u["y_test"])
            u["test_p"] = {m: np.asarray(p) for m, p in u["test_p"].items()}
            u["knn"] = np.asarray(u.get("knn_proba", []))
            u["ev"] = GateEvidence(proba={m: np.asarray(p) for m, p in u["ev_proba"].items()},
                                   y=np.asarray(u["ev_y"]), groups=np.asarray(u["ev_groups"]),
                                   source_accuracy=u["ev_src"], chance=1 / len(u["classes"]))
        name = path.rsplit("/", 1)[1].split("_", 1)[1][:-5]
        if name.startswith("f") and name.split("_", 1)[0][1:].isdigit():  # a later fold range
            name = name.split("_", 1)[1]
        out.setdefault(name, []).extend(units)
    return out


def features(u):
    ev = u["ev"]
    v = ev.valid()
    hit = {m: np.argmax(p, 1) == ev.y for m, p in ev.proba.items()}
    f = {"valid": len(np.unique(ev.groups[v])),
         "b_oof": float(hit["baseline"][v].mean()) if v.any() else np.nan,
         "k_oof": float(hit["kema"][v].mean()) if v.any() else np.nan,
         "k_all": float(hit["kema"].mean()),
         "src": float(ev.source_accuracy.get("kema", np.nan))}
    f["knn_all"] = float(np.mean(np.argmax(u["knn"], 1) == ev.y)) if u["knn"].size else np.nan
    return f


def gate(params=None):
    def fn(u):
        d = decide(u["ev"], params)
        return d.weights, d.pool
    return fn


def fixed(wb, rule="log"):
    return lambda u: ({"baseline": wb, "kema": 1 - wb}, rule)


VARIANTS = {
    "baseline": fixed(1.0, "linear"),
    "kema": fixed(0.0, "linear"),
    "round 2 (log 1:1, shrink 64, guard)": gate({"skill_slope": 0.0}),
    "round 4 (shipped: round 2 + baseline skill rule)": gate(),
}
for _wb in (0.6, 0.7, 0.8, 0.9):
    VARIANTS[f"fixed log pool, baseline {_wb}"] = fixed(_wb)
for _guard in ({"min_objects": 2.0}, {"min_objects": 3.0, "alpha": 0.1}):
    VARIANTS[f"round 2, guard {_guard}"] = gate({"skill_slope": 0.0, **_guard})
for _z in (0.0, 1.0):
    for _slope in (2.0, 4.0):
        for _cap in (0.7, 0.8):
            for _objects in (5.0, 8.0, 99.0):
                VARIANTS[f"skill z {_z} slope {_slope} max {_cap} objects <= {_objects:g}"] = \
                    gate({"skill_z": _z, "skill_slope": _slope, "skill_max": _cap,
                          "skill_objects": _objects})
VARIANTS["skill as a band: baseline 0.7 at 1-8 objects with a class-mate"] = gate(
    {"skill_z": 0.0, "skill_slope": 1000.0})
AUDIO = ["content_shake-audio_shake-audio", "content_drop-audio_drop-audio",
         "content_lower-audio_lower-audio", "content_pick-audio_pick-audio"]


def curve(units, fn):
    counts = sorted({u["count"] for u in units})
    per = {c: [] for c in counts}
    for u in units:
        w, rule = fn(u)
        per[u["count"]].append(acc(pool(w, u["test_p"], rule), u["y_test"]) * 100)
    return counts, np.array([np.mean(per[c]) for c in counts])


def run(seed, real_dir, sim_dir, names, variants=None):
    variants = variants or VARIANTS
    data = {}
    if real_dir != "-":
        data.update({"real " + k: v for k, v in load(f"{real_dir}/seed{seed}_*.json").items()})
    if sim_dir != "-":
        data.update({"sim " + k: v for k, v in load(f"{sim_dir}/seed{seed}_*.json").items()})
    base = {k: curve(v, variants["baseline"])[1] for k, v in data.items()}
    summary = {}
    for vname in names or variants:
        fn = variants[vname]
        print(f"== {vname}")
        real_gain, real_worst, sim_gain = [], [], {}
        for k, units in data.items():
            _, r = curve(units, fn)
            g = r - base[k]
            print(f"  {k:<42} gain {g.mean():+5.2f} worst {g.min():+5.1f} | "
                  + " ".join(f"{x:+.1f}" for x in g))
            if k.startswith("real"):
                real_gain.append(g.mean())
                real_worst.append(g.min())
            else:
                sim_gain[k[4:]] = g.mean()
        audio = [sim_gain[a] for a in AUDIO if a in sim_gain]
        line = (f"  FLOORS real: pairs >= +3: {sum(x >= 3 for x in real_gain)}/{len(real_gain)}, "
                f"worst count {min(real_worst, default=np.nan):+.1f}; sim: lowest pair "
                f"{min(sim_gain.values(), default=np.nan):+.1f}, audio >= +4: "
                f"{sum(x >= 4 for x in audio)}/{len(audio)} (lowest "
                f"{min(audio, default=np.nan):+.1f})")
        print(line, flush=True)
        summary[vname] = line
    return summary


if __name__ == "__main__":
    run(int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:])
