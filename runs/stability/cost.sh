#!/bin/bash
# The cost table of docs/notes/stability.md: a 10-mode `petsheet stability` per solver choice.
# W100: a converged W = 100a state (the validation sweep's w100_chi78/005_epsilon_5e-06.h5);
# w300_partial.h5: runs/winkler_paper.toml interrupted after 793 iterations
# (`petsheet run runs/winkler_paper.toml -o w300.h5 --set solver.max_it=3000`, SIGTERM).
export PETSC_DIR=/usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real SLEPC_DIR=/usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$(pwd)
ROOT=$(pwd)  # run from the repository's root
mkdir -p ${OUT:-out/stability/cost}; cd ${OUT:-out/stability/cost}
P=${P:-$ROOT/.venv/bin/python}
run() { # name src nprocs timeout opts...
  name=$1; src=$2; np=$3; to=$4; shift 4
  cp $src $name.h5
  echo "== $name np=$np $(date -u +%T) load: $(cat /proc/loadavg) opts: $*" >> cost2.log
  /usr/bin/time -v timeout $to mpirun --oversubscribe -n $np nice -n 5 $P -m petsheet stability $name.h5 -k 10 "$@" -log_view :$name.logview > $name.log 2>&1
  echo "rc=$? $(date -u +%T) load: $(cat /proc/loadavg)" >> cost2.log
}
W100=${W100:-$ROOT/out/validation/w100_chi78/005_epsilon_5e-06.h5}
run w100_si_np1 $W100 1 1500
run w100_si_np2 $W100 2 1500
run w300p_si_np2 w300_partial.h5 2 2400
run w100_lobpcg_np1 $W100 1 1200 -stability_eps_type lobpcg -stability_st_type precond -stability_st_pc_type gamg -stability_eps_smallest_real
run w100_ks_np1 $W100 1 1500 -stability_st_type shift -stability_eps_smallest_real -stability_eps_max_it 3000
