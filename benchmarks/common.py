"""What every benchmark section shares: paths, the environment of a measured run, and
running a probe that prints one JSON line (used by run.py and tradeoffs.py alike)."""
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PY = sys.executable
# Ranks of the solver and trade-off runs (run.py --ranks; 2 unless the machine is too loaded
# for two oversubscribed ranks to be in step).
RANKS = 2


def env():
    """This environment for a measured child: one BLAS thread, mpirun as root, no inherited MPI singleton."""
    e = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_COMM", "PMIX_", "OMPI_MCA_ess"))}
    e.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMP_NUM_THREADS="1",
             OPENBLAS_NUM_THREADS="1")
    return e


def run_json(cmd, np_=None, timeout=None):
    """Run ``cmd`` (under ``mpirun -n np_`` when given) and return its last JSON line, timed."""
    if np_:
        cmd = ["mpirun", "--oversubscribe", "-n", str(np_)] + cmd
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env(), cwd=ROOT, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr[-3000:]}")
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("{")][-1]
    d = json.loads(line)
    d["_elapsed"] = time.time() - t
    return d
