"""Options and runs that said too little: each was silent or misleading before (one line now).

Stability's options and the threshold's are checked before any work; PETSc options no
solver reads are named; a run PETSc stopped logs the energy its file holds.
"""
import re

import h5py
import pytest

from conftest import run_cli
from test_user_faults import refused, scene_file, solved


def test_a_petsc_error_stop_logs_the_energy_the_file_holds(tmp_path):
    out = tmp_path / "e.h5"
    r = run_cli("run", str(scene_file(tmp_path)), "-o", str(out), "-tao_view", "ascii:/nonexistent/x.txt")
    assert r.returncode == 2, r.stderr[-2000:]
    logged = re.search(r"PETSC_ERROR after .*\(E = (\S+), \|g\| = (\S+),", r.stderr)
    assert logged, r.stderr[-2000:]
    with h5py.File(out) as f:
        total = float(f["energy"].attrs["total"])
        assert f.attrs["reason"] == "PETSC_ERROR"
    # The log prints 13 significant digits of the same state's energy.
    assert float(logged.group(1)) == pytest.approx(total, rel=1e-11)
    assert float(logged.group(2)) > 0


def test_unprefixed_ksp_and_pc_options_are_named(tmp_path):
    r = run_cli("run", str(scene_file(tmp_path)), "-o", str(tmp_path / "n.h5"), "--set", "solver.type=newton",
                "-ksp_type", "gmres", "-pc_type", "jacobi")
    assert r.returncode == 0, r.stderr[-2000:]
    line = next(ln for ln in r.stderr.splitlines() if "no solver of petsheet read" in ln)
    assert "-ksp_type" in line and "-pc_type" in line and "-tao_bnk_ksp_type" in line
