"""Session 11: how many (run, order) cells of the shipped borrowed plan dip below the target's
own at some k, and how many by more than two standard errors (the reports of mass_exp.py runs,
`gain_by_k` / `gain_se_by_k`). Usage: python dips.py [DIR]   (default: runs/ beside this file)"""
import json
import sys
from pathlib import Path

here = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "runs"
cells = dips = beyond = 0
for path in sorted(here.glob("*.report.json")):
    entry = json.loads(path.read_text())["methods"]["baseline"]["10"]["borrowed"]
    for order in ("fixed", "learned", "active"):
        gain, se = entry["gain_by_k"][order], entry["gain_se_by_k"][order]
        z = min((g / s for g, s in zip(gain, se, strict=True) if s > 0), default=0.0)
        cells += 1
        dips += min(gain) < 0
        if z < -2:
            beyond += 1
            print(f"{path.name.split('.')[0]:<20} {order:<8} worst z {z:+.2f}")
print(f"{cells} cells: {dips} with a negative worst k, {beyond} with a dip beyond 2 standard "
      "errors")
