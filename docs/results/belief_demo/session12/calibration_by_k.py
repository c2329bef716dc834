"""Session 12: a bundle's belief along its plan's order, after k = 1..13 trials: mean top
probability and accuracy on the target's out-of-fold episodes (what the belief is fitted on)
and on the novel objects, per design seed (prep.py ... all), with the demo's options.

Usage: PYTHONPATH=.:docs/results/belief_demo python calibration_by_k.py kema:mixed DIR1/inputs.json ...
"""
import sys, numpy as np
from ev import fit
from ev2 import load
from ikt_ros.belief import ObjectBelief
from ikt_ros.catalogue import task_label
from ikt_ros.belief.order import prefix_posteriors
for path in sys.argv[2:]:
    seed, inputs, _ = load(path)
    for m in sys.argv[1].split(","):
        bf = fit(inputs[m], temperature_prior=0.0)  # DEMO_BELIEF
        plan = bf.plan
        print(f"seed {seed} {m} order", plan.order)
        for t in ("weight", "content"):
            print("  thr", t, [round(x, 2) for x in plan.thresholds_by_k[t]])
        ev = inputs[m][1]
        for t in ("weight", "content"):
            A, R = [], []
            for obj, per in ev.items():
                left = {k: list(v) for k, v in per.items()}
                b = ObjectBelief(obj, bf.fusion); a, r = [], []
                for beh in plan.order:
                    if left.get(beh):
                        b.update(left[beh].pop(0)); p = b.posterior(t)
                        a.append(p.probability); r.append(p.label == task_label(obj, t))
                A.append(a); R.append(r)
            print("  novel", t, "max", np.round(np.mean(A, 0), 2).tolist())
            print("  novel", t, "acc", np.round(np.mean(R, 0), 2).tolist())
            tab = inputs[m][0][t]
            from ikt_ros.belief.learn import align
            tb = align(tab, bf.fusion.tasks[t].classes) if tab is not None else None
            if tb is not None:
                valid = tb.y >= 0; sub = tb.subset(valid)
                post = prefix_posteriors(sub, bf.fusion.tasks[t], plan.order)
                print("  oof  ", t, "n", len(sub), "max", np.round(post.max(2).mean(1), 2).tolist())
                print("  oof  ", t, "acc", np.round((post.argmax(2) == sub.y[None]).mean(1), 2).tolist())
