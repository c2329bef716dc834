#!/bin/bash
# Two-source transfer (sim): ur5 target; sources baxter, fetch, baxter+fetch; 3 fold seeds.
# One evaluate at a time, --jobs 1, nice, single-threaded BLAS.
cd /work/wt-s4-14multi
export PYTHONPATH=$PWD OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PY=/work/main/.venv/bin/python
OUT=docs/results/sim/multi
mkdir -p $OUT
run() {  # name task pair-args...
  name=$1; shift
  [ -f $OUT/$name.json ] && return
  s=$(date +%s)
  nice -n 10 $PY -m ikt_ros.cli evaluate --target out/ds/ur5 "$@" --augment 5 \
      --counts 4,5,6,7,8,9,10 --repeats 10 --jobs 1 --backend sequential --quiet \
      --json $OUT/$name.json > out/logs/$name.txt 2>&1
  echo "$name rc=$? $(( $(date +%s) - s )) s" >> out/logs/measure.log
}
for seed in ${SEEDS:-1 2 3}; do
  for spec in "content shake-audio shake-audio" "weight pick-force pick-force"; do
    set -- $spec; task=$1; sc=$2; tc=$3
    run ${task}_${tc}_baxter_seed$seed --task $task --seed $seed --methods baseline,kema \
        --source out/ds/baxter --source-context $sc --target-context $tc
    run ${task}_${tc}_fetch_seed$seed --task $task --seed $seed --methods kema \
        --source out/ds/fetch --source-context $sc --target-context $tc
    run ${task}_${tc}_baxter+fetch_seed$seed --task $task --seed $seed --methods kema \
        --source out/ds/baxter --source out/ds/fetch --source-context $sc --target-context $tc
  done
done
echo done >> out/logs/measure.log
