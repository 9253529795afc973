"""Solves against physics: the bare state, stamping bounds, flat limits, wrinkling."""
import math

import h5py
import numpy as np
import pytest

from conftest import BARE, STAMP, run_cli, solve


@pytest.fixture(scope="module")
def bare():
    out = {}
    for W in (25, 50):
        res, P, q, _ = solve(BARE.format(W=W))
        assert res.status == "converged"
        out[W] = P.energy_parts(q)["strain"] / P.scene.U_bare
    return out


def test_bare_state_energy(bare):
    # A stiff sheet on a stiff substrate stays axisymmetric, with the bare strain energy
    # pi Y W^6/(384 R^4) up to a lattice-edge deficit that shrinks like a/W.
    # Measured: 0.901 (W = 25a), 0.948 (W = 50a), 0.976 (W = 100a, docs/validation).
    d25, d50 = 1 - bare[25], 1 - bare[50]
    assert 0 < d50 < d25
    assert d50 < 0.055
    assert d25 / d50 == pytest.approx(2.0, rel=0.15)  # deficit ~ a/W
    # Richardson extrapolation in a/W recovers the continuum value.
    assert 2 * bare[50] - bare[25] == pytest.approx(1.0, abs=0.01)


def test_bare_state_is_axisymmetric():
    res, P, q, _ = solve(BARE.format(W=25))
    X = P.ds.X_owned
    h = q.getArray().reshape(-1, 3)[:, 2]
    r = np.hypot(*X.T)
    ring = (r > 20) & (r < 23)
    # Deflection varies with r only: within a ring it is constant to a small fraction of W^2/R.
    assert np.ptp(h[ring]) < 0.02 * (25**2 / 250)




def test_stamp_bounds_exact_and_both_shells_touched(tmp_path):
    res, P, q, path = solve(STAMP.format(R=200.0, delta=0.15), tmp_path, write=True)
    assert res.status == "converged"
    with h5py.File(path) as f:
        x = f["state/positions"][...]
        react = f["vertex/contact"][...]
        assert f["vertex/contact"].attrs["kind"] == "stamp_reaction"
    rad = np.linalg.norm(x, axis=1)
    d = 0.15
    assert rad.min() >= 200 - d - 1e-9 and rad.max() <= 200 + d + 1e-9
    h = q.getArray().reshape(-1, 3)[:, 2]
    assert h.min() >= -d and h.max() <= d  # exact in the solver's coordinate
    assert (h == -d).sum() > 0 and (h == d).sum() > 0  # some vertices on each shell
    assert (react > 0).sum() > 0 and (react < 0).sum() > 0


@pytest.mark.parametrize("conf", ["winkler", "stamp"])
def test_flat_limit(conf):
    # R = inf: a flat bed or a flat gap.  The flat sheet is the zero-energy minimum.
    if conf == "winkler":
        text = "[sheet]\nW = 8\nperturbation = 0.2\n[physics]\nR = inf\nkappa = 0.1\nK = 0.05\n"
    else:
        text = ('terms = ["strain", "bend"]\nconfinement = "stamp"\n[sheet]\nW = 8\nperturbation = 0.2\n'
                "[physics]\nR = inf\nkappa = 0.1\ndelta = 0.1\n")
    res, P, q, _ = solve(text + "[solver]\ngatol = 1e-9\n")
    assert res.status == "converged"
    assert res.energy < 1e-12
    h = q.getArray().reshape(-1, 3)[:, 2]
    if conf == "stamp":
        assert np.all(np.abs(h) <= 0.1)
    else:
        assert np.abs(h - h.mean()).max() < 1e-4 and abs(h.mean()) < 1e-4


def azimuthal_spectrum(X, h, lo, hi):
    r = np.hypot(*X.T)
    th = np.arctan2(X[:, 1], X[:, 0])
    W = r.max()
    m = (r > lo * W) & (r < hi * W)
    dh = h[m] - h[m].mean()
    modes = np.arange(1, 60)
    amp = np.abs(np.exp(-1j * np.outer(modes, th[m])) @ dh) * 2 / m.sum()
    return modes, amp


def test_default_scene_wrinkles(tmp_path):
    # `make run` path: mpirun -n 2 petsheet on the embedded scene.
    out = tmp_path / "default.h5"
    r = run_cli("-o", str(out), np_=2, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "CONVERGED" in r.stderr
    with h5py.File(out) as f:
        assert f.attrs["nprocs"] == 2 and f.attrs["status"] == "converged"
        X = f["sheet/reference_positions"][...]
        h = f["state/deflection"][...]
    # Near the edge the deflection oscillates around the azimuth with many wrinkles ...
    modes, amp = azimuthal_spectrum(X, h, 0.85, 0.95)
    m_peak = modes[amp.argmax()]
    assert m_peak >= 8
    assert amp.max() > 10 * np.median(amp)
    # ... and the core is smooth (unwrinkled) in comparison.
    _, amp_core = azimuthal_spectrum(X, h, 0.2, 0.3)
    assert amp_core.max() < 0.05 * amp.max()
