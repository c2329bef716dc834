"""Session 11 experiment: every candidate source mass scored on the test objects, so that rules
for choosing it can be compared offline (issue 11: the borrowed plan must not be worse than the
target's own at any k).

For every (fold, count) unit of `ikt evaluate --protocol anytime --counts 10 --repeats 5` with
the baseline method and borrowing on, this records:
  - ``test[mass][order]``: right answers after k = 1..B behaviors, summed over the fold's test
    episodes, and the episodes (the belief fitted with that mass forced);
  - ``heldout[mass]``: the source check's cross-validation per target-object group (the same
    call the shipped check makes, captured with its arguments): per group, the summed
    log-likelihood score after k = 1..B, the right answers after k, and the episodes;
  - ``chosen``: the mass the shipped check chose.
Usage: python mass_exp.py TASK SEED TARGET_DS SOURCE_DS OUT.json
"""
import json
import math
import sys

import numpy as np

import ikt_ros.belief.learn as learn
import ikt_ros.evaluation.anytime as anytime
from ikt_ros.belief.blend import SOURCE_MASSES, fitting_table, object_groups
from ikt_ros.belief.fit import fit_temperatures, fit_weights
from ikt_ros.belief.fusion import TaskFusion
from ikt_ros.belief.order import learn_order, prefix_posteriors
from ikt_ros.cli import main

captured: list = []
records: list = []
_choose = learn.choose_source_mass
_unit = anytime._anytime_unit


def spy_choose(own, source, behaviors, **kw):
    captured.append((own, source, behaviors, kw))
    return _choose(own, source, behaviors, **kw)


learn.choose_source_mass = spy_choose


def per_group(own, source, mass, behaviors, *, groups, seed, max_trials, weights_for,
              temperature_prior, **_):
    """blend.heldout_curve, kept per group (same code path, not aggregated)."""
    out = []
    log_c = math.log(max(len(own.classes), 2))
    for held in object_groups([str(o) for o in own.objects], groups):
        test_rows = np.isin(own.objects, held) & (own.y >= 0)
        train = own.subset(~np.isin(own.objects, held))
        test = own.subset(test_rows)
        fit_on = fitting_table(train if len(train) else None, source, mass)
        if fit_on is None or not len(test) or not np.any(fit_on.y >= 0):
            continue
        weights = (dict(weights_for(fit_on)) if weights_for is not None
                   else fit_weights(fit_on, seed=seed))
        calibrate = train if len(train) and np.any(train.y >= 0) else fit_on
        fusion = TaskFusion(classes=own.classes, context_weights=weights,
                            temperatures=fit_temperatures(calibrate, weights, seed=seed,
                                                          prior=temperature_prior))
        order = learn_order({"t": fit_on}, {"t": fusion}, behaviors, max_trials=max_trials)
        post = prefix_posteriors(test, fusion, order)
        idx = np.arange(len(test))
        k = min(len(behaviors), post.shape[0])
        p_true = post[:k, idx, test.y]
        ll = np.log(np.clip(p_true, 1e-12, None)).sum(axis=1) / log_c
        right = (post[:k].argmax(axis=2) == test.y[None, :]).sum(axis=1)
        out.append({"objects": list(held), "ll": ll.tolist(), "right": right.tolist(),
                    "n": len(test)})
    return out


def unit(setup, method, fold, count, borrow):
    source_objects = anytime._source_objects(setup, fold) if method != "baseline" else []
    model = anytime.train_transfer(
        anytime._options(setup, method, count), setup.target, setup.target_robot,
        list(fold.train[:count]), setup.pairs, source=setup.source,
        source_robot=setup.source_robot, source_objects=source_objects)
    table, _ = anytime.held_out_table(setup, model, fold.test)
    behaviors = table.behaviors
    durations = anytime.behavior_durations(behaviors)
    own = anytime.table_from_oof(model.recognizer)
    src = anytime.source_table(setup, fold)
    rec = {"fold": fold.name, "count": count, "test": {}, "heldout": {}}
    for masses in [SOURCE_MASSES] + [(m,) for m in SOURCE_MASSES]:
        captured.clear()
        fitted = anytime.fit_belief(
            {setup.task: own}, {setup.task: model.classes}, durations_s=durations,
            durations_from=anytime.DURATIONS_FROM, source_tables={setup.task: src},
            fallback_weights={setup.task: dict(model.recognizer.weights_)},
            behaviors=behaviors, seed=setup.seed, source_masses=masses)
        choice = fitted.info["statistics_by_task"][setup.task]
        if len(masses) > 1:  # the shipped check: its choice and its per-group evidence
            rec["chosen"] = choice
            o, s, b, kw = captured[0]
            for m in SOURCE_MASSES:
                rec["heldout"][key(m)] = per_group(o, s, m, b, **{
                    "groups": learn_groups(), **kw})
            continue
        runs = {order: anytime.walk(table, fitted.fusion, learn.with_policy(fitted.plan, order),
                                    setup.task, behaviors) for order in anytime.ORDERS}
        rec["test"][key(masses[0])] = {o: {"right": r.right.sum(axis=1).tolist(),
                                           "n": int(r.right.shape[1])}
                                       for o, r in runs.items()}
    records.append(rec)
    print(fold.name, count, "chosen", rec["chosen"]["used"], flush=True)
    trained = anytime.train_transfer
    anytime.train_transfer = lambda *a, **k: model  # the report's unit reuses this model
    try:
        return _unit(setup, method, fold, count, borrow)
    finally:
        anytime.train_transfer = trained


def learn_groups():
    import ikt_ros.belief.blend as blend
    return blend.GROUPS


def key(m):
    return "inf" if math.isinf(m) else f"{m:g}"


if __name__ == "__main__":
    task, seed, target, source, out = sys.argv[1:6]
    anytime._anytime_unit = unit
    rc = main(["evaluate", "--protocol", "anytime", "--target", target, "--source", source,
               "--task", task, "--methods", "baseline", "--counts", "10", "--repeats", "5",
               "--seed", seed, "--jobs", "1", "--quiet", "--json", out + ".report.json"])
    with open(out, "w") as fh:
        json.dump(records, fh)
    sys.exit(rc)
