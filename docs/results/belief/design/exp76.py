import sys, numpy as np
sys.path.insert(0, __import__("os").path.dirname(__file__))
from lib import folds
from ikt_ros.belief.learn import fit_belief, MAX_TRIALS
from ikt_ros.belief.order import prefix_posteriors
from ikt_ros.belief.durations import behavior_durations
task, prefix = sys.argv[1], sys.argv[2]
R = []
for own, test, _ in folds(prefix):
    b = test.behaviors
    fit = fit_belief({task: own}, {task: own.classes}, durations_s=behavior_durations(b), durations_from="x", behaviors=b)
    f = fit.fusion.tasks[task]; order = fit.plan.order
    acc = lambda o: (prefix_posteriors(test, f, o).argmax(axis=2) == test.y[None]).mean(axis=1) * 100
    curve = acc(order); once = acc(b)[-1]; allt = acc(list(b) * MAX_TRIALS)[-1]
    R.append((curve, once, allt)); print(order, np.round(curve, 1), once, allt, flush=True)
K = max(len(r[0]) for r in R)
pad = np.array([np.concatenate([r[0], np.repeat(r[0][-1], K - len(r[0]))]) for r in R])
print("learned", np.round(pad.mean(0), 1)); print("once", np.mean([r[1] for r in R]), "alltrials", np.mean([r[2] for r in R]))
