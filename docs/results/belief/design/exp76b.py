import sys, numpy as np
sys.path.insert(0, __import__("os").path.dirname(__file__))
from lib import folds
from ikt_ros.belief.learn import fit_belief, MAX_TRIALS
from ikt_ros.belief import order as om
from ikt_ros.belief.order import prefix_posteriors, has_repeats
from ikt_ros.belief.durations import behavior_durations
task, prefix = sys.argv[1], sys.argv[2]

def acc_score(table, f, beh):
    valid = table.y >= 0
    post = prefix_posteriors(table.subset(valid), f, beh)
    right = (post[-1].argmax(axis=1) == table.y[valid]).mean()
    return float(right)

def greedy(table, f, behaviors, score, max_trials=2):
    chosen = []
    while any(b not in chosen for b in behaviors):
        cands = [b for b in behaviors if b not in chosen] + [b for b in behaviors if 0 < chosen.count(b) < max_trials]
        s = [score(table, f, chosen, b, cands) for b in cands]
        chosen.append(cands[int(np.argmax(s))])
    return tuple(chosen)

def s_ll(t, f, ch, b, c): return om.order_score(t, f, [*ch, b])
def s_acc(t, f, ch, b, c): return acc_score(t, f, [*ch, b]) + 1e-3 * om.order_score(t, f, [*ch, b])
def s_look(t, f, ch, b, c):
    base = om.order_score(t, f, [*ch, b])
    nxt = [x for x in set(c) | {b} if [*ch, b].count(x) < 2]
    if not nxt: return base
    return base + max(om.order_score(t, f, [*ch, b, x]) for x in nxt)

V = {"ll": s_ll, "acc": s_acc, "look": s_look}
R = {v: [] for v in V}
for own, test, _ in folds(prefix):
    b = test.behaviors
    fit = fit_belief({task: own}, {task: own.classes}, durations_s=behavior_durations(b), durations_from="x", behaviors=b)
    f = fit.fusion.tasks[task]
    oof = own.subset(own.y >= 0)
    for v, sc in V.items():
        order = greedy(oof, f, b, sc)
        curve = (prefix_posteriors(test, f, order).argmax(axis=2) == test.y[None]).mean(axis=1) * 100
        R[v].append(np.concatenate([curve, np.repeat(curve[-1], 14 - len(curve))]))
    print(" ".join(f"{v}:{R[v][-1][:4].round(1)}" for v in V), flush=True)
for v in V:
    print(v, np.mean(R[v], axis=0).round(1))
