r"""Energy terms of the Seung--Nelson sheet, each with its exact gradient.

Each term evaluates over the elements a rank owns (local indices, ghosts
included) and *adds* its gradient into a local array; the ghost contributions
are summed across ranks afterwards.

* :class:`Strain` -- nearest-neighbour springs,
  :math:`E_\mathrm{strain} = \frac{k}{2}\sum_{\langle ab\rangle}(|x_a - x_b| - \ell_{ab})^2`,
  with rest length :math:`\ell_{ab} = a` on the lattice.
* :class:`Bend` -- dihedral bending,
  :math:`E_\mathrm{bend} = \frac{\kappa}{2}\sum_{\langle\alpha\beta\rangle}|n_\alpha - n_\beta|^2`
  over pairs of edge-sharing triangles with unit normals :math:`n`.  With rest
  dihedral angles :math:`\theta^0` (a curved target, :mod:`petsheet.model.target`) it is
  Seung and Nelson's general form

  .. math::  E_\mathrm{bend} = \kappa\sum_{\langle\alpha\beta\rangle}\big[1 - \cos(\theta_{\alpha\beta}
             - \theta^0_{\alpha\beta})\big] = \kappa\sum\big[1 - c_0\, n_\alpha\cdot n_\beta
             - s_0\, \hat e\cdot(n_\alpha\times n_\beta)\big],

  :math:`c_0 = \cos\theta^0`, :math:`s_0 = \sin\theta^0`, :math:`\hat e` the shared edge
  in :math:`\alpha`'s counter-clockwise order, so that
  :math:`\cos\theta = n_\alpha\cdot n_\beta` and :math:`\sin\theta = \hat e\cdot(n_\alpha\times n_\beta)`.
  It is evaluated as :math:`\frac\kappa2|n_\alpha - m_\beta|^2` with
  :math:`m_\beta = c_0 n_\beta + s_0\, n_\beta\times\hat e`, :math:`n_\beta` turned by
  :math:`\theta^0` about the edge (equal, since :math:`|m_\beta| = 1` when
  :math:`\hat e\perp n_\beta`): a square, with no cancellation at the rest state.
  Why this form and not :math:`\frac\kappa2(\theta - \theta^0)^2`: it is the form of the
  flat energy (at :math:`\theta^0 = 0` it *is* :math:`\frac\kappa2|n_\alpha - n_\beta|^2`;
  the flat target keeps today's arithmetic, bit for bit), it needs no ``arccos`` (smooth
  at :math:`\theta = 0`, polynomial in :math:`n_\alpha, n_\beta, \hat e`, so the Hessian
  is too), and the two agree to :math:`O((\theta - \theta^0)^4)`.  Its gradient:
  :math:`\partial E/\partial n_\alpha = -\kappa m_\beta`,
  :math:`\partial E/\partial n_\beta = -\kappa(c_0 n_\alpha + s_0\,\hat e\times n_\alpha)`,
  :math:`\partial E/\partial\hat e = -\kappa s_0\, n_\alpha\times n_\beta`, through
  :math:`n = N/|N|` and :math:`\hat e = e/|e|` by their projectors.
* :class:`PenaltyWall` -- one-sided stiff springs instead of exact stamp bounds (what
  MD codes do), :math:`\frac{K_w}{2}\sum_\alpha [\max(0, h_\alpha - \delta)^2
  + \max(0, -\delta - h_\alpha)^2]`, in chart coordinates.
* :class:`Substrate` -- the spherical Winkler foundation,
  :math:`E_\mathrm{sub} = \frac{K}{2}\sum_\alpha (|x_\alpha| - R)^2 = \frac{K}{2}\sum_\alpha h_\alpha^2`,
  in the solver's chart coordinates, where the deflection
  :math:`h = |x| - R` is a coordinate (no cancellation at large :math:`R`).

What runs (``Term.space``):

* ``"cartesian"`` (strain, bend): :meth:`Term.energy_gradient` on the local
  positions, compiled (:mod:`petsheet.energy.kernel`) or this numpy reference;
* ``"radial"`` (the substrate): a function of :math:`h` alone, which the chart's
  pull-back evaluates in the same pass over the owned vertices
  (:meth:`petsheet.discretize.chart.Chart.pullback` with ``K``), compiled or numpy;
  :meth:`Substrate.energy_gradient` is the reference the tests hold that pass to;
* ``"chart"`` (penalty walls): :meth:`Term.energy_gradient` on the owned chart
  coordinates, numpy in both back-ends (a vectorised O(N) clip with no scatter:
  nothing for a compiled loop to gain).

The tests hold the compiled kernel and the chart's fused pass to this reference to 1e-12.
"""
from __future__ import annotations

import numpy as np


def _scatter_add(g: np.ndarray, idx: np.ndarray, f: np.ndarray):
    """``g[idx] += f`` for repeated indices, one bincount per component (fast)."""
    n = len(g)
    for c in range(3):
        g[:, c] += np.bincount(idx, weights=f[:, c], minlength=n)


class Term:
    """One energy term: a value and its exact gradient on local elements.

    ``space`` is ``"cartesian"`` for terms of the positions ``x`` (local,
    ghosts included), ``"chart"`` for terms of the solver coordinates ``q`` of
    owned vertices, and ``"radial"`` for ``K/2 sum h^2``, which the chart's
    pull-back evaluates (see the module docstring).
    """

    name = "term"
    space = "cartesian"

    def energy_gradient(self, x: np.ndarray, g: np.ndarray) -> float:  # pragma: no cover
        raise NotImplementedError

    def vertex_energy(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover
        """Energy shares per local vertex; they sum to the term's local energy."""
        raise NotImplementedError


class Strain(Term):
    """Stretching springs on bonds ``(b0, b1)`` with rest lengths ``rest``."""

    name = "strain"

    def __init__(self, k: float, bonds: np.ndarray, rest: np.ndarray):
        self.k = float(k)
        self.bonds = np.asarray(bonds)
        self.b0, self.b1 = self.bonds[:, 0], self.bonds[:, 1]  # views: no copies of the table
        self.rest = np.ascontiguousarray(rest, dtype=float)

    def _stretch(self, x):
        d = x[self.b1] - x[self.b0]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        return d, length, length - self.rest

    def energy_gradient(self, x, g):
        d, length, e = self._stretch(x)
        f = (self.k * e / length)[:, None] * d  # force on b1 along the bond
        _scatter_add(g, self.b1, f)
        _scatter_add(g, self.b0, -f)
        return 0.5 * self.k * float(e @ e)

    def vertex_energy(self, x):
        _, _, e = self._stretch(x)
        eb = 0.25 * self.k * e * e  # half of each bond's energy to each end
        n = len(x)
        return np.bincount(self.b0, eb, n) + np.bincount(self.b1, eb, n)


def count_bad(triangles: np.ndarray, x: np.ndarray, inv_R: float) -> int:
    r"""Triangles that are degenerate (zero area) or inverted.

    A triangle is inverted when its normal points into the sphere,
    :math:`N\cdot(p_0/R + \hat z) \le 0` with positions measured from the pole
    (``inv_R = 0`` when flat).  Such a trial state is outside the model's domain.
    """
    t = triangles
    p0 = x[t[:, 0]]
    N = np.cross(x[t[:, 1]] - p0, x[t[:, 2]] - p0)
    up = N[:, 2] + inv_R * np.einsum("ij,ij->i", N, p0)
    area2 = np.sqrt(np.einsum("ij,ij->i", N, N))
    return int(np.count_nonzero(~((area2 > 0) & (up > 0))))


class Bend(Term):
    """Dihedral bending over hinges ``(ta, tb)`` of local triangles ``tri``.

    A degenerate or inverted triangle makes the energy ``inf`` (a domain error,
    from which TAO's line search backs off) and sets ``n_bad``.
    """

    name = "bend"

    def __init__(self, kappa: float, triangles: np.ndarray, hinges: np.ndarray, R: float = np.inf,
                 theta0: np.ndarray | None = None):
        self.kappa = float(kappa)
        self.tri = np.ascontiguousarray(triangles)
        self.ha, self.hb = hinges[:, 0], hinges[:, 1]  # views: no copies of the table
        self.inv_R = 0.0 if np.isinf(R) else 1.0 / float(R)
        self.n_bad = 0
        # Rest angles (None: the flat sheet, today's arithmetic): cos, sin and the shared edge.
        self.theta0 = None if theta0 is None else np.ascontiguousarray(theta0, dtype=float)
        if self.theta0 is not None:
            from ..model.target import shared_edges

            self.c0, self.s0 = np.cos(self.theta0), np.sin(self.theta0)
            self.edge = shared_edges(self.tri[self.ha], self.tri[self.hb])

    def _normals(self, x):
        t = self.tri
        e1 = x[t[:, 1]] - x[t[:, 0]]
        e2 = x[t[:, 2]] - x[t[:, 0]]
        N = np.cross(e1, e2)
        area2 = np.sqrt(np.einsum("ij,ij->i", N, N))
        return e1, e2, N / area2[:, None], area2

    def _rest_terms(self, x, n):
        """Edge vector ``d``, its length, ``m_beta`` and ``Delta = n_alpha - m_beta`` per hinge (rest angles)."""
        d = x[self.edge[:, 1]] - x[self.edge[:, 0]]
        L = np.sqrt(np.einsum("ij,ij->i", d, d))
        e = d / L[:, None]
        na, nb = n[self.ha], n[self.hb]
        m = self.c0[:, None] * nb + self.s0[:, None] * np.cross(nb, e)
        return d, L, e, na, nb, m, na - m

    def energy_gradient(self, x, g):
        self.n_bad = count_bad(self.tri, x, self.inv_R)
        if self.n_bad:
            return np.inf
        e1, e2, n, area2 = self._normals(x)
        nt = len(n)
        gn = np.empty_like(n)
        if self.theta0 is None:
            dn = n[self.ha] - n[self.hb]
            E = 0.5 * self.kappa * float(np.einsum("ij,ij->", dn, dn))
            for c in range(3):
                w = self.kappa * dn[:, c]
                gn[:, c] = np.bincount(self.ha, w, nt) - np.bincount(self.hb, w, nt)
        else:
            d, L, e, na, nb, m, dn = self._rest_terms(x, n)
            E = 0.5 * self.kappa * float(np.einsum("ij,ij->", dn, dn))
            wa = -self.kappa * m
            wb = -self.kappa * (self.c0[:, None] * na + self.s0[:, None] * np.cross(e, na))
            for c in range(3):
                gn[:, c] = np.bincount(self.ha, wa[:, c], nt) + np.bincount(self.hb, wb[:, c], nt)
            # The edge direction e = d/|d|: through its projector onto the edge vector.
            we = -self.kappa * self.s0[:, None] * np.cross(na, nb)
            gd = (we - e * np.einsum("ij,ij->i", e, we)[:, None]) / L[:, None]
            _scatter_add(g, self.edge[:, 1], gd)
            _scatter_add(g, self.edge[:, 0], -gd)
        # Through the normalisation n = N/|N| (projector onto the tangent plane) ...
        gN = (gn - n * np.einsum("ij,ij->i", n, gn)[:, None]) / area2[:, None]
        # ... and the cross product N = e1 x e2.
        g1 = np.cross(e2, gN)
        g2 = np.cross(gN, e1)
        t = self.tri
        _scatter_add(g, t[:, 1], g1)
        _scatter_add(g, t[:, 2], g2)
        _scatter_add(g, t[:, 0], -(g1 + g2))
        return E

    def vertex_energy(self, x):
        _, _, n, _ = self._normals(x)
        dn = n[self.ha] - n[self.hb] if self.theta0 is None else self._rest_terms(x, n)[-1]
        eh = 0.5 * self.kappa * np.einsum("ij,ij->i", dn, dn)
        nt = len(n)
        et = (np.bincount(self.ha, eh, nt) + np.bincount(self.hb, eh, nt)) / 6.0
        nv = len(x)  # half a hinge to each triangle, a third of that to each corner
        return sum(np.bincount(self.tri[:, c], et, nv) for c in range(3))


class Substrate(Term):
    """Winkler springs ``K/2 h^2`` on the owned vertices (chart coordinates).

    In a solve the chart's pull-back evaluates it (``space = "radial"``); this
    method is the reference.
    """

    name = "substrate"
    space = "radial"

    def __init__(self, K: float):
        self.K = float(K)

    def energy_gradient(self, q, g):
        h = q[:, 2]
        g[:, 2] += self.K * h
        return 0.5 * self.K * float(h @ h)

    def vertex_energy(self, q):
        return 0.5 * self.K * q[:, 2] ** 2


class PenaltyWall(Term):
    """Penalty walls at ``h = +-delta``: ``K_w/2 [max(0, h - delta)^2 + max(0, -delta - h)^2]``."""

    name = "wall"
    space = "chart"

    def __init__(self, K_w: float, delta: float):
        self.K_w, self.delta = float(K_w), float(delta)

    def _pen(self, h):
        return np.maximum(0.0, h - self.delta) - np.maximum(0.0, -self.delta - h)

    def energy_gradient(self, q, g):
        p = self._pen(q[:, 2])
        g[:, 2] += self.K_w * p
        return 0.5 * self.K_w * float(p @ p)

    def vertex_energy(self, q):
        return 0.5 * self.K_w * self._pen(q[:, 2]) ** 2
