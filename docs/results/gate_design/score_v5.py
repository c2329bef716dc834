"""Round-5 gate variants (issue 14, gate floors) scored offline on collect_v5.py data.

Usage: python score_v5.py SEED REAL_DIR SIM_DIR [VARIANT ...]   (a DIR of "-" skips it)
       python score_v5.py diagnose SEED DIR                       (evidence against test, per
                                                                   pair and count)
Per variant: per pair the mean gain over the baseline (real: counts 4..20; sim: 4..10), the worst
count, then the issue's floors read on that seed. Round 5 swaps KEMA's in-projection out-of-fold
evidence for its held-out view (``GateEvidence.held_out``). Design was done on SEED 0 only."""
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
            u["ev"] = GateEvidence(
                proba={m: np.asarray(p) for m, p in u["ev_proba"].items()},
                y=np.asarray(u["ev_y"]), groups=np.asarray(u["ev_groups"]),
                source_accuracy=u["ev_src"], chance=1 / len(u["classes"]),
                held_out={m: np.asarray(p) for m, p in u.get("ev_held_out", {}).items()})
        name = path.rsplit("/", 1)[1].split("_", 1)[1][:-5]
        if name.startswith("f") and name.split("_", 1)[0][1:].isdigit():  # a later fold range
            name = name.split("_", 1)[1]
        out.setdefault(name, []).extend(units)
    return out


def gate(params=None, honest=False):
    """The shipped ``decide`` with ``params``; ``honest``: on the evidence with KEMA's
    held-out view in place of its in-projection out-of-fold one (round 4 reads the latter)."""
    def fn(u):
        d = decide(u["ev"].honest() if honest else u["ev"], params)
        return d.weights, d.pool
    return fn


def fixed(wb, rule="log"):
    return lambda u: ({"baseline": wb, "kema": 1 - wb}, rule)


R4_OFF = {"held_out": 0.0}  # round 4's reading of the evidence (the default)
VARIANTS = {
    "baseline": fixed(1.0, "linear"),
    "kema": fixed(0.0, "linear"),
    "round 2 (log 1:1, shrink 64, guard)": gate({**R4_OFF, "skill_slope": 0.0}),
    "round 4 (round 2 + baseline skill rule)": gate(R4_OFF),
    "round 5 (held-out view in round 4's rule; not adopted)": gate({"held_out": 1.0}),
}
for _shrink in (64.0, 16.0, 8.0, 4.0, 1.0):
    for _skill in (0.0, 4.0):
        for _alpha in (0.05, 0.0):
            VARIANTS[f"honest: shrink {_shrink:g}, skill slope {_skill:g}, guard {_alpha:g}"] = \
                gate({**R4_OFF, "shrink": _shrink, "skill_slope": _skill, "alpha": _alpha},
                     honest=True)


def _per_object(hit, groups):
    objs = np.unique(groups)
    return np.array([hit[groups == o].mean() for o in objs])


def honest_guard(alpha=0.05, base=None):
    """Round 4's weights, then the guard re-run on the honest evidence (held-out KEMA): the
    pooled recogniser significantly worse than the baseline there -> baseline only."""
    from ikt_ros.gating.gate import _per_object_gain, _significantly_worse

    def fn(u):
        w, rule = (base or gate(R4_OFF))(u)
        if w.get("kema", 0.0) <= 0:
            return w, rule
        ev = u["ev"].honest()
        v = ev.valid()
        if not v.any():
            return w, rule
        p = _significantly_worse(_per_object_gain(ev, w, rule, v), alpha, 4)
        if p is not None and p < alpha:
            return {"baseline": 1.0, "kema": 0.0}, rule
        return w, rule
    return fn


def margin(delta, w_kema=0.0, z=0.0, base=None):
    """Round 4's weights unless KEMA's held-out accuracy on the rows with a class-mate is
    below the baseline's out-of-fold accuracy by more than ``delta`` (per-object mean
    difference, less ``z`` standard errors): then KEMA's weight is cut to ``w_kema``."""
    def fn(u):
        w, rule = (base or gate(R4_OFF))(u)
        ev = u["ev"].honest()
        v = ev.valid()
        if not v.any() or w.get("kema", 0.0) <= w_kema:
            return w, rule
        hb = np.argmax(ev.proba["baseline"], 1) == ev.y
        hk = np.argmax(ev.proba["kema"], 1) == ev.y
        d = _per_object(hb[v].astype(float) - hk[v], ev.groups[v])
        se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else 0.0
        if d.mean() - z * se > delta:
            return {"baseline": 1.0 - w_kema, "kema": w_kema}, rule
        return w, rule
    return fn


def kema_prior(slope, cap, z=1.0, base=None):
    """Where no target object has a class-mate (the gate is its prior), KEMA's weight from
    its held-out skill on every target row: ``min(cap, 0.5 + slope * skill)``, ``skill`` its
    per-object mean accuracy less ``z`` SE, as a share of the way from chance."""
    def fn(u):
        w, rule = (base or gate(R4_OFF))(u)
        ev = u["ev"]
        if ev.valid().any() or "kema" not in ev.held_out:
            return w, rule
        hk = np.argmax(ev.held_out["kema"], 1) == ev.y
        a = _per_object(hk.astype(float), ev.groups)
        se = a.std(ddof=1) / np.sqrt(len(a)) if len(a) > 1 else 0.0
        skill = (a.mean() - z * se - ev.chance) / (1 - ev.chance)
        if skill <= 0:
            return w, rule
        wk = max(w["kema"], min(cap, 0.5 + slope * skill))
        return {"baseline": 1.0 - wk, "kema": wk}, rule
    return fn


def blended(share, params=None):
    """Round 4's rule on KEMA evidence mixed from both views: ``share`` of the held-out one
    and the rest of the in-projection one (their biases point opposite ways)."""
    import dataclasses

    def fn(u):
        ev = u["ev"]
        k = share * ev.held_out["kema"] + (1 - share) * ev.proba["kema"]
        mixed = dataclasses.replace(ev, proba={**ev.proba, "kema": k}, held_out={})
        d = decide(mixed, {**R4_OFF, **(params or {})})
        return d.weights, d.pool
    return fn


for _share in (0.5,):
    for _skill in (0.0, 4.0):
        VARIANTS[f"blend {_share:g} held-out + in-projection, skill slope {_skill:g}"] = \
            blended(_share, {"skill_slope": _skill})
for _alpha in (0.05, 0.2):
    VARIANTS[f"round 4 + honest guard p < {_alpha:g}"] = honest_guard(_alpha)
for _delta in (0.1, 0.2, 0.3):
    for _wk in (0.0, 0.3):
        VARIANTS[f"round 4, KEMA -> {_wk:g} if held-out below baseline by > {_delta:g}"] = \
            margin(_delta, _wk)
for _slope, _cap in ((1.0, 0.7), (2.0, 0.8), (4.0, 0.8), (100.0, 0.8), (100.0, 0.9)):
    VARIANTS[f"round 4 + KEMA prior from held-out skill, slope {_slope:g}, cap {_cap:g}"] = \
        kema_prior(_slope, _cap)
AUDIO = ["content_shake-audio_shake-audio", "content_drop-audio_drop-audio",
         "content_lower-audio_lower-audio", "content_pick-audio_pick-audio",
         "content_shake-audio_drop-audio"]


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


def diagnose(seed, d):
    """Per pair and count, means over folds: the baseline's and KEMA's (in-projection and
    held-out) out-of-fold accuracy on the rows with a class-mate, KEMA held-out on every row,
    and both candidates' test accuracy."""
    for pair, units in load(f"{d}/seed{seed}_*.json").items():
        print(f"== {pair}\n  n  valid_obj  b_oof  k_oof  k_held | k_held_all | b_test k_test")
        for c in sorted({u["count"] for u in units}):
            rows = []
            for u in (u for u in units if u["count"] == c):
                ev = u["ev"]
                v = ev.valid() & ev.honest().valid()
                hit = {m: np.argmax(p, 1) == ev.y for m, p in ev.proba.items()}
                held = np.argmax(ev.held_out["kema"], 1) == ev.y
                rows.append([len(np.unique(ev.groups[v])),
                             hit["baseline"][v].mean() if v.any() else np.nan,
                             hit["kema"][v].mean() if v.any() else np.nan,
                             held[v].mean() if v.any() else np.nan, held.mean(),
                             acc(u["test_p"]["baseline"], u["y_test"]),
                             acc(u["test_p"]["kema"], u["y_test"])])
            r = np.nanmean(np.array(rows, dtype=float), axis=0)
            print(f"  {c:>2} {r[0]:6.1f}     " + "  ".join(f"{100 * x:5.1f}" for x in r[1:4])
                  + f" | {100 * r[4]:5.1f}      | {100 * r[5]:5.1f}  {100 * r[6]:5.1f}")


if __name__ == "__main__":
    if sys.argv[1] == "diagnose":
        diagnose(int(sys.argv[2]), sys.argv[3])
    else:
        run(int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:])
