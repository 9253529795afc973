"""Numerical stability at the extremes, and nothing lost under faults (issue: robustness).

Every extreme case checks: a finite energy, no NaN or Inf anywhere in the final state,
an energy no higher than at the start, bounds respected where there are bounds, and
the physics the case implies.
"""
import math
import os
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, clean_env, run_cli, run_cmd, solve, wait_for


def start_energy(P):
    q0 = P.initial_state()
    return P.evaluate(q0, q0.duplicate())


def sane(res, P, q):
    qa = q.getArray()
    assert np.all(np.isfinite(qa)), "NaN/Inf in the final state"
    assert math.isfinite(res.energy) and np.all(np.isfinite(res.history))
    E0 = start_energy(P)
    assert res.energy <= E0
    assert res.status in ("converged", "stopped"), res.reason
    return qa.reshape(-1, 3)


def winkler(W, WR, eps, chi_inv, extra=""):
    return (f"[sheet]\nW = {W}\nperturbation = 0.01\n[physics]\nW_over_R = {WR}\nepsilon = {eps}\n"
            f"chi_inv = {chi_inv}\n[solver]\ngatol = 1e-6\nmax_it = 20000\n{extra}")


def test_high_bendability_stable_and_warns():
    # epsilon = 1e-8 at chi^-1 = 78: lambda/a ~ 0.6, unresolvable; stays stable and warns.
    from petsheet.app import resolution_warning
    from petsheet.model.scene import parse_scene

    text = winkler(20, 0.1, 1e-8, 78)
    assert "cannot resolve" in resolution_warning(parse_scene(text))
    res, P, q, _ = solve(text)
    sane(res, P, q)
    assert res.status == "converged", res.reason  # stable: it converges, not merely stops


def test_stiff_substrate_conforms():
    # chi^-1 = 1e5: the sheet conforms to the sphere, |dzeta| << W^2/R.
    res, P, q, _ = solve(winkler(20, 0.1, 1e-4, 1e5))
    qa = sane(res, P, q)
    assert res.status == "converged"
    assert np.abs(qa[:, 2]).max() < 0.01 * (20 * 0.1)


STAMP = ('terms = ["strain", "bend"]\nconfinement = "stamp"\n[sheet]\nW = 25\nperturbation = 0.01\n'
         "[physics]\nR = 250\nepsilon = 5e-5\ndelta = {delta}\n[solver]\ngatol = 1e-7\nmax_it = 20000\n")


def test_nearly_pinched_gap_is_the_bare_state():
    # delta -> 0 forces the sheet onto the sphere: its strain energy approaches the bare
    # value of the same lattice on a rigid sphere, U_rigid = (1 + chi)^2 U_Winkler (the
    # Winkler bare state of the core's test at chi = 1e-3).  The relief the gap allows is
    # first order in delta (the Gaussian curvature changes by del^2 zeta / R with
    # |zeta| <= delta), so the deficit D = 1 - U/U_rigid falls tenfold from delta = 0.01a to
    # 0.001a, up to a second-order correction of relative size ~ D(0.01a).
    bare, Pb, qb, _ = solve("[sheet]\nW = 25\n[physics]\nW_over_R = 0.1\nchi_inv = 1000\nepsilon = 5e-5\n"
                            "[solver]\ngatol = 1e-7\n")
    Ub = Pb.energy_parts(qb)["strain"]
    ratios = []
    for delta in (0.01, 0.001):
        res, P, q, _ = solve(STAMP.format(delta=delta))
        qa = sane(res, P, q)
        assert np.abs(qa[:, 2]).max() <= delta
        ratios.append(P.energy_parts(q)["strain"] / (Ub * (1 + 1e-3) ** 2))
    D = [1 - r for r in ratios]
    assert 0 < D[1] < D[0]
    assert D[1] / D[0] == pytest.approx(0.1, rel=2 * D[0])


def test_wide_gap_is_a_free_sheet(tmp_path):
    # delta >= W^2/R: the sheet relaxes inside the gap, never touching the shells.
    W, R = 15.0, 150.0
    text = STAMP.format(delta=W * W / R).replace("W = 25", f"W = {W}").replace("R = 250", f"R = {R}")
    res, P, q, path = solve(text, tmp_path, write=True)
    qa = sane(res, P, q)
    assert np.abs(qa[:, 2]).max() < W * W / R  # off both shells
    with h5py.File(path) as f:
        assert np.all(f["vertex/reaction"][...] == 0.0)
        assert f["energy"].attrs["reaction_top"] == 0.0 and f["energy"].attrs["reaction_bottom"] == 0.0
    assert res.energy < 1e-5 * P.scene.U_bare  # a free sheet: flat, stress-free


def test_strong_curvature_converges():
    # W/R = 0.5: far beyond small slopes, the nonlinear lattice still converges.
    res, P, q, _ = solve(winkler(15, 0.5, 1e-3, 78).replace("max_it = 20000", "max_it = 50000"))
    sane(res, P, q)
    assert res.status == "converged"


def test_stiff_sheet_stays_unwrinkled():
    from petsheet.post import analysis as A

    res, P, q, _ = solve(winkler(20, 0.1, 1.0, 78))
    qa = sane(res, P, q)
    X = P.ds.X_owned
    r, th = np.hypot(*X.T), np.arctan2(X[:, 1], X[:, 0])
    prof = A.wrinkle_profile(r, th, qa[:, 2], 20.0)
    assert np.all(prof[:, 1] == 0)


def test_big_perturbation_converges_lower():
    text = winkler(15, 0.1, 1e-4, 10).replace("perturbation = 0.01", "perturbation = 0.3")
    res, P, q, _ = solve(text)
    sane(res, P, q)
    # Lower than the unperturbed start, too.
    _, P0, _, _ = solve(text.replace("perturbation = 0.3", "perturbation = 0.0").replace("max_it = 20000", "max_it = 1"))
    assert res.energy < start_energy(P0)


def test_domain_errors_back_off_instead_of_poisoning():
    # A sheet compressed by 30% makes a trial step fold triangles: a domain error the
    # line search backs off from; the solve still converges, finite throughout.
    from petsc4py import PETSc

    from petsheet.app import build_sheet
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.solve.minimizer import Minimizer
    from petsheet.solve.problem import Problem
    from conftest import scene_from

    s = scene_from('terms = ["strain", "bend"]\n[sheet]\nW = 8\n[physics]\nR = inf\nkappa = 0.01\n'
                   "[solver]\ngatol = 1e-8\n")
    ds = DistributedSheet(build_sheet(s), PETSc.COMM_SELF)
    P = Problem(s, ds)
    q = ds.from_global_array(np.column_stack([0.7 * ds.X_owned, 0.05 * np.sin(ds.X_owned[:, 0])]))
    res = Minimizer(P, s.solver).solve(q)
    assert P.n_domain_errors > 0
    assert res.status == "converged" and math.isfinite(res.energy)
    assert np.all(np.isfinite(res.history)) and np.all(np.isfinite(q.getArray()))
    assert res.energy < 1e-10
    # A start that is itself folded is refused with a message, not minimised.
    from petsheet.errors import PetsheetError

    qa = 0.7 * ds.X_owned
    qa = np.column_stack([qa, np.zeros(len(qa))])
    t = ds.triangles[0]
    qa[t[2], :2] = 2 * qa[t[0], :2] - qa[t[2], :2]
    P2 = Problem(s, ds)
    with pytest.raises(PetsheetError, match="initial state"):
        Minimizer(P2, s.solver).solve(ds.from_global_array(qa))


def test_zero_area_mesh_triangle_rejected(tmp_path):
    import meshio

    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0.0]])
    path = tmp_path / "bad.vtu"
    meshio.write(str(path), meshio.Mesh(pts, [("triangle", np.array([[0, 1, 3], [0, 1, 2]]))]))
    scene = tmp_path / "m.toml"
    scene.write_text(f'[sheet]\nmesh = "{path}"\n[physics]\nR = 100\nkappa = 0.1\nK = 0.1\n')
    r = run_cli("run", str(scene), "-o", str(tmp_path / "o.h5"))
    assert r.returncode == 2 and "zero area" in r.stderr and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- nothing lost
def test_output_is_atomic_and_has_status(tmp_path):
    res, P, q, path = solve(winkler(8, 0.1, 1e-4, 10), tmp_path, write=True)
    assert sorted(os.listdir(tmp_path)) == ["out.h5", "out.xdmf"]  # no temporary left
    with h5py.File(path) as f:
        assert f.attrs["status"] == "converged"


BARE = ("[sheet]\nW = 14\nperturbation = 0.02\n[physics]\nW_over_R = 0.1\nchi_inv = 1000\nepsilon = 5e-5\n"
        "[solver]\ngatol = 1e-9\n")


def test_checkpoint_restart_reaches_the_same_result(tmp_path):
    # A run cut off by an iteration limit leaves a complete file; --restart from it
    # reaches the uninterrupted run's result to the solver tolerance.
    scene = tmp_path / "b.toml"
    scene.write_text(BARE + "[output]\ncheckpoint_every = 20\n")
    full = tmp_path / "full.h5"
    r = run_cli("run", str(scene), "-o", str(full))
    assert r.returncode == 0
    cut = tmp_path / "cut.h5"
    r = run_cli("run", str(scene), "-o", str(cut), "-tao_max_it", "50")
    assert r.returncode == 0 and "checkpoint at iteration 40" in r.stderr
    with h5py.File(cut) as f:
        assert f.attrs["status"] == "stopped" and f.attrs["iterations"] == 50
    again = tmp_path / "again.h5"
    r = run_cli("run", str(scene), "--restart", str(cut), "-o", str(again))
    assert r.returncode == 0, r.stderr
    with h5py.File(cut) as c, h5py.File(again) as b:
        # The restart continues from the checkpointed state itself (no new perturbation).
        assert b["history"][0, 1] == pytest.approx(c["energy"].attrs["total"], rel=1e-12)
    with h5py.File(full) as a, h5py.File(again) as b:
        Ea, Eb = a["energy"].attrs["total"], b["energy"].attrs["total"]
        assert Eb == pytest.approx(Ea, rel=1e-9)
        assert np.abs(a["state/deflection"][...] - b["state/deflection"][...]).max() < 1e-6


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_under_mpirun_writes_interrupted_checkpoint(tmp_path, sig):
    out = tmp_path / "s.h5"
    cmd = ["mpirun", "--oversubscribe", "-n", "2", sys.executable, "-m", "petsheet", "-o", str(out),
           "--set", "solver.gatol=1e-12", "--set", "output.checkpoint_every=100"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(out, p)  # the first checkpoint (iteration 100) has been written: the solve is running
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0
    assert "received at iteration" in err
    with h5py.File(out) as f:
        assert f.attrs["status"] == "interrupted" and f.attrs["iterations"] > 0
        assert np.all(np.isfinite(f["state/q"][...]))
    # And the run continues from it.
    r = run_cli("-o", str(tmp_path / "c.h5"), "--restart", str(out), "-tao_max_it", "5")
    assert r.returncode == 0, r.stderr


def test_divergence_keeps_last_finite_state(tmp_path):
    # With a unit-step line search nothing backs off, so an injected NaN lands on an
    # accepted point: the run stops 'diverged' and keeps the last finite state.
    script = tmp_path / "nan.py"
    script.write_text(
        "import sys, math, petsc4py\n"
        "petsc4py.init([sys.argv[0], '-tao_type', 'lmvm', '-tao_ls_type', 'unit'])\n"
        "sys.argv = ['petsheet', '-o', sys.argv[1]]\n"
        "import petsheet.solve.problem as p\n"
        "orig = p.Problem.evaluate\n"
        "def bad(self, q, g):\n"
        "    E = orig(self, q, g)\n"
        "    return math.nan if self.n_evals > 30 else E\n"
        "p.Problem.evaluate = bad\n"
        "from petsheet.cli import main\nsys.exit(main())\n")
    out = tmp_path / "d.h5"
    r = run_cmd([sys.executable, str(script), str(out)], np_=2, timeout=120)
    assert r.returncode != 0
    assert "non-finite" in r.stderr and "degenerate" in r.stderr
    with h5py.File(out) as f:
        assert f.attrs["status"] == "diverged"
        assert np.all(np.isfinite(f["state/q"][...]))
        assert np.all(np.isfinite(f["history"][...]))


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("opts, needle", [
    (["-tao_type", "nonsense"], "not a TAO type"),
    (["-tao_gatol", "abc"], "PETSc option"),
    (["-tao_ls_type", "nosuch"], "PETSc option"),
])
def test_bad_petsc_options_exit_2(opts, needle, tmp_path):
    r = run_cli("--set", "sheet.W=5", *opts, "-o", str(tmp_path / "bad-opt.h5"))
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("petsheet: error")]) == 1


# ----------------------------------------------------------------------------- determinism
def test_same_rank_count_is_bitwise_deterministic(tmp_path):
    outs = []
    for i in range(2):
        out = tmp_path / f"r{i}.h5"
        r = run_cli("-o", str(out), "--set", "sheet.W=16", np_=2, timeout=300)
        assert r.returncode == 0, r.stderr[-1000:]
        outs.append(out)
    with h5py.File(outs[0]) as a, h5py.File(outs[1]) as b:
        assert np.array_equal(a["state/positions"][...], b["state/positions"][...])
        assert a["energy"].attrs["total"] == b["energy"].attrs["total"]


@pytest.mark.parametrize("order", ["flag-first", "flag-last"])
def test_a_petsc_flag_never_swallows_the_scene(tmp_path, order):
    # PETSc flags take optional values: `-tao_converged_reason SCENE` must not eat SCENE.
    scene = tmp_path / "small.toml"
    scene.write_text("name = \"small-one\"\n[sheet]\nW = 5\n[physics]\nR = 50\nkappa = 0.01\nK = 0.01\n")
    out = tmp_path / "o.h5"
    args = (["run", "-tao_converged_reason", str(scene)] if order == "flag-first"
            else ["run", str(scene), "-tao_converged_reason"]) + ["-o", str(out)]
    r = run_cli(*args)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "small-one" in r.stderr and "default" not in r.stderr.split("\n")[0]
    assert "CONVERGED" in r.stdout + r.stderr


def test_log_view_shows_petsheet_stages_and_events(tmp_path):
    r = run_cli("run", "--set", "sheet.W=6", "-o", str(tmp_path / "o.h5"), "-log_view")
    assert r.returncode == 0, r.stderr[-2000:]
    for name in ("petsheet: set-up", "petsheet: solve", "petsheet: output", "psEnergyGrad", "psGhostFwd",
                 "psGhostRev", "psSheet", "psDistribute", "psWrite"):
        assert name in r.stdout, name


def test_checkpoints_are_not_solver_evaluations(tmp_path):
    # A checkpoint measures its state (one evaluation) without counting it as the solver's.
    counts = []
    for every in (None, 7):
        out = tmp_path / f"c{every}.h5"
        extra = ["--set", f"output.checkpoint_every={every}"] if every else []
        r = run_cli("run", "--set", "sheet.W=8", "-o", str(out), *extra)
        assert r.returncode == 0, r.stderr[-2000:]
        if every:
            assert "checkpoint at iteration 7" in r.stderr
        with h5py.File(out) as f:
            counts.append((f.attrs["iterations"], f.attrs["function_evaluations"]))
            ranks, cols = f["ranks"][...], f["ranks"].attrs["columns"].split(", ")
            e = f["energy"].attrs
            for name in ("strain", "bend", "substrate", "wall"):  # one quantity per column
                assert ranks[:, cols.index(name)].sum() == pytest.approx(e[name], rel=1e-12, abs=1e-300)
            assert np.array_equal(f["vertex/substrate"][...] > 0, f["state/deflection"][...] != 0)
    assert counts[0] == counts[1]


@pytest.mark.parametrize("args", [["-tao_view", "run"], ["-tao_converged_reason", "run"]])
def test_a_petsc_flag_never_swallows_the_subcommand(tmp_path, args):
    out = tmp_path / "o.h5"
    r = run_cli(*args, "--set", "sheet.W=5", "-o", str(out), "-tao_max_it", "3")
    assert r.returncode == 0, r.stderr[-2000:]
    assert out.exists()
    r = run_cli("-tao_converged_reason", "info", "--set", "sheet.W=5")
    assert r.returncode == 0 and "vertices:" in r.stdout, r.stderr[-2000:]


def test_a_petsc_error_inside_the_solve_keeps_the_result(tmp_path):
    # -tao_view with a viewer PETSc cannot open is read only at the end of TaoSolve.
    out = tmp_path / "o.h5"
    r = run_cli("run", "--set", "sheet.W=5", "-o", str(out), "-tao_view", "nosuchviewer")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and "PETSc stopped the solve" in r.stderr
    with h5py.File(out) as f:
        assert f.attrs["status"] == "stopped" and f.attrs["reason"] == "PETSC_ERROR"
        assert f.attrs["iterations"] > 0 and np.all(np.isfinite(f["state/q"][...]))
