import sys, numpy as np
from dataclasses import replace
sys.path.insert(0, __import__("os").path.dirname(__file__))
from lib import folds
from ikt_ros.belief.learn import fit_belief, MAX_TRIALS
from ikt_ros.belief.order import prefix_posteriors, order_score, learn_order
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.records import BEHAVIORS
task, prefix = sys.argv[1], sys.argv[2]
def prune(oof, f, b):
    alive = list(b)
    def sc(al):
        w = {k: (v if k.split("-", 1)[0] in al else 0.0) for k, v in f.context_weights.items()}
        return order_score(oof, replace(f, context_weights=w), list(b) * MAX_TRIALS), w
    cur, w = sc(alive)
    while len(alive) > 1:
        best = max(((sc([x for x in alive if x != d])[0], d) for d in alive))
        if best[0] < cur: break
        cur = best[0]; alive.remove(best[1])
    return replace(f, context_weights=sc(alive)[1]), alive
A = {"plain": [], "pruned": []}
for own, test, _ in folds(prefix):
    b = test.behaviors
    fit = fit_belief({task: own}, {task: own.classes}, durations_s=behavior_durations(b), durations_from="x", behaviors=b)
    f = fit.fusion.tasks[task]; oof = own.subset(own.y >= 0)
    fp, alive = prune(oof, f, b)
    for name, ff in (("plain", f), ("pruned", fp)):
        order = fit.plan.order if name == "plain" else learn_order({task: oof}, {task: ff}, b, max_trials=2)
        acc = lambda o: (prefix_posteriors(test, ff, o).argmax(axis=2) == test.y[None]).mean(axis=1) * 100
        c = acc(order); c = np.concatenate([c, np.repeat(c[-1], 14 - len(c))])
        fx = acc([x for x in BEHAVIORS if x in b])
        A[name].append((c, fx, acc(list(b) * MAX_TRIALS)[-1]))
    print(alive, flush=True)
for n, r in A.items():
    c = np.mean([x[0] for x in r], 0); fx = np.mean([x[1] for x in r], 0)
    print(n, "learned", c.round(1), "max", c.max().round(1), "| fixed", fx.round(1), "| alltrials", np.mean([x[2] for x in r]).round(1))
