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

import ikt_ros.belief.learn as learn
import ikt_ros.evaluation.anytime as anytime
from ikt_ros.belief.blend import SOURCE_MASSES, heldout_groups
from ikt_ros.cli import main

captured: list = []
records: list = []
_choose = learn.choose_source_mass
_unit = anytime._anytime_unit


def spy_choose(own, source, behaviors, **kw):
    captured.append((own, source, behaviors, kw))
    return _choose(own, source, behaviors, **kw)


learn.choose_source_mass = spy_choose


def per_group(own, source, mass, behaviors, **kw):
    """The shipped check's cross-validation of ``mass``, kept per group
    (:func:`ikt_ros.belief.blend.heldout_groups`)."""
    return [{"objects": list(g.objects), "ll": g.ll.tolist(), "right": g.right.tolist(),
             "n": g.episodes} for g in heldout_groups(own, source, mass, behaviors, **kw)]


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
            kw = {"groups": learn_groups(), **{k: v for k, v in kw.items() if k != "masses"}}
            for m in SOURCE_MASSES:
                rec["heldout"][key(m)] = per_group(o, s, m, b, **kw)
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
