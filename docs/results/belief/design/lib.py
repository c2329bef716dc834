import numpy as np, glob
from ikt_ros.belief.tables import EpisodeTable
def load(p):
    d = np.load(p)
    keys = [str(k) for k in d["keys"]]
    return EpisodeTable(tuple(str(c) for c in d["classes"]), d["y"], d["objects"], d["trials"],
                        {k: d["lp_" + k] for k in keys})
def folds(prefix):
    n = len(glob.glob(prefix + "_f*_test.npz"))
    out = []
    for i in range(n):
        t = load(f"{prefix}_f{i}_test.npz"); o = load(f"{prefix}_f{i}_own.npz")
        try: s = load(f"{prefix}_f{i}_src.npz")
        except FileNotFoundError: s = None
        out.append((o, t, s))
    return out
