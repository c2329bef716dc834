"""Session 11 experiment: how each behavior alone does on the target's own out-of-fold episodes
and on the source's episodes, per fold of the 10-object own-vs-borrowed runs (the same folds,
models and tables as mass_exp.py), to test a rule that borrows only where the source ranks the
behaviors as the target's own objects do.

Per (fold, count): ``own[b]``, ``source[b]``: accuracy (fraction) of behavior ``b``'s contexts
summed in log space, on the target's out-of-fold episodes / on the source's episodes.
Usage: python behavior_exp.py TASK SEED TARGET_DS SOURCE_DS OUT.json
"""
import json
import sys

import numpy as np

import ikt_ros.evaluation.anytime as anytime
from ikt_ros.cli import main


def behavior_accuracy(table):
    """{behavior: accuracy} of each behavior's contexts summed (log space), labeled rows."""
    ok = table.y >= 0
    out = {}
    for b in table.behaviors:
        score = sum(table.log_p[k] for k in table.contexts_of([b]))
        out[b] = float(np.mean(np.argmax(score[ok], axis=1) == table.y[ok])) if ok.any() else None
    return out


def protocol(setup, methods, folds, counts, **_):
    records = []
    for fold in folds:
        for count in counts:
            model = anytime.train_transfer(
                anytime._options(setup, "baseline", count), setup.target, setup.target_robot,
                list(fold.train[:count]), setup.pairs, source=setup.source,
                source_robot=setup.source_robot, source_objects=[])
            own = anytime.table_from_oof(model.recognizer)
            src = anytime.source_table(setup, fold)
            records.append({"fold": fold.name, "count": count, "own": behavior_accuracy(own),
                            "source": behavior_accuracy(src)})
            print(fold.name, count, flush=True)
    with open(OUT, "w") as fh:
        json.dump(records, fh, indent=0)
    sys.exit(0)


if __name__ == "__main__":
    task, seed, target, source, OUT = sys.argv[1:6]
    anytime.run_anytime_protocol = protocol
    main(["evaluate", "--protocol", "anytime", "--target", target, "--source", source,
          "--task", task, "--methods", "baseline", "--counts", "10", "--repeats", "5",
          "--seed", seed, "--jobs", "1", "--quiet", "--json", OUT + ".unused.json"])
