"""The options manager: a scene's PETSc options live through the whole solve, the
command line wins, nothing is left behind, and options nobody read are reported.

Each check reads what PETSc itself reports (``-tao_view``, the TAO's tolerances, the
options database), never petsheet's own record of what it set.
"""
import re

import pytest
from petsc4py import PETSc

from conftest import minimizer, solve
from petsheet.solve.minimizer import QUASI_NEWTON
from petsheet.solve.options import HYBRID_PREFIXES, SHEET_PREFIX, OptionsManager, option_used

SCENE = """
[sheet]
W = 6.0
perturbation = 0.01
[physics]
R = 40.0
epsilon = 1e-3
chi_inv = 10
[solver]
type = "{ttype}"
history = {history}
gatol = 1e-5
max_it = 40
{extra}
"""


def scene(ttype="bqnls", history=10, extra=""):
    return SCENE.format(ttype=ttype, history=history, extra=extra)


def snapshot():
    return dict(PETSc.Options().getAll())


@pytest.mark.parametrize("ttype", QUASI_NEWTON)
def test_the_lmvm_history_reaches_every_quasi_newton_family(ttype, capfd):
    # The scene's history (3, not PETSc's default 5) is what TAO's own view reports.
    res, *_ = solve(scene(ttype, 3, 'options = { tao_view = "" }'))
    out = capfd.readouterr().out
    assert "Tao Object" in out  # the view ran: a scene's viewer option survives until the solve ends
    assert res.unused_options == []
    if ttype == "python":  # petsheet's L-BFGS says its history in its view
        assert "petsheet L-BFGS: history 3," in out
        return
    if ttype == "lmvm":
        # Its view does not show the matrix (PETSc 3.18): the history must change the iterates.
        res10, *_ = solve(scene(ttype, 10))
        assert abs(res10.energy - res.energy) > 1e-12 * abs(res.energy)
        return
    storage = re.findall(r"Max\. storage: (\d+)", out)
    assert set(storage) - {"1"} == {"3"}, storage  # "1": the J0 of the inner diagonal LMVM


@pytest.mark.parametrize("ttype, expected", [("lbfgs", 7), ("bqnls", 10)])
def test_the_default_history_is_the_measured_one_of_each_family(ttype, expected, capfd):
    # history = 0 (the default): 7 pairs for petsheet's L-BFGS, 10 for PETSc's LMVM (stamps:
    # 7 took 7 % more BQNLS iterations); read from TAO's own view, not from petsheet's table.
    solve(scene(ttype, 0, 'options = { tao_view = "" }'))
    out = capfd.readouterr().out
    if ttype == "lbfgs":
        assert f"petsheet L-BFGS: history {expected}," in out
    else:
        assert set(re.findall(r"Max\. storage: (\d+)", out)) - {"1"} == {str(expected)}, out


def test_scene_options_are_in_force_during_the_solve_and_removed_after(capfd):
    before = snapshot()
    solve(scene(extra='options = { tao_view = "", tao_converged_reason = "" }'))
    out = capfd.readouterr().out
    # Both are read only at the end of TaoSolve, long after setFromOptions.
    assert "Tao Object" in out or "TAO Object" in out
    assert re.search(r"TAO +sheet_ solve (converged|did not converge)", out), out  # under its prefix
    assert snapshot() == before


def test_the_command_line_wins_and_is_left_as_it_was():
    opts = PETSc.Options()
    opts.setValue("tao_gatol", "3e-3")
    opts.setValue("tao_bqnls_mat_lmvm_hist_size", "4")
    try:
        before = snapshot()
        res, *_ = solve(scene(history=7))
        assert snapshot() == before  # the command line's values, nothing of the scene
    finally:
        opts.delValue("tao_gatol")
        opts.delValue("tao_bqnls_mat_lmvm_hist_size")
    # gatol 3e-3 stops this sheet long before the scene's 1e-5 would.
    assert res.gnorm < 3e-3 and res.gnorm > 1e-5 and res.reason == "CONVERGED_GATOL"


def test_options_no_solver_read_are_reported(caplog):
    res, *_ = solve(scene(extra="options = { tao_bogus_tolerance = 3, tao_bncg_type = \"hs\" }"))
    # bncg's options mean nothing to bqnls: both are reported, nothing else.
    assert res.unused_options == ["tao_bncg_type", "tao_bogus_tolerance"]
    assert any("no solver read" in r.getMessage() and "-tao_bogus_tolerance" in r.getMessage()
               for r in caplog.records)


@pytest.mark.parametrize("ttype", ["bncg", "newton", "hybrid", "blmvm", "lbfgs", "bqnls"])
def test_petsheet_sets_no_option_its_solver_ignores(ttype):
    # A default under a prefix no object reads would be silently lost (the BQNK history was).
    res, *_ = solve(scene(ttype, extra="switch_gatol = 1e-3" if ttype == "hybrid" else ""))
    assert res.unused_options == []


def test_manager_restores_previous_values_and_tracks_use():
    opts = PETSc.Options()
    opts.setValue("ps_test_forced", "old")
    try:
        m = OptionsManager({"ps_test_forced": "new", "ps_test_read": 2, "ps_test_unread": True},
                           forced=("ps_test_forced",))
        with m.inserted():
            inside = snapshot()  # getAll marks nothing as read
            with m.inserted():  # nested: a no-op, still in force
                assert opts.getInt("ps_test_read") == 2
            assert snapshot() == inside
        assert {k: inside[k] for k in ("ps_test_forced", "ps_test_read", "ps_test_unread")} == \
            {"ps_test_forced": "new", "ps_test_read": "2", "ps_test_unread": "true"}
        after = snapshot()
        assert after.get("ps_test_forced") == "old" and "ps_test_read" not in after and "ps_test_unread" not in after
        if option_used("ps_test_read") is not None or hasattr(opts, "used"):
            assert "ps_test_unread" in m.unused() and "ps_test_read" not in m.unused()
    finally:
        opts.delValue("ps_test_forced")


@pytest.fixture
def command_line():
    """Set options as a command line would; they are removed after the test."""
    opts, keys = PETSc.Options(), []

    def put(**given):
        for key, value in given.items():
            opts.setValue(key, value)
            keys.append(key)
        return snapshot()

    yield put
    for key in keys:
        opts.delValue(key)


def _lmvm_matrix_prefix(tao):
    """The options prefix of a BQNK-family TAO's LMVM matrix, read from the matrix itself."""
    import ctypes

    from petsheet.energy.hessian import libpetsc

    lib = libpetsc()
    lib.TaoGetLMVMMatrix.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
    lib.PetscObjectGetOptionsPrefix.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_char_p)]
    mat, prefix = ctypes.c_void_p(), ctypes.c_char_p()
    assert lib.TaoGetLMVMMatrix(tao.handle, ctypes.byref(mat)) == 0
    assert lib.PetscObjectGetOptionsPrefix(mat, ctypes.byref(prefix)) == 0
    return prefix.value.decode()


@pytest.mark.parametrize("spelling", ["", SHEET_PREFIX], ids=["plain", "prefixed"])
def test_the_sheets_tao_takes_the_command_line_under_its_prefix(command_line, spelling, capfd):
    """-tao_type, the tolerances, petsheet's L-BFGS history and -tao_view, plain or under ``sheet_``,
    read back from the TAO (its type, tolerances, python context) and from its own view."""
    before = command_line(**{spelling + k: v for k, v in {
        "tao_type": "python", "tao_gatol": "3e-3", "tao_max_it": "17", "tao_lbfgs_mat_lmvm_hist_size": "4",
        "tao_view": ""}.items()})
    m, P = minimizer(scene())  # the scene asks for bqnls, history 10, gatol 1e-5, max_it 40
    tao = m.tao
    assert tao.getOptionsPrefix() == SHEET_PREFIX and len(m.stages) == 1
    assert tao.getType() == "python" and tao.getPythonContext().m == 4
    gatol, grtol, gttol = tao.getTolerances()
    assert gatol == 3e-3 and tao.getMaximumIterations() == 17
    res = m.solve(P.initial_state())
    out = capfd.readouterr().out
    assert "Tao Object: (sheet_)" in out and "petsheet L-BFGS: history 4," in out  # read at the solve's end
    assert res.unused_options == [] and res.reason == "CONVERGED_GATOL"
    assert snapshot() == before  # the command line as it was, the prefixed copies gone
    if spelling == "" and option_used("tao_gatol") is not None:
        # read through their prefixed copies: PETSc's -options_left does not call them unused
        assert all(option_used(k) for k in ("tao_type", "tao_gatol", "tao_lbfgs_mat_lmvm_hist_size", "tao_view"))
    m.destroy()


def test_the_lmvm_matrix_takes_its_history_under_the_prefix(command_line, capfd):
    command_line(tao_bqnls_mat_lmvm_hist_size="4", tao_view="")
    m, P = minimizer(scene(history=7))
    assert _lmvm_matrix_prefix(m.tao) == SHEET_PREFIX + "tao_bqnls_"
    m.solve(P.initial_state())
    out = capfd.readouterr().out
    view = out[out.index("Mat Object: (sheet_tao_bqnls_)"):]  # the matrix's own view
    assert re.search(r"Max\. storage: (\d+)", view).group(1) == "4"  # the command line's, not the scene's 7
    m.destroy()


@pytest.mark.parametrize("given, expected", [
    ({}, 9),  # the scene's solver.options
    ({"tao_max_it": "5"}, 5),  # the command line wins over the scene
    ({"tao_max_it": "5", "sheet_tao_max_it": "3"}, 3),  # and its prefixed spelling over its plain one
])
def test_the_most_specific_spelling_wins(command_line, given, expected):
    before = command_line(**given)
    m, _ = minimizer(scene(extra="options = { tao_max_it = 9 }"))
    assert m.tao.getMaximumIterations() == expected
    assert snapshot() == before
    m.destroy()


def test_each_hybrid_stage_reads_under_its_own_prefix(command_line):
    """An option under one stage's prefix reaches that stage alone; a plain one reaches both."""
    before = command_line(sheet_newton_tao_max_it="7", tao_max_funcs="12345", tao_bnk_ksp_max_it="50")
    m, _ = minimizer(scene("hybrid", history=7, extra='switch_gatol = 1e-3\nscale_type = "scalar"'))
    qn, newton = m.stages
    assert (qn.getOptionsPrefix(), newton.getOptionsPrefix()) == HYBRID_PREFIXES
    assert qn.getType() == "python" and newton.getType() == "bntr"  # petsheet's L-BFGS: no bounds here
    # the scene's history and scaling (not the L-BFGS's own defaults, 10 and diagonal)
    assert (qn.getPythonContext().m, qn.getPythonContext().scale) == (7, "scalar")
    assert newton.getMaximumIterations() == 7 and qn.getMaximumIterations() == 40
    assert qn.getMaximumFunctionEvaluations() == newton.getMaximumFunctionEvaluations() == 12345
    ksp = newton.getKSP()
    assert ksp.getOptionsPrefix() == "sheet_newton_tao_bnk_" and ksp.getTolerances()[3] == 50
    assert snapshot() == before
    m.destroy()


@pytest.mark.parametrize("given, qn_cap, newton_cap", [
    ({"sheet_tao_max_it": "11"}, 11, 11),  # sheet_ names the sheet's solver, hybrid or not
    ({"sheet_tao_max_it": "11", "tao_max_it": "13"}, 11, 11),  # over the plain spelling
    ({"sheet_tao_max_it": "11", "sheet_newton_tao_max_it": "7"}, 11, 7),  # under a stage's own
])
def test_a_hybrid_stage_takes_the_sheets_prefix_below_its_own(command_line, given, qn_cap, newton_cap):
    before = command_line(**given)
    m, _ = minimizer(scene("hybrid", extra="switch_gatol = 1e-3"))
    qn, newton = m.stages
    assert (qn.getMaximumIterations(), newton.getMaximumIterations()) == (qn_cap, newton_cap)
    assert snapshot() == before
    if option_used("sheet_tao_max_it") is not None:  # read through the stages' copies: not left unused
        assert option_used("sheet_tao_max_it")
    m.destroy()


def test_the_hybrid_newton_stage_keeps_its_krylov_cap():
    """Without the command line, the Newton stage takes petsheet's 300 Krylov iterations per step."""
    from petsheet.solve.minimizer import HYBRID_NEWTON_OPTIONS

    m, _ = minimizer(scene("hybrid", extra="switch_gatol = 1e-3"))
    assert m.stages[1].getKSP().getTolerances()[3] == HYBRID_NEWTON_OPTIONS["tao_bnk_ksp_max_it"]
    m.destroy()


@pytest.mark.parametrize("paper_gtol, qn_gatol, stages", [
    (0.0, 1e-5, 1),  # gatol 1e-5 is the stop: no Newton stage, the quasi-Newton stage stops there
    (5e-7, 1e-6, 2),  # the paper's rule is the stop: the scene's gatol does not move the switch
])
def test_the_hybrid_switch_under_the_papers_rule(paper_gtol, qn_gatol, stages):
    """The quasi-Newton stage stops at switch_gatol (1e-6) under the paper's rule, whatever the
    scene's gatol (1e-5 here; TAO's gatol is then off, the rule is the stop)."""
    m, _ = minimizer(scene("hybrid", extra=f"switch_gatol = 1e-6\npaper_gtol = {paper_gtol}"))
    assert len(m.stages) == stages
    assert m.stages[0].getTolerances()[0] == pytest.approx(qn_gatol, rel=1e-12)  # k = a = 1
    if stages == 2:
        assert m.stages[1].getTolerances()[0] == 0.0
    m.destroy()


def _lmvm_solves_per_iteration(text):
    """LMVM applications (MatSolve) per iteration of a BQNLS solve of ``text``."""
    from petsheet.profiling import event_totals

    PETSc.Log.begin()
    before, _ = event_totals("MatSolve")  # over every log stage (the solve runs in petsheet's own)
    res, *_ = solve(text)
    return (event_totals("MatSolve")[0] - before) / res.iterations


def test_the_active_set_estimate_is_off():
    # The Bertsekas estimate applies the LMVM matrix a second time per iteration, and it did
    # not pay in iterations on stamps (benchmarks/run.py, to_gatol): petsheet switches it off,
    # with bounds or without, so BQNLS makes one MatSolve per iteration (the first, a scaled
    # gradient step, none), two with the estimate put back.
    stamp = scene("bqnls").replace("[sheet]", 'confinement = "stamp"\nterms = ["strain", "bend"]\n[sheet]')
    stamp = stamp.replace("chi_inv = 10", "delta = 0.1\nkappa = 0.01").replace("epsilon = 1e-3\n", "")
    for text in (scene("bqnls"), stamp):
        assert 0.9 < _lmvm_solves_per_iteration(text) <= 1.0
        on = _lmvm_solves_per_iteration(text.replace("max_it = 40", 'max_it = 40\noptions = { tao_bnk_as_type = "bertsekas" }'))
        assert 1.8 < on <= 2.0
