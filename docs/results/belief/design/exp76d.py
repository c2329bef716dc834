import sys, numpy as np
sys.path.insert(0, __import__("os").path.dirname(__file__))
from lib import folds
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.order import prefix_posteriors
from ikt_ros.belief.durations import behavior_durations
task, prefix = sys.argv[1], sys.argv[2]
R = []
for own, test, _ in folds(prefix):
    b = test.behaviors
    fit = fit_belief({task: own}, {task: own.classes}, durations_s=behavior_durations(b), durations_from="x", behaviors=b)
    f = fit.fusion.tasks[task]
    nt = np.bincount(np.unique(test.objects, return_inverse=True)[1]).max()
    row = [ (prefix_posteriors(test, f, list(b) * r)[-1].argmax(1) == test.y).mean() * 100 for r in range(1, nt + 1)]
    R.append(row); print(nt, np.round(row, 1), flush=True)
print("by trials per behavior", np.mean(R, 0).round(1))
