#!/usr/bin/env bash
# The validation sweeps of docs/notes/validation.md (Fig. 2G/H at reduced size), 2 ranks each.
# Usage: runs/validation/run.sh [OUTDIR]   (default out/validation); resumable.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-out/validation}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1
PS=".venv/bin/petsheet"
for chi in 78 156; do
  mpirun -n 2 $PS sweep runs/validation/w100_chi$chi.toml --param epsilon \
    --values 1.6e-4 8e-5 4e-5 2e-5 1e-5 5e-6 --continuation -o "$out/w100_chi$chi"
done
# More points inside the wrinkled range.
mpirun -n 2 $PS sweep runs/validation/w100_chi78.toml --param epsilon --values 1.4e-5 7e-6 \
  --continuation -o "$out/w100_chi78_more"
mpirun -n 2 $PS sweep runs/validation/w100_chi156.toml --param epsilon --values 7e-6 \
  -o "$out/w100_chi156_more"
# Two deeper points on a larger sheet (lambda/a = 17 and 14: resolved).
mpirun -n 2 $PS sweep runs/validation/w200_chi78.toml --param epsilon --values 2.5e-6 1.25e-6 \
  --continuation -o "$out/w200_chi78"
