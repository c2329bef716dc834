"""Compact JSON of the round-6 scoring (docs/results/gate_round6/): per content pair, fold and
count the test accuracy of the baseline, KEMA, the round-4 gate (``coverage_prior`` 0) and the
round-6 gate (the shipped default), with round 6's weights and the target's class coverage, from
``collect_v4.py sim SEED 10 UR5 BAXTER DIR content`` data.
Usage: python export_v6.py SEED DIR OUT.json"""
import json
import sys

from score_v4 import acc, load

from ikt_ros.gating.gate import class_coverage, decide, pool


def main(seed: int, d: str, out: str) -> None:
    report = {"kind": "sim", "fold_seed": seed, "model_seed": "fold_seed + 7919 * count",
              "protocol": "strict novel objects, --augment 5, contents",
              "collect": f"collect_v4.py sim {seed} 10 UR5_DS BAXTER_DS DIR content",
              "pairs": {}}
    for pair, units in load(f"{d}/seed{seed}_*.json").items():
        rows = []
        for u in units:
            r4, r6 = decide(u["ev"], {"coverage_prior": 0.0}), decide(u["ev"])
            rows.append({"fold": u["fold"], "count": u["count"],
                         "class_coverage": round(class_coverage(u["ev"]), 4),
                         "accuracy": {
                             "baseline": acc(u["test_p"]["baseline"], u["y_test"]),
                             "kema": acc(u["test_p"]["kema"], u["y_test"]),
                             "gated_round4": acc(pool(r4.weights, u["test_p"], r4.pool),
                                                 u["y_test"]),
                             "gated_round6": acc(pool(r6.weights, u["test_p"], r6.pool),
                                                 u["y_test"])},
                         "round6_weights": {m: round(w, 4) for m, w in r6.weights.items()},
                         "round6_why": r6.why})
        report["pairs"][pair] = rows
    with open(out, "w") as fh:
        json.dump(report, fh, indent=0)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2], sys.argv[3])
