"""Solves against physics: the bare state, stamping bounds, flat limits, wrinkling."""
import math

import h5py
import numpy as np
import pytest

from conftest import BARE, STAMP, run_cli, solve
from petsheet.model.sheet import build_lattice


@pytest.fixture(scope="module")
def bare():
    out = {}
    for W in (25, 50):
        res, P, q, _ = solve(BARE.format(W=W))
        assert res.status == "converged", res.reason
        out[W] = (P, q)
    return out


def bare_ratio(P, q):
    """U_strain / U_bare, with U_bare taken from the scene's dimensionless inputs and the
    Winkler compliance: on a foundation of finite stiffness the membrane's stresses are
    those of the rigid sphere divided by 1 + chi (the Airy function obeys
    (1/Y + 1/(K_sub R^2)) del^4 phi = -1/R^2), so the energy carries (1 + chi)^-2."""
    W, WR, chi = P.scene.W, 0.1, 1e-3  # BARE: W_over_R = 0.1, chi_inv = 1000
    Y = 2 * P.scene.k / math.sqrt(3)
    U_bare = math.pi * Y * W**6 / (384 * (W / WR) ** 4) / (1 + chi) ** 2
    return P.energy_parts(q)["strain"] / U_bare


def test_bare_state_energy(bare):
    # A stiff sheet on a stiff substrate stays axisymmetric, with the bare strain energy
    # pi Y W^6/(384 R^4) up to a deficit from the lattice's free edge.  U ~ W^6, so an
    # effective edge alpha a inside W gives a deficit d = 1 - ratio = 6 alpha a/W + O(a/W)^2.
    # The edge lies between the circle |X| = W, beyond which no vertex lies, and the
    # boundary polygon of the triangles, whose mean depth alpha_max a follows from the
    # triangulated area: 0 < alpha < alpha_max (~ 0.5).  Richardson extrapolation in a/W
    # removes the first order; the remainder is of the order of its square, at most
    # (6 alpha_max a/W)^2 at W = 25a.
    alpha_max = {}
    for W, (P, q) in bare.items():
        T = len(build_lattice(W).triangles)
        alpha_max[W] = (1 - math.sqrt(T * math.sqrt(3) / 4 / (math.pi * W**2))) * W
        alpha = (1 - bare_ratio(P, q)) * W / 6
        assert 0 < alpha < alpha_max[W]
    r25, r50 = (bare_ratio(*bare[W]) for W in (25, 50))
    assert 2 * r50 - r25 == pytest.approx(1.0, abs=(6 * alpha_max[25] / 25) ** 2)


def test_bare_state_has_the_lattice_symmetry(bare):
    # The bare state of a six-fold symmetric sheet from a symmetric start (BARE has no
    # perturbation) is six-fold symmetric: every vertex's strain share equals that of its
    # image under the 60-degree rotation.  A sheet missing boundary elements on one side
    # (the pre-fix lattice) breaks this at its edge by the share of a bond: 0.8 of the
    # largest share, measured on that lattice.  The solver's residual (|g| < 1e-7) and its
    # path leave ~5e-5 here; the bound is 1e-3.
    P, q = bare[25]
    X = P.ds.X_owned
    share = P.vertex_energies(q)["strain"]
    c, s = math.cos(math.pi / 3), math.sin(math.pi / 3)
    Xr = X @ np.array([[c, -s], [s, c]]).T
    key = {tuple(np.round(x, 6) + 0.0): i for i, x in enumerate(X)}
    image = np.array([key[tuple(np.round(x, 6) + 0.0)] for x in Xr])
    assert np.abs(share[image] - share).max() <= 1e-3 * share.max()


def test_bare_stress_profiles(bare):
    # Interior stresses of the solved bare state: sigma_rr = Y (W^2 - r^2)/(16 R^2) and
    # sigma_tt = Y (W^2 - 3 r^2)/(16 R^2), over 1 + chi.  The free edge's softening
    # (deficit d, above) shifts them by O(d) of the scale Y W^2/(16 R^2).
    from petsheet.post import analysis as A

    P, q = bare[50]
    W, R = 50.0, 500.0
    x = P.positions(q)
    X = P.ds.X_owned
    sigma = A.virial_stress(x, X, build_lattice(W).triangles, P.scene.k)
    srr, stt = A.project_stress(sigma, x, R)
    r = np.hypot(*X.T)
    inner = r < 0.7 * W
    Y = 2 * P.scene.k / math.sqrt(3)
    scale = Y * W**2 / (16 * R**2) / (1 + 1e-3)
    d = 1 - bare_ratio(P, q)
    assert np.abs(srr[inner] / scale - (1 - (r[inner] / W) ** 2)).max() < 2 * d
    assert np.abs(stt[inner] / scale - (1 - 3 * (r[inner] / W) ** 2)).max() < 2 * d


def test_bare_state_is_axisymmetric(bare):
    P, q = bare[25]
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
        react = f["vertex/reaction"][...]
        assert f["vertex/reaction"].attrs["unit"] == "k a"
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
    # The paper measures lambda at r = W: lambda(W) = 2 pi W/m, with m the pattern's number
    # of wrinkles, read in the outer annulus.  ITFT (Eq. 14): lambda = 2 pi (B/K_eff)^(1/4),
    # K_eff = K_sub (1 + chi), so 2 pi W/lambda = (epsilon chi)^(-1/4) (1 + chi)^(1/4) = 18.2
    # for the default scene (epsilon = 1e-4, chi = 0.1).  Allowed: m's integer rounding
    # (1/2) and ITFT's next order, a relative sqrt(epsilon/chi) = 3 %.
    modes, amp = azimuthal_spectrum(X, h, 0.85, 0.95)
    m_peak = modes[amp.argmax()]
    m_itft = (1e-4 * 0.1) ** -0.25 * 1.1**0.25
    assert abs(m_peak - m_itft) <= 0.5 + m_itft * math.sqrt(1e-3)
    assert amp.max() > 10 * np.median(amp)
    # ... and the core is smooth (unwrinkled) in comparison.
    _, amp_core = azimuthal_spectrum(X, h, 0.2, 0.3)
    assert amp_core.max() < 0.05 * amp.max()
