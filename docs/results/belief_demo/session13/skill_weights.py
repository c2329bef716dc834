"""Session 13, exploratory (not preregistered, not adopted): usage python skill_weights.py DIR/inputs.json ...
The belief's fallback weights as each context's skill above chance (from its
out-of-fold episodes) instead of the recognisers' accuracy-proportional weights."""
import sys, json, numpy as np
from pathlib import Path
HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE.parent / "session12"), str(HERE)]
from ev import evaluate, fit
from ev2 import load
from ev_all_novel import verdict
from ikt_ros.demo import DEMO_BELIEF
from hindsight_stop import walk_rights

def skill_weights(tab, src):
    v = tab.y >= 0
    C = len(tab.classes)
    out = {}
    for k, lp in tab.log_p.items():
        acc = float(np.mean(np.argmax(lp[v], axis=1) == tab.y[v]))
        out[k] = max(acc - 1.0 / C, 0.0)
    tot = sum(out.values())
    return {k: w / tot for k, w in out.items()} if tot > 0 else src

for path in sys.argv[1:]:
    seed, inputs, _ = load(path)
    for m in ("kema:mixed", "gated", "baseline"):
        tabs, ev, classes, fb = inputs[m]
        fb2 = {t: skill_weights(tabs[t], fb[t]) if tabs[t] is not None else fb[t] for t in fb}
        for name, inp in (("shipped", inputs[m]), ("skill", (tabs, ev, classes, fb2))):
            bf = fit(inp, **DEMO_BELIEF)
            s = evaluate(bf, ev)
            walks = [walk_rights(per, bf.fusion, bf.plan, obj) for obj, per in sorted(ev.items())]
            c6 = 100 * np.mean([w[0][min(6, len(w[0])) - 1, 1] for w in walks])
            used = {t: bf.info["weights_by_task"].get(t, {}).get("used") for t in ("weight", "content")}
            print(seed, m, name, "all", s["all"], "stop", s["stop"], s["trials"], "c@6", round(c6, 1), used, flush=True)
