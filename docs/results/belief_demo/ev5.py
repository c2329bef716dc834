"""Issue 11 design harness, part 6 (session 8): the held-out view restricted to, or weighted
towards, the episodes of objects that keep a class-mate among the other target objects.

Why: a novel object meets recognisers trained on all 10 target objects, which (in the demo)
cover its class; a target object held out of its own KEMA fold loses its class's only target
rows when it has no class-mate, so the held-out view is pessimistic there. Variants per bundle
(DEMO_BELIEF options applied to every fit, as the demo does):
  full     every episode (the shipped fit)
  mates    only episodes whose object has a class-mate for that property
  w<x>     episodes without a class-mate weighted x (the others 1)
Never run on seed 0.

Usage: python ev5.py OUT.json '{"temperature_prior": 0.0}' /tmp/seed1/inputs.json ...
"""
import json, sys
import numpy as np
from ev import fit
from ev2 import each_seed, score
from ikt_ros.belief.tables import EpisodeTable


def mate_mask(tab: EpisodeTable) -> np.ndarray:
    """(n,) True where the episode's object shares its class with another object of the table."""
    label = {}
    for o, y in zip(tab.objects, tab.y):
        label[str(o)] = int(y)
    per_class = {}
    for o, y in label.items():
        per_class.setdefault(y, set()).add(o)
    return np.asarray([len(per_class[int(y)]) > 1 and int(y) >= 0 for y in tab.y])


def reweighted(inp, weight):
    tabs, ev, classes, fb = inp
    out = {}
    for t, tab in tabs.items():
        if tab is None:
            out[t] = None
            continue
        mask = mate_mask(tab)
        if weight == 0.0:
            out[t] = tab.subset(np.flatnonzero(mask))
        else:
            w = tab.weights() * np.where(mask, 1.0, weight)
            out[t] = EpisodeTable(tab.classes, tab.y, tab.objects, tab.trials, tab.log_p, w)
    return (out, ev, classes, fb)


if __name__ == "__main__":
    for kw, doc, entry, seed, inputs in each_seed(sys.argv):
        for m in ("kema:mixed", "gated", "baseline"):
            for name, w in (("full", None), ("mates", 0.0), ("w0.25", 0.25)):
                inp = inputs[m] if w is None else reweighted(inputs[m], w)
                if w is not None:
                    entry.setdefault("mates", {})[m] = {
                        t: [int(mate_mask(tab).sum()), len(tab)] for t, tab in inputs[m][0].items()
                        if tab is not None}
                s = score(fit(inp, **kw), inp[1])
                entry[f"{m} | {name}"] = s
                print(seed, m, name, "all", s["all"], "stop", s["stop"], "trials", s["trials"],
                      "ece", s["ece"], flush=True)
                json.dump(doc, open(sys.argv[1], "w"), indent=1)
