"""The campaign's post-processing (petsheet.post.profile, theory.U_strain_numeric) against
constructions whose answer is known by hand: exact wrinkle counts, hand-integrated
energies, synthetic zone patterns."""
import math

import numpy as np
import pytest

from petsheet.post import profile as P
from petsheet import theory as T


def test_fit_m_recovers_a_constant_wavelength():
    lam = 12.5
    r = np.arange(30.0, 100.0, 4.0)
    m = 2 * math.pi * r / lam  # exact, non-integer counts
    f = P.fit_m(r, m)
    assert f["lambda_fit"] == pytest.approx(lam, rel=1e-12)
    assert f["lambda_fit_err"] == pytest.approx(0.0, abs=1e-9)
    assert f["m0"] == pytest.approx(0.0, abs=1e-9)
    # A constant count (no splitting) shows as m0 = m and slope 0; unwrinkled annuli are ignored.
    g = P.fit_m(np.r_[r, 5.0], np.r_[np.full(len(r), 6.0), 0.0])
    assert g["n"] == len(r) and g["m0"] == pytest.approx(6.0) and g["slope"] == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(P.fit_m([10.0], [3.0])["lambda_fit"])


def test_wavelength_class_and_zones():
    wl = P.wavelength_class([10.0, 30.0, np.nan, 18.0], [9.0, 9.0, 9.0, 9.0], 40.0)
    assert wl == ["gap", "curvature", "none", "gap"]  # 18/9 = 2 < 40/18 = 2.2: nearer the gap-limited one in log
    z = P.combined_zones(["gap", "gap", "curvature", "core"], ["gap", "curvature", "curvature", "none"])
    assert z == ["gap", "mixed", "curvature", "core"]


@pytest.mark.parametrize("pattern, name, L1, L2", [
    ("c" * 10 + "g" * 15, "2-zone", 10, 10),
    ("c" * 6 + "k" * 8 + "g" * 11, "3-zone", 14, 6),
    ("c" * 9 + "k" * 16, "curvature-limited", 25, 9),
    ("c" * 25, "no wrinkles", 25, 25),
    ("c" * 10 + "g" * 14 + "k", "2-zone", 10, 10),  # a different edge annulus does not break the rim
    ("c" * 9 + "k" * 15 + "c", "curvature-limited", 25, 9),  # nor an unwrinkled one
])
def test_regime_of_synthetic_zone_sequences(pattern, name, L1, L2):
    zones = [{"c": "core", "g": "gap", "k": "curvature"}[ch] for ch in pattern]
    reg = P.regime(zones)
    assert (reg["regime"], reg["L1_index"], reg["L2_index"]) == (name, L1, L2)


def test_curvature_wavelength_is_eq14_without_substrate():
    Y, B, R = 2 / math.sqrt(3), math.sqrt(3) * 0.005 / 2, 500.0
    # 2 pi (B/K_eff)^(1/4) with K_eff = Y/R^2; and 2 pi (12 (1 - nu^2))^(-1/4) sqrt(R t) at nu = 1/3.
    assert T.wavelength_curvature(B, Y, R) == pytest.approx(2 * math.pi * (B / (Y / R**2)) ** 0.25, rel=1e-14)
    t = math.sqrt(12 * (1 - 1 / 9) * B / Y)
    assert T.wavelength_curvature(B, Y, R) == pytest.approx(2 * math.pi * (32 / 3) ** -0.25 * math.sqrt(R * t),
                                                            rel=1e-12)


@pytest.mark.parametrize("eps, chi_inv", [(1e-5, 78.0), (4e-6, 156.0), (2e-7, 340.0)])
def test_numeric_strain_energy_is_the_integral_of_the_itft_field(eps, chi_inv):
    # The field integrated by hand (units pi Y W^6/R^4, l = L/W, e = eps/chi):
    #   core r < L: s_rr = A - rho^2/16, s_tt = A - 3 rho^2/16  ->  A^2 l^2 - A l^4/8 + 10 l^6/1536
    #   wrinkled:   s_rr = 2 sqrt(e)(1/rho - 1), s_tt = -2 sqrt(e) ->  4 e [ln(1/l) - 2(1 - l) + (1 - l^2)]
    #   oscillatory part over the wrinkled zone: sqrt(eps chi)/12 (1 - l^4).
    Y, W, R = 1.1, 300.0, 3000.0
    chi = 1 / chi_inv
    e = eps / chi
    l = T.core_radius(eps, chi, W) / W
    A = 3 * e ** (1 / 3) / 16 ** (1 / 3) - 2 * math.sqrt(e)
    hand = (A**2 * l**2 - A * l**4 / 8 + 10 * l**6 / 1536 + 4 * e * (math.log(1 / l) - 2 * (1 - l) + 1 - l**2)
            + math.sqrt(eps * chi) / 12 * (1 - l**4))
    scale = math.pi * Y * W**6 / R**4
    assert T.U_strain_numeric(eps, chi, Y, W, R, nu=0.0) == pytest.approx(hand * scale, rel=1e-10)
    # The cross term integrates to zero for any balanced axisymmetric field with a free edge
    # (int s_rr s_tt r dr = int g g' dr = [g^2/2], g = r s_rr): no Poisson-ratio dependence.
    assert T.U_strain_numeric(eps, chi, Y, W, R, nu=0.5) == pytest.approx(hand * scale, rel=1e-10)
    assert math.isnan(T.U_strain_numeric(T.WRINKLING_THRESHOLD * chi, chi, Y, W, R))


def test_regime_merges_runs_split_by_a_dropped_short_run():
    zones = ["core"] * 9 + ["curvature"] * 7 + ["gap"] + ["curvature"] * 8
    reg = P.regime(zones)
    assert reg["sequence"] == "curvature|core" and reg["regime"] == "curvature-limited" and reg["L2_index"] == 9


def test_an_annulus_counts_as_wrinkled_by_the_excess_length_it_takes_up():
    # The slaved amplitude f = lambda sqrt(Delta)/pi takes up the sphere's whole excess length
    # Delta = r^2/(6 R^2) (fraction exactly 1); a fiftieth of it, as the lattice's six-fold
    # modes have, takes up 4e-4 and is no wrinkle: that annulus is core, whatever its contact.
    # The excess length of h = f sin(2 pi x/lambda), by arc length on a fine grid: (pi f/lambda)^2
    # to leading order in f/lambda.
    x = np.linspace(0.0, 30.0, 300001)
    h = 0.3 * np.sin(2 * math.pi * x / 30.0)
    arc = np.sum(np.hypot(np.diff(x), np.diff(h)))
    assert arc / 30.0 - 1 == pytest.approx((math.pi * 0.3 / 30.0) ** 2, rel=2e-3)
    R, r, lam = 500.0, np.array([40.0, 40.0, 40.0]), np.array([30.0, 30.0, np.nan])
    slaved = lam * np.sqrt(r**2 / (6 * R**2)) / math.pi
    f = slaved * np.array([1.0, 0.02, 1.0])
    taken = P.excess_taken(f, lam, r, R)
    assert taken[0] == pytest.approx(1.0, rel=1e-12) and taken[1] == pytest.approx(4e-4, rel=1e-12)
    assert math.isnan(taken[2])
    assert P.wavelength_class(lam, [9.0] * 3, 35.0, taken) == ["curvature", "none", "none"]
    # A thick sheet's profile: 10 core annuli, 15 carrying the six-fold mode: no wrinkles;
    # the same 15 at the slaved amplitude: curvature-limited.
    rr = np.arange(25) * 4.0 + 2.0
    ll = np.where(np.arange(25) >= 10, 35.0, np.nan)
    fs = ll * rr / (math.sqrt(6) * R) / math.pi
    contact = ["core"] * 10 + ["curvature"] * 15
    weak = P.classify(rr, ll, 0.02 * fs, contact, np.full(25, 9.0), 35.0, R, 100.0)
    strong = P.classify(rr, ll, fs, contact, np.full(25, 9.0), 35.0, R, 100.0)
    assert weak["regime"] == "no wrinkles" and strong["regime"] == "curvature-limited"
    assert strong["L2"] == pytest.approx(40.0) and weak["L2"] == pytest.approx(100.0)


def _x_minus_sin(x):
    """x - sin x without cancellation: its alternating series below 0.5 (first term dominant)."""
    if x >= 0.5:
        return x - math.sin(x)
    term, total, k = x**3 / 6.0, 0.0, 1
    while abs(term) > 1e-18 * x**3:
        total += term
        term *= -x * x / ((2 * k + 2) * (2 * k + 3))
        k += 1
    return total


@pytest.mark.parametrize("eps, chi_inv, R", [(1e-5, 78.0, 3000.0), (4e-6, 156.0, 3000.0), (3e-8, 39.0, 3000.0),
                                             (1e-5, 10.0, 30000.0), (1e-6, 78.0, 1000.0)])
def test_exact_bending_substrate_energy_is_the_wrinkled_zone_integral(eps, chi_inv, R):
    # Brute force from the moduli themselves (not e): the wrinkles of Eq. 14's wavenumber,
    # q^4 = K_eff/B (theory.K_eff = K_sub + Y/R^2), with the amplitude that takes up the exact
    # excess length, A^2 = 4 Delta/q^2, Delta = 1 - (R/r) sin(r/R), store (B q^4 + K_sub) A^2/4
    # in bending and substrate; adaptive quadrature over L < r < W.  W/R = 0.01, 0.1, 0.3: the
    # antiderivative's Taylor branch, both branches, and the cosine's.
    from scipy.integrate import quad

    Y, W = 1.1, 300.0
    chi = 1 / chi_inv
    B = eps * Y * W**4 / R**2
    K_sub = Y / (chi * R**2)
    q2 = math.sqrt(T.K_eff(K_sub, Y, R) / B)
    L = T.core_radius(eps, chi, W)

    def density(r):
        delta = R * _x_minus_sin(r / R) / r
        return (B * q2**2 + K_sub) * (4 * delta / q2) / 4 * 2 * math.pi * r

    ref, _ = quad(density, L, W, epsabs=0, epsrel=1e-13, limit=200)
    assert T.U_bend_plus_sub_exact(eps, chi, Y, W, R) / ref == pytest.approx(1, abs=1e-10)
    assert math.isnan(T.U_bend_plus_sub_exact(T.WRINKLING_THRESHOLD * chi, chi, Y, W, R))


def test_exact_bending_substrate_energy_is_smooth_across_its_taylor_switch():
    # The antiderivative switches from its Taylor series to the cosine form at W/R = 0.1:
    # R one part in 1e9 either side of it moves the energy by ~1e-9 of itself, not by a jump.
    eps, chi, Y, W = 1e-5, 1 / 78, 1.0, 300.0
    lo = T.U_bend_plus_sub_exact(eps, chi, Y, W, W / 0.1 * (1 + 1e-9))
    hi = T.U_bend_plus_sub_exact(eps, chi, Y, W, W / 0.1 * (1 - 1e-9))
    assert hi / lo - 1 == pytest.approx(0, abs=2e-8)


def test_exact_bending_substrate_energy_tends_to_the_leading_form_with_the_fourth_power():
    # Small angle (W/R = 1e-3) and chi -> 0: (pi Y W^6/R^4) sqrt(e)/6 [1 - (L/W)^4], where
    # the printed Eq. UReg has (L/W)^3 -- which this limit must tell apart (L/W ~ 0.5 here).
    Y, W, R, chi = 1.0, 300.0, 3.0e5, 1e-9
    eps = 1e-4 * chi
    e = eps / chi
    l = T.core_radius(eps, chi, W) / W
    scale = math.pi * Y * W**6 / R**4
    got = T.U_bend_plus_sub_exact(eps, chi, Y, W, R) / scale
    assert got / (math.sqrt(e) / 6 * (1 - l**4)) == pytest.approx(1, abs=1e-6)
    assert abs(got / (math.sqrt(e) / 6 * (1 - l**3)) - 1) > 0.05
