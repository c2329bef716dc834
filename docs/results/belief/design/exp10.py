import sys, math, numpy as np
sys.path.insert(0, __import__("os").path.dirname(__file__))
from lib import folds
import ikt_ros.belief.learn as learn
import se_rule
ORIGINAL = learn.choose_source_mass
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.order import prefix_posteriors
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.records import BEHAVIORS
task, prefix = sys.argv[1], sys.argv[2]
variants = [("old", None, False, 0.005), ("se1", 1.0, False, 0.005),
            ("se1acc", 1.0, True, 0.005), ("acc", 0.0, True, 0.005), ("se2", 2.0, False, 0.005)]
variants = [v for v in variants if v[0] in sys.argv[3].split(",")] if len(sys.argv) > 3 else variants
data = folds(prefix)
def curves(fit, test, b):
    f = fit.fusion.tasks[task]
    acc = lambda o: (prefix_posteriors(test, f, o).argmax(axis=2) == test.y[None]).sum(axis=1)
    lo = acc(fit.plan.order); lo = np.concatenate([lo, np.repeat(lo[-1], 13 - len(lo))])
    fo = acc([x for x in BEHAVIORS if x in b])
    return lo, fo
res = {}
for own, test, src in data:
    b = test.behaviors
    kw = dict(durations_s=behavior_durations(b), durations_from="x", behaviors=b)
    base = curves(fit_belief({task: own}, {task: own.classes}, **kw), test, b)
    for name, z, guard, mg in variants:
        se_rule.ACCURACY_GUARD, se_rule.MIN_GAIN = guard, mg
        se_rule.SE_FACTOR = 0.0 if z is None else z
        learn.choose_source_mass = ORIGINAL if z is None else se_rule.choose_source_mass
        fit = fit_belief({task: own}, {task: own.classes}, source_tables={task: src}, **kw)
        c = curves(fit, test, b)
        used = fit.info["statistics_by_task"][task]["used"]
        r = res.setdefault(name, [0, 0, 0, []])
        r[0] = r[0] + c[0] - base[0]; r[1] = r[1] + c[1] - base[1]; r[2] += len(test); r[3].append(used)
    print("fold done", flush=True)
for name, (dl, df, n, used) in res.items():
    dl, df = 100 * dl / n, 100 * df / n
    print(f"{name:8s} learned min {dl.min():+.1f} mean {dl.mean():+.1f} | fixed min {df.min():+.1f} mean {df.mean():+.1f} | {used}")
