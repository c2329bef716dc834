"""Session 10 experiment: the source-mass check with G object groups instead of 5 (G = 10:
one object out when the target has 10; the deployed own fit sees all of them, a 5-group check
only 8 of 10, which may favour borrowing). Runs `ikt evaluate --protocol anytime` in this
process with `belief.learn.choose_source_mass` bound to groups=G.

Usage: python groups_exp.py G real|sim TASK SEED TARGET_DS SOURCE_DS OUT.json"""
import functools
import sys

import ikt_ros.belief.learn as learn
from ikt_ros.cli import main

groups, data, task, seed, target, source, out = sys.argv[1:8]
learn.choose_source_mass = functools.partial(learn.choose_source_mass, groups=int(groups))
sys.exit(main(["evaluate", "--protocol", "anytime", "--target", target, "--source", source,
               "--task", task, "--counts", "10", "--repeats", "5", "--seed", seed,
               "--jobs", "1", "--quiet", "--json", out]))
