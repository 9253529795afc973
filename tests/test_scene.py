"""Scenes: both parameter forms, validation that names the key, CLI exit status 2."""
import math

import pytest

from conftest import run_cli
from petsheet.errors import PetsheetError
from petsheet.model.scene import default_scene_text, parse_scene


def test_groups_round_trip():
    s = parse_scene("[sheet]\nW = 100\n[physics]\nW_over_R = 0.1\nepsilon = 2e-6\nchi_inv = 78\n")
    assert s.R == pytest.approx(1000.0)
    assert s.epsilon == pytest.approx(2e-6, rel=1e-12)
    assert 1 / s.chi == pytest.approx(78.0, rel=1e-12)
    # The moduli of the paper: Y = 2k/sqrt3, B = sqrt3 kappa/2, K_sub = 2K/(sqrt3 a^2).
    assert s.Y == pytest.approx(2 / math.sqrt(3))
    assert s.B == pytest.approx(math.sqrt(3) / 2 * s.kappa)
    assert s.K_sub == pytest.approx(2 * s.K / math.sqrt(3))
    # The lattice form of the same scene gives the same groups.
    t = parse_scene(f"[sheet]\nW = 100\n[physics]\nR = 1000\nkappa = {s.kappa!r}\nK = {s.K!r}\n")
    assert t.groups() == pytest.approx(s.groups())
    # And the resolved TOML reloads to the same scene.
    u = parse_scene(s.to_toml())
    assert u.groups() == pytest.approx(s.groups())


def test_paper_parameters():
    # Paper, W = 300a, R = 3000a: kappa/(k a^2) = 6e-5 is epsilon = 5e-8.  (Its other quoted
    # ends, 0.13 -> 1.67e-4 and K/k -> chi, differ from its own definitions by ~1.5 and 2/sqrt3.)
    s = parse_scene("[sheet]\nW = 300\n[physics]\nR = 3000\nkappa = 6e-5\nK = 5e-5\n")
    assert s.epsilon == pytest.approx(5e-8, rel=1e-12)
    assert s.chi == pytest.approx(1 / 450, rel=1e-12)  # Y/(K_sub R^2) = k/(K R^2) with a = 1


def test_default_scene_is_valid():
    s = parse_scene(default_scene_text())
    assert s.terms == ["strain", "bend", "substrate"] and s.confinement == "none"


def test_flat_accepts_inf():
    s = parse_scene('confinement = "stamp"\n[physics]\nR = inf\nkappa = 0.1\ndelta = 0.5\n')
    assert s.flat and math.isnan(s.wavelength)


@pytest.mark.parametrize("text, needle", [
    ("[physics]\nkapa = 1\n", "physics.kapa' (did you mean 'physics.kappa'"),
    ("wrinkle = 1\n", "unknown key 'wrinkle'"),
    ("[physics]\nkappa = -1\n", "physics.kappa"),
    ("[physics]\nK = -0.1\n", "physics.K"),
    ("[physics]\nk = 0\n", "physics.k"),
    ("[physics]\nepsilon = 0\nR = 100\n", "physics.epsilon"),
    ('confinement = "stamp"\n[physics]\ndelta = 0\n', "physics.delta"),
    ('confinement = "stamp"\n[physics]\ndelta = -1\n', "physics.delta"),
    ('confinement = "stamp"\n', "physics.delta"),
    ("[sheet]\nW = 50\n[physics]\nR = 50\n", "physics.R"),
    ("[sheet]\nW = 50\n[physics]\nR = 20\n", "must be > W"),
    ("[physics]\nW_over_R = 1.5\n", "physics.W_over_R"),
    ("[sheet]\nW = 5\na = 6\n", "sheet.a"),
    ("[sheet]\nW = 'big'\n", "sheet.W"),
    ("terms = ['strain', 'bending']\n", "did you mean 'bend'"),
    ('confinement = "glue"\n', "confinement"),
    ("[physics]\nkappa = 1\nepsilon = 1e-4\n", "one form only"),
    ("[solver]\nmax_it = 0\n", "solver.max_it"),
    ("[solver]\nrefactor_every = 0\n", "solver.refactor_every"),
    ("[solver]\nnewton_max_it = -1\n", "solver.newton_max_it"),
    ("[solver]\nhistroy = 5\n", "did you mean 'solver.history'"),
    ("[sheet\nW = 3\n", "malformed TOML"),
])
def test_validation_names_the_key(text, needle):
    with pytest.raises(PetsheetError) as exc:
        parse_scene(text)
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg


@pytest.mark.parametrize("sets, expected", [
    ([], "lbfgs"),  # fewer passes per iteration than BQNLS, its iteration counts (docs/notes/performance.md)
    (["solver.gatol=1e-9"], "lbfgs"),
    (["confinement='stamp'", "physics.delta=0.5"], "bqnls"),  # bounds: the L-BFGS takes none
    (["solver.paper_gtol=5e-7"], "hybrid"),  # the paper's rule: the measured winner (docs/notes/newton.md)
    (["solver.paper_gtol=5e-7", "solver.type='bqnls'"], "bqnls"),  # a type given is kept
    (["solver.type='newton'"], "newton"),
])
def test_auto_solver_type(sets, expected):
    text = default_scene_text()
    assert 'type = "auto"' in text  # the default scene leaves the type to 'auto'
    assert parse_scene(text, sets).solver.type == expected


def test_set_overrides():
    s = parse_scene(default_scene_text(), ["sheet.W=12", "physics.chi_inv=20", "solver.type='blmvm'"])
    assert s.W == 12 and s.chi == pytest.approx(0.05) and s.solver.type == "blmvm"


@pytest.mark.parametrize("content, needle", [
    ("[physics]\nkapa = 1\n", "did you mean"),
    ("[physics]\nkappa = -2\n", "physics.kappa"),
    ('confinement = "stamp"\n[physics]\nR = 100\ndelta = 0\n', "physics.delta"),
    ("[sheet]\nW = 40\n[physics]\nR = 30\n", "physics.R"),
    ("[[[\n", "malformed TOML"),
])
def test_cli_bad_scene_exits_2(tmp_path, content, needle):
    p = tmp_path / "bad.toml"
    p.write_text(content)
    r = run_cli("run", str(p), timeout=120)
    assert r.returncode == 2
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_missing_scene_and_bad_set(tmp_path):
    r = run_cli("run", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "cannot read scene" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("info", "--set", "physics.kappa=-1")
    assert r.returncode == 2 and "physics.kappa" in r.stderr


def test_cli_info_reports_predictions():
    r = run_cli("info", "runs/winkler_paper.toml")
    assert r.returncode == 0, r.stderr
    assert "vertices: 326467" in r.stdout
    assert "lambda" in r.stdout and "epsilon" in r.stdout and "chi" in r.stdout
    r = run_cli("info", "--set", "physics.epsilon=1e-8", "--set", "physics.chi_inv=78")
    assert "cannot resolve the predicted wavelength" in r.stdout


def test_cli_unwritable_output_reported_before_solving(tmp_path):
    r = run_cli("run", "-o", str(tmp_path / "no" / "such" / "dir.h5"))
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert "it       0" not in r.stderr  # no solving started


def test_lmvm_scaling_by_tolerance():
    from petsheet.solve.minimizer import lmvm_scale_type

    assert lmvm_scale_type(parse_scene("[solver]\ngatol = 1e-6\n").solver) == "diagonal"
    assert lmvm_scale_type(parse_scene("[solver]\ngatol = 1e-9\n").solver) == "scalar"
    assert lmvm_scale_type(parse_scene("[solver]\ngatol = 1e-9\nscale_type = 'diagonal'\n").solver) == "diagonal"


def test_scene_solver_settings_do_not_leak_between_solves():
    # Two solves in one process: the second must use its own tolerance, not the first's.
    from conftest import solve

    text = "[sheet]\nW = 6\n[physics]\nR = 60\nkappa = 0.1\nK = 0.1\n[solver]\ngatol = {g}\n"
    r1, *_ = solve(text.format(g=1e-3))
    r2, *_ = solve(text.format(g=1e-9))
    assert r1.gnorm <= 1e-3 and r2.gnorm <= 1e-9 < r1.gnorm
    from petsc4py import PETSc

    assert not PETSc.Options().hasName("tao_gatol")


def test_key_table_is_the_schema():
    # Every row of `petsheet keys` is a key the validator accepts with its default, and the
    # defaults are what a scene without the key gets.
    from petsheet.model.scene import SCHEMA, SolverSettings, key_table

    rows = key_table()
    assert len({r["key"] for r in rows}) == len(rows)
    for r in rows:
        assert r["type"] and r["allowed"] and r["meaning"] and "\n" not in r["meaning"]
    names = {r["key"] for r in rows}
    assert {"sheet.W", "physics.delta", "solver.gatol", "output.path", "confinement"} <= names
    s = parse_scene("")
    for key, row in SCHEMA["solver"].items():
        if key != "type":  # 'auto' resolves to a TAO type
            assert getattr(s.solver, key) == row.default == getattr(SolverSettings(), key), key
    assert (s.a, s.k, s.kappa, s.K, s.R, s.output) == tuple(
        SCHEMA[sec][k].default for sec, k in (("sheet", "a"), ("physics", "k"), ("physics", "kappa"),
                                              ("physics", "K"), ("physics", "R"), ("output", "path")))


@pytest.mark.parametrize("key, bad", [
    ("sheet.perturbation", "-0.5"), ("sheet.seed", "-1"), ("physics.chi_inv", "0"), ("physics.K_w", "-1"),
    ("solver.gatol", "inf"), ("solver.history", "-1"), ("solver.scale_type", "'fast'"),
    ("solver.pc_matrix", "'ilu'"), ("output.checkpoint_every", "-1"), ("output.checkpoint_minutes", "-2.0"),
    ("solver.near_null", "1"), ("kernel", "'fortran'"),
])
def test_every_range_in_the_table_is_enforced(key, bad):
    # The generated validator: a value outside a row's range, choices or type is one line naming the key.
    with pytest.raises(PetsheetError) as exc:
        parse_scene(default_scene_text(), [f"{key}={bad}"])
    msg = str(exc.value)
    assert f"'{key}'" in msg and "\n" not in msg


def test_keys_command_lists_every_key():
    from petsheet.model.scene import key_table

    r = run_cli("keys", timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 1 + len(key_table())
    for row, line in zip(key_table(), lines[1:]):
        assert line.split()[0] == row["key"] and row["meaning"] in line
