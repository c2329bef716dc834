"""Replay outputs of one tree: sha256 of predictions/beliefs JSONL + the summary, per case."""
import hashlib, json, sys, tempfile
from pathlib import Path
from ikt_ros.replay import replay
R = Path("/tmp/s6-replay-bench")
cases = [
 ("bench-kema", R/"replay-session", R/"bundle-kema", {}),
 ("bench-kema-nobatch", R/"replay-session", R/"bundle-kema", {"bag_replay": {"batch": False}}),
 ("bench-baseline", R/"replay-session", R/"bundle-baseline", {}),
 ("bench-edn", R/"replay-session", R/"bundle-edn", {}),
 ("unlabeled-kema", R/"demo-unlabeled", R/"bundle-kema", {}),
 ("unlabeled-kema-nobatch", R/"demo-unlabeled", R/"bundle-kema", {"bag_replay": {"batch": False}}),
 ("sqlite-kema", R/"demo-sqlite", R/"bundle-kema", {}),
 ("sqlite-baseline", R/"demo-sqlite", R/"bundle-baseline", {}),
 ("bench-kema-step005", R/"replay-session", R/"bundle-kema", {"bag_replay": {"step_s": 0.05}}),
]
if (R/"bundle-gated").exists():
    cases.append(("bench-gated", R/"replay-session", R/"bundle-gated", {}))
only = sys.argv[2:]
out = {}
for name, bag, bundle, params in cases:
    if only and name not in only:
        continue
    with tempfile.TemporaryDirectory() as d:
        res = replay(bag, bundle, "ur5", out=Path(d)/"p.jsonl", beliefs=Path(d)/"b.jsonl",
                     mcap=Path(d)/"r.mcap", parameters=params)
        h = {k: hashlib.sha256((Path(d)/f).read_bytes()).hexdigest()[:16] for k, f in
             (("predictions", "p.jsonl"), ("beliefs", "b.jsonl"))}
        summ = {"trials": res.trials, "features": res.features, "n_pred": len(res.predictions),
                "accuracy": res.accuracy, "rejected": res.rejected, "segmentation": res.segmentation,
                "played": res.played, "dropped": res.dropped, "diagnostics": res.diagnostics}
        s = json.dumps(summ, sort_keys=True, default=str)
        h["summary"] = hashlib.sha256(s.encode()).hexdigest()[:16]
        out[name] = h
        (Path(sys.argv[1]).parent / f"{Path(sys.argv[1]).stem}-{name}-summary.json").write_text(s)
        print(name, h, flush=True)
Path(sys.argv[1]).write_text(json.dumps(out, indent=1, sort_keys=True))
