"""The paper's stopping rule, sum over vertices of the Cartesian |dE/dx| < paper_gtol k a:
the measure against a brute-force Cartesian finite difference of the energy (free sheet
and stamp), the stop itself (plain, Newton and hybrid), and its report (HDF5, log)."""
import math

import h5py
import numpy as np
import pytest
from petsc4py import PETSc

from conftest import CURVED, STAMP, scene_from
from test_newton import WINKLER as NEWTON_WINKLER
from petsheet.discretize.dmesh import DistributedSheet
from petsheet.model.sheet import build_lattice
from petsheet.solve.minimizer import Minimizer
from petsheet.solve.problem import Problem

# test_newton's small Winkler scene, with the paper's rule on (format tol and extra).
WINKLER = NEWTON_WINKLER.replace("gatol = 1e-9", "gatol = 1e-12\npaper_gtol = {tol}\n{extra}")


def problem(text):
    s = scene_from(text)
    return Problem(s, DistributedSheet(build_lattice(s.W), PETSc.COMM_SELF))


def brute_force_sum(P, q, radial_out=None, h=1e-6):
    """sum_alpha |dE/dx_alpha| by central differences in the Cartesian positions.

    Each position is moved in x, y, z and charted back (Chart.from_cartesian, the
    inverse map); ``radial_out`` marks vertices whose radial component is removed
    (a shell's normal reaction), G - (G.n) n with n the radial unit vector."""
    c = P.chart
    qa = q.getArray(readonly=True).reshape(-1, 3).copy()
    x = c.to_cartesian(qa)
    g = q.duplicate()
    trial = q.duplicate()
    G = np.zeros_like(x)
    for a in range(len(x)):
        for i in range(3):
            e = []
            for sgn in (1, -1):
                xp = x.copy()
                xp[a, i] += sgn * h
                trial.getArray()[:] = c.from_cartesian(xp).ravel()
                e.append(P.evaluate(trial, g))
            G[a, i] = (e[0] - e[1]) / (2 * h)
    if radial_out is not None:
        n = c.absolute(x)
        n /= np.linalg.norm(n, axis=1)[:, None]
        G[radial_out] -= (G[radial_out] * n[radial_out]).sum(axis=1)[:, None] * n[radial_out]
    return float(np.linalg.norm(G, axis=1).sum())


@pytest.fixture(params=[None, 7], ids=["one block", "blocks of 7"])
def block(request, monkeypatch):
    # The measure is summed in blocks of vertices; a block size that does not divide the
    # sheet must give the same sum.
    if request.param:
        import petsheet.solve.minimizer as mz

        monkeypatch.setattr(mz, "_BLOCK", request.param)
    return request.param


@pytest.mark.parametrize("R", [25.0, math.inf])
def test_measure_against_cartesian_finite_differences(R, block):
    text = CURVED.format(terms=["strain", "bend", "substrate"], conf="none", R=R, W=4, extra="")
    P = problem(text)
    q = P.initial_state()  # perturbed: far from stationary, every vertex has a gradient
    m = Minimizer(P, P.scene.solver)
    g = q.duplicate()
    P.evaluate(q, g)
    got = m.paper_gradient_sum(q, g)
    ref = brute_force_sum(P, q)
    m.destroy()
    assert got == pytest.approx(ref, rel=1e-7)
    # ... and it is not the solver-coordinate sum (the chart matters on a sphere).
    if not math.isinf(R):
        qsum = np.linalg.norm(g.getArray().reshape(-1, 3), axis=1).sum()
        assert abs(qsum - ref) > 1e-4 * ref


def test_measure_on_a_stamp_drops_the_shell_reaction(tmp_path, block):
    # A solved small stamp: many vertices on the shells, pushing into them.
    text = STAMP.format(R=60.0, delta=0.05).replace("W = 20.0", "W = 5.0").replace("gatol = 1e-7", "gatol = 1e-5")
    P = problem(text)
    q = P.initial_state()
    m = Minimizer(P, P.scene.solver)
    m.solve(q)
    g = q.duplicate()
    P.evaluate(q, g)
    active, _, _ = P.contact(q, g)
    assert (active != 0).sum() >= 5  # the projection is exercised
    got = m.paper_gradient_sum(q, g)
    ref = brute_force_sum(P, q, radial_out=active != 0)
    full = brute_force_sum(P, q)
    m.destroy()
    assert got == pytest.approx(ref, rel=1e-6)
    assert full > 2 * ref  # the shells' reactions dominate the unprojected sum


@pytest.mark.parametrize("ttype", ["bqnls", "lbfgs", "newton", "hybrid"])
def test_rule_stops_the_solve_at_its_first_crossing(ttype):
    tol = 1e-5
    extra = f'type = "{ttype}"' + ("\nswitch_gatol = 1e-3" if ttype == "hybrid" else "")
    P = problem(WINKLER.format(tol=tol, extra=extra))
    m = Minimizer(P, P.scene.solver)
    q = P.initial_state()
    res = m.solve(q)
    m.destroy()
    assert res.status == "converged" and res.reason == "CONVERGED_PAPER_GTOL"
    assert res.paper_gsum < tol
    hist = np.array(m.paper_history)
    # The monitor's value (TAO's gradient) is the final state's fresh one ...
    assert hist[-1, 1] == pytest.approx(res.paper_gsum, rel=1e-9)
    # ... and the rule was not met before: the stop is the rule's (gatol 1e-12 is far off).
    assert (hist[:-1, 1] >= tol).all()
    assert res.gnorm > 1e-12
    if ttype == "hybrid":
        assert res.n_hessians > 0


def test_rule_off_by_default_and_reported(tmp_path):
    from petsheet.app import solve_scene

    s = scene_from(WINKLER.format(tol=0.0, extra="").replace("gatol = 1e-12", "gatol = 1e-6"))
    path = str(tmp_path / "r.h5")
    res, _, P, q = solve_scene(s, comm=PETSc.COMM_SELF, output=path, write=True)
    assert res.reason == "CONVERGED_GATOL"
    assert res.paper_gsum > 0
    g = q.duplicate()
    P.evaluate(q, g)
    with h5py.File(path, "r") as f:
        assert f.attrs["paper_gradient_sum"] == res.paper_gsum
        # Near the minimum the differences lose digits to the energy's rounding (~1e-10 per
        # component of ~1e-7): agreement to 1e-4 is what they can show here.
        assert f.attrs["paper_gradient_sum"] == pytest.approx(brute_force_sum(P, q), rel=1e-4)
        assert f.attrs["paper_gtol"] == 0.0


def test_final_log_line_reports_the_rule(caplog):
    import logging

    P = problem(WINKLER.format(tol=1e-4, extra=""))
    m = Minimizer(P, P.scene.solver)
    with caplog.at_level(logging.INFO, logger="petsheet"):
        res = m.solve(P.initial_state())
    m.destroy()
    line = [r.getMessage() for r in caplog.records if "stopped:" in r.getMessage()][-1]
    assert f"paper's sum |dE/dx| = {res.paper_gsum:.3e} k a, rule 0.0001 met" in line
