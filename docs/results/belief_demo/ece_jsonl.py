"""ECE (and mean confidence minus accuracy) of a demo folder's published beliefs, per method: python ece_jsonl.py DEMO_FOLDER"""
import json, sys
import numpy as np
from ikt_ros.catalogue import task_label
from ikt_ros.evaluation.anytime import expected_calibration_error as ece
d = sys.argv[1]
for m in ("baseline", "kema", "edn", "gated"):
    rows = [json.loads(l) for l in open(f"{d}/beliefs/{m}.jsonl")]
    out = {}
    for t in ("weight", "content"):
        c = np.array([r["beliefs"][t]["probability"] for r in rows])
        ok = np.array([r["beliefs"][t]["label"] == task_label(r["object"], t) for r in rows], float)
        out[t] = (round(ece(c, ok)[0], 3), round(float(c.mean() - ok.mean()), 3))
    print(m, len(rows), out)
