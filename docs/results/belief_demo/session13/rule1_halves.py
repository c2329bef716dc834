"""Session 13, rule 1 (exploratory): each half of rule1.patch alone, monkeypatched onto the
patched learn.py (git apply rule1.patch first), design seeds 1-3. Usage: python rule1_halves.py grid_only|walk_only INPUTS.json...
Writes /tmp/s13/variant_<half>.json."""
import sys, json
from pathlib import Path
HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE.parent / "session12")]
import ikt_ros.belief.learn as L
from ev import evaluate, fit
from ev2 import load
from ev_all_novel import verdict
which = sys.argv[1]
if which == "grid_only":
    L.accepted_floor = lambda mark, margin, current: mark - margin
elif which == "walk_only":
    L.threshold_grid = lambda floor: tuple(t for t in (*L.LOW_THRESHOLDS, *L.THRESHOLDS) if t >= floor - 1e-9)
out = {}
for p in sys.argv[2:]:
    seed, inputs, _ = load(p)
    for m in ("baseline", "kema:mixed", "gated", "edn"):
        s = evaluate(fit(inputs[m], temperature_prior=0.0), inputs[m][1])
        lost, ok = verdict(s)
        out[f"{seed} {m}"] = (s["trials"], lost, ok)
        print(which, seed, m, s["trials"], lost, ok, flush=True)
json.dump(out, open(f"/tmp/s13/variant_{which}.json", "w"))
