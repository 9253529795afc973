#!/bin/bash
# docs/newton.md, session 3: the paper's scene to the paper's rule with petsheet's default for it
# (solver.type auto -> the hybrid: BQNLS to gatol 1e-6, then Newton on the MUMPS factor of the
# shifted Hessian), 2 ranks, about 5.2 GB per rank in the Newton stage.  Checkpoints every 10
# minutes; resume with  bash runs/newton/w300_rule.sh OUTDIR --restart OUTDIR/w300_rule.h5 -o OUTDIR/w300_rule_2.h5
set -u
out=${1:-out/newton}; shift || true; mkdir -p "$out"
PY=${PY:-.venv/bin/python}
date -u
/usr/bin/time -v mpirun --oversubscribe -n 2 $PY -m petsheet run runs/winkler_paper.toml -o "$out/w300_rule.h5" \
  --set solver.paper_gtol=5e-7 --set output.checkpoint_minutes=10 --set solver.monitor_seconds=60 "$@"
date -u
