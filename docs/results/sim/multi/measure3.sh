#!/bin/bash
# The drop-audio pair only (time: the shake-force pair of measure2.sh was not run).
cd /work/wt-s4-14multi
export PYTHONPATH=$PWD OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PY=/work/main/.venv/bin/python
M=docs/results/sim/multi
run() {
  name=$1; shift
  [ -f $M/$name.json ] && return
  s=$(date +%s)
  nice -n 10 $PY -m ikt_ros.cli evaluate --target out/ds/ur5 "$@" --augment 5 \
      --counts 4,5,6,7,8,9,10 --repeats 10 --jobs 1 --backend sequential --quiet \
      --json $M/$name.json > out/logs/$name.txt 2>&1
  echo "$M/$name rc=$? $(( $(date +%s) - s )) s" >> out/logs/measure.log
}
for seed in 1 2 3; do
  run content_drop-audio_baxter_seed$seed --task content --seed $seed --methods baseline,kema \
      --source out/ds/baxter --source-context drop-audio --target-context drop-audio
  run content_drop-audio_fetch_seed$seed --task content --seed $seed --methods kema \
      --source out/ds/fetch --source-context drop-audio --target-context drop-audio
  run content_drop-audio_baxter+fetch_seed$seed --task content --seed $seed --methods kema \
      --source out/ds/baxter --source out/ds/fetch --source-context drop-audio \
      --target-context drop-audio
done
echo done3 >> out/logs/measure.log
