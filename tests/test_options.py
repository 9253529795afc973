"""The options manager: a scene's PETSc options live through the whole solve, the
command line wins, nothing is left behind, and options nobody read are reported.

Each check reads what PETSc itself reports (``-tao_view``, the TAO's tolerances, the
options database), never petsheet's own record of what it set.
"""
import re

import pytest
from petsc4py import PETSc

from conftest import solve
from petsheet.solve.minimizer import QUASI_NEWTON
from petsheet.solve.options import OptionsManager, option_used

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


def test_scene_options_are_in_force_during_the_solve_and_removed_after(capfd):
    before = snapshot()
    solve(scene(extra='options = { tao_view = "", tao_converged_reason = "" }'))
    out = capfd.readouterr().out
    # Both are read only at the end of TaoSolve, long after setFromOptions.
    assert "Tao Object" in out or "TAO Object" in out
    assert re.search(r"TAO +solve (converged|did not converge)", out), out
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
