"""Issue 16: the accuracy / CPU table of the check.py result JSONs in this folder (seedS_NAME.json).

Usage: python docs/results/edn_stopping/table.py
"""
import json
from pathlib import Path

rows = []
for p in sorted(Path(__file__).parent.glob("seed*_*.json")):
    r = json.loads(p.read_text())
    pt, af = r["per_trial"], r["all_fused"]
    rows.append((p.stem, r["params"], 100 * pt["weight"], 100 * pt["content"], 100 * af["weight"],
                 100 * af["content"], round(af["weight"] * 19), round(af["content"] * 19),
                 r["fit_cpu_s_median"]))
print("| run | edn_params | per trial weight | per trial content | objects weight | objects content "
      "| (of 19) | fit CPU s, median |")
print("|---|---|---|---|---|---|---|---|")
for s, prm, a, b, c, d, e, f, g in rows:
    print(f"| {s} | `{json.dumps(prm)}` | {a:.1f} | {b:.1f} | {c:.1f} | {d:.1f} | {e} / {f} | {g:.1f} |")
