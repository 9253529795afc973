#!/bin/sh
# The 5.2M-vertex run of docs/notes/scale.md: W = 1,200a on 2 ranks with the lean solver
# (BLMVM, history 5, scalar J0), 100 iterations, written, then analysed on 2 ranks.
# Memory of each rank sampled every second (rss_watch.py), log lines timestamped.
#   sh benchmarks/scale_bigrun.sh OUTDIR
set -e
cd "$(dirname "$0")/.."
PY=${PY:-python}
D=$1
mkdir -p "$D"
stamp() { while IFS= read -r line; do echo "$(date +%s.%N) $line"; done; }
phase() {  # phase NAME COMMAND...: run one mpirun, its output timestamped, its ranks' memory sampled
  name=$1; shift
  rm -f "$D/$name.fifo"; mkfifo "$D/$name.fifo"
  stamp < "$D/$name.fifo" > "$D/$name.log" &
  echo "$(date +%s.%N) start" > "$D/$name.log.start"
  "$@" > "$D/$name.fifo" 2>&1 &
  mp=$!
  $PY benchmarks/rss_watch.py $mp "$D/${name}_rss.jsonl" &
  wait $mp || echo "exit status $?" >> "$D/$name.log.start"
  wait
  rm -f "$D/$name.fifo"
}
phase run mpirun --oversubscribe -n 2 $PY -m petsheet run petsheet/data/default.toml --set sheet.W=1200 \
  --set solver.type=blmvm --set solver.history=5 --set solver.scale_type=scalar --set solver.max_it=100 \
  --set solver.monitor_every=10 --set output.xdmf=false -o "$D/w1200.h5"
phase analyze mpirun --oversubscribe -n 2 $PY -m petsheet analyze "$D/w1200.h5"
