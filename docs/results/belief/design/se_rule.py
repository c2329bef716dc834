"""The one-standard-error borrowing rule tried on fold seed 0 and rejected (docs/belief.md).

Like ikt_ros.belief.blend.choose_source_mass, but a candidate must beat the target's own
statistics by MIN_GAIN after subtracting SE_FACTOR standard errors of the per-held-out-object
gain (mean over k of the normalised log-likelihood), and with ACCURACY_GUARD its held-out
accuracy must not be below own's after any k.
"""
import math
import numpy as np
from ikt_ros.belief import blend
from ikt_ros.belief.blend import (GROUPS, SOURCE_MASSES, SourceMassChoice, _key, fitting_table,
                                  object_groups)
from ikt_ros.belief.fit import fit_temperatures, fit_weights
from ikt_ros.belief.fusion import TaskFusion
from ikt_ros.belief.order import learn_order, prefix_posteriors

SE_FACTOR, ACCURACY_GUARD, MIN_GAIN = 1.0, False, 0.005


def heldout_by_object(own, source, mass, behaviors, *, groups=GROUPS, seed=0, max_trials=1):
    names, lls, rights = [], [], []
    log_c = math.log(max(len(own.classes), 2))
    for held in object_groups([str(o) for o in own.objects], groups):
        test = own.subset(np.isin(own.objects, held) & (own.y >= 0))
        train = own.subset(~np.isin(own.objects, held))
        fit_on = fitting_table(train if len(train) else None, source, mass)
        if fit_on is None or not len(test) or not np.any(fit_on.y >= 0):
            continue
        w = fit_weights(fit_on, seed=seed)
        cal = train if len(train) and np.any(train.y >= 0) else fit_on
        f = TaskFusion(classes=own.classes, context_weights=w,
                       temperatures=fit_temperatures(cal, w, seed=seed))
        order = learn_order({"t": fit_on}, {"t": f}, behaviors, max_trials=max_trials)
        post = prefix_posteriors(test, f, order)
        k = min(len(behaviors), post.shape[0])
        post = np.concatenate([post[:k], np.repeat(post[k - 1:k], len(behaviors) - k, 0)])
        ll = np.log(np.clip(post[:, np.arange(len(test)), test.y], 1e-12, None)) / log_c
        right = (post.argmax(axis=2) == test.y[None]).astype(float)
        for o in sorted(set(str(x) for x in test.objects)):
            m = test.objects == o
            names.append(o); lls.append(ll[:, m].mean(1)); rights.append(right[:, m].mean(1))
    return names, np.array(lls), np.array(rights)


def choose_source_mass(own, source, behaviors, *, masses=SOURCE_MASSES, groups=GROUPS, seed=0,
                       max_trials=1):
    if source is None or not len(source):
        return SourceMassChoice(0.0, reason="no source episodes")
    cands = sorted(set(masses))
    if len(cands) == 1:
        return SourceMassChoice(cands[0], reason="forced")
    ev = {m: heldout_by_object(own, source, m, behaviors, groups=groups, seed=seed,
                               max_trials=max_trials) for m in cands}
    score = {m: float(ev[m][1].mean()) for m in cands}
    bn, bll, br = ev[0.0]
    best = 0.0
    for m in cands:
        n, ll, r = ev[m]
        if m == 0.0 or n != bn:
            continue
        d = (ll - bll).mean(axis=1)
        se = d.std(ddof=1) / math.sqrt(len(d))
        if (d.mean() - SE_FACTOR * se < MIN_GAIN or (ll - bll).mean(0).min() < -blend.MAX_STEP_LOSS
                or (ACCURACY_GUARD and (r - br).mean(0).min() < 0)):
            continue
        if best == 0.0 or score[m] > score[best]:
            best = m
    return SourceMassChoice(best, {_key(m): round(score[m], 5) for m in cands}, groups,
                            "held-out (one-SE rule)")
