#!/bin/bash
# Simulate and extract the three full sessions (seed 0, world seed 0, 5 trials), one at a time.
set -e
cd /work/wt-s4-14multi
export PYTHONPATH=$PWD OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
PY=/work/main/.venv/bin/python
for r in fetch ur5 baxter; do
  s=$(date +%s)
  nice -n 10 $PY -m ikt_ros.cli simulate --robot $r --objects all --trials 5 --seed 0 -o out/bags/$r
  m=$(date +%s)
  nice -n 10 $PY -m ikt_ros.cli extract out/bags/$r --robot $r -o out/ds/$r --no-progress
  e=$(date +%s)
  echo "$r simulate $((m-s)) s extract $((e-m)) s" >> out/logs/sim3_times.txt
  rm -rf out/bags/$r
done
echo done >> out/logs/sim3_times.txt
