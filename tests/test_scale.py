"""Beyond one machine: the distributed set-up, slab restarts and the parallel analysis.

Each check is its own item on 1, 2 and 3 ranks (the parallel marker of conftest.py)
and compares against an independent one-rank construction (tests/mpi/check_scale.py).
"""
import os
import sys

import pytest

from conftest import ROOT

RANKS = [pytest.param(n, marks=pytest.mark.parallel(nprocs=n), id=f"np{n}") for n in (1, 2, 3)]
CURVE_RANKS = [pytest.param(n, marks=pytest.mark.parallel(nprocs=n), id=f"np{n}") for n in (2, 3, 8)]


def _checks():
    sys.path.insert(0, os.path.join(ROOT, "tests", "mpi"))
    import check_scale

    return check_scale


@pytest.mark.parametrize("how", ["lattice", "root"])
@pytest.mark.parametrize("nprocs", RANKS)
def test_generated_sheet_equals_the_whole_one(nprocs, how):
    # Energy and gradient of every test scene (numpy and C), with each rank generating its
    # own rows (or rank 0 scattering a sheet it read), equal to 1e-12 to the whole sheet's.
    from mpi4py import MPI

    assert MPI.COMM_WORLD.size == nprocs
    _checks().check_generation(MPI.COMM_WORLD, how)


@pytest.mark.parametrize("nprocs", CURVE_RANKS)
def test_curve_partition_equals_the_whole_sheet(nprocs):
    # Blocks of the Hilbert order (compact patches, not row bands), 8 ranks oversubscribed:
    # energy and gradient equal to 1e-12 to the whole sheet's, files' slabs in today's order.
    from mpi4py import MPI

    _checks().check_generation(MPI.COMM_WORLD, "curve")


@pytest.mark.parametrize("check", ["restart", "analysis"])
@pytest.mark.parametrize("nprocs", RANKS)
def test_slab_reads_equal_whole_reads(nprocs, check, tmp_path):
    # A restart reads each rank's slab and equals the file's rows; the analysis on P ranks
    # (slabs, reductions) equals the one-rank analysis of the same file.
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    getattr(_checks(), f"check_{check}")(comm, comm.bcast(str(tmp_path), root=0))


@pytest.mark.parametrize("nprocs", CURVE_RANKS)
def test_curve_partition_files_and_restarts(nprocs, tmp_path):
    # A solve on curve blocks writes the file a one-rank solve writes (the global order),
    # and a restart from it on curve blocks reads its state back exactly.
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    _checks().check_curve_files(comm, comm.bcast(str(tmp_path), root=0))


def test_analyze_command_under_mpirun(tmp_path):
    # `petsheet analyze` on 2 ranks (each its slab) prints and stores what one rank does.
    import json
    import math

    import h5py

    from conftest import run_cli

    out = tmp_path / "a.h5"
    r = run_cli("-o", str(out), "--set", "sheet.W=16", "--set", "solver.max_it=40", timeout=300)
    assert r.returncode == 0, r.stderr[-1000:]
    par = run_cli("analyze", str(out), "--json", np_=2, timeout=300)
    assert par.returncode == 0, par.stderr[-2000:]
    with h5py.File(out) as f:
        stored = f["analysis/stress_profile/sigma_rr"][...]
    ser = run_cli("analyze", str(out), "--json", timeout=300)
    assert ser.returncode == 0, ser.stderr[-2000:]
    a, b = json.loads(par.stdout), json.loads(ser.stdout)
    assert a["m_edge"] == b["m_edge"] and a["has_wrinkles"] == b["has_wrinkles"]
    assert a["wrinkle_profile"]["m"] == b["wrinkle_profile"]["m"]
    for x, y in zip(a["stress_profile"]["sigma_rr"] + [a["energies"]["total"]],
                    b["stress_profile"]["sigma_rr"] + [b["energies"]["total"]]):
        assert (x is None and y is None) or math.isclose(x, y, rel_tol=1e-10, abs_tol=1e-13)
    assert [x if x is not None else math.nan for x in a["stress_profile"]["sigma_rr"]] == \
        pytest.approx(stored, rel=1e-10, abs=1e-13, nan_ok=True)
