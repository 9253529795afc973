#!/bin/bash
# docs/notes/newton.md, session 3: the W = 100a table (2 ranks; run on a quiet machine, one job at a time).
#   bash runs/newton/w100.sh OUTDIR
# Needs the Makefile's environment (PETSC_DIR, OMPI_ALLOW_RUN_AS_ROOT...) and the venv's python as $PY.
set -u
out=${1:-out/newton}; mkdir -p "$out"
PY=${PY:-.venv/bin/python}
P="mpirun --oversubscribe -n 2 $PY -m petsheet run runs/winkler_w100.toml"
run() { local name=$1; shift; /usr/bin/time -v $P -o "$out/$name.h5" "$@" > "$out/$name.log" 2>&1
        grep -E "stopped|Newton:" "$out/$name.log"; grep -E "Maximum resident" "$out/$name.log"; }
for g in 1e-4 1e-5 1e-6; do run q$g --set solver.gatol=$g; done       # BQNLS, the default
run newton_scratch --set solver.type=newton                           # Newton from the flat sheet
run rule --set solver.paper_gtol=5e-7                                 # the default for the rule: the hybrid
run rule_switch1e-5 --set solver.type=hybrid --set solver.switch_gatol=1e-5 --set solver.paper_gtol=5e-7
run end_phase --restart "$out/q1e-6.h5" --set solver.type=newton --set solver.paper_gtol=5e-7
run from1e-4 --restart "$out/q1e-4.h5" --set solver.type=newton --set solver.paper_gtol=5e-7
# The 40a stamp to the rule, hybrid against BQNLS (capped at 330 s).
S="mpirun --oversubscribe -n 2 $PY -m petsheet run runs/stamp.toml"
for t in hybrid bqnls; do timeout 330 $S -o "$out/stamp_$t.h5" --set solver.type=$t --set solver.paper_gtol=5e-7 \
    > "$out/stamp_$t.log" 2>&1; grep -E "stopped" "$out/stamp_$t.log"; done
