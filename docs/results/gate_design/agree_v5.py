"""Does the offline harness reproduce ``ikt evaluate --methods baseline,kema,gated``?

Usage: python agree_v5.py EVAL.json DIR PAIR [HELD_OUT]
EVAL.json: an ``ikt evaluate`` report; DIR: collect_v5.py data of the same fold seed; PAIR: e.g.
weight_shake-force_shake-effort; HELD_OUT: the ``held_out`` gate parameter the run's code had
(default: the current default). Per (fold, count) in both: the baseline and KEMA accuracies of the
report's ``baseline`` / ``kema`` methods and of the gated run's components, against the collected
candidates, and the gated accuracy and weights against ``decide`` scored offline."""
import json
import sys

from score_v5 import acc, load

from ikt_ros.gating.gate import GATE_DEFAULTS, decide, pool


def main(report: str, d: str, pair: str, held_out: float) -> None:
    with open(report) as f:
        r = json.load(f)
    units = {(u["fold"], u["count"]): u for u in load(f"{d}/seed{r['seed']}_{pair}.json")[pair]}
    worst = 0.0
    for c, cell in r["methods"]["gated"].items():
        for i, (fold, gates) in enumerate(cell["gates"].items()):
            u = units.get((fold, int(c)))
            if u is None:
                continue
            (_, g), = gates.items()
            dec = decide(u["ev"], {"held_out": held_out})
            off = {"baseline": 100 * acc(u["test_p"]["baseline"], u["y_test"]),
                   "kema": 100 * acc(u["test_p"]["kema"], u["y_test"]),
                   "gated": 100 * acc(pool(dec.weights, u["test_p"], dec.pool), u["y_test"])}
            cli = {"baseline": r["methods"]["baseline"][c]["per_fold"][i],
                   "kema": r["methods"]["kema"][c]["per_fold"][i],
                   "gated": cell["per_fold"][i]}
            comp = {m: cell["components"][m]["per_fold"][i] for m in ("baseline", "kema")}
            dw = max(abs(dec.weights[m] - g["weights"][m]) for m in dec.weights)
            diff = max([abs(off[m] - cli[m]) for m in off]
                       + [abs(off[m] - comp[m]) for m in comp])
            worst = max(worst, diff)
            print(f"{fold} n={c}: evaluate " + " ".join(f"{m} {v:.1f}" for m, v in cli.items())
                  + " | offline " + " ".join(f"{m} {v:.1f}" for m, v in off.items())
                  + f" | weights {g['weights']['baseline']:.3f}/{dec.weights['baseline']:.3f}"
                  f" (|diff| {dw:.1e}) {dec.method}")
    print(f"largest accuracy difference {worst:.3f} points")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3],
         float(sys.argv[4]) if len(sys.argv) > 4 else GATE_DEFAULTS["held_out"])
