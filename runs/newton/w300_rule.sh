#!/bin/bash
# docs/notes/newton.md: the paper's scene to the paper's rule with petsheet's default for it
# (solver.type auto -> the hybrid: petsheet's L-BFGS to |g| < 1e-6, then Newton on the MUMPS factor of the
# shifted Hessian, one factor for up to 4 steps), 2 ranks, about 5.2 GB per rank in the Newton
# stage.  Checkpoints every 10 minutes; a piece stopped by SIGTERM or a cap resumes from its file:
#   bash runs/newton/w300_rule.sh OUTDIR                                    # from the flat sheet
#   bash runs/newton/w300_rule.sh OUTDIR --restart OUTDIR/w300_rule.h5 -o OUTDIR/w300_rule_2.h5 \
#        --set solver.type=newton                                         # Newton from a stored state
# Runs from the flat sheet met the rule in 1,593 s, 1,615 s and 1,427 s (docs/notes/newton.md, 2026-12-25:
# 48,269 L-BFGS iterations with history 7 + 15 Newton steps, E = 0.05962570902804, the second with the line
# search fused into the L-BFGS's passes, the third with those passes in AVX2: the same iterates each time;
# 1,852 s with history 10).  The campaign's row (fig2.csv, study paper) is of
# an earlier run in three pieces (docs/notes/newton.md, session 4): the default (BQNLS, SIGTERM'd
# after 2,510 s at |g| = 2e-5), then `--set solver.type=newton --set solver.refactor_every=1`
# (37 steps, stopped by a 21-minute cap), then `--set solver.type=newton --set solver.refactor_every=4`
# (49 steps, 967 s, the rule met).  The row in docs/campaign/fig2.csv (sums over the pieces):
#   .venv/bin/python runs/campaign/fig2.py import OUTDIR/w300_rule_3.h5 --study-name paper \
#        --column wall_s=4746 --column solve_s=4725 --column iterations=18938 --column evaluations=19500 \
#        --column solver=bqnls+bntr --column "date=2026-12-13 23:18 UTC" --column commit=8cfc9f2+0d4698a+a89e1ec
set -u
out=${1:-out/newton}; shift || true; mkdir -p "$out"
PY=${PY:-.venv/bin/python}
date -u
/usr/bin/time -v mpirun --oversubscribe -n 2 $PY -m petsheet run runs/winkler_paper.toml -o "$out/w300_rule.h5" \
  --set solver.paper_gtol=5e-7 --set output.checkpoint_minutes=10 --set solver.monitor_seconds=60 "$@"
date -u
