"""Session 9: issue 14's fused runs before (session 8's chosen_*) and after (margin_*) the
one-object margin of the belief's weight choice. Usage: python compare.py (from anywhere)."""
import json
from pathlib import Path

here = Path(__file__).parent
print("| task | seed | objects | baseline | gated, session 8 (gain) | gated, margin (gain) | combined recogniser | ECE before / after |")
print("|---|---|---|---|---|---|---|---|")
for task in ("weight", "content"):
    for seed in (1, 2, 3):
        try:
            a = json.load(open(here.parent / f"fused_session8/chosen_{task}_seed{seed}.json"))
            b = json.load(open(here / f"margin_{task}_seed{seed}.json"))
        except FileNotFoundError:
            continue
        for c in b["methods"]["gated"]:
            ba, bb = a["methods"]["baseline"][c], b["methods"]["baseline"][c]
            ga, gb = a["methods"]["gated"][c], b["methods"]["gated"][c]
            print(f"| {task} | {seed} | {c} | {ba['all_behaviors_accuracy']:.1f}"
                  + ("" if abs(ba['all_behaviors_accuracy'] - bb['all_behaviors_accuracy']) < 0.05 else f" -> {bb['all_behaviors_accuracy']:.1f}")
                  + f" | {ga['all_behaviors_accuracy']:.1f} ({ga['all_behaviors_accuracy'] - ba['all_behaviors_accuracy']:+.1f})"
                  + f" | {gb['all_behaviors_accuracy']:.1f} ({gb['all_behaviors_accuracy'] - bb['all_behaviors_accuracy']:+.1f})"
                  + f" | {gb['property_accuracy']:.1f} | {ga['ece']:.3f} / {gb['ece']:.3f} |")
