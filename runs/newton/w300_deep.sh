#!/bin/bash
# docs/notes/newton.md, "Deep series points": Newton against BQNLS on the deepest W = 300a series point
# of docs/notes/campaign.md (chi^-1 = 340, epsilon = 2.7e-7, lambda_ITFT = 10a), to the campaign's rule
# (gatol 1e-6), from the same state BQNLS started from: the chain's previous point (epsilon = 6.28e-7).
# BQNLS's run is the campaign row (docs/campaign/fig2.csv: 29,479 iterations, 1,875 s of TAO).
#   bash runs/newton/w300_deep.sh OUTDIR NAME [--set ...]          # one variant, e.g.
#   bash runs/newton/w300_deep.sh out/newton newton --set solver.type=newton
#   bash runs/newton/w300_deep.sh out/newton hybrid1e-4 --set solver.type=hybrid --set solver.switch_gatol=1e-4
# START (default: the campaign chain's file) is the epsilon = 6.28e-7 result; on a machine without it,
#   PETSHEET_NP=2 .venv/bin/python runs/campaign/fig2.py series --chi-inv 340 --only 5 --rerun
# solves the chain to there again.  About 5 GB per rank in a Newton stage at W = 300a.
set -u
out=${1:-out/newton}; name=${2:-newton}; shift 2 || true; mkdir -p "$out"
PY=${PY:-.venv/bin/python}
START=${START:-out/campaign/fig2/series/W300_chi340_seed1_gatol1e-06/eps_6.28e-07.h5}
[ -f "$START" ] || { echo "w300_deep.sh: no start state $START (see the header)" >&2; exit 2; }
date -u; git rev-parse --short HEAD
/usr/bin/time -v mpirun --oversubscribe -n 2 $PY -m petsheet run runs/newton/w300_deep.toml \
  -o "$out/w300_deep_$name.h5" --restart "$START" --set output.checkpoint_minutes=10 "$@"
date -u
