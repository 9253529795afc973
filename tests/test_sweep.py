"""Sweeps under mpirun: continuation, summary equal to the point files, resume without recomputing."""
import csv
import os
import signal
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, clean_env, file_identity, run_cli, wait_for

SCENE = """
[sheet]
W = 14
perturbation = 0.01
[physics]
W_over_R = 0.1
chi_inv = 10
epsilon = 1e-4
[solver]
gatol = 1e-5
"""


def read_summary(d):
    with open(os.path.join(d, "summary.csv")) as fh:
        return list(csv.DictReader(fh))


def test_sweep_runs_resumes_and_matches_files(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    out = tmp_path / "sw"
    args = ["sweep", str(scene), "--param", "epsilon", "--values", "1e-4", "5e-5", "--continuation",
            "-o", str(out)]
    r = run_cli(*args, np_=2, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = read_summary(out)
    assert [float(x["value"]) for x in rows] == [1e-4, 5e-5]
    files = [out / x["file"] for x in rows]
    before = [file_identity(f) for f in files]
    # The summary matches the per-point files.
    for row, f in zip(rows, files):
        with h5py.File(f) as h:
            assert h.attrs["nprocs"] == 2
            assert float(row["U_total"]) == pytest.approx(h["energy"].attrs["total"], rel=1e-12)
            assert int(row["iterations"]) == h.attrs["iterations"]
            assert float(row["epsilon"]) == pytest.approx(h["parameters"].attrs["epsilon"], rel=1e-12)
    with h5py.File(out / "summary.h5") as h:
        assert np.allclose(h["U_total"][...], [float(x["U_total"]) for x in rows], rtol=1e-12)
    # Extending the sweep keeps the finished points (not recomputed) and adds the new one.
    r = run_cli(*args[:5], "1e-4", "5e-5", "3e-5", *args[7:], np_=2, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stderr.count("done already, kept") == 2
    assert [file_identity(f) for f in files] == before
    assert len(read_summary(out)) == 3
    assert os.path.exists(out / "sweep_L_lambda.png") and os.path.exists(out / "sweep_energies.png")


def test_interrupted_sweep_resumes(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE.replace("W = 14", "W = 22").replace("gatol = 1e-5", "gatol = 1e-9")
                     + "[output]\ncheckpoint_every = 100\n")
    out = tmp_path / "sw"
    args = ["sweep", str(scene), "--param", "epsilon", "--values", "1e-4", "8e-5", "--continuation", "-o", str(out)]
    cmd = ["mpirun", "--oversubscribe", "-n", "2", sys.executable, "-m", "petsheet", *args]
    import subprocess

    # Point 2 converges about a second after its first checkpoint, so a signal sent when that
    # checkpoint appears could arrive after the point had finished.  In the interrupted run
    # point 2 holds after its first checkpoint until this rank has the signal (a 60 s guard
    # against a hang), so the signal always lands inside the solve.
    held = tmp_path / "held.py"
    held.write_text(
        "import sys, time\n"
        "import petsheet.solve.minimizer as m, petsheet.solve.problem as p\n"
        "got = []\n"
        "on = m.Minimizer._on_signal\n"
        "m.Minimizer._on_signal = lambda self, s, f: (got.append(s), on(self, s, f))[1]\n"
        "evaluate = p.Problem.evaluate\n"
        "def hold(self, q, g):\n"
        "    E = evaluate(self, q, g)\n"
        "    if self.scene.epsilon == 8e-5 and self.n_evals > 150:\n"
        "        t = time.monotonic()\n"
        "        while not got and time.monotonic() - t < 60:\n"
        "            time.sleep(0.01)\n"
        "    return E\n"
        "p.Problem.evaluate = hold\n"
        "sys.argv = ['petsheet'] + sys.argv[1:]\n"
        "from petsheet.cli import main\nsys.exit(main())\n")
    p = subprocess.Popen(["mpirun", "--oversubscribe", "-n", "2", sys.executable, str(held), *args], cwd=ROOT,
                         env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    second = out / "001_epsilon_8e-05.h5"
    wait_for(second, p)  # the first checkpoint of point 2: the sweep is inside its second solve
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode != 0
    first = out / "000_epsilon_0.0001.h5"
    with h5py.File(first) as h:
        assert h.attrs["status"] == "converged"
    with h5py.File(second) as h:
        assert h.attrs["status"] in ("interrupted", "running")
    m0 = file_identity(first)
    r = subprocess.run(
        cmd, cwd=ROOT, env=clean_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "done already, kept" in r.stderr and "starting from" in r.stderr
    assert file_identity(first) == m0
    with h5py.File(second) as h:
        assert h.attrs["status"] in ("converged", "stopped")
    assert len(read_summary(out)) == 2


def test_the_sweep_figure_draws_half_the_fwhm_as_the_error_bar_on_L(tmp_path, monkeypatch):
    # plots.sweep_plots: the summary's L_error_over_W is the full width at half maximum of the
    # bending-curvature peak (analysis.core_radius_from_bending); the bar is +- half of it, as
    # in docs/campaign and docs/validation (by hand: FWHM 0.2 and 0.08 give bars 0.1 and 0.04).
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.axes import Axes

    from petsheet.post import plots

    seen = []
    real = Axes.errorbar
    monkeypatch.setattr(Axes, "errorbar", lambda self, x, y, yerr=None, **kw: (seen.append(np.asarray(yerr)),
                                                                                real(self, x, y, yerr=yerr, **kw))[1])
    rows = [{"epsilon_over_chi": 1e-3, "epsilon": 1e-4, "chi": 0.1, "L_over_W": 0.7, "L_error_over_W": 0.2},
            {"epsilon_over_chi": 1e-4, "epsilon": 1e-5, "chi": 0.1, "L_over_W": 0.5, "L_error_over_W": 0.08}]
    plots.sweep_plots(rows, str(tmp_path))
    assert len(seen) == 1 and np.allclose(seen[0], [0.04, 0.1])  # sorted by eps/chi


def test_a_point_solved_by_an_earlier_auto_is_the_same_scene():
    # "auto" picked BQNLS without bounds before petsheet's L-BFGS became the default: a point
    # file recording that type is the same request, not a changed scene; an explicit type and
    # any physical key still differ.
    import petsheet
    from petsheet.study import scene_difference

    text = "[sheet]\nW = 6.0\n[physics]\nR = 40.0\nepsilon = 1e-3\nchi_inv = 10\n"
    now = petsheet.load_scene(text)
    assert now.solver.type == "lbfgs"
    then = now.to_toml().replace('type = "lbfgs"', 'type = "bqnls"')
    assert 'type = "bqnls"' in then
    assert scene_difference(then, now) is None
    explicit = petsheet.load_scene(text + '[solver]\ntype = "lbfgs"\n')
    assert "solver.type" in scene_difference(then, explicit)
    assert scene_difference(then.replace("R = 40.0", "R = 41.0"), now).startswith("physics.R")


def test_a_point_solved_with_the_earlier_default_history_is_the_same_scene():
    # The default history was 10 for every family, and is 0 (each family's measured one) now:
    # a file recording 10 is the same request as the default; any other history differs.
    import petsheet
    from petsheet.study import scene_difference

    text = "[sheet]\nW = 6.0\n[physics]\nR = 40.0\nepsilon = 1e-3\nchi_inv = 10\n"
    now = petsheet.load_scene(text)
    assert now.solver.history == 0 and "history = 0" in now.to_toml()
    then = now.to_toml().replace("history = 0", "history = 10")
    assert scene_difference(then, now) is None
    assert "solver.history" in scene_difference(then.replace("history = 10", "history = 5"), now)
    explicit = petsheet.load_scene(text + "[solver]\nhistory = 7\n")
    assert "solver.history" in scene_difference(then, explicit)
