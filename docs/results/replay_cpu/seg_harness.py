"""Record the segmenter calls of a replay, replay them on fresh segmenters: CPU time, and a
digest of every trial and the report (to compare trees)."""
import hashlib, pickle, sys, time, cProfile, pstats
from pathlib import Path
import numpy as np
from ikt_ros.segmentation import Segmenter
import ikt_ros.nodes.feature_extractor as fx
from ikt_ros.replay import replay
calls = []
for name in ("push", "push_all", "advance_to", "finish"):
    orig = getattr(Segmenter, name)
    def wrap(self, *a, _o=orig, _n=name):
        calls.append((_n, a)); return _o(self, *a)
    setattr(Segmenter, name, wrap)
R = Path("/tmp/s6-replay-bench")
res = replay(R/"replay-session", R/"bundle-kema", "ur5")
for name in ("push", "push_all", "advance_to", "finish"):
    setattr(Segmenter, name, getattr(Segmenter, name).__wrapped__ if hasattr(getattr(Segmenter, name), "__wrapped__") else None)
import importlib, ikt_ros.segmentation as S
importlib.reload(S)
from ikt_ros.config import load_profile
prof = load_profile("ur5")
def run():
    seg = S.Segmenter.from_profile(prof, reorder_window_s=0.5, max_gap_s=0.1, time_jump_s=5.0)
    out = []
    for n, a in calls:
        out += getattr(seg, n)(*a)
    return seg, out
seg, trials = run()
h = hashlib.sha256()
for t in trials:
    for f in ("behavior", "object_label", "trial", "start_ns", "end_ns", "audio_rate_hz", "audio_t_ns", "missing", "gaps"):
        h.update(repr(getattr(t, f)).encode())
    for f in ("effort_t_ns", "effort", "force_t_ns", "force", "audio"):
        h.update(np.ascontiguousarray(getattr(t, f)).tobytes())
h.update(repr(sorted(seg.report.summary().items())).encode())
print("calls", len(calls), "trials", len(trials), "digest", h.hexdigest()[:16])
ts = []
for _ in range(5):
    t0 = time.process_time(); run(); ts.append(time.process_time() - t0)
print("segmenter cpu median", round(sorted(ts)[2], 4))
if sys.argv[1:] == ["prof"]:
    pr = cProfile.Profile(); pr.enable(); run(); pr.disable()
    pstats.Stats(pr).sort_stats("tottime").print_stats(15)
