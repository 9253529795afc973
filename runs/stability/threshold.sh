#!/bin/bash
# The thresholds of docs/notes/stability.md (run from the repository root; nice, one rank each).
# W = 12a, 18a (chi^-1 = 10), the stamp (W = 20a), then W = 100a (the validation scenes).
set -e
O=${OUT:-out/stability}
mkdir -p $O
P="nice -n 5 python -m petsheet stability --threshold"
$P runs/stability/w12.toml --param epsilon --values 4e-4 2e-4 1e-4 5e-5 -k 4 -o $O/thr12 2> $O/thr12.log
$P runs/stability/w18.toml --param epsilon --values 1e-3 5e-4 2.5e-4 1.25e-4 -k 4 -o $O/thr18 2> $O/thr18.log
$P runs/stability/stamp20.toml --param delta --values 0.0125 0.025 0.05 0.1 0.2 0.4 0.8 1.6 -k 4 -o $O/thr_stamp20 2> $O/thr_stamp20.log || true
$P runs/validation/w100_chi78.toml --param epsilon --values 4e-05 2.828e-05 --rtol 0.03 -k 4 -o $O/thr_w100_chi78 \
   --set solver.gatol=1e-8 2> $O/thr_w100_chi78.log &
$P runs/validation/w100_chi156.toml --param epsilon --values 2e-05 1.414e-05 --rtol 0.03 -k 4 -o $O/thr_w100_chi156 \
   --set solver.gatol=1e-8 2> $O/thr_w100_chi156.log
wait
