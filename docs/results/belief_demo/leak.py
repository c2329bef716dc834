"""Mean per-context accuracy of each bundle's belief-fitting view (out of fold) and on the novel objects: python leak.py INPUTS.json"""
import sys, numpy as np
sys.path.insert(0, __import__("os").path.dirname(__file__))
from ev import load, TASKS
from ikt_ros.catalogue import task_label
inp = load(sys.argv[1])
for m, (tabs, ev, classes, fb) in inp.items():
    for t in TASKS:
        tab = tabs[t]
        if tab is None: print(m, t, "no table"); continue
        v = tab.y >= 0
        oof = np.mean([np.mean(tab.log_p[k][v].argmax(1) == tab.y[v]) for k in tab.log_p])
        cls = classes[t]
        hits = []
        for o, per in ev.items():
            for trs in per.values():
                for e in trs:
                    for k, p in e.probabilities[t].items():
                        hits.append(cls[int(np.argmax(p))] == task_label(o, t))
        print(m, t, "mean per-context acc OOF %.3f novel %.3f" % (oof, np.mean(hits)), "episodes", int(v.sum()))
