"""Issue 16: CPU seconds (time.process_time, one torch thread) of single EDN fits of one demo
context under several edn_params, interleaved (A B A B ...) so that a busy machine slows all alike.

Usage: python bench_fit.py DEMO_FOLDER SEED CONTEXT_INDEX REPS PARAMS_JSON [PARAMS_JSON ...]
e.g. bench_fit.py /tmp/s7-edn-seed1 1 9 2 '{}' '{"epochs": 300, "lr": 0.0003}'
"""
import json, statistics, sys, time
from pathlib import Path
from ikt_ros.dataset import FeatureDataset
from ikt_ros.demo import make_plan
from ikt_ros.transfer import TransferOptions, fit_projection, projection_work

demo = Path(sys.argv[1]); seed = int(sys.argv[2]); index = int(sys.argv[3]); reps = int(sys.argv[4])
variants = [json.loads(a) for a in sys.argv[5:]]
d = demo / "datasets"
source = FeatureDataset.load(d / "baxter_source"); target = FeatureDataset.load(d / "ur5_target")
plan = make_plan(False, seed, fast_edn=False)  # the paper-EDN plan these runs were made with (session 7)
pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
base = TransferOptions(method="edn", task="weight", augment=plan.augment, seed=plan.seed,
                       edn_epochs=plan.edn_epochs, torch_threads=1)
work = projection_work(base, target, "ur5", list(plan.target_objects), pairs, source=source,
                       source_robot="baxter", source_objects=source.objects("baxter"))[index]
cpu = {json.dumps(v): [] for v in variants}
for _ in range(reps):
    for v in variants:
        opts = TransferOptions(method="edn", task="weight", augment=plan.augment, seed=plan.seed,
                               edn_epochs=plan.edn_epochs, edn_params=v, torch_threads=1)
        t = time.process_time()
        fit_projection(opts, work.s_rows, work.t_rows)
        cpu[json.dumps(v)].append(round(time.process_time() - t, 2))
        print(json.dumps(v), cpu[json.dumps(v)][-1], flush=True)
res = {"context": work.target_context.key, "seed": seed,
       "cpu_s": cpu, "median_s": {k: statistics.median(x) for k, x in cpu.items()}}
print(json.dumps(res))
