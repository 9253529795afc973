"""Stamping: contact reactions, force balance, virtual work, zones, exact bounds vs penalty walls."""
import csv
import math

import h5py
import numpy as np
import pytest

from conftest import STAMP as STAMP_R, run_cli, solve

STAMP = STAMP_R.replace("R = {R}", "R = 200.0")
from petsheet.post import analysis as A



def test_reactions_balance(tmp_path):
    # The sheet is otherwise free: the force vectors of both shells cancel, up to the
    # residual gradient: |F_bottom + F_top| <= |sum of residuals| <= 2 sqrt(N) |g|.
    res, P, q, path = solve(STAMP.format(delta=0.2), tmp_path, write=True)
    assert res.status == "converged"
    with h5py.File(path) as f:
        e = dict(f["energy"].attrs)
        fb, ft = e["force_bottom"], e["force_top"]
        act = f["vertex/active"][...]
        rb, rt = f["vertex/reaction_bottom"][...], f["vertex/reaction_top"][...]
        ranks = f["ranks"][...]
        N = f.attrs["n_vertices"]
    assert np.linalg.norm(fb) > 0 and np.linalg.norm(ft) > 0
    assert np.linalg.norm(fb + ft) <= 2 * math.sqrt(N) * res.gnorm
    assert np.linalg.norm(fb + ft) < 0.01 * np.linalg.norm(fb)
    # Reactions only where a vertex touches its shell, with the right sign.
    assert np.all(rb[act != -1] == 0) and np.all(rt[act != 1] == 0)
    assert np.all(rb[act == -1] > 0) and np.all(rt[act == 1] > 0)
    assert e["reaction_top"] == pytest.approx(rt.sum()) and ranks[:, 7].sum() == pytest.approx(rt.sum())


def test_virtual_work_matches_reaction(tmp_path):
    # F from the top shell's reaction against F = -1/2 dU/d(delta) along a sweep.
    scene = tmp_path / "s.toml"
    scene.write_text(STAMP.format(delta=0.25))
    out = tmp_path / "sw"
    r = run_cli("sweep", str(scene), "--param", "delta", "--values", "0.26", "0.24", "0.22",
                "--continuation", "-o", str(out), timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    mid = rows[1]
    F_react, F_vw = float(mid["reaction_top"]), float(mid["force_virtual_work"])
    assert F_react > 0
    assert F_vw == pytest.approx(F_react, rel=0.03)
    assert (out / "stamp_U_F.png").exists()


def test_pinched_gap_reaction_changes_sign_near_W_over_sqrt2(tmp_path):
    # delta -> t: the stamp balances the membrane's (sigma_rr + sigma_tt)/R, tensile (the
    # bottom shell pushes up) inside r < W/sqrt2 and compressive (the top shell pushes
    # down) outside; in between the sheet floats in the gap.
    text = STAMP.format(delta=0.01).replace("W = 20.0", "W = 25.0").replace("R = 200.0", "R = 250.0")
    res, P, q, path = solve(text.replace("kappa = 0.005", "kappa = 0.0005"), tmp_path, write=True)
    res_ = A.load(path)
    r, th, _ = A.polar_coordinates(res_.x, 250.0)
    W = 25.0
    rc, mean_react = A.radial_profile(r, res_.reaction, W, nbins=25)
    assert np.all(mean_react[rc < 0.5 * W] > 0) and np.all(mean_react[rc > 0.85 * W] < 0)
    last_up = rc[np.flatnonzero(mean_react > 0)[-1]]
    first_down = rc[np.flatnonzero(mean_react < 0)[0]]
    assert last_up < first_down
    # The bare membrane's sigma_rr + sigma_tt = Y (2 W^2 - 4 r^2)/(16 R^2) vanishes at
    # r = W/sqrt2; the profile resolves it to one bin (a/W).
    assert abs(0.5 * (last_up + first_down) / W - 1 / math.sqrt(2)) < 1 / W
    out = A.analyze(res_)
    assert abs(out.stamp.pressure_sign_change / W - 1 / math.sqrt(2)) < 1 / W


def test_zone_finder_synthetic():
    from petsheet.model.sheet import build_lattice

    W, L1, L2 = 60.0, 0.72, 0.4
    lat = build_lattice(W)
    X = lat.X
    r, th = np.hypot(*X.T), np.arctan2(X[:, 1], X[:, 0])
    delta = 0.5
    m = 30
    c = np.cos(m * th)
    gap = np.clip(1.5 * delta * c, -delta, delta)  # fills the gap: touches both shells
    curv = np.clip(-0.4 * delta + 0.7 * delta * c, -delta, delta)  # touches the bottom only
    dz = np.where(r > L1 * W, gap, np.where(r > L2 * W, curv, -delta))
    active = np.zeros(len(r), dtype=np.int8)
    active[dz <= -delta + 1e-12] = -1
    active[dz >= delta - 1e-12] = 1
    active[r < L2 * W] = -1  # the smooth core lies on the bottom shell
    prof = A.wrinkle_profile(r, th, dz, W)
    z = A.stamp_zones(r, active, prof, W)
    assert abs(z["L1_contact"] / W - L1) <= 0.04 + 1e-9
    assert abs(z["L2_contact"] / W - L2) <= 0.04 + 1e-9
    assert z["zones"][0] == "core" and z["zones"][-1] == "gap"
    assert "curvature" in z["zones"]


def test_penalty_walls_approach_exact_bounds():
    exact, Pe, qe, _ = solve(STAMP.format(delta=0.2))
    Ue = Pe.energy_parts(qe)
    Ue = Ue["strain"] + Ue["bend"]
    errs, pens = [], []
    for K_w in (0.1, 1.0, 10.0, 100.0):
        text = STAMP.format(delta=0.2).replace('"stamp"', '"penalty"').replace(
            "delta = 0.2", f"delta = 0.2\nK_w = {K_w}")
        res, P, q, _ = solve(text)
        assert res.status == "converged"
        parts = P.energy_parts(q)
        h = q.getArray().reshape(-1, 3)[:, 2]
        pens.append(max(h.max() - 0.2, -0.2 - h.min(), 0.0))
        errs.append(abs(parts["strain"] + parts["bend"] - Ue) / Ue)
    # A wall of stiffness K_w balances the contact force f with a penetration f/K_w, and
    # the energy differs from the exact bounds' by the work of that force: both ~ 1/K_w,
    # here each tenfold step of K_w divides them by 10.
    for a, b in zip(pens, pens[1:]):
        assert a / b == pytest.approx(10, rel=0.05)
    for a, b in zip(errs, errs[1:]):
        assert a / b == pytest.approx(10, rel=0.05)
