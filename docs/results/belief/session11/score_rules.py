"""Score rules for choosing the source mass offline, on mass_exp.py records (session 11).

Usage: python score_rules.py DIR SEEDS [RULE ...]
Reads DIR/{real,sim}_{weight,content}_seed{K}.json. Per rule: per (data, task, seed, order) the
borrowed plan's gain over the target's own after k = 1..B behaviors (worst k / mean over k,
points), then the count of cells with a negative worst k and the mean gain."""
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats

MASSES = ["0", "0.25", "1", "4", "inf"]
MIN_GAIN = 0.005
ORDERS = ("fixed", "learned", "active")


def curves(groups):
    """Aggregate per-group held-out records: (score by k, accuracy by k)."""
    n = sum(g["n"] for g in groups)
    ll = np.sum([g["ll"] for g in groups], axis=0) / n
    acc = 100.0 * np.sum([g["right"] for g in groups], axis=0) / n
    return ll, acc


def per_object_gain(rec, m):
    """Per held-out group: mean (over episodes and k) score gain of mass m over own."""
    own, other = rec["heldout"]["0"], rec["heldout"][m]
    return np.array([np.sum(b["ll"]) / (b["n"] * len(b["ll"]))
                     - np.sum(a["ll"]) / (a["n"] * len(a["ll"]))
                     for a, b in zip(own, other, strict=True)])


def rule(acc_guard=False, alpha=None, min_gain=MIN_GAIN):
    def choose(rec):
        base_ll, base_acc = curves(rec["heldout"]["0"])
        best, best_s = "0", float(np.mean(base_ll))
        for m in MASSES[1:]:
            ll, acc = curves(rec["heldout"][m])
            s = round(float(np.mean(ll)), 5)
            n = min(len(ll), len(base_ll))  # orders of different lengths: the common steps
            if np.min(ll[:n] - base_ll[:n]) < 0 or s < float(np.mean(base_ll)) + min_gain:
                continue
            if acc_guard and np.min(acc[:n] - base_acc[:n]) < 0:
                continue
            if alpha is not None:
                g = per_object_gain(rec, m)
                sd = float(np.std(g, ddof=1))
                if sd > 0:
                    p = 1.0 - float(stats.t.cdf(np.mean(g) / (sd / math.sqrt(len(g))),
                                                len(g) - 1))
                    if p >= alpha:
                        continue
            if best == "0" or s > best_s:
                best, best_s = m, s
        return best
    return choose


def oracle(rec):
    """Not a rule: the mass whose learned-order gain over own on the *test* objects is
    largest (ties: own) -- how far a per-fold choice of the mass could go at best."""
    def mean_gain(m):
        a, b = rec["test"]["0"]["learned"], rec["test"][m]["learned"]
        k = min(len(a["right"]), len(b["right"]))
        return float(np.mean(np.subtract(b["right"][:k], a["right"][:k])))
    return max(MASSES, key=lambda m: (mean_gain(m), m == "0"))


def oracle_worst(rec):
    """Not a rule: the mass whose worst step (any order, any k) against own on the fold's
    *test* objects is highest (ties: own)."""
    def worst(m):
        vals = []
        for o in ORDERS:
            a, b = rec["test"]["0"][o], rec["test"][m][o]
            k = min(len(a["right"]), len(b["right"]))
            vals.append(float(np.min(np.subtract(b["right"][:k], a["right"][:k]))))
        return min(vals)
    return max(MASSES, key=lambda m: (worst(m), m == "0"))


def never(rec):
    """Not a rule either: the target's own statistics always (gain 0 everywhere)."""
    return "0"


RULES = {
    "shipped (re-derived)": rule(),
    "+ held-out accuracy never below own at any k": rule(acc_guard=True),
    "+ paired test over objects, p < 0.2": rule(alpha=0.2),
    "+ paired test over objects, p < 0.1": rule(alpha=0.1),
    "+ paired test p < 0.1 and the accuracy guard": rule(acc_guard=True, alpha=0.1),
    "+ paired test over objects, p < 0.05": rule(alpha=0.05),
    "min gain 0.02": rule(min_gain=0.02),
    "min gain 0.05": rule(min_gain=0.05),
    "min gain 0.08": rule(min_gain=0.08),
    "min gain 0.1": rule(min_gain=0.1),
    "oracle on the test objects (an upper bound, not a rule)": oracle,
    "oracle on the fold's worst step (not a rule)": oracle_worst,
}


def score(records, choose):
    """Gain by k per order of the chosen masses over own, pooled over folds (a fold whose
    order is shorter keeps its final belief, as the protocol pads it)."""
    out = {}
    for order in ORDERS:
        pairs = []
        for rec in records:
            m = choose(rec)
            pairs.append((rec["test"]["0"][order], rec["test"][m][order]))
        K = max(max(len(a["right"]), len(b["right"])) for a, b in pairs)

        def pad(r, K=K):
            return np.array(r + [r[-1]] * (K - len(r)), dtype=float)

        right_own = sum(pad(a["right"]) for a, _ in pairs)
        right_b = sum(pad(b["right"]) for _, b in pairs)
        n = sum(a["n"] for a, _ in pairs)
        out[order] = 100.0 * (right_b - right_own) / n
    return out


def main():
    here, seeds = Path(sys.argv[1]), [int(s) for s in sys.argv[2].split(",")]
    names = sys.argv[3:] or list(RULES)
    runs = {}
    for data in ("real", "sim"):
        for task in ("weight", "content"):
            for s in seeds:
                p = here / f"{data}_{task}_seed{s}.json"
                if p.exists():
                    runs[(data, task, s)] = json.loads(p.read_text())
    for name in names:
        choose = RULES[name]
        neg, means, lines = 0, [], []
        for (data, task, s), recs in runs.items():
            if name.startswith("shipped"):
                mism = sum(choose(r) != _key(r["chosen"]) for r in recs)
                if mism:
                    lines.append(f"  ! {data} {task} seed {s}: {mism} folds differ from the run")
            g = score(recs, choose)
            used = [choose(r) for r in recs]
            cells = []
            for order in ORDERS:
                neg += g[order].min() < -1e-9
                means.append(g[order].mean())
                cells.append(f"{g[order].min():+.1f} / {g[order].mean():+.1f}")
            lines.append(f"  {data:<4} {task:<7} seed {s}: " + " | ".join(cells)
                         + f"   masses {used}")
        print(f"== {name}: mean gain {np.mean(means):+.2f}, cells with a negative worst k "
              f"{neg} of {len(means)}")
        print("\n".join(lines))


def _key(choice):
    m = choice.get("source_mass")
    return "inf" if m is None else f"{float(m):g}"


if __name__ == "__main__":
    main()
