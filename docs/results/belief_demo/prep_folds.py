"""Issue 11 design harness (session 8): prep.py with `gating.model.HELD_OUT_FOLDS` set to argv[1]
(10 = leave one target object out) instead of 5, so the held-out KEMA view is fitted on 9 of the
10 target objects instead of 8.

Usage: python prep_folds.py 10 SEED OUT_FOLDER baseline,kema,gated  (run from the repository root)
"""
import runpy, sys
import ikt_ros.gating.model as gm
gm.HELD_OUT_FOLDS = int(sys.argv[1])
sys.argv = ["prep.py", *sys.argv[2:]]
runpy.run_path("docs/results/belief_demo/prep.py", run_name="__main__")
