"""The campaign's CSV tables (runs/campaign/common.Table): rows are never lost between
scripts that run at once."""
import math
import os
import subprocess
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "runs", "campaign"))
import common  # noqa: E402


def test_two_scripts_keep_each_others_rows(tmp_path):
    # A sweep and an import, each holding the table it read at its start: the second one's
    # write must not bring back its stale copy of a row the first changed, nor drop a row
    # the first added (the loss that once reverted the paper point's row).
    path = str(tmp_path / "t.csv")
    cols, key = ["study", "eps", "wall_s"], ["study", "eps"]
    common.Table(path, cols, key).put({"study": "paper", "eps": 1.0, "wall_s": 10})
    sweep = common.Table(path, cols, key)  # read now, written much later
    importer = common.Table(path, cols, key)
    importer.put({"study": "paper", "eps": 1.0, "wall_s": 4746})  # a corrected row
    sweep.put({"study": "series", "eps": 2.0, "wall_s": 362})  # the sweep's next point
    rows = {(r["study"], r["eps"]): r["wall_s"] for r in common.Table(path, cols, key).rows}
    assert rows == {("paper", "1"): "4746", ("series", "2"): "362"}, rows
    assert common.Table(path, cols, key).find(study="series", eps=2.0)["wall_s"] == "362"


def test_a_point_that_later_meets_the_rule_replaces_its_capped_row(tmp_path):
    # A provisional (or capped) row is "paper-not-reached"; the finished point is "paper":
    # the same point, one row.  Another rule (gatol) is another row.
    path = str(tmp_path / "t.csv")
    cols, key = ["t", "delta", "gtol_rule", "U"], ["t", "delta", "gtol_rule"]
    tab = common.Table(path, cols, key)
    tab.put({"t": 0.3, "delta": 3.18, "gtol_rule": "paper-not-reached", "U": 1.0})
    tab.put({"t": 0.3, "delta": 3.18, "gtol_rule": "gatol1e-06", "U": 3.0})
    tab.put({"t": 0.3, "delta": 3.18, "gtol_rule": "paper", "U": 2.0})
    rows = sorted((r["gtol_rule"], r["U"]) for r in common.Table(path, cols, key).rows)
    assert rows == [("gatol1e-06", "3"), ("paper", "2")], rows
    annuli = common.Table(str(tmp_path / "a.csv"), cols + ["r"], key + ["r"])
    annuli.replace([{"t": 0.3, "delta": 3.18, "gtol_rule": "paper-not-reached", "r": r} for r in (1, 2)], by=key)
    annuli.replace([{"t": 0.3, "delta": 3.18, "gtol_rule": "paper", "r": r} for r in (1, 2)], by=key)
    assert [r["gtol_rule"] for r in annuli.rows] == ["paper", "paper"]


def test_a_kept_state_restarts_the_solve_it_was_kept_from(tmp_path, monkeypatch):
    # out/ does not outlive a machine: a series continues on the next one from the state
    # kept in the repository.  The restored file must be what the restart reader accepts,
    # hold the state to float32 rounding of its offsets (1e-6 a here), and be found only
    # for the file it was kept from.
    import h5py
    import numpy as np

    from conftest import BARE, solve
    from petsheet.io.reader import read_state

    out = tmp_path / "out" / "campaign"
    monkeypatch.setattr(common, "OUT", str(out))
    monkeypatch.setattr(common, "STATES", str(tmp_path / "states"))
    (out / "fig2" / "chain").mkdir(parents=True)
    _, prob, q, path = solve(BARE.format(W=8), out / "fig2" / "chain", write=True, name="eps_1.h5")
    with h5py.File(path, "r") as f:
        q_file, X = f["state/q"][...], f["sheet/reference_positions"][...]
        R, a = (float(f["parameters"].attrs[k]) for k in ("R", "a"))
    kept = common.stash(path)
    assert common.restore(path) is None  # the file is here: nothing is written over it
    os.rename(path, path + ".gone")
    other = str(out / "fig2" / "chain" / "eps_2.h5")
    assert common.restore(other) is None and not os.path.exists(other)  # kept from another file
    assert common.restore(path) == "converged" and common.is_stashed(path)
    assert common.file_status(path) == "converged"
    q_back = read_state(path, X, R, a)
    assert np.abs(q_back - q_file).max() < 1e-6
    common.drop_stash(other)
    assert os.path.exists(kept)  # another point's finish does not drop it
    common.drop_stash(path)
    assert not os.path.exists(kept)


def test_a_chain_continues_on_the_next_machine_from_its_kept_state(tmp_path, monkeypatch):
    # The continuation chain of fig2.py across wiped machines: each run finds its finished
    # rows in the table, their files gone, and continues from the state kept in the
    # repository: a finished point's, then a checkpoint's (which resumes itself, and the
    # point after it continues from it).  Without a kept state it stops and says why.
    import shutil

    import h5py
    import pytest

    import fig2

    out = tmp_path / "out"
    for name, value in (("OUT", out), ("STATES", tmp_path / "states"), ("DOCS", tmp_path / "docs")):
        monkeypatch.setattr(common, name, str(value))
    monkeypatch.setenv("PETSHEET_NP", "1")
    eps = [2e-4, 1e-4, 5e-5, 2.5e-5, 1.25e-5]
    monkeypatch.setattr(fig2, "chains", lambda study, chi_invs=None: [(10.0, 100.0, 78.0, 1, "gatol1e-06", eps, None)])
    point = lambda e: str(out / "fig2" / "series" / "W10_chi78_seed1_gatol1e-06" / f"eps_{e:.3g}.h5")

    def run(*args):
        monkeypatch.setattr(sys, "argv", ["fig2.py", "series", *args])
        fig2.main()
        return {float(r["epsilon"]): r for r in common.Table(str(tmp_path / "docs" / "fig2.csv"), fig2.COLUMNS,
                                                             fig2.KEY).rows}

    run("--only", "2")
    shutil.rmtree(out)  # a new machine: the rows and the kept state remain
    rows = run("--only", "3")
    assert rows[5e-5]["restart_from"] == point(1e-4) and rows[5e-5]["status"] == "converged"
    # a session stopped during point 4: its checkpoint is kept (common.py stash)
    shutil.copy(point(5e-5), point(2.5e-5))
    with h5py.File(point(2.5e-5), "r+") as f:
        f.attrs["status"] = "interrupted"
    common.stash_checkpoints()
    shutil.rmtree(out)
    rows = run()
    assert rows[2.5e-5]["restart_from"] == point(2.5e-5)  # resumed itself
    assert rows[1.25e-5]["restart_from"] == point(2.5e-5)  # and the chain went on from it
    shutil.rmtree(out)
    os.remove(common._state_path(point(1.25e-5)))
    eps.append(6e-6)
    with pytest.raises(common.BadInput, match="--rerun"):
        run()


def test_the_depth_model_recovers_a_power_law_of_the_series_iterations():
    # report.depth_model: n = n0 (eps/chi)^p through the wrinkled series rows at W = 300a only.
    import report

    rows = [{"study": "series", "W": "300", "has_wrinkles": "True", "gtol_rule": "gatol1e-06",
             "chi_inv": "78", "epsilon": repr(e / 78), "eps_over_chi": str(e),
             "iterations": str(250.0 * e ** -0.6)} for e in (2e-3, 8e-4, 3e-4)]
    rows += [{"study": "series", "W": "300", "has_wrinkles": "False", "gtol_rule": "gatol1e-06",
              "chi_inv": "78", "epsilon": "8.01e-5", "eps_over_chi": "6e-3",
              "iterations": "3612"},  # unwrinkled: not a depth point
             {"study": "wconv", "W": "300", "has_wrinkles": "True", "gtol_rule": "gatol1e-06",
              "chi_inv": "78", "epsilon": "2e-5", "eps_over_chi": "1.6e-3",
              "iterations": "19558"}]  # a cold start, not a chain point
    n0, p = report.depth_model(rows)
    assert abs(p + 0.6) < 1e-12 and abs(n0 / 250.0 - 1) < 1e-12
    assert report.depth_model(rows[:1]) is None


def test_the_depth_check_prices_by_the_depth_that_predicts_a_held_out_chain():
    # report.depth_check: each chain's points predicted from the other chains' fit.  Iterations
    # that are an exact power of one depth across two chains are predicted exactly by that depth
    # (rms 0) and not by the other, whose chains sit apart: at equal eps/chi the wrinkle count
    # N = ((1 + chi)/(eps chi))^(1/4) differs by sqrt(340/78) between them.
    import report

    def rows(law):
        out = []
        for ci in (78, 340):
            for e in (2e-3 / ci, 8e-4 / ci, 3e-4 / ci):  # the same eps/chi in both chains
                N = ((1 + 1 / ci) * ci / e) ** 0.25
                out.append({"study": "series", "W": "300", "has_wrinkles": "True", "gtol_rule": "gatol1e-06",
                            "chi_inv": str(ci), "epsilon": repr(e), "eps_over_chi": repr(e * ci),
                            "iterations": repr(law(e * ci, N))})
        return out

    # N of the committed row chi^-1 = 78, eps = 1.34e-6, whose lambda_itft_over_W = 0.071705 (theory.py)
    assert abs(report.DEPTHS["N"](1.34e-6, 78) / (2 * math.pi / 0.071705) - 1) < 1e-4
    by_depth = rows(lambda x, N: 250.0 * x ** -0.75)
    _, rms = report.depth_check(by_depth)
    # a pooled fit (the held-out chain inside it) would give the wrong depth an rms of ~0.5 only
    assert rms["eps/chi"] < 1e-9 and rms["N"] > 1.2 and report.best_depth(rms) == "eps/chi"
    by_count = rows(lambda x, N: 3.0 * N ** 2)
    _, rms = report.depth_check(by_count)
    assert rms["N"] < 1e-9 and rms["eps/chi"] > 1.2 and report.best_depth(rms) == "N"
    n0, p = report.depth_model(by_count, by="N")
    assert abs(p - 2) < 1e-9 and abs(n0 / 3 - 1) < 1e-9
    # leaving a chain out is fitting the other alone, whatever the type chi^-1 is given in
    assert report.depth_model(by_count, by="N", skip_chi=340.0) == report.depth_model(by_count[:3], by="N")
    assert report.depth_check(by_depth[:3])[1] == {}  # one chain: nothing to hold out
    assert report.best_depth({}) == "eps/chi"
    blank = {"study": "series", "W": "300", "has_wrinkles": "True", "gtol_rule": "gatol1e-06",
             "chi_inv": "39", "epsilon": "", "iterations": "5"}  # a provisional row without its epsilon
    assert report.depth_model(by_depth + [blank]) == report.depth_model(by_depth)


def test_reclassify_reads_the_committed_annuli_in_their_units(tmp_path):
    # fig4.py --reclassify: half heights in units of delta, radii in units of W.  A sheet whose
    # 15 outer annuli carry a mode at a fiftieth of the slaved amplitude f = lambda sqrt(Delta)/pi
    # is unwrinkled; at the slaved amplitude the same annuli make it curvature-limited.
    import math

    import fig4

    W, R, delta, lam = 100.0, 500.0, 0.5, 35.0
    for scale, regime, L2 in ((0.02, "no wrinkles", 100.0), (1.0, "curvature-limited", 40.0)):
        table = common.Table(str(tmp_path / f"f{scale}.csv"), fig4.COLUMNS, fig4.KEY)
        annuli = common.Table(str(tmp_path / f"a{scale}.csv"), fig4.ANNULI, fig4.KEY + ["r_over_W"])
        key = {"W": W, "t": 0.2, "delta": delta, "start": "cold", "gtol_rule": "paper"}
        table.put({**key, "R": R, "lambda_curv": lam, "regime": "stale", "zones": "stale"})
        rows = []
        for j in range(25):
            r = (j + 0.5) * W / 25
            wrinkled = j >= 10
            f = scale * lam * r / (math.sqrt(6) * R) / math.pi if wrinkled else 0.0
            rows.append({**key, "r_over_W": r / W, "m": 6 if wrinkled else 0, "lambda": lam if wrinkled else "",
                         "half_height_over_delta": f / delta, "lambda_gap": 9.0,
                         "zone_contact": "curvature" if wrinkled else "core"})
        annuli.replace(rows, by=fig4.KEY)
        fig4.reclassify(common.Table(table.path, fig4.COLUMNS, fig4.KEY),
                        common.Table(annuli.path, fig4.ANNULI, fig4.KEY + ["r_over_W"]))
        row = common.Table(table.path, fig4.COLUMNS, fig4.KEY).rows[0]
        assert row["regime"] == regime and float(row["L2"]) == L2, (scale, row["regime"], row["L2"])
        taken = [float(a["excess_taken"]) for a in common.Table(annuli.path, fig4.ANNULI, fig4.KEY).rows
                 if a["excess_taken"] not in ("", "nan")]
        assert len(taken) == 15 and max(abs(e / scale**2 - 1) for e in taken) < 5e-5  # 6-digit CSV cells


def test_a_stopped_point_ends_a_campaign_script_in_one_line(capsys):
    # common.main_guarded: a point whose solve stops (SIGTERM at a session's end) ends the
    # script with one line and status 1, not a traceback; bad input with one line and status
    # 2; any other error still raises.
    def stopped():
        raise common.PointStopped("out/x.h5: exit status 1, file status interrupted (log out/x.log)")

    with pytest.raises(SystemExit) as e:
        common.main_guarded(stopped, "fig2.py")
    assert e.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fig2.py: stopped: out/x.h5") and "resume" in err

    def asked_wrong():
        raise common.BadInput("unknown study 'x'")

    with pytest.raises(SystemExit) as e:
        common.main_guarded(asked_wrong, "fig2.py")
    assert e.value.code == 2 and capsys.readouterr().err == "fig2.py: unknown study 'x'\n"

    def broken():
        raise KeyError("a bug")

    with pytest.raises(KeyError):
        common.main_guarded(broken, "fig2.py")


def test_a_point_run_in_pieces_counts_every_piece(tmp_path, monkeypatch):
    # A point stopped (SIGTERM: checkpoint) and resumed is one row: its iterations, evaluations
    # and seconds are the sums over its pieces, not the last piece's (which is all its file
    # holds), across a wiped machine too; a fresh solve of the point starts the count anew.
    # The stop is simulated by marking a finished file interrupted: it then resumes itself.
    import h5py
    import shutil

    import fig2

    out = tmp_path / "out" / "campaign"
    monkeypatch.setattr(common, "OUT", str(out))
    monkeypatch.setattr(common, "STATES", str(tmp_path / "states"))
    monkeypatch.setenv("PETSHEET_NP", "1")
    path = str(out / "fig2" / "series" / "W8_chi78" / "eps_1e-05.h5")
    text = fig2.winkler_scene(8.0, 80.0, 78.0, 1e-5, 1, 1e-6)

    def own():
        with h5py.File(path, "r") as f:
            return int(f.attrs["iterations"]), int(f.attrs["function_evaluations"]), float(f.attrs["wall_time"])

    def stop():
        with h5py.File(path, "r+") as f:
            f.attrs["status"] = "interrupted"

    cap = ["solver.max_it=5"]  # pieces 1 and 2 stop short of the minimum
    wall1 = common.solve(text, path, sets=cap)
    it1, ev1, s1 = own()
    assert common.file_counts(path)["legs"] == 1 and common.file_counts(path)["iterations"] == it1
    stop()
    wall2 = common.solve(text, path, sets=cap)  # resumes itself: a second piece
    it2, ev2, s2 = own()
    c = common.file_counts(path)
    assert it2 == 5 and c["legs"] == 2
    assert (c["iterations"], c["evaluations"]) == (it1 + it2, ev1 + ev2)
    assert math.isclose(c["solve_s"], s1 + s2)
    assert math.isclose(wall2, wall1 + common.legs(path)[1]["wall_s"], abs_tol=0.02)  # the command's, summed
    stop()
    common.stash(path)  # a session stops here; the next machine has only the repository
    shutil.rmtree(out)
    assert common.restore(path) == "interrupted"
    common.solve(text, path)
    it3, ev3, _ = own()
    c = common.file_counts(path)
    assert it3 > 0 and c["legs"] == 3 and (c["iterations"], c["evaluations"]) == (it1 + it2 + it3, ev1 + ev2 + ev3)
    three = common.legs(path)
    # a state kept before the record existed resumes with the pieces from there on only
    import numpy as np

    z = dict(np.load(common.stash(path)))
    np.savez_compressed(common._state_path(path), **{k: v for k, v in z.items() if k != "legs"})
    os.remove(path)
    assert common.restore(path) == "converged" and common.legs(path) == []
    os.remove(path)
    common._write_legs(path, three)  # a stale record: the file it counted is gone
    common.solve(text, path)  # solved again from the flat sheet
    assert common.file_counts(path)["legs"] == 1 and common.file_counts(path)["iterations"] == own()[0]


@pytest.mark.parametrize("chi_inv", [39, 78, 156, 340])
def test_a_series_runs_from_above_the_threshold_to_the_resolution_limit(chi_inv):
    # fig2.series_epsilons: from 1.6x the wrinkling threshold eps/chi = 2^-8 down to the ITFT
    # lambda = 10a, geometric, >= 6 points.  Reference: Eq. 14 by hand, lambda = 2 pi
    # (B/K_eff)^(1/4) with B = eps Y W^4/R^2, K_eff = Y (1 + chi)/(chi R^2) (Y, a = 1).
    import fig2

    W, R = 300.0, 3000.0
    chi = 1.0 / chi_inv
    eps = fig2.series_epsilons(chi_inv, W, R)
    lam = lambda e: 2 * math.pi * (e * W**4 / R**2 / ((1 + chi) / (chi * R**2))) ** 0.25
    assert len(eps) >= 6 and eps == sorted(eps, reverse=True)
    assert math.isclose(eps[0], 1.6 * chi * 2.0**-8, rel_tol=5e-3)  # 3 digits
    assert math.isclose(lam(eps[-1]), 10.0, rel_tol=2e-3)
    ratios = [b / a for a, b in zip(eps, eps[1:])]
    assert max(ratios) / min(ratios) < 1.01 and min(ratios) >= 10**-0.5 * 0.99  # geometric, <= half a decade


def test_the_extrapolation_block_prices_the_series_left_from_the_fit(monkeypatch):
    # report.extrapolation: two chains on one power of eps/chi with prefactors 250 (chi^-1 = 78) and
    # 500 (340).  By hand: the pooled fit has the slope and the geometric-mean prefactor; each
    # chain held out is predicted by the other's law (measured/predicted 0.5 and 2); the chi^-1
    # term is q = ln 2 / ln(340/78); the hours left are the pooled law summed over fig2.py's own
    # series lists at W = 300a (none has a row here) at the seconds per iteration.
    import fig2
    import report

    pre = {78: 250.0, 340: 500.0}
    rows = [{"study": "series", "W": "300", "R": "3000", "seed": "1", "has_wrinkles": "True",
             "gtol_rule": "gatol1e-06", "chi_inv": str(ci), "epsilon": repr(x / ci), "eps_over_chi": repr(x),
             "iterations": repr(pre[ci] * x ** -0.75)} for ci in pre for x in (3e-3, 7e-4, 1e-4)]
    monkeypatch.setattr(report, "cost_model", lambda rows, probes=(): ({300.0: 0.05}, {}))
    x = report.extrapolation(rows)
    n0 = math.sqrt(250.0 * 500.0)
    assert abs(x["p"] + 0.75) < 1e-9 and abs(x["n0"] / n0 - 1) < 1e-9 and (x["points"], x["chains"]) == (6, 2)
    q = math.log(2) / math.log(340 / 78)
    assert abs(x["q"] - q) < 1e-9 and abs(x["p_q"] + 0.75) < 1e-9
    assert all(abs(v - 0.5) < 1e-9 for v in x["held"][78.0]) and all(abs(v - 2) < 1e-9 for v in x["held"][340.0])
    chains = [(ci, epss) for W, R, ci, seed, rule, epss, _ in fig2.chains("series") if W == 300]
    by_hand = sum(0.05 * n0 * (e * ci) ** -0.75 for ci, epss in chains for e in epss) / 3600
    with_q = sum(0.05 * 250 * (ci / 78) ** q * (e * ci) ** -0.75 for ci, epss in chains for e in epss) / 3600
    assert abs(x["hours"] / by_hand - 1) < 1e-9 and abs(x["hours_q"] / with_q - 1) < 1e-9
    # the bound by the deep points: none deeper than DEEP takes more than the 500 (1e-4)^-0.75 measured
    assert report.DEEP == 2e-4 and abs(x["cap"] / (500.0 * 1e-4 ** -0.75) - 1) < 1e-9
    capped = sum(0.05 * (min(n0 * (e * ci) ** -0.75, x["cap"]) if e * ci < 2e-4 else n0 * (e * ci) ** -0.75)
                 for ci, epss in chains for e in epss) / 3600
    assert abs(x["hours_cap"] / capped - 1) < 1e-9 and capped < by_hand
    x39 = fig2.series_epsilons(39)[-1] * 39
    assert abs(x["n_last"] / (n0 * x39 ** -0.75) - 1) < 1e-9 and abs(x["below_deepest"] * x39 / 1e-4 - 1) < 1e-9
    line = report.extrapolation_lines(x)[0]
    assert f"n = {n0:.3g} (ε/χ)^-0.75" in line and f"**{by_hand:.1f} h**" in line and "0.50–0.50× (3 points)" in line
    assert f"The deepest point left, χ⁻¹ = 39's at ε/χ = {x39:.3g}" in line
    # the sentence follows the points left: with chi^-1 = 39's chain run, the deepest left is the
    # last of another chain, found by hand from fig2.py's lists; with every chain run, no sentence
    done = lambda ci, e: {"study": "series", "W": "300", "R": "3000", "seed": "1", "has_wrinkles": "False",
                          "gtol_rule": "gatol1e-06", "chi_inv": str(ci), "epsilon": repr(e), "iterations": "1"}
    run39 = rows + [done(39, e) for e in fig2.series_epsilons(39)]
    ci2, x2 = min(((ci, epss[-1] * ci) for ci, epss in chains if ci != 39), key=lambda c: c[1])
    y = report.extrapolation(run39)
    assert (y["chi_last"], y["x_last"]) == (ci2, x2) and f"χ⁻¹ = {ci2:g}'s at ε/χ = {x2:.3g}" in report.extrapolation_lines(y)[0]
    # and with that chain's last two run as well, the deepest left is any chain's deepest point
    # left, not the next point of the chain cut short
    cut = rows + [done(39, e) for e in fig2.series_epsilons(39)] + [done(ci2, e) for e in fig2.series_epsilons(ci2)[-2:]]
    left = [(e * ci, ci) for ci, epss in chains if ci != 39 for e in (epss[:-2] if ci == ci2 else epss)]
    x3, ci3 = min(left)
    y = report.extrapolation(cut)
    assert ci3 != ci2 and (y["chi_last"], y["x_last"]) == (ci3, x3)
    z = report.extrapolation(rows + [done(ci, e) for ci, epss in chains for e in epss])
    assert z["x_last"] is None and z["hours"] == 0 and "deepest point left" not in report.extrapolation_lines(z)[0]
    assert "The series are complete" in report.extrapolation_lines(z)[0] and "**0.0 h**" not in report.extrapolation_lines(z)[0]
    # one chain: nothing to hold out, and the block says so instead of fitting q to nothing
    assert report.extrapolation(rows[:3]) is None and report.extrapolation_lines(None)[0].startswith("—")


def test_a_stamping_point_that_ran_is_priced_at_no_less_than_it_spent():
    # report.remaining: the W = 100a plan done at 100 s a point but for one point interrupted after
    # 3,600 s: that thickness is priced at the 3,600 s (not the median's 100 s), W = 300a at the
    # median scaled as W^3 (100 s x 27 a point, 8 points a thickness).
    import fig4
    import report

    f4 = []
    for t in fig4.thicknesses(100.0):
        for d in fig4.deltas(100.0, 500.0, t, 8):
            f4.append({"W": "100", "R": "500", "t": repr(t), "delta": repr(d), "start": "cold", "gtol_rule": "paper",
                       "status": "converged", "solve_s": "100", "iterations": "1000"})
    f4[5].update(status="interrupted", gtol_rule="paper-not-reached", solve_s="3600")
    lines = report.remaining([], f4, by="eps/chi")
    row = [ln for ln in lines if "| 100 |" in ln and "fig4" in ln]
    assert len(row) == 1 and f"t = {float(f4[5]['t']):g}a | 1 | 1.00 (≥; 1 interrupted after 3,600 s)" in row[0], row
    w300 = [ln for ln in lines if "| 300 |" in ln and "fig4" in ln]
    assert len(w300) == len(fig4.thicknesses(300.0)) and all("| 8 | 6.00 |" in ln for ln in w300), w300


def test_a_kicked_start_is_the_state_plus_a_bounded_seeded_perturbation_and_nothing_else(tmp_path):
    # common.kicked (the kick studies of fig2.py): every solver coordinate moves by at most the
    # amplitude and by a nonzero amount; the perturbation is centred (its mean over 3 x 4000
    # uniform draws is 0 within 5 standard errors, amplitude / sqrt(3 * 12000)); the same seed
    # gives the same start, another seed another; every other dataset and attribute is the
    # source's, and the source is untouched.
    import h5py
    import numpy as np

    rng = np.random.default_rng(7)
    q0 = rng.normal(size=(4000, 3))
    src = str(tmp_path / "src.h5")
    with h5py.File(src, "w") as f:
        f["state/q"] = q0
        f["sheet/reference_positions"] = q0[:, :2]
        f.attrs["status"] = "converged"
    A = 0.1
    one = common.kicked(src, str(tmp_path / "one.h5"), A, (1, 3))
    two = common.kicked(src, str(tmp_path / "two.h5"), A, (1, 3))
    other = common.kicked(src, str(tmp_path / "new" / "other.h5"), A, (1, 4))  # into a directory not made yet
    with h5py.File(src) as f, h5py.File(one) as g, h5py.File(two) as h, h5py.File(other) as o:
        d = g["state/q"][...] - q0
        assert np.array_equal(f["state/q"][...], q0)
        assert np.all(np.abs(d) <= A) and np.all(d != 0) and abs(d.mean()) < 5 * A / math.sqrt(3 * 12000)
        assert np.abs(d).max() > 0.99 * A  # it is the amplitude, not a fraction of it
        assert np.array_equal(g["state/q"][...], h["state/q"][...])
        assert not np.allclose(o["state/q"][...], g["state/q"][...])
        assert np.array_equal(g["sheet/reference_positions"][...], q0[:, :2]) and g.attrs["status"] == "converged"
    assert sorted(os.listdir(tmp_path)) == ["new", "one.h5", "src.h5", "two.h5"]  # no temporary left
    assert os.listdir(tmp_path / "new") == ["other.h5"]


@pytest.mark.parametrize("script, args, says", [
    ("fig2.py", ["bogus"], "unknown study 'bogus'"),
    ("fig2.py", ["kick-0.1a", "--W", "250", "--dry-run"], "no chain has"),
    ("fig2.py", ["series", "--W", "-300", "--dry-run"], "not a positive number"),
    ("fig2.py", ["series", "--chi-inv", "78", "39", "--from", "/", "--dry-run"], "not a finished result"),
    ("fig4.py", ["--W", "-3", "--dry-run"], "not a positive number"),
    ("fig4.py", ["--points", "1", "--dry-run"], "at least 2 points"),
    ("fig4.py", ["--t", "nan", "--dry-run"], "not a positive number"),
    ("fig4.py", ["--points", "1" + "0" * 400, "--dry-run"], "at most 64"),  # no overflow on the way
    ("fig4.py", ["--W", "40", "--dry-run"], "no default thickness"),
    ("fig4.py", ["--t", "50", "--dry-run"], "not above the pinched limit"),
    ("fig2.py", ["seeds", "--chi-inv", "39", "--dry-run"], "no chain has"),
    ("fig2.py", ["series", "--from", "/no/such.h5", "--chi-inv", "78", "--dry-run"], "not a finished result"),
    ("fig2.py", ["import"], "no sweep directory"),
    ("fig2.py", ["import", "/no/such/dir"], "no such file"),
    ("fig2.py", ["import", "/", "--column", "wall_s"], "not NAME=VALUE"),
    ("fig2.py", ["import", "/", "--column", "epsilon=3"], "a key column"),
    ("probe.py", ["fig4", "--W", "40"], "no thickness"),
    ("probe.py", ["fig2", "--W", "0"], "not a positive number"),
    ("report.py", ["--bogus"], "unrecognized arguments"),
])
def test_a_campaign_script_refuses_bad_input_in_one_line_with_status_2(script, args, says):
    # README's rule for bad input, for the campaign's scripts too: a clear line and status 2,
    # no traceback, and nothing run or written (these would have selected nothing or the
    # wrong chains, divided by zero, planned points at negative radii or rising gaps,
    # imported nothing with status 0, or rewritten the docs).
    here = os.path.join(os.path.dirname(__file__), os.pardir, "runs", "campaign")
    p = subprocess.run([sys.executable, os.path.join(here, script), *args], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    err = p.stderr.strip().splitlines()
    assert says in err[-1] and "Traceback" not in p.stderr, p.stderr
    assert "to run:" not in p.stdout


def test_report_energies_use_the_rows_own_modulus_and_fit_the_shortfall():
    # report.bend_sub_exact recovers Y from the row's U_bare (pi Y W^6/(384 R^4)); the energies
    # block fits 1 - measured/UReg as a power of eps/chi: rows built on 0.5 (eps/chi)^(1/3) give 1/3.
    import report
    from petsheet import theory as T

    W, R, Y = 300.0, 3000.0, 1.3
    rows = []
    for eps in (1e-6, 1e-7, 1e-8):
        chi = 1 / 78
        th = T.energies(eps, chi, Y, W, R)
        short = 0.5 * (eps / chi) ** (1 / 3)
        rows.append({"study": "series", "W": W, "R": R, "chi_inv": 78, "epsilon": eps, "eps_over_chi": eps / chi,
                     "U_bare": T.U_bare(Y, W, R), "U_bend": (1 - short) * th["U_bend_plus_sub"] / 2,
                     "U_sub": (1 - short) * th["U_bend_plus_sub"] / 2, "U_bend_sub_itft": th["U_bend_plus_sub"],
                     "U_strain": th["U_strain"], "U_strain_itft": th["U_strain"], "U_strain_numeric": math.nan})
    assert report.bend_sub_exact(rows[0]) == pytest.approx(T.U_bend_plus_sub_exact(1e-6, 1 / 78, Y, W, R), rel=1e-12)
    text = "\n".join(report.energies(rows))
    assert "0.5 (ε/χ)^0.33 (± " in text and "over all 3 points" in text
