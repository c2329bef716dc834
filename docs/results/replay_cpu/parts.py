"""Inclusive CPU time per wrapped function over N replays (after a warm-up), unprofiled."""
import sys, time, functools, importlib, json
from collections import defaultdict
from pathlib import Path
from ikt_ros.bench.common import one_core
from ikt_ros.bench.replay import build_session
from ikt_ros import replay as R
acc = defaultdict(float); cnt = defaultdict(int)
def wrap(modname, clsname, fname):
    mod = importlib.import_module(modname)
    owner = getattr(mod, clsname) if clsname else mod
    fn = getattr(owner, fname)
    key = f"{clsname or modname.split('.')[-1]}.{fname}"
    @functools.wraps(fn)
    def w(*a, **k):
        t = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            acc[key] += time.process_time() - t; cnt[key] += 1
    setattr(owner, fname, w)
targets = [
 ("ikt_ros.belief.fusion", "TaskFusion", "log_scores"),
 ("ikt_ros.belief.plan", "ExplorationPlan", "next_step"),
 ("ikt_ros.belief.plan", "ExplorationPlan", "settled"),
 ("ikt_ros.belief.sessions", "SessionTable", "add"),
 ("ikt_ros.nodes.feature_extractor", None, "extract_trial"),
 ("ikt_ros.nodes.feature_extractor", None, "trial_features_msg"),
 ("ikt_ros.nodes.feature_extractor", None, "flat_modalities"),
 ("ikt_ros.nodes.transfer_node", None, "trial_features_from_msg"),
 ("ikt_ros.nodes.transfer_node", None, "prediction_msg"),
 ("ikt_ros.nodes.transfer_node", None, "belief_msg"),
 ("ikt_ros.bundle", "Bundle", "predict_with_probabilities"),
 ("ikt_ros.belief.sessions", "SessionTable", "add"),
 ("ikt_ros.belief.sessions", "ObjectSession", "report"),
 ("ikt_ros.segmentation", "Segmenter", "push_all"),
 ("ikt_ros.segmentation", "Segmenter", "_push_block"),
 ("ikt_ros.segmentation", "Segmenter", "_flush_blocks"),
 ("ikt_ros.segmentation", "Segmenter", "_process"),
 ("ikt_ros.segmentation", "Segmenter", "advance_to"),
 ("ikt_ros.io.audio", "PcmDecoder", "decode_many"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_converted"),
 ("ikt_ros.nodes.bag_replay", "BagReplay", "_send_span"),
 ("ikt_ros.io.lookahead", None, "_decode"),
 ("ikt_ros.io.batch_decode", None, "decode_run"),
 ("ikt_ros.io.mcap_chunks", None, "read_chunks"),
 ("ikt_ros.runtime.offline", "OfflineHost", "_fire_due"),
 ("ikt_ros.runtime.offline", "OfflineHost", "flush"),
 ("ikt_ros.nodes.transfer_node", None, "load_bundle"),
 ("ikt_ros.bundle", None, "load_npz"),
 ("ikt_ros.bundle", None, "read_hashed"),
 ("ikt_ros.belief", "FusionModel", "from_bundle"),
 ("ikt_ros.belief", "ExplorationPlan", "from_bundle"),
 ("ikt_ros.io.bags", "BagReader", "open"),
 ("ikt_ros.replay", None, "_accuracy"),
 ("ikt_ros.replay", "Pipeline", "predictions"),
 ("ikt_ros.replay", "Pipeline", "beliefs"),
 ("ikt_ros.runtime.offline", "OfflineHost", "shutdown"),
 ("ikt_ros.replay", "Pipeline", "diagnostics"),
 ("ikt_ros.replay", None, "pipeline"),
 ("ikt_ros.nodes.transfer_node", "TransferNode", "__init__"),
 ("ikt_ros.nodes.bag_replay", "BagReplay", "__init__"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "__init__"),
 ("ikt_ros.replay", "Pipeline", "run"),
 ("ikt_ros.nodes.bag_replay", "BagReplay", "_load_chunk"),
 ("ikt_ros.nodes.bag_replay", "BagReplay", "_tick_chunks"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_on_joint_block"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_on_wrench_block"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_on_audio_block"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_advance"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_publish"),
 ("ikt_ros.nodes.feature_extractor", "FeatureExtractor", "_on_event"),
 ("ikt_ros.segmentation", "Segmenter", "_release"),
 ("ikt_ros.segmentation", "Segmenter", "_emit"),
 ("ikt_ros.nodes.transfer_node", "TransferNode", "_on_features"),
 ("ikt_ros.nodes.transfer_node", "TransferNode", "_predict"),
 ("ikt_ros.nodes.transfer_node", "TransferNode", "_fuse"),
 ("ikt_ros.replay", "Recorder", "_on_diagnostics"),
 ("ikt_ros.runtime.offline", "OfflineHost", "_fire_wall_timers"),
 ("ikt_ros.runtime.offline", "OfflineHost", "_set_clock"),
]
for t in targets: wrap(*t)
bag, bundle = build_session(Path("/tmp/s6-replay-bench"))
n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
tot = []
with one_core():
    R.replay(bag, bundle, "ur5")
    acc.clear(); cnt.clear()
    for _ in range(n):
        t = time.process_time(); R.replay(bag, bundle, "ur5"); tot.append(time.process_time() - t)
print("total median", sorted(tot)[n//2], [round(x,3) for x in tot])
for k, v in sorted(acc.items(), key=lambda kv: -kv[1]):
    print(f"{k:45s} {v/n:7.3f} s  {cnt[k]//n:6d} calls")
