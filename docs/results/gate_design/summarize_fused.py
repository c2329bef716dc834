"""Table of an `ikt evaluate --protocol anytime` report: per method and count the object-level
accuracy with every behavior fused (all_behaviors_accuracy, per-fold spread), the property
protocol's combined recogniser on the same models and rows (property_accuracy), and the gain
of each transfer method over the baseline. Usage: python summarize_fused.py REPORT.json"""
import json
import sys

import numpy as np

d = json.load(open(sys.argv[1]))
methods = d["methods"]
print(f"{d['task']}, seed {d['seed']}, {len(d['folds'])} folds, elapsed {d['elapsed_s']:.0f} s\n")
print("| method | objects | all behaviors fused (object level) | fold min..max | gain | combined recogniser (per trial) | gain | ECE |")
print("|---|---|---|---|---|---|---|---|")
for m, per in methods.items():
    for c, x in per.items():
        b = methods["baseline"][c]
        pf = np.array(x["all_behaviors_per_fold"])
        g = x["all_behaviors_accuracy"] - b["all_behaviors_accuracy"]
        gp = x["property_accuracy"] - b["property_accuracy"]
        print(f"| {m} | {c} | {x['all_behaviors_accuracy']:.1f} | {pf.min():.1f}..{pf.max():.1f} | "
              f"{g:+.1f} | {x['property_accuracy']:.1f} | {gp:+.1f} | {x['ece']:.3f} |")
