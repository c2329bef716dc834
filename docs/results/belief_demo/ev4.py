"""Issue 11 design harness, part 5 (session 7): one belief option set scored for every bundle
of the dumped design seeds (prep.py), as the demo would fit it (DEMO_BELIEF applies to all).
Never run on seed 0.

Usage: python ev4.py OUT.json '{"temperature_prior": 0.0}' /tmp/seed1/inputs.json ...
"""
import json, sys
from ev import fit
from ev2 import each_seed, score

if __name__ == "__main__":
    for kw, doc, entry, seed, inputs in each_seed(sys.argv):
        for m in ("baseline", "kema", "kema:mixed", "gated"):
            s = score(fit(inputs[m], **kw), inputs[m][1])
            entry[f"{m} | {json.dumps(kw)}"] = s
            print(seed, m, "all", s["all"], "stop", s["stop"], "trials", s["trials"], flush=True)
            json.dump(doc, open(sys.argv[1], "w"), indent=1)
