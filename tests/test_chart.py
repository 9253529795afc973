"""The solver chart: exact round trips, no cancellation, flat limit."""
import math

import numpy as np
import pytest

from petsheet.discretize.chart import Chart
from petsheet.energy.terms import Substrate


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("R", [50.0, 3000.0, math.inf])
def test_round_trip(R, compiled, rng):
    c = Chart(R, compiled=compiled)
    q = np.column_stack([rng.uniform(-20, 20, (100, 2)), rng.uniform(-1, 1, 100)])
    x = c.to_cartesian(q)
    assert np.allclose(c.from_cartesian(x), q, rtol=1e-12, atol=1e-10)
    if not math.isinf(R):
        # h is the radial offset |x| - R of the absolute position.
        xa = c.absolute(x)
        assert np.allclose(np.linalg.norm(xa, axis=1) - R, q[:, 2], atol=1e-9 * R)


def test_projection_is_orthographic():
    c = Chart(100.0)
    X = np.array([[0.0, 0.0], [30.0, 40.0], [-10.0, 5.0]])
    x = c.absolute(c.to_cartesian(c.project_plane(X)))
    assert np.allclose(x[:, :2], X)  # orthographic: the in-plane coordinates are kept
    assert np.allclose(np.linalg.norm(x, axis=1), 100.0)


def test_no_cancellation_at_large_R():
    # At R = 1e6 a, a deflection of 1e-6 a is carried exactly by the coordinate h.
    c = Chart(1e6)
    q = np.array([[3.0, -4.0, 1e-6]])
    x = c.to_cartesian(q)
    # z from the pole, to first order: h - (u^2 + v^2)/(2R) (plus O(1/R^2) terms).
    assert abs(x[0, 2] - (1e-6 - 25.0 / 2e6)) < 1e-15


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("R", [40.0, math.inf])
def test_cached_pullback_and_fused_substrate(R, compiled, rng):
    # The pullback that reuses the map's 1/s, with the Winkler term fused in, equals the
    # plain pullback followed by K h (K/2 sum h^2 returned).
    c = Chart(R, compiled=compiled)
    q = np.column_stack([rng.uniform(-15, 15, (60, 2)), rng.uniform(-1, 1, 60)])
    g0 = rng.normal(size=q.shape)
    c.to_cartesian(q, keep=True)
    g1 = g0.copy()
    E = c.pullback(q[:40], g1[:40], K=0.3, cached=True)
    g2 = g0.copy()
    assert Chart(R, compiled=compiled).pullback(q[:40], g2[:40]) == 0.0
    # The substrate term's reference (what the fused pass stands in for in a solve).
    E2 = Substrate(0.3).energy_gradient(q[:40], g2[:40])
    assert np.allclose(g1, g2, rtol=1e-13, atol=1e-15)
    assert E == pytest.approx(0.15 * float(q[:40, 2] @ q[:40, 2]), rel=1e-13)
    assert E == pytest.approx(E2, rel=1e-13)
