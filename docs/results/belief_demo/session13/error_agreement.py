"""Session 13: do a bundle's contexts make the same mistakes? For each novel object and
property, every context's answer (argmax of each recorded trial's probabilities); among pairs
of contexts (of different behaviors) that are both wrong on the same object, the share that name
the same wrong class. Errors that agree do not average out when fused.

Usage (from the repository root): PYTHONPATH=.:docs/results/belief_demo:docs/results/belief_demo/session12:docs/results/belief_demo/session13 python docs/results/belief_demo/session13/error_agreement.py OUT.json DIR/inputs.json ...
"""
import itertools, json, sys
import numpy as np
from ikt_ros.catalogue import task_label
from ev2 import load

METHODS = ("baseline", "kema:mixed", "gated", "edn")

if __name__ == "__main__":
    doc = {}
    for path in sys.argv[2:]:
        seed, inputs, _ = load(path)
        for m in METHODS:
            tabs, ev, classes, _ = inputs[m]
            for task in ("weight", "content"):
                cls = list(classes[task])
                same = pairs = wrong = total = 0
                for obj, per in ev.items():
                    truth = task_label(obj, task)
                    said = {}
                    for b, trials in per.items():
                        for k, p in trials[0].probabilities[task].items():
                            said[(b, k)] = cls[int(np.argmax(p))]
                    total += len(said)
                    bad = {key: c for key, c in said.items() if c != truth}
                    wrong += len(bad)
                    for (ka, ca), (kb, cb) in itertools.combinations(bad.items(), 2):
                        if ka[0] != kb[0]:
                            pairs += 1
                            same += ca == cb
                chance = 1 / (len(cls) - 1)
                entry = {"context_error_rate": round(wrong / total, 3),
                         "wrong_pairs_agreeing": round(same / max(pairs, 1), 3),
                         "if_errors_were_uniform": round(chance, 3)}
                doc.setdefault(f"seed {seed}", {}).setdefault(m, {})[task] = entry
                print(seed, m, task, entry, flush=True)
    json.dump(doc, open(sys.argv[1], "w"), indent=1)
