"""Issue 16 design harness, part 0: extract one demo seed's bags (made by ../belief_demo/prep.py) into
the folder layout check.py reads: OUT/datasets/{baxter_source,ur5_target,ur5_novel} and a link
OUT/bags/ur5_novel to the novel bag (the bags are only read).

Usage: python extract.py SEED BAGS_FOLDER OUT_FOLDER
"""
import sys, time
from pathlib import Path
from ikt_ros import demo as D
from ikt_ros.dataset import merge

seed = int(sys.argv[1]); bags = Path(sys.argv[2]); out = Path(sys.argv[3])
plan = D.make_plan(False, seed)
t0 = time.process_time()
ex = {s.name: D._extract_bag(bags / s.name, s.robot)[0] for s in D._sessions(plan, seed)}
(out / "datasets").mkdir(parents=True, exist_ok=True)
merge(ex[n] for n in ex if n.startswith("baxter")).save(out / "datasets" / "baxter_source")
ex["ur5_target"].save(out / "datasets" / "ur5_target")
ex["ur5_novel"].save(out / "datasets" / "ur5_novel")
(out / "bags").mkdir(exist_ok=True)
link = out / "bags" / "ur5_novel"
if not link.exists():
    link.symlink_to((bags / "ur5_novel").resolve())
print("extracted seed", seed, "cpu", round(time.process_time() - t0, 1), "s", flush=True)
