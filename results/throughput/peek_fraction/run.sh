#!/bin/bash
# alternating: old default, new default, new fraction 0.25
A="--steps 800 --warmup 600 --repeats 1 --threads 1"
for r in 1 2; do
  (cd /work/exp && OMP_NUM_THREADS=1 PYTHONPATH=/work/exp_path:/work/exp/benchmarks /usr/bin/time -f "%U %S %e" -o /tmp/tp/old_$r.cpu .venv/bin/python benchmarks/train_throughput.py $A --json /tmp/tp/old_$r.json > /dev/null 2>&1)
  (cd /work/main && OMP_NUM_THREADS=1 /usr/bin/time -f "%U %S %e" -o /tmp/tp/new_$r.cpu .venv/bin/python benchmarks/train_throughput.py $A --json /tmp/tp/new_$r.json > /dev/null 2>&1)
  (cd /work/main && OMP_NUM_THREADS=1 /usr/bin/time -f "%U %S %e" -o /tmp/tp/f25_$r.cpu .venv/bin/python benchmarks/train_throughput.py $A --set aux_gain_peek_fraction=0.25 --json /tmp/tp/f25_$r.json > /dev/null 2>&1)
done
echo done > /tmp/tp/DONE
