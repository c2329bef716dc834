"""Session 12: prep.py with gate parameters changed (ikt_ros.gating.gate.GATE_DEFAULTS), e.g.
``skill_by_total=1``, for scoring a gate variant on the demo's design seeds.

Usage: python prep_gate.py NAME=VALUE[,NAME=VALUE] SEED OUT_FOLDER gated all  (repository root)
"""
import runpy, sys
import ikt_ros.gating.gate as gate
for item in sys.argv[1].split(","):
    name, value = item.split("=")
    if name not in gate.GATE_DEFAULTS:
        sys.exit(f"unknown gate parameter {name!r}")
    gate.GATE_DEFAULTS[name] = float(value)
sys.argv = ["prep.py", *sys.argv[2:]]
runpy.run_path("docs/results/belief_demo/prep.py", run_name="__main__")
