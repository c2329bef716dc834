#!/bin/bash
# After measure.sh: pick-effort with per-source
# contexts (fetch's effort is an unusable estimate: it lends its wrist force instead).
cd /work/wt-s4-14multi
export PYTHONPATH=$PWD OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PY=/work/main/.venv/bin/python
while kill -0 $(cat out/logs/measure.pid) 2>/dev/null; do sleep 10; done
run() {  # folder name args...
  dir=$1; name=$2; shift 2
  mkdir -p $dir
  [ -f $dir/$name.json ] && return
  s=$(date +%s)
  nice -n 10 $PY -m ikt_ros.cli evaluate --target out/ds/ur5 "$@" --augment 5 \
      --counts 4,5,6,7,8,9,10 --repeats 10 --jobs 1 --backend sequential --quiet \
      --json $dir/$name.json > out/logs/$name.txt 2>&1
  echo "$dir/$name rc=$? $(( $(date +%s) - s )) s" >> out/logs/measure.log
}
M=docs/results/sim/multi
P=docs/results/sim/multi/percontext
for seed in 1 2 3; do
  run $P weight_pick-effort_baxter_seed$seed --task weight --seed $seed --methods baseline,kema \
      --source out/ds/baxter --source-context pick-effort --target-context pick-effort
  run $P weight_pick-effort_fetch_seed$seed --task weight --seed $seed --methods kema \
      --source out/ds/fetch --source-context pick-force --target-context pick-effort
  run $P weight_pick-effort_baxter+fetch_seed$seed --task weight --seed $seed --methods kema \
      --source out/ds/baxter --source out/ds/fetch --source-context pick-effort \
      --source-context pick-force --target-context pick-effort
done
# (a loop over drop-audio and shake-force followed; stopped for time after one run, the
# drop-audio pair was then run by measure3.sh and shake-force not at all)
echo done2 >> out/logs/measure.log
