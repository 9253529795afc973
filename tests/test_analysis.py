"""Analysis: wrinkle counting, virial stress, core radius, bad files, the analyze command."""
import math
import os

import h5py
import numpy as np
import pytest

from conftest import BARE, run_cli, solve
from petsheet.post import analysis as A
from petsheet import theory as T
from petsheet.model.sheet import build_lattice


def synthetic(W=60.0, noise=0.02, seed=0):
    lat = build_lattice(W)
    X = lat.X
    r = np.hypot(*X.T)
    th = np.arctan2(X[:, 1], X[:, 0])
    edges = A.annuli(W)
    k = np.clip(np.digitize(r, edges) - 1, 0, len(edges) - 2)
    m_true = np.where(edges[k] >= 0.3 * W, 8 + 2 * k, 0)  # m varies by annulus
    f = 0.4 * (m_true > 0)
    rng = np.random.default_rng(seed)
    dz = -r**2 / 600 + f * np.cos(m_true * th) + noise * rng.normal(size=len(r))
    return lat, r, th, dz, m_true, edges


def test_wrinkle_counting_recovers_every_m():
    lat, r, th, dz, m_true, edges = synthetic()
    prof = A.wrinkle_profile(r, th, dz, 60.0)
    for j, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        expected = m_true[(r >= lo) & (r < hi)]
        assert prof[j, 1] == expected[0], (j, prof[j, 1], expected[0])
    # lambda = 2 pi r / m in the wrinkled annuli.
    wr = prof[:, 1] > 0
    assert np.allclose(prof[wr, 2], 2 * np.pi * prof[wr, 0] / prof[wr, 1])


def test_points_on_bin_edges_do_not_follow_round_off():
    # A symmetric state has vertices on the mirror lines theta = 0, +-pi/2, pi, which are bin
    # edges; round-off of 1e-13 rad either way (another summation order, another rank count),
    # or -pi for pi (arctan2 of a y of -0.0), must not move them between bins.
    W = 30.0
    X = build_lattice(W).X
    r = np.hypot(*X.T)
    th = np.arctan2(X[:, 1], X[:, 0])
    on_edge = np.isclose(np.abs(np.cos(th) * np.sin(th)), 0.0, atol=1e-15) & (r > 0)
    assert on_edge.sum() > 3 * W  # the lattice's x axis (2W points) and y axis
    dz = -r**2 / 600 + 0.3 * np.cos(6 * th) * (r > 0.5 * W) + 0.05 * np.cos(18 * th)
    ref = A.wrinkle_profile(r, th, dz, W)
    for th2 in (th + 1e-13, th - 1e-13, np.where(np.isclose(th, math.pi), -math.pi, th)):
        np.testing.assert_array_equal(A.wrinkle_profile(r, th2, dz, W), ref)
    # Each azimuth's bin, periodic: pi and -pi in bin 0, an edge's points in the bin above it,
    # a point 1e-6 of a bin below an edge in the bin below (the tolerance is round-off's only).
    below = -1e-6 * 2 * math.pi / 16
    assert list(A.azimuth_bin(np.array([-math.pi, math.pi, 0.0, -1e-13, 1e-13, 0.5, below]), 16)) \
        == [0, 0, 8, 8, 8, 9, 7]


def test_smooth_cap_has_no_wrinkles(tmp_path):
    lat, r, th, dz, _, _ = synthetic(noise=0.0)
    prof = A.wrinkle_profile(r, th, -r**2 / 600 + 1e-5 * np.cos(6 * th), 60.0)  # lattice-scale ripple only
    assert np.all(prof[:, 1] == 0)
    # And through the analysis of a solved bare state.
    res, P, q, path = solve(BARE.format(W=25), tmp_path, write=True)
    assert res.status == "converged", res.reason  # a solved bare state, not the flat start
    out = A.analyze(A.load(path))
    assert out.has_wrinkles is False
    assert out.core_radius_method == "no wrinkles" and math.isnan(out.core_radius)


def test_virial_stress_uniform_stretch():
    # Interior vertices of an isotropically stretched flat lattice: sigma = sqrt3 k e (1+e) I,
    # the exact virial stress (reference area per vertex sqrt3/2 a^2).
    lat = build_lattice(8.0)
    e, k = 0.013, 1.7
    x = np.column_stack([lat.X * (1 + e), np.zeros(lat.n_vertices)])
    s = A.virial_stress(x, lat.X, lat.triangles, k)
    interior = np.hypot(*lat.X.T) < 6.5
    exact = math.sqrt(3) * k * e * (1 + e)
    assert np.allclose(s[interior][:, 0, 0], exact, rtol=1e-10)
    assert np.allclose(s[interior][:, 1, 1], exact, rtol=1e-10)
    assert np.allclose(s[interior][:, 0, 1], 0.0, atol=1e-10 * exact)
    assert np.allclose(s[interior][:, 2, :], 0.0)




def test_virial_stress_bare_state(tmp_path):
    # sigma_rr, sigma_tt of the converged bare state follow Y(W^2 - r^2)/16R^2 and
    # Y(W^2 - 3r^2)/16R^2 within 10% of Y(W/R)^2/16 over r < 0.8 W (W = 50a).
    res, P, q, path = solve(BARE.format(W=50), tmp_path, write=True)
    out = A.analyze(A.load(path))
    sp = out.stress_profile
    r = np.array(sp.r) / 50.0
    sel = r < 0.8
    brr, btt = T.bare_stress(r * 50.0, 50.0)
    tol = 0.1 / 16
    assert np.all(np.abs(np.array(sp.sigma_rr)[sel] - brr[sel]) < tol)
    assert np.all(np.abs(np.array(sp.sigma_tt)[sel] - btt[sel]) < tol)


@pytest.mark.parametrize("L", [0.35, 0.6, 0.8])
def test_core_radius_recovers_known_step(L):
    W = 100.0
    rc = (np.arange(50) + 0.5) * 2.0
    density = 0.01 + 10 * np.maximum(0.0, rc / W - L)  # flat core, rising wrinkled zone
    Lf, err = A.core_radius_from_bending(rc, density, W)
    assert abs(Lf / W - L) < 0.02
    assert 0 < err < 0.2 * W


def test_envelope_extrapolation():
    rc = np.linspace(2, 98, 25)
    amp = np.maximum(0, (rc - 60) * 0.01)
    prof = np.column_stack([rc, (amp > 0) * 20, np.zeros(25), amp, np.zeros(25), np.ones(25)])
    assert A.core_radius_from_envelope(prof, 100.0) == pytest.approx(60.0, abs=1.0)


def test_analyze_command_writes_group_and_plots(tmp_path):
    out = tmp_path / "d.h5"
    r = run_cli("-o", str(out), "--set", "sheet.W=25", "--set", "solver.gatol=1e-5", timeout=300)
    assert r.returncode == 0, r.stderr[-1000:]
    r = run_cli("analyze", str(out), "--plots", str(tmp_path / "plots"), "--json")
    assert r.returncode == 0, r.stderr
    import json

    data = json.loads(r.stdout)
    assert "core_radius_method" in data and "theory" in data and "energies" in data
    with h5py.File(out) as f:
        assert "analysis" in f and "stress_profile" in f["analysis"]
        assert f.attrs["status"] == "converged"  # the result itself is untouched
    pngs = sorted(os.listdir(tmp_path / "plots"))
    assert pngs == ["d_stress.png", "d_top.png"]
    r = run_cli("analyze", str(out))
    assert "lambda/W" in r.stdout and "L/W" in r.stdout


@pytest.mark.parametrize("kind", ["truncated", "foreign", "old-schema", "missing"])
def test_bad_files_are_clear_errors(tmp_path, kind):
    src = tmp_path / "good.h5"
    p = tmp_path / "bad.h5"
    if kind in ("truncated", "old-schema"):
        r = run_cli("-o", str(src), "--set", "sheet.W=6", timeout=120)
        assert r.returncode == 0, r.stderr
        if kind == "truncated":
            data = src.read_bytes()
            p.write_bytes(data[: len(data) // 2])
        else:
            os.rename(src, p)
            with h5py.File(p, "a") as f:
                f.attrs["schema_version"] = 0
    elif kind == "foreign":
        with h5py.File(p, "w") as f:
            f["x"] = np.arange(3)
    for args in (["analyze", str(p)], ["run", "--set", "sheet.W=6", "--restart", str(p),
                                        "-o", str(tmp_path / "o.h5")]):
        r = run_cli(*args, timeout=120)
        assert r.returncode == 2, (kind, args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) <= 1 + r.stderr.count("petsheet: ")
        assert "error" in r.stderr
