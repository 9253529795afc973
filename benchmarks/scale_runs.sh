#!/bin/sh
# The measurements of docs/notes/scale.md (targets of issue 16), one JSON line each into
# benchmarks/results/scale_*.jsonl:  sh benchmarks/scale_runs.sh [memory|setup]
# Run niced, on a machine whose load is noted beside the numbers.
set -e
cd "$(dirname "$0")/.."
PY=${PY:-python}
MPI="mpirun --oversubscribe"
case "$1" in
memory)  # peak above the process base at W = 1,000a, -tao_max_it 0 (set-up, problem, TAO set-up)
  # OUT names the results file; LEAN=1 uses the lean solver (BLMVM, history 5, scalar J0).
  # PYTHONPATH chooses the tree (the baseline: an export of b6443d9 with the same kernel).
  sets="--set sheet.W=1000"
  [ -n "$LEAN" ] && sets="$sets --set solver.type=blmvm --set solver.history=5 --set solver.scale_type=scalar"
  for p in 1 8; do
    $MPI -n $p $PY benchmarks/probe.py solve petsheet/data/default.toml $sets -- -tao_max_it 0 \
      | tail -1 >> benchmarks/results/${OUT:-scale_memory}.jsonl
  done ;;
setup)  # set-up wall and CPU time per rank at W = 1,000a
  for p in 1 2 4 8; do
    $MPI -n $p $PY benchmarks/scale_setup.py 1000 | tail -1 >> benchmarks/results/scale_setup.jsonl
  done ;;
whole)  # the old set-up (the whole lattice on every rank), for comparison
  for p in 1 8; do
    $MPI -n $p $PY benchmarks/scale_setup.py 1000 --whole | tail -1 >> benchmarks/results/scale_setup.jsonl
  done ;;
esac
