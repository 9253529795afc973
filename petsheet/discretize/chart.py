r"""Solver coordinates: a chart in which the stamp is a box bound.

Every vertex is described by :math:`q = (u, v, h)`: two gnomonic coordinates
:math:`(u, v)` on the sphere of radius :math:`R` centred at the origin, and the
radial offset :math:`h = |x| - R`.  With :math:`s = \sqrt{u^2 + v^2 + R^2}` and
the unit direction :math:`\hat n = (u, v, R)/s`,

.. math::  x = (R + h)\,\hat n - R\,\hat z,

i.e. positions are measured from the pole :math:`R\hat z`, so that they stay of
the size of the sheet and no digits are lost to :math:`R` (the :math:`z`
component is evaluated as :math:`R\,[h - (u^2+v^2)/(R+s)]/s`).  The stamp
:math:`R-\delta \le |x| \le R+\delta` is the box :math:`-\delta \le h \le \delta`
and the Winkler deflection is :math:`h` itself, exact at any :math:`R`.

The gradient pulls back through the Jacobian,

.. math::  g_h = \hat n\cdot g,\qquad
           g_{u} = \frac{R+h}{s}\,\big(g_x - (\hat n\cdot g)\,\hat n_x\big),\qquad
           g_{v} = \frac{R+h}{s}\,\big(g_y - (\hat n\cdot g)\,\hat n_y\big).

For a flat substrate (:math:`R = \infty`) the chart is the identity,
:math:`x = (u, v, h)`.
"""
from __future__ import annotations

import math

import numpy as np


class Chart:
    """Map between solver coordinates ``q = (u, v, h)`` and Cartesian positions.

    Parameters
    ----------
    R : float
        Sphere radius; ``inf`` for a flat substrate.
    """

    def __init__(self, R: float, compiled: bool | None = None):
        self.R = float(R)
        self.flat = math.isinf(self.R)
        if compiled is None:
            from ..energy import kernel

            compiled = kernel.available()
        self._c = None
        self._inv_s, self._kept = None, False
        if compiled:
            from ..energy import kernel

            self._c = kernel

    def to_cartesian(self, q: np.ndarray, out: np.ndarray | None = None,
                     zero: np.ndarray | None = None, keep: bool = False) -> np.ndarray:
        """Positions ``x`` (from the pole) of solver coordinates ``q``, shape (n, 3).

        ``zero``, an array of the same shape, is set to zero in the same pass (the
        gradient accumulator: one sweep over memory less).  ``keep`` keeps ``1/s``
        per vertex for a following ``pullback(..., cached=True)`` at the same ``q``
        (or its leading rows): the pullback then needs no square root or division.
        """
        self._kept = False
        if out is None:
            out = np.empty_like(q)
        if self.flat:
            out[...] = q
            if zero is not None:
                zero.fill(0.0)
            return out
        R = self.R
        if self._c is not None and q.flags.c_contiguous and out.flags.c_contiguous and (
                zero is None or zero.flags.c_contiguous):
            inv_s = None
            if keep:
                if self._inv_s is None or len(self._inv_s) < len(q):
                    self._inv_s = np.empty(len(q))
                inv_s, self._kept = self._inv_s, True
            self._c.chart_map(R, q, out, zero, inv_s)
            return out
        if zero is not None:
            zero.fill(0.0)
        u, v, h = q[:, 0], q[:, 1], q[:, 2]
        w = u * u + v * v
        s = np.sqrt(w + R * R)
        rho_s = (R + h) / s
        out[:, 0] = rho_s * u
        out[:, 1] = rho_s * v
        out[:, 2] = R * (h - w / (R + s)) / s
        return out

    def pullback(self, q: np.ndarray, g: np.ndarray, K: float = 0.0, cached: bool = False) -> float:
        """Turn a Cartesian gradient ``g`` into the gradient in ``q``, in place.

        With ``K > 0`` the Winkler term ``K/2 sum h^2`` is added in the
        same pass (its gradient into ``g``); its energy is returned (0 otherwise).
        ``cached``: ``q`` is (the leading rows of) the last ``to_cartesian(..., keep=True)``.
        """
        c = self._c is not None and q.flags.c_contiguous and g.flags.c_contiguous
        h = q[:, 2]
        if self.flat:
            if K == 0.0:
                return 0.0
            g[:, 2] += K * h  # flat: q is x, so nothing to pull back; one vector operation
            return 0.5 * K * float(h @ h)
        R = self.R
        if c:
            inv_s = self._inv_s[:len(q)] if cached and self._kept else None
            return self._c.chart_pullback(R, q, g, K, inv_s)
        u, v = q[:, 0], q[:, 1]
        s = np.sqrt(u * u + v * v + R * R)
        ng = (u * g[:, 0] + v * g[:, 1] + R * g[:, 2]) / s
        f = (R + h) / s
        gu = f * (g[:, 0] - ng * u / s)
        gv = f * (g[:, 1] - ng * v / s)
        g[:, 0] = gu
        g[:, 1] = gv
        g[:, 2] = ng + K * h
        return 0.5 * K * float(h @ h)

    def from_cartesian(self, x: np.ndarray) -> np.ndarray:
        """Solver coordinates of positions ``x`` measured from the pole."""
        if self.flat:
            return np.array(x, dtype=float)
        R = self.R
        z = x[:, 2] + R
        if np.any(z <= 0):
            raise ValueError("positions beyond the equator cannot be charted")
        r = np.sqrt(x[:, 0] ** 2 + x[:, 1] ** 2 + z * z)
        return np.stack([R * x[:, 0] / z, R * x[:, 1] / z, r - R], axis=1)

    def project_plane(self, X: np.ndarray) -> np.ndarray:
        """Orthographic projection of the planar sheet ``X`` (n, 2) onto the sphere."""
        q = np.zeros((len(X), 3))
        if self.flat:
            q[:, :2] = X
            return q
        R = self.R
        Z = np.sqrt(R * R - (X * X).sum(axis=1))
        q[:, 0] = R * X[:, 0] / Z
        q[:, 1] = R * X[:, 1] / Z
        return q

    def absolute(self, x: np.ndarray) -> np.ndarray:
        """Cartesian positions with the sphere's centre at the origin (for output)."""
        if self.flat:
            return x
        y = np.array(x, dtype=float)
        y[:, 2] += self.R
        return y
