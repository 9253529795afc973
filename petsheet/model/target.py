r"""The sheet's target (rest) geometry: flat, a spherical cap, or a disclinated disk.

A sheet is at rest when every bond has its rest length :math:`\ell_{ab}` and every hinge
its rest dihedral angle :math:`\theta^0_{\alpha\beta}`.  Three targets:

* ``"flat"``: the lattice of spacing :math:`a`, :math:`\ell = a`, :math:`\theta^0 = 0`.
* ``"sphere"``, radius :math:`R_t` (signed): the planar lattice mapped orthographically
  onto the cap (the map of the chart's :meth:`~petsheet.discretize.chart.Chart.project_plane`),
  measured from its pole,

  .. math::  P(X) = \Big(X,\ Y,\ -\frac{\rho^2}{R_t + \operatorname{sgn}(R_t)\sqrt{R_t^2 - \rho^2}}\Big),
             \qquad \rho = |X| < |R_t|,

  so :math:`R_t > 0` curves like the chart's sphere (centre at :math:`-R_t\hat z`) and
  :math:`R_t < 0` the other way.  Every bond's rest length is its chord
  :math:`|P(X_b) - P(X_a)|` and every hinge's rest angle the dihedral angle of the
  inscribed triangles, so the cap is free of stress and of bending energy on its own sphere.
* ``"disclination"`` with charge :math:`\pm 1`: :math:`6 \mp 1` copies of a 60° sector of
  the lattice glued cyclically edge to edge (:func:`build_disclination`): a five-fold
  (a wedge of :math:`s = \pi/3` removed) or seven-fold (a wedge inserted) centre,
  :math:`\ell = a` and :math:`\theta^0 = 0` everywhere.  Its planar positions are the
  flat disclination, polar angle scaled by :math:`6/n`: the state held flat (not at rest).

The dihedral angle of a hinge :math:`(\alpha, \beta)` is signed,

.. math::  \theta = \operatorname{atan2}\big(\hat e\cdot(n_\alpha\times n_\beta),\ n_\alpha\cdot n_\beta\big),

with :math:`\hat e` the shared edge run in :math:`\alpha`'s counter-clockwise order (the
same value from :math:`\beta`'s side: both the edge and the cross product reverse).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import PetsheetError

#: The targets a scene may name.
TARGETS = ("flat", "sphere", "disclination")


@dataclass(frozen=True)
class Target:
    """A sheet's rest geometry.

    Attributes
    ----------
    kind : {"flat", "sphere", "disclination"}
    R_target : float or None
        The cap's signed radius (``"sphere"``).
    charge : int or None
        +1 (five-fold) or -1 (seven-fold) (``"disclination"``).
    """

    kind: str = "flat"
    R_target: Optional[float] = None
    charge: Optional[int] = None

    @property
    def flat(self) -> bool:
        """True when the target is the flat lattice (today's sheet, unchanged)."""
        return self.kind == "flat"

    @property
    def n_sectors(self) -> int:
        """The number of 60° sectors around the centre (6 unless a disclination)."""
        return 6 - int(self.charge) if self.kind == "disclination" else 6

    def embed(self, X: np.ndarray) -> np.ndarray:
        """Rest positions (n, 3) of planar positions ``X`` (n, 2): the cap for ``"sphere"``,
        the plane otherwise."""
        X = np.asarray(X, dtype=float)
        out = np.zeros((len(X), 3))
        out[:, :2] = X
        if self.kind == "sphere":
            R = float(self.R_target)
            rho2 = np.einsum("ij,ij->i", X, X)
            out[:, 2] = -rho2 / (R + math.copysign(1.0, R) * np.sqrt(R * R - rho2))
        return out

    def rest_part(self, rows, part):
        """Rest lengths and rest angles of a lattice part (:func:`~petsheet.model.sheet.lattice_part`),
        in place, from the rest positions of its own vertices and ghosts (functions of the axial
        indices alone, so each rank computes its own)."""
        tid = np.concatenate([part.tid_own, part.tid_ghost])
        tri = np.concatenate([part.tri_own, part.tri_ghost])
        order = np.argsort(tid)
        tid, tri = tid[order], tri[order]
        verts = np.unique(np.concatenate([part.bonds.ravel(), tri.ravel()]))
        P = self.embed(rows.positions(*rows.ij(verts)))
        part.rest = rest_lengths(P, np.searchsorted(verts, part.bonds))
        local = np.searchsorted(verts, tri)
        ta, tb = (local[np.searchsorted(tid, part.pairs[:, c])] for c in range(2))
        part.theta0 = dihedral_angles(P, ta, tb)

    def attrs(self) -> dict:
        """The target as HDF5 attributes (``target``, ``R_target``, ``charge``; nan/0 when unset)."""
        return {"target": self.kind, "R_target": float("nan") if self.R_target is None else float(self.R_target),
                "charge": 0 if self.charge is None else int(self.charge)}


def shared_edges(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """The edge ``(p, q)`` that triangle ``ta`` shares with ``tb``, run in ``ta``'s order (H, 2)."""
    ta, tb = np.asarray(ta), np.asarray(tb)
    inb = (ta[:, :, None] == tb[:, None, :]).any(axis=2)  # which of ta's vertices are in tb
    first = np.where(inb[:, 0] & inb[:, 1], 0, np.where(inb[:, 1] & inb[:, 2], 1, 2))
    if not np.all(inb.sum(axis=1) == 2):
        raise ValueError("every hinge must join two triangles sharing exactly one edge")
    rows = np.arange(len(ta))
    return np.stack([ta[rows, first], ta[rows, (first + 1) % 3]], axis=1)


def dihedral_angles(P: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    r"""Signed dihedral angles :math:`\theta` (module docstring) of triangle pairs at positions ``P``."""
    def normal(t):
        N = np.cross(P[t[:, 1]] - P[t[:, 0]], P[t[:, 2]] - P[t[:, 0]])
        return N / np.linalg.norm(N, axis=1)[:, None]

    na, nb = normal(ta), normal(tb)
    e = shared_edges(ta, tb)
    d = P[e[:, 1]] - P[e[:, 0]]
    d /= np.linalg.norm(d, axis=1)[:, None]
    return np.arctan2(np.einsum("ij,ij->i", d, np.cross(na, nb)), np.einsum("ij,ij->i", na, nb))


def rest_lengths(P: np.ndarray, bonds: np.ndarray) -> np.ndarray:
    """Chords ``|P[b1] - P[b0]|`` of the bonds at rest positions ``P``."""
    d = P[bonds[:, 1]] - P[bonds[:, 0]]
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def apply_target(sheet, target: Target):
    """``sheet`` with the rest lengths and rest angles of ``target`` (a curved target only)."""
    import dataclasses

    if target.kind != "sphere":
        return sheet
    P = target.embed(sheet.X)
    T = sheet.triangles
    return dataclasses.replace(sheet, rest=rest_lengths(P, sheet.bonds),
                               theta0=dihedral_angles(P, T[sheet.hinges[:, 0]], T[sheet.hinges[:, 1]]))


# --- the disclinated disk -------------------------------------------------------------
def build_disclination(W: float, a: float, charge: int):
    r"""The disk of radius ``W`` of a lattice with a disclination of ``charge`` at its centre.

    Construction: the closed 60° sector of the lattice between the rays :math:`(i, 0)` and
    :math:`(0, j)`, :math:`i, j \ge 0`, cut by :math:`|X| \le W` (vertices :math:`(i, j)`,
    :math:`i, j \ge 0`; triangles: the up triangles :math:`(i,j),(i+1,j),(i,j+1)` and the down
    triangles :math:`(i+1,j),(i+1,j+1),(i,j+1)` in it, both counter-clockwise).  Copy
    :math:`k = 0 \ldots n-1`, :math:`n = 6 - q`, is glued to copy :math:`k+1` along the
    ray: vertex :math:`(0, j)` of copy :math:`k` is vertex :math:`(j, 0)` of copy :math:`k+1`
    (the sector's 60° rotation maps the ray :math:`(i,0)` onto :math:`(0,i)`), and the centre
    is shared by all.  Every bond is an edge of one sector's triangle: rest length
    :math:`a` everywhere.  With :math:`n = 6` it is the lattice itself (a test).

    Planar positions: a vertex at radius :math:`r` and angle :math:`\phi \in [0, \pi/3]` in
    copy :math:`k` sits at radius :math:`r`, angle :math:`(k\pi/3 + \phi)\,6/n`.  Vertices
    are numbered by those positions' rows (``y``, then ``x``), the triangles in their
    lowest vertex's order.
    """
    if charge not in (1, -1):
        raise PetsheetError(f"disclination: charge must be +1 or -1, got {charge!r}")
    return _disclination_sectors(W, a, 6 - int(charge))


def _disclination_sectors(W: float, a: float, n: int):
    """:func:`build_disclination` with ``n`` sectors (6: the lattice itself)."""
    from .sheet import from_triangles

    if not (W >= a > 0):
        raise PetsheetError(f"disclination: need W >= a > 0, got W={W}, a={a}")
    h = math.sqrt(3.0) / 2.0
    m = int(math.ceil(2.0 * W / a)) + 2
    i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    x, y = a * (i + 0.5 * j), a * h * j
    inside = x * x + y * y <= W * W * (1.0 + 1e-12)
    i, j = i[inside], j[inside]
    # Sector vertices: the centre, the ray (i, 0) (owned by this copy), the interior
    # (i, j > 0 and i > 0); the ray (0, j) belongs to the next copy as its (j, 0).
    own = ~((i == 0) & (j > 0)) & ~((i == 0) & (j == 0))
    oi, oj = i[own], j[own]  # per copy: the ray (i >= 1, 0) and the interior
    n_own = len(oi)
    local = -np.ones((m + 2, m + 2), dtype=np.int64)
    local[oi, oj] = np.arange(n_own)

    def vid(k, ii, jj):
        """Global (pre-sort) id of vertex (ii, jj) of copy k: 0 the centre, then copies in turn."""
        ii, jj = np.asarray(ii), np.asarray(jj)
        on_next = (ii == 0) & (jj > 0)  # the ray (0, j) is the next copy's (j, 0)
        kk = np.where(on_next, (k + 1) % n, k)
        li = np.where(on_next, jj, ii)
        lj = np.where(on_next, 0, jj)
        v = local[li, lj]
        centre = (ii == 0) & (jj == 0)
        return np.where(centre, 0, np.where(v >= 0, 1 + kk * n_own + v, -1))

    # Sector triangles (anchored at (i, j) with all three vertices in the disk).
    tris = []
    for k in range(n):
        for corners in (((0, 0), (1, 0), (0, 1)), ((1, 0), (1, 1), (0, 1))):
            t = np.stack([vid(k, i + di, j + dj) for di, dj in corners], axis=1)
            tris.append(t[(t >= 0).all(axis=1)])
    tri = np.concatenate(tris)
    # Planar positions of the flat disclination.
    r = np.hypot(a * (oi + 0.5 * oj), a * h * oj)
    phi = np.arctan2(a * h * oj, a * (oi + 0.5 * oj))
    X = np.zeros((1 + n * n_own, 2))
    for k in range(n):
        ang = (k * math.pi / 3.0 + phi) * 6.0 / n
        X[1 + k * n_own:1 + (k + 1) * n_own] = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    if n == 6:  # the lattice itself: exact lattice coordinates, not rounded through the polar form
        for k in range(6):
            c, s = math.cos(k * math.pi / 3.0), math.sin(k * math.pi / 3.0)
            px, py = a * (oi + 0.5 * oj), a * h * oj
            X[1 + k * n_own:1 + (k + 1) * n_own] = np.stack([c * px - s * py, s * px + c * py], axis=1)
    # Row order of the planar positions (rounded rows: the lattice's own order when n = 6).
    order = np.lexsort((X[:, 0], np.round(X[:, 1] / (a * h), 6)))
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    X, tri = X[order], inv[tri]
    tri = tri[np.lexsort((tri.max(axis=1), tri.min(axis=1)))]
    return from_triangles(X, tri, W=float(W), a=float(a), uniform_rest=float(a))
