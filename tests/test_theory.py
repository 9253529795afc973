"""The theory module against exact identities it must satisfy (quadrature, force balance,
the appendix's own minimisation), not against its own numbers."""
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from petsheet import theory as T

W, R = 100.0, 1000.0


@pytest.mark.parametrize("nu", [0.0, 1 / 3, 0.5])
def test_bare_energy_is_the_integral_of_the_bare_stresses(nu):
    # u = (s_rr^2 + s_tt^2 - 2 nu s_rr s_tt) / (2 Y), plane stress, over the disk.
    Y = 1.3

    def u(r):
        srr, stt = (Y * W**2 / R**2 * s for s in T.bare_stress(r, W))
        return 2 * math.pi * r * (srr**2 + stt**2 - 2 * nu * srr * stt) / (2 * Y)

    assert quad(u, 0, W)[0] == pytest.approx(T.U_bare(Y, W, R), rel=1e-12)


def test_bare_stresses_balance_and_free_edge():
    # Axisymmetric equilibrium d(r s_rr)/dr = s_tt, and s_rr(W) = 0.
    r = np.linspace(1.0, W, 50)
    h = 1e-4
    srr = lambda x: T.bare_stress(x, W)[0]  # noqa: E731
    d = ((r + h) * srr(r + h) - (r - h) * srr(r - h)) / (2 * h)
    assert np.allclose(d, T.bare_stress(r, W)[1], atol=1e-10)
    assert T.bare_stress(W, W)[0] == 0.0


def test_wavelength_forms():
    m = T.moduli(k=1.0, kappa=2e-3, K=1e-4)
    Y, B, K_sub = m["Y"], m["B"], m["K_sub"]
    eps, chi = B * R**2 / (Y * W**4), Y / (K_sub * R**2)
    assert T.wavelength_leading(B, K_sub) == pytest.approx(2 * math.pi * W * (eps * chi) ** 0.25, rel=1e-12)
    assert T.wavelength(B, K_sub, Y, R) / T.wavelength_leading(B, K_sub) == pytest.approx((1 + chi) ** -0.25,
                                                                                          rel=1e-12)
    assert T.wavelength(B, K_sub, Y, math.inf) == T.wavelength_leading(B, K_sub)


def test_core_radius_minimises_the_appendix_energy():
    # L balances the singular strain 4 e ln(W/L) against the core's (L/W)^6/384 (units pi Y W^6/R^4).
    for e in (1e-4, 1e-3):
        f = lambda x: 4 * e * math.log(1 / x) + x**6 / 384  # noqa: E731
        best = minimize_scalar(f, bounds=(1e-3, 1.0), method="bounded", options={"xatol": 1e-10}).x
        assert T.core_radius(e, 1.0, W) / W == pytest.approx(best, rel=1e-6)
    assert T.core_radius(T.WRINKLING_THRESHOLD, 1.0, W) == pytest.approx(W, rel=1e-12)


def test_itft_stresses_continuous_at_the_core_and_hoop_is_2_sqrt_BK():
    eps, chi = 2e-6, 1 / 78
    L = T.core_radius(eps, chi, W)
    inside, outside = T.stress([L * (1 - 1e-9), L * (1 + 1e-9)], W, eps, chi)[0]
    assert inside == pytest.approx(outside, rel=1e-6)
    # Hoop stress in the wrinkled zone: -2 sqrt(B K_sub), in units of Y W^2/R^2.
    Y = 1.0
    B = eps * Y * W**4 / R**2
    K_sub = Y / (chi * R**2)
    stt = T.stress([0.9 * W], W, eps, chi)[1][0]
    assert stt * Y * W**2 / R**2 == pytest.approx(-2 * math.sqrt(B * K_sub), rel=1e-12)
    assert T.stress([W], W, eps, chi)[0][0] == pytest.approx(0.0, abs=1e-15)  # free edge


def test_energies_reduce_to_their_leading_terms():
    # As e -> 0 the two-term strain energy and the core-corrected bending energy approach
    # their leading asymptotes (relative corrections O(1/ln e) and O(sqrt e)).
    Y = 1.0
    for e in (1e-6, 1e-10):
        out = T.energies(e, 1.0, Y, W, R)
        assert out["U_bend_plus_sub"] / out["U_bend_plus_sub_leading"] == pytest.approx(1, abs=20 * math.sqrt(e))
    small, tiny = (T.energies(e, 1e-6, Y, W, R) for e in (1e-12, 1e-20))
    r = [x["U_strain"] / x["U_strain_leading"] - 1 for x in (small, tiny)]
    assert abs(r[1]) < abs(r[0])
    assert r[0] == pytest.approx((1 - 8 * math.log(2)) / -math.log(1e-6), rel=0.01)


def test_no_itft_energies_above_the_threshold():
    for e in (T.WRINKLING_THRESHOLD, 0.025):
        assert all(math.isnan(v) for v in T.energies(e, 1.0, 1.0, W, R).values())
    assert all(math.isfinite(v) for v in T.energies(0.9 * T.WRINKLING_THRESHOLD, 1.0, 1.0, W, R).values())
