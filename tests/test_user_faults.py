"""Nothing a user does may lose a result or silently break a constraint (issue 15).

Each test reproduces one defect of the issue through the real command line, on a
tiny sheet, under mpirun where the ranks matter.  "Refused" means: exit status 2,
one line on stderr, no traceback, and no file that existed before is changed.
"""
import hashlib
import json
import os
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, clean_env, run_cli, wait_for

WINKLER = """
[sheet]
W = 8
perturbation = 0.01
[physics]
W_over_R = 0.1
chi_inv = 10
epsilon = 1e-4
[solver]
gatol = 1e-5
"""

STAMP = """
terms = ["strain", "bend"]
confinement = "stamp"
[sheet]
W = 10
perturbation = 0.01
[physics]
R = 100
kappa = 0.01
delta = 0.05
[solver]
gatol = 1e-6
"""


def digest(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def refused(r, needle=None):
    """Exit 2 with exactly one line on stderr (that names ``needle``), no traceback."""
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "PETSC ERROR" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("petsheet: error")]
    assert len(errors) == 1, r.stderr
    if needle:
        assert needle in errors[0], errors[0]
    return errors[0]


def scene_file(tmp_path, text=WINKLER, name="w.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def solved(tmp_path, name="r.h5", text=WINKLER, *extra):
    out = tmp_path / name
    r = run_cli("run", str(scene_file(tmp_path, text)), "-o", str(out), *extra)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


# ----------------------------------------------------------------------------- 1, 7: export
def test_export_to_xdmf_keeps_the_result(tmp_path):
    import meshio

    res = solved(tmp_path, "ex.h5")
    before = digest(res)
    r = run_cli("export", str(res), "-o", str(tmp_path / "ex.xdmf"))
    assert r.returncode == 0, r.stderr
    assert digest(res) == before
    assert run_cli("analyze", str(res)).returncode == 0
    # The XDMF file opens the result's own data.
    mesh = meshio.read(str(tmp_path / "ex.xdmf"))
    with h5py.File(res) as f:
        assert np.array_equal(mesh.points, f["state/positions"][...])
        assert np.array_equal(mesh.point_data["bend"], f["vertex/bend"][...])


def test_export_never_overwrites_its_input(tmp_path):
    res = solved(tmp_path, "r.vtu")  # an HDF5 result named .vtu: export's default target
    before = digest(res)
    refused(run_cli("export", str(res)), "is the input")
    refused(run_cli("export", str(res), "-o", str(res)), "is the input")
    assert digest(res) == before


# ----------------------------------------------------------------------------- 2, 10: TAO types
def test_stamp_with_an_unbounded_type_keeps_its_bounds(tmp_path):
    out = tmp_path / "s.h5"
    r = run_cli("run", str(scene_file(tmp_path, STAMP)), "-o", str(out), "-tao_type", "lmvm")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "bounded twin 'blmvm'" in r.stderr
    with h5py.File(out) as f:
        assert f.attrs["tao_type"] == "blmvm"
        assert np.abs(f["state/q"][:, 2]).max() <= 0.05
    # A type without a bounded twin is refused for a stamp, before any solving.
    refused(run_cli("run", str(scene_file(tmp_path, STAMP)), "-o", str(tmp_path / "n.h5"),
                    "-tao_type", "nm"), "cannot take the stamp's bounds")
    assert not (tmp_path / "n.h5").exists()


@pytest.mark.parametrize("confinement, ttype", [("penalty", "lmvm"), ("none", "blmvm")])
def test_unbounded_scenes_take_any_working_type(tmp_path, confinement, ttype):
    # Penalty walls are an energy, not bounds; a free scene has no bounds: nothing to map.
    text = STAMP.replace('"stamp"', f'"{confinement}"')
    text = text.replace("delta = 0.05", "delta = 0.05\nK_w = 10.0" if confinement == "penalty" else "")
    out = tmp_path / "p.h5"
    r = run_cli("run", str(scene_file(tmp_path, text)), "-o", str(out), "-tao_type", ttype)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "twin" not in r.stderr
    with h5py.File(out) as f:
        assert f.attrs["tao_type"] == ttype and f.attrs["status"] == "converged"


def _tao_types():
    from petsheet.solve.minimizer import TAO_TYPES

    return TAO_TYPES


@pytest.mark.parametrize("ttype", _tao_types())
def test_every_tao_type_runs_or_is_refused_in_one_line(tmp_path, ttype):
    from petsheet.solve.minimizer import REFUSED

    out = tmp_path / "t.h5"
    r = run_cli("--set", "sheet.W=5", "--set", "solver.max_it=40", "-o", str(out), "-tao_type", ttype,
                timeout=120)
    if ttype in REFUSED:
        refused(r, ttype)
        assert not out.exists()
        assert REFUSED[ttype] in r.stderr
    else:
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stderr.count("petsheet: it ") <= 3  # the log is not one line per evaluation
        with h5py.File(out) as f:
            assert np.all(np.isfinite(f["state/q"][...]))


def test_a_tao_type_in_the_options_table_is_checked_too(tmp_path):
    scene = scene_file(tmp_path, WINKLER + 'options = { tao_type = "gpcg" }\n')
    refused(run_cli("run", str(scene), "-o", str(tmp_path / "o.h5")), "quadratic programs")


def test_not_a_tao_type_suggests_only_types_that_run(tmp_path):
    from petsheet.solve.minimizer import REFUSED, WORKING

    line = refused(run_cli("--set", "sheet.W=5", "-tao_type", "nonsense", "-o", str(tmp_path / "x.h5")),
                   "not a TAO type")
    suggested = line.split("petsheet runs: ")[1].rstrip(")").split(", ")
    assert suggested == WORKING and not set(suggested) & set(REFUSED)


# ----------------------------------------------------------------------------- 3, 8: sweeps
SWEEP = ["--param", "epsilon", "--values", "2e-5", "1e-5"]


def test_sweep_resume_over_a_damaged_point_is_refused_on_every_rank(tmp_path):
    scene = scene_file(tmp_path)
    out = tmp_path / "sw"
    r = run_cli("sweep", str(scene), *SWEEP, "-o", str(out), np_=2, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    first = next(out.glob("000_*.h5"))
    with h5py.File(first, "a") as f:
        del f["vertex/bend"]
    before = digest(first)
    # A hang fails by run_cli's timeout.
    r = run_cli("sweep", str(scene), *SWEEP, "-o", str(out), np_=2, timeout=120)
    refused(r, "missing")
    assert digest(first) == before


def test_sweep_with_a_changed_scene_refuses_stale_points(tmp_path):
    scene = scene_file(tmp_path)
    out = tmp_path / "sw"
    r = run_cli("sweep", str(scene), "--param", "epsilon", "--values", "2e-5", "-o", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    point = next(out.glob("000_*.h5"))
    before = digest(point)
    r = run_cli("sweep", str(scene), "--param", "epsilon", "--values", "2e-5", "-o", str(out),
                "--set", "physics.chi_inv=20")
    refused(r, "another scene")
    assert digest(point) == before
    # The unchanged scene (another monitor setting is no change) resumes: the point is kept.
    r = run_cli("sweep", str(scene), "--param", "epsilon", "--values", "2e-5", "-o", str(out),
                "--set", "solver.monitor_every=7")
    assert r.returncode == 0 and "done already, kept" in r.stderr, r.stderr[-2000:]
    assert digest(point) == before


# ----------------------------------------------------------------------------- 4, 5, 16: outputs
def test_run_to_an_xdmf_name_is_refused(tmp_path):
    refused(run_cli("run", str(scene_file(tmp_path)), "-o", str(tmp_path / "res.xdmf")), "sidecar")
    assert sorted(os.listdir(tmp_path)) == ["w.toml"]


@pytest.mark.parametrize("how", [["-o", "nodir/"], ["--set", 'output.path=""'], ["-o", ""]])
def test_output_path_is_checked_for_real_before_solving(tmp_path, how):
    scene_file(tmp_path)
    r = run_cli("run", "w.toml", *how, cwd=str(tmp_path))
    refused(r, "not a file name")
    assert "petsheet: sheet:" not in r.stderr  # before the sheet is built
    assert sorted(os.listdir(tmp_path)) == ["w.toml"]  # no orphan temporary file


def test_a_failed_rename_keeps_the_finished_file(tmp_path):
    from petsheet.errors import PetsheetError
    from petsheet.io.atomic import atomic_write

    target = tmp_path / "r.h5"
    kept = []

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.attrs["x"] = 1
        kept.append(tmp)
        target.mkdir()  # something takes the name while the file is written

    with pytest.raises(PetsheetError, match="kept in") as exc:
        atomic_write(str(target), write)
    assert kept[0] in str(exc.value)
    with h5py.File(kept[0]) as f:
        assert f.attrs["x"] == 1


def test_output_never_overwrites_the_scene_or_the_mesh(tmp_path):
    scene = scene_file(tmp_path)
    before = digest(scene)
    refused(run_cli("run", str(scene), "-o", str(scene)), "is the input")
    assert digest(scene) == before


def test_an_unwritable_sidecar_is_reported_before_solving(tmp_path):
    (tmp_path / "res.xdmf").mkdir()
    r = run_cli("run", str(scene_file(tmp_path)), "-o", str(tmp_path / "res.h5"))
    refused(r, "sidecar")
    assert not (tmp_path / "res.h5").exists()


def test_a_sidecar_that_fails_at_the_end_keeps_the_result(tmp_path, monkeypatch):
    from petsheet.io import output

    def no_sidecar(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(output, "write_xdmf", no_sidecar)
    from conftest import solve

    res, P, q, path = solve(WINKLER, tmp_path, write=True)
    with h5py.File(path) as f:
        assert f.attrs["status"] == "converged"


# ----------------------------------------------------------------------------- 6, 13: meshes
def _mesh(tmp_path, W=6.0):
    import meshio

    from petsheet.model.sheet import build_lattice

    s = build_lattice(W, 1.0)
    path = tmp_path / "sheet.vtu"
    meshio.write(str(path), meshio.Mesh(np.column_stack([s.X, np.zeros(len(s.X))]),
                                        [("triangle", s.triangles)]))
    return path


def test_mesh_scenes_use_the_mesh_radius(tmp_path):
    mesh = _mesh(tmp_path)
    scene = scene_file(tmp_path, f'[sheet]\nmesh = "{mesh.name}"\n[physics]\nW_over_R = 0.2\n'
                                 "epsilon = 1e-3\nchi_inv = 10\n[solver]\ngatol = 1e-5\n")
    out = tmp_path / "m.h5"
    r = run_cli("run", str(scene), "-o", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    with h5py.File(out) as f:
        p = f["parameters"].attrs
        assert p["W"] == pytest.approx(6.0) and p["R"] == pytest.approx(30.0)
        assert p["epsilon"] == pytest.approx(1e-3, rel=1e-12)
        assert p["U_bare"] == pytest.approx(np.pi * p["Y"] * 6.0**6 / (384 * 30.0**4))
    # R = 20 is a valid cap for a mesh of radius 6 (the default W = 40 refused it).
    r = run_cli("info", str(scene), "--set", "physics.R=20")
    assert r.returncode == 0 and "W = 6," in r.stdout, r.stderr
    refused(run_cli("info", str(scene), "--set", "sheet.W=12"), "mesh's own radius")


def test_an_unreadable_mesh_is_one_line(tmp_path):
    (tmp_path / "bad.vtu").write_text("not a mesh\n")
    scene = scene_file(tmp_path, '[sheet]\nmesh = "bad.vtu"\n[physics]\nR = 100\nkappa = 0.1\nK = 0.1\n')
    r = run_cli("run", str(scene), "-o", str(tmp_path / "o.h5"))
    refused(r, "cannot read")
    assert r.stderr.count("\n") == 1 and r.stdout == ""


# ----------------------------------------------------------------------------- 9: memory
def test_info_counts_vertices_analytically():
    from petsheet.model.sheet import count_lattice_vertices, lattice_vertices

    for W, a in [(0.5, 0.5), (1.0, 1.0), (7.3, 1.0), (12.0, 0.7), (40.0, 1.0), (25.0, 2.0 / 3.0)]:
        assert count_lattice_vertices(W, a) == len(lattice_vertices(W, a)[1])
    r = run_cli("info", "runs/winkler_w100.toml", "--set", "sheet.W=2000", "--set", "physics.R=20000",
                timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"vertices: {count_lattice_vertices(2000.0)}" in r.stdout and "memory: about" in r.stdout


def test_memory_guard_refuses_before_allocating(tmp_path):
    out = tmp_path / "big.h5"
    r = run_cli("run", str(scene_file(tmp_path)), "--set", "sheet.W=20000", "--set", "physics.W_over_R=0.1",
                "-o", str(out), timeout=60)
    refused(r, "--force")
    assert sorted(os.listdir(tmp_path)) == ["w.toml"]


def test_memory_guard_force_warns_and_goes_on(monkeypatch):
    from petsheet import app
    from petsheet.errors import PetsheetError
    from conftest import scene_from

    s = scene_from(WINKLER)
    monkeypatch.setattr(app, "available_memory", lambda: 1024)
    with pytest.raises(PetsheetError, match="--force"):
        app.check_memory(s, "bqnls", 1)
    app.check_memory(s, "bqnls", 1, force=True)  # a warning, no error
    # More history, more memory; Nelder-Mead grows with N^2.
    n = app.vertex_count(s)
    assert app.solver_bytes_per_vertex("blmvm", 10, n) > app.solver_bytes_per_vertex("blmvm", 5, n)
    assert app.solver_bytes_per_vertex("nm", 10, 10 * n) > 5 * app.solver_bytes_per_vertex("nm", 10, n)


def test_memory_guard_counts_the_newton_factor(monkeypatch):
    # A hybrid's Newton stage factors the Hessian (~32 kB per vertex, measured): the guard
    # must refuse before the quasi-Newton stage has run, not let the factor fail after it.
    from petsheet import app
    from petsheet.errors import PetsheetError
    from conftest import scene_from

    s = scene_from(WINKLER)
    n = app.vertex_count(s)
    bqnls = app.memory_estimate(s, "bqnls", 1)
    monkeypatch.setattr(app, "available_memory", lambda: int(bqnls * 1.01))
    app.check_memory(s, "bqnls", 1)
    h = scene_from(WINKLER.replace("[solver]", '[solver]\ntype = "hybrid"'))
    assert app.memory_estimate(h, "bqnls", 1) >= 30e3 * n
    with pytest.raises(PetsheetError, match="--force"):
        app.check_memory(h, "bqnls", 1)


# ----------------------------------------------------------------------------- 11, 12, 16: analyze
def test_analyze_a_flat_result(tmp_path):
    flat = WINKLER.replace("W_over_R = 0.1", "R = inf").replace("chi_inv = 10", "K = 0.01").replace(
        "epsilon = 1e-4", "kappa = 0.01")
    res = solved(tmp_path, "flat.h5", flat)
    r = run_cli("analyze", str(res))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "converged" in r.stdout
    with h5py.File(res) as f:
        assert "analysis" in f


def test_analyze_a_read_only_result_prints_and_explains(tmp_path):
    res = solved(tmp_path)
    os.chmod(res, 0o444)
    before = digest(res)
    r = run_cli("analyze", str(res), "--json")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert json.loads(r.stdout)["status"] == "converged"
    assert "/analysis was not stored" in r.stderr and "read-only" in r.stderr
    assert digest(res) == before
    assert sorted(os.listdir(tmp_path)) == ["r.h5", "r.xdmf", "w.toml"]


def test_analysis_table_shows_a_stopped_status(tmp_path):
    res = solved(tmp_path, "r.h5", WINKLER, "-tao_max_it", "3")
    r = run_cli("analyze", str(res))
    assert r.returncode == 0, r.stderr
    assert "stopped" in r.stdout and "provisional" in r.stdout


def test_plots_naming_a_file_is_refused(tmp_path):
    res = solved(tmp_path)
    (tmp_path / "figs").write_text("mine\n")
    refused(run_cli("analyze", str(res), "--plots", str(tmp_path / "figs")), "not a directory")
    assert (tmp_path / "figs").read_text() == "mine\n"


def test_missing_options_file_is_one_line(tmp_path):
    refused(run_cli("--set", "sheet.W=5", "-o", str(tmp_path / "o.h5"), "-options_file",
                    str(tmp_path / "nonexistent")), "-options_file")


# ----------------------------------------------------------------------------- 14: SIGHUP
def test_sighup_is_treated_like_sigterm(tmp_path):
    out = tmp_path / "s.h5"
    cmd = [sys.executable, "-m", "petsheet", "-o", str(out), "--set", "solver.gatol=1e-12",
           "--set", "output.checkpoint_every=50"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    wait_for(out, p)  # the first checkpoint has been written: the solve is running
    p.send_signal(signal.SIGHUP)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + signal.SIGHUP, err[-2000:]
    assert "SIGHUP received at iteration" in err
    with h5py.File(out) as f:
        assert f.attrs["status"] == "interrupted" and f.attrs["reason"] == "INTERRUPTED_SIGHUP"


# ----------------------------------------------------------------------------- 15, 16: restarts
def test_restart_checks_the_lattice_spacing(tmp_path):
    text = WINKLER.replace("W_over_R = 0.1", "R = 200")
    res = solved(tmp_path, "a1.h5", text.replace("W = 8", "W = 6"))
    # a = 2 and W = 12: the same vertex count, another sheet.
    other = scene_file(tmp_path, text.replace("W = 8", "W = 12\na = 2.0"), "a2.toml")
    refused(run_cli("run", str(other), "--restart", str(res), "-o", str(tmp_path / "x.h5")), "lattice spacing")


@pytest.mark.parametrize("damage, needle", [
    ("q2", "state/q has shape"), ("parameters", "missing /parameters"), ("schema", "not an integer")])
def test_restart_from_a_damaged_file_is_one_line(tmp_path, damage, needle):
    res = solved(tmp_path)
    with h5py.File(res, "a") as f:
        if damage == "q2":
            q = f["state/q"][...]
            del f["state/q"]
            f["state/q"] = q[:, :2]
        elif damage == "parameters":
            del f["parameters"]
        else:
            f.attrs["schema_version"] = "one"
    refused(run_cli("run", str(tmp_path / "w.toml"), "--restart", str(res), "-o", str(tmp_path / "x.h5")),
            needle)


def test_delta_beyond_the_sphere_is_refused(tmp_path):
    refused(run_cli("info", str(scene_file(tmp_path, STAMP.replace("delta = 0.05", "delta = 150")))), "< R")
