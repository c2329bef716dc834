"""Issue 11 design harness, part 4 (session 7): the KEMA bundle's belief fitted on the geometric
mean of its two out-of-fold views (in-projection: optimistic, the held-out view: pessimistic),
scored like ev2.py on dumped design seeds (prep.py). Never run on seed 0.

Usage: python ev3.py OUT.json /tmp/seed1/inputs.json ...
"""
import json, sys
import numpy as np
from ev import fit
from ev2 import load, score, fallback_all
from ikt_ros.belief.tables import table_from_rows


def averaged(a, b, w=0.5):
    """The episodes both tables hold, each context's p the normalised a^(1-w) b^w."""
    keys_b = {(o, t): i for i, (o, t) in enumerate(zip(b.objects.tolist(), b.trials.tolist()))}
    ia, ib = [], []
    for i, (o, t) in enumerate(zip(a.objects.tolist(), a.trials.tolist())):
        if (o, t) in keys_b:
            ia.append(i); ib.append(keys_b[(o, t)])
    ia, ib = np.asarray(ia), np.asarray(ib)
    assert np.array_equal(a.y[ia], b.y[ib])
    proba = {}
    for k in a.log_p:
        lp = (1 - w) * a.log_p[k][ia] + w * b.log_p[k][ib]
        p = np.exp(lp - lp.max(axis=1, keepdims=True))
        proba[k] = p / p.sum(axis=1, keepdims=True)
    labels = [a.classes[i] if i >= 0 else "?" for i in a.y[ia]]
    return table_from_rows(a.classes, labels, a.objects[ia], a.trials[ia], proba)


VARIANTS = {"now": {}, "joint": {"stop": "joint"}, "prior 0": {"temperature_prior": 0.0},
            "joint prior 0": {"stop": "joint", "temperature_prior": 0.0}}

if __name__ == "__main__":
    doc = {}
    for path in sys.argv[2:]:
        seed, inputs, held = load(path)
        entry = doc.setdefault(f"seed {seed}", {})
        tabs_in, ev, classes, fb = inputs["kema"]
        tabs_out = inputs["kema:mixed"][0]
        for w in (0.25, 0.5, 0.75):
            tabs = {t: None if tabs_in[t] is None or tabs_out[t] is None
                    else averaged(tabs_in[t], tabs_out[t], w) for t in tabs_in}
            for vname, kw in VARIANTS.items():
                s = score(fit((tabs, ev, classes, fb), **kw), ev)
                s["all_recogniser_weights"] = fallback_all(inputs["kema"])
                entry[f"kema:avg{w} | {vname}"] = s
                print(seed, f"kema:avg{w} {vname:14s} all {s['all']} stop {s['stop']} trials "
                      f"{s['trials']} ({s['distinct']}) ece {s['ece']}", flush=True)
                json.dump(doc, open(sys.argv[1], "w"), indent=1)
