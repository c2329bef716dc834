"""Compact JSON of the round-4 scoring (docs/results/gate_round4/): per pair, fold and count the
test accuracy of the baseline, KEMA, the round-2 gate and the round-4 gate (the candidates of
``ikt evaluate --methods gated``, from collect_v4.py data), and the round-4 gate's decision
(method, weights, why, evidence). Usage: python export_v4.py SEED DIR KIND OUT.json"""
import json
import sys

from score_v4 import VARIANTS, acc, load

from ikt_ros.gating.gate import decide, pool

R2 = VARIANTS["round 2 (log 1:1, shrink 64, guard)"]


def main(seed: int, d: str, kind: str, out: str) -> None:
    report = {"kind": kind, "fold_seed": seed, "model_seed": "fold_seed + 7919 * count",
              "protocol": "strict novel objects, --augment 5, weight (real) / as named (sim)",
              "collect": f"collect_v4.py {kind} {seed} ...", "pairs": {}}
    for pair, units in load(f"{d}/seed{seed}_*.json").items():
        rows = []
        for u in units:
            dec = decide(u["ev"])
            w2, rule2 = R2(u)
            rows.append({"fold": u["fold"], "count": u["count"],
                         "accuracy": {
                             "baseline": acc(u["test_p"]["baseline"], u["y_test"]),
                             "kema": acc(u["test_p"]["kema"], u["y_test"]),
                             "gated_round2": acc(pool(w2, u["test_p"], rule2), u["y_test"]),
                             "gated_round4": acc(pool(dec.weights, u["test_p"], dec.pool),
                                                 u["y_test"])},
                         "gate_round4": dec.to_dict()})
        report["pairs"][pair] = rows
    with open(out, "w") as f:
        json.dump(report, f, indent=1)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4])
