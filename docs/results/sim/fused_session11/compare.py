"""Session 11: issue 14's fused contents runs before (session 9's margin_*, round-4 gate) and
after (round6_*, the coverage prior). Usage: python compare.py (from anywhere)."""
import json
from pathlib import Path

here = Path(__file__).parent
print("| seed | objects | baseline | gated, round 4 (gain) | gated, round 6 (gain) | "
      "combined recogniser, round 6 | ECE round 4 / 6 |")
print("|---|---|---|---|---|---|---|")
for seed in (1, 2, 3, 4, 5):
    try:
        a = json.loads((here.parent / f"fused_session9/margin_content_seed{seed}.json")
                       .read_text())
        b = json.loads((here / f"round6_content_seed{seed}.json").read_text())
    except FileNotFoundError:
        continue
    for c in b["methods"]["gated"]:
        ba, bb = a["methods"]["baseline"][c], b["methods"]["baseline"][c]
        assert abs(ba["all_behaviors_accuracy"] - bb["all_behaviors_accuracy"]) < 1e-9
        ga, gb = a["methods"]["gated"][c], b["methods"]["gated"][c]
        base = bb["all_behaviors_accuracy"]
        print(f"| {seed} | {c} | {base:.1f} | {ga['all_behaviors_accuracy']:.1f} "
              f"({ga['all_behaviors_accuracy'] - base:+.1f}) | "
              f"{gb['all_behaviors_accuracy']:.1f} ({gb['all_behaviors_accuracy'] - base:+.1f}) | "
              f"{gb['property_accuracy']:.1f} | {ga['ece']:.3f} / {gb['ece']:.3f} |")
