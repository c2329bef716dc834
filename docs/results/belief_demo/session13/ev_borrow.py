"""Session 13, third rule: the demo's beliefs fitted with and without the source's statistics
(``prep_borrow.py``), scored on a seed's novel objects like ``session12/ev_all_novel.py``.

Usage: PYTHONPATH=.:docs/results/belief_demo:docs/results/belief_demo/session12 \
    python ev_borrow.py OUT.json DIR1 DIR2 ...   (each DIR has inputs.json and source_tables.json)
"""
import json, sys
from pathlib import Path
import numpy as np
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.tables import table_from_rows
from ikt_ros.demo import DEMO_BELIEF
from ikt_ros.records import BEHAVIORS
from ev import evaluate, fit
from ev2 import load
from ev_all_novel import verdict

METHODS = ("baseline", "kema:mixed", "gated", "edn")


def tables_of(path):
    doc = json.loads(Path(path).read_text())
    return {t: table_from_rows(tb["classes"], [tb["classes"][i] if i >= 0 else "?" for i in tb["y"]],
                               tb["objects"], tb["trials"], {k: np.asarray(v) for k, v in tb["p"].items()})
            for t, tb in doc["tables"].items()}


def fit_borrowed(inp, source):
    tabs, _, classes, fb = inp
    return fit_belief(tabs, classes, durations_s=behavior_durations(), durations_from="sim",
                      source_tables=source, fallback_weights=fb, behaviors=BEHAVIORS,
                      **DEMO_BELIEF)


def best(entry):
    return max(entry, key=lambda m: sum(entry[m]["all"].values()))


if __name__ == "__main__":
    doc = {"options": DEMO_BELIEF}
    for folder in sys.argv[2:]:
        seed, inputs, _ = load(str(Path(folder) / "inputs.json"))
        source = tables_of(Path(folder) / "source_tables.json")
        for name, fitter in (("shipped", lambda inp: fit(inp, **DEMO_BELIEF)),
                             ("borrowed", lambda inp: fit_borrowed(inp, source))):
            entry = {}
            for m in METHODS:
                bf = fitter(inputs[m])
                s = evaluate(bf, inputs[m][1])
                s["points_lost"], s["floor_met"] = verdict(s)
                s["statistics_by_task"] = {t: c.get("used") for t, c in
                                           bf.info.get("statistics_by_task", {}).items()}
                entry[m] = s
                print(seed, name, m, "all", s["all"], "stop", s["stop"], "trials", s["trials"],
                      "stats", s["statistics_by_task"], flush=True)
            entry["best"] = {"method": best({m: entry[m] for m in METHODS})}
            entry["best"]["floor_met"] = entry[entry["best"]["method"]]["floor_met"]
            doc.setdefault(f"seed {seed}", {})[name] = entry
        json.dump(doc, open(sys.argv[1], "w"), indent=1, default=float)
