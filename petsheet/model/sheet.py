r"""The sheet: reference positions, bonds, triangles and hinges.

The Seung--Nelson sheet is an equitriangular lattice of spacing :math:`a` cut by
the disk :math:`|X| \le W`, with one vertex at the centre.  Vertex
:math:`(i, j)` (axial indices) sits at

.. math::  X = a\,(i + j/2), \qquad Y = a\,\tfrac{\sqrt 3}{2}\, j .

Vertices are numbered row by row (``j`` then ``i``): this *global vertex order*
is cache-friendly, is the order of every output file and does not depend on the
number of ranks.  Triangles are all counter-clockwise in the reference plane.
A bond is an edge; a hinge is a pair of triangles that share an edge, and the
bending energy of the sheet sums over hinges.

Any planar triangulation that meshio reads can replace the lattice; its rest
lengths are then the reference edge lengths.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import PetsheetError


@dataclass
class Sheet:
    """Topology and reference geometry of a sheet, in global vertex order.

    Attributes
    ----------
    X : (N, 2) float array
        Reference (planar) positions.
    triangles : (T, 3) int array
        Counter-clockwise vertex triples.
    bonds : (M, 2) int array
        Edges ``(lo, hi)`` with ``lo < hi``, sorted.
    rest : (M,) float array
        Rest length of every bond.
    hinges : (H, 2) int array
        Triangle pairs sharing an edge.
    hinge_edges : (H, 2) int array
        The shared edge ``(lo, hi)`` of every hinge.
    W, a : float
        Radius of the sheet and lattice spacing (mean rest length for meshes).
    theta0 : (H,) float array or None
        Rest dihedral angle of every hinge (:mod:`petsheet.model.target`); None: all zero,
        the flat sheet.
    """

    X: np.ndarray
    triangles: np.ndarray
    bonds: np.ndarray
    rest: np.ndarray
    hinges: np.ndarray
    hinge_edges: np.ndarray
    W: float
    a: float
    theta0: Optional[np.ndarray] = None

    @property
    def n_vertices(self) -> int:
        return len(self.X)


def lattice_vertices(W: float, a: float = 1.0):
    """Axial indices and positions of the lattice vertices with ``|X| <= W``.

    Returns ``(ij, X)`` in global (row-major) order.
    """
    h = a * math.sqrt(3.0) / 2.0
    J = int(math.floor(W / h + 1e-9))
    j = np.arange(-J, J + 1)
    imax = int(math.ceil(W / a + J / 2.0)) + 1
    i = np.arange(-imax, imax + 1)
    jj, ii = np.meshgrid(j, i, indexing="ij")
    x = a * (ii + 0.5 * jj)
    y = h * jj
    # A relative tolerance keeps vertices that lie on the circle up to rounding.
    inside = x * x + y * y <= W * W * (1.0 + 1e-12)
    ij = np.stack([ii[inside], jj[inside]], axis=1)
    X = np.stack([x[inside], y[inside]], axis=1)
    return ij, X


def build_lattice(W: float, a: float = 1.0) -> Sheet:
    """The equitriangular lattice cut by the disk of radius ``W`` (vectorised, O(N) memory).

    The sheet is the disk of the lattice: every vertex with ``|X| <= W``, every lattice
    triangle whose three vertices are in the disk, the edges of those triangles as
    bonds, and every pair of edge-sharing triangles as a hinge.  (For ``W >= a`` every
    nearest-neighbour pair in the disk is an edge of some triangle of the disk: the
    third vertex on one side of a bond of midpoint ``m`` is no farther from the centre
    than the bond's far end once ``|m| >= a/2``.)

    Topology comes straight from the axial indices, without sorting edges.  Each
    triangle is anchored at its lowest-left vertex ``v = (i, j)``, which it contains:

    * up ``(i,j),(i+1,j),(i,j+1)`` and down ``(i,j),(i,j+1),(i-1,j+1)``, both
      counter-clockwise, numbered up-then-down in vertex order; a triangle exists
      exactly when its three vertices do;
    * bonds of vertex ``v``: to ``(i+1, j)`` (in up(v) or down(i+1, j-1)), to
      ``(i-1, j+1)`` (in down(v) or up(i-1, j)) and to ``(i, j+1)`` (in up(v) or down(v));
    * hinges: each up triangle with the down triangles across its three edges,
      ``down(i+1, j-1)`` (its bottom edge), ``down(i, j)`` (its left edge) and
      ``down(i+1, j)`` (its hypotenuse).

    :func:`from_triangles` builds the same tables for any mesh; a test holds the two
    equal, and another holds all four sets equal to a brute-force construction.
    """
    if not (W > 0 and a > 0):
        raise PetsheetError(f"lattice: need W > 0 and a > 0, got W={W}, a={a}")
    ij, X = lattice_vertices(W, a)
    n = len(X)
    it = np.int32 if n < 2**31 // 3 else np.int64  # indices: half the memory of int64
    i0, j0 = ij.min(axis=0) - 1
    ni, nj = ij.max(axis=0) - ij.min(axis=0) + 3
    index = np.full((nj, ni), -1, dtype=it)
    ii, jj = ij[:, 0] - i0, ij[:, 1] - j0
    index[jj, ii] = np.arange(n, dtype=it)
    del ij

    def at(di, dj):
        return index[jj + dj, ii + di]

    v = np.arange(n, dtype=it)
    right, up, upleft = at(1, 0), at(0, 1), at(-1, 1)
    downright, left = at(1, -1), at(-1, 0)
    del index, ii, jj
    has_up = (right >= 0) & (up >= 0)
    has_dn = (up >= 0) & (upleft >= 0)

    def shifted(mask, other):  # mask at another vertex (False where it does not exist)
        return np.where(other >= 0, mask[np.maximum(other, 0)], False)

    # Bonds are the edges of triangles, in (lo, hi) order, sorted: per vertex to the
    # right, up-left and up (row-major order makes each such pair (lo, hi)).
    b = np.stack([right, upleft, up], axis=1)
    keep = np.stack([has_up | shifted(has_dn, downright), has_dn | shifted(has_up, left),
                     has_up | has_dn], axis=1)
    bonds = np.empty((int(keep.sum()), 2), dtype=it)
    bonds[:, 0] = np.broadcast_to(v[:, None], keep.shape)[keep]
    bonds[:, 1] = b[keep]
    del b, keep
    exists = np.stack([has_up, has_dn], axis=1)
    tid = np.full((n, 2), -1, dtype=it)
    tid[exists] = np.arange(int(exists.sum()), dtype=it)
    triangles = np.empty((int(exists.sum()), 3), dtype=it)
    up_rows, dn_rows = tid[has_up, 0], tid[has_dn, 1]
    triangles[up_rows] = np.stack([v[has_up], right[has_up], up[has_up]], axis=1)
    triangles[dn_rows] = np.stack([v[has_dn], up[has_dn], upleft[has_dn]], axis=1)
    del exists, upleft, up_rows, dn_rows
    # Hinges in up-triangle order (no sort): each up triangle with the down triangles
    # across its bottom edge, its left edge and its hypotenuse.
    t_up, t_dn = tid[:, 0], tid[:, 1]

    def dn_at(other):
        return np.where(other >= 0, t_dn[np.maximum(other, 0)], -1)

    other = np.stack([dn_at(downright), t_dn, dn_at(right)], axis=1)
    ok = has_up[:, None] & (other >= 0)
    ta = np.broadcast_to(t_up[:, None], ok.shape)[ok]
    tb = other[ok]
    hinges = np.stack([np.minimum(ta, tb), np.maximum(ta, tb)], axis=1)
    e0 = np.broadcast_to(np.stack([v, v, right], axis=1), ok.shape)[ok]
    e1 = np.broadcast_to(np.stack([right, up, up], axis=1), ok.shape)[ok]
    hinge_edges = np.stack([e0, e1], axis=1)
    return Sheet(X=X, triangles=triangles, bonds=bonds, rest=np.broadcast_to(float(a), (len(bonds),)),
                 hinges=hinges, hinge_edges=hinge_edges, W=float(W), a=float(a))


def from_triangles(X, triangles, W=None, a=None, uniform_rest=None) -> Sheet:
    """Build bonds and hinges of any planar triangulation (vectorised).

    Parameters
    ----------
    X : (N, 2) array
        Reference positions.
    triangles : (T, 3) int array
        Vertex triples; they are reoriented counter-clockwise.
    uniform_rest : float, optional
        Rest length of every bond (the lattice); else the reference lengths.
    """
    X = np.ascontiguousarray(X, dtype=float)
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    n = len(X)
    if tri.ndim != 2 or tri.shape[1] != 3 or len(tri) == 0:
        raise PetsheetError("mesh: needs at least one triangle")
    if tri.min() < 0 or tri.max() >= n:
        raise PetsheetError("mesh: a triangle refers to a vertex that does not exist")
    e1 = X[tri[:, 1]] - X[tri[:, 0]]
    e2 = X[tri[:, 2]] - X[tri[:, 0]]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    scale = np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2))
    degenerate = np.abs(area2) <= 1e-10 * scale
    if degenerate.any():
        t = int(np.flatnonzero(degenerate)[0])
        raise PetsheetError(f"mesh: triangle {t} (vertices {tri[t].tolist()}) has zero area")
    flip = area2 < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]

    # Every directed edge once; an interior edge appears in two triangles.
    a_, b_ = tri[:, [0, 1, 2]].ravel(), tri[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a_, b_), np.maximum(a_, b_)
    key = lo * n + hi
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    first = np.ones(len(key_s), dtype=bool)
    first[1:] = key_s[1:] != key_s[:-1]
    starts = np.flatnonzero(first)
    counts = np.diff(np.append(starts, len(key_s)))
    if counts.max() > 2:
        raise PetsheetError("mesh: an edge is shared by more than two triangles (not a sheet)")
    bonds = np.stack([lo[order][starts], hi[order][starts]], axis=1)
    pair = starts[counts == 2]
    ta, tb = order[pair] // 3, order[pair + 1] // 3
    # Consistent orientation: the two triangles run the shared edge in opposite senses.
    if np.any(a_[order[pair]] == a_[order[pair + 1]]):
        raise PetsheetError("mesh: triangles are not consistently orientable")
    hinges = np.stack([np.minimum(ta, tb), np.maximum(ta, tb)], axis=1)
    hinge_edges = bonds[counts == 2]
    used = np.zeros(n, dtype=bool)
    used[tri.ravel()] = True
    if not used.all():
        raise PetsheetError(f"mesh: {int((~used).sum())} vertices belong to no triangle")
    d = X[bonds[:, 1]] - X[bonds[:, 0]]
    if uniform_rest is not None:
        rest = np.full(len(bonds), float(uniform_rest))
    else:
        rest = np.sqrt(np.einsum("ij,ij->i", d, d))
    if W is None:
        W = float(np.sqrt(np.einsum("ij,ij->i", X, X)).max())
    if a is None:
        a = float(rest.mean())
    return Sheet(X=X, triangles=tri, bonds=bonds, rest=rest, hinges=hinges,
                 hinge_edges=hinge_edges, W=float(W), a=float(a))


def _read_points(path: str):
    """Points (centred on their centroid, planar) and triangles of a meshio file."""
    import contextlib
    import io

    import meshio

    said = io.StringIO()  # meshio prints its reasons and may exit: keep them for one line
    try:
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            mesh = meshio.read(path)
    except (Exception, SystemExit) as exc:  # many types (and an exit): all mean "not readable"
        lines = [ln.strip() for ln in said.getvalue().splitlines() if ln.strip()]
        reason = str(exc) if not isinstance(exc, SystemExit) or not lines else lines[-1]
        reason = reason.removeprefix("Error:").strip()
        if "need at least one array to concatenate" in reason:  # meshio's VTU reader on zero cells
            raise PetsheetError(f"mesh {path!r}: has no triangles") from None
        raise PetsheetError(f"mesh {path!r}: cannot read: {reason}") from None
    # Points and lines (a boundary, markers) are harmless; a cell of any other kind is
    # part of the sheet that petsheet would not see: refused, never dropped.
    others = {}
    for c in mesh.cells:
        if c.type not in ("triangle", "vertex", "line") and len(c.data):
            others[c.type] = others.get(c.type, 0) + len(c.data)
    if others:
        what = ", ".join(f"{n} {t}" for t, n in others.items())
        raise PetsheetError(f"mesh {path!r}: holds cells other than triangles ({what}): petsheet reads "
                            "triangle meshes only (triangulate it first)")
    tris = [np.asarray(c.data) for c in mesh.cells if c.type == "triangle" and len(c.data)]
    if not tris:
        raise PetsheetError(f"mesh {path!r}: has no triangles")
    pts = np.asarray(mesh.points, dtype=float)
    if pts.ndim != 2 or len(pts) == 0:
        raise PetsheetError(f"mesh {path!r}: has no points")
    if not np.isfinite(pts).all():
        i = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise PetsheetError(f"mesh {path!r}: point {i} has a coordinate that is NaN or infinite")
    if pts.shape[1] == 3:
        z = pts[:, 2]
        if np.ptp(z) > 1e-9 * max(1.0, np.ptp(pts[:, :2])):
            raise PetsheetError(f"mesh {path!r}: the reference sheet must be planar (z = const)")
        pts = pts[:, :2]
    return pts - pts.mean(axis=0), np.concatenate(tris)


def mesh_extent(path: str):
    """``(radius, n_vertices)`` of the sheet a mesh file holds: the radius the scene's W takes."""
    pts, _ = _read_points(path)
    return float(np.sqrt(np.einsum("ij,ij->i", pts, pts)).max()), len(pts)


def read_mesh(path: str) -> Sheet:
    """Read a planar triangulated sheet with meshio, centred on its centroid."""
    return from_triangles(*_read_points(path))


def count_lattice_vertices(W: float, a: float = 1.0) -> int:
    """The number of vertices :func:`lattice_vertices` gives, counted row by row in O(W/a)."""
    return LatticeRows(W, a).n_vertices


class LatticeRows:
    r"""The analytic numbering of the disk lattice, in O(W/a) memory.

    Row :math:`j \in [-J, J]` of the disk holds the interval :math:`i \in [i_{lo}(j), i_{hi}(j)]`
    (the disk is convex).  Each row's range comes from the circle, then its ends are
    settled with the very comparison :func:`lattice_vertices` makes (rounding on the
    circle).  Prefix sums of the row counts give the global index of any vertex,
    and prefix sums of the per-row triangle counts the global index of any triangle,
    in the order of :func:`build_lattice` (vertex order; at each vertex its up
    triangle, then its down triangle).  Indices are int64: W = 3,000a has 3.3e7 vertices.
    """

    def __init__(self, W: float, a: float = 1.0):
        if not (W > 0 and a > 0):
            raise PetsheetError(f"lattice: need W > 0 and a > 0, got W={W}, a={a}")
        self.W, self.a = float(W), float(a)
        h = a * math.sqrt(3.0) / 2.0
        J = int(math.floor(W / h + 1e-9))
        j = np.arange(-J, J + 1, dtype=np.int64)
        r2 = W * W * (1.0 + 1e-12)

        def inside(i):
            x, y = a * (i + 0.5 * j), h * j
            return x * x + y * y <= r2

        xm = np.sqrt(np.maximum(r2 - (h * j) ** 2, 0.0)) / a
        lo = np.ceil(-xm - 0.5 * j).astype(np.int64)
        hi = np.floor(xm - 0.5 * j).astype(np.int64)
        for _ in range(2):  # a rounding step at each end, in either direction
            lo = np.where(inside(lo - 1), lo - 1, lo)
            lo = np.where(~inside(lo) & (lo <= hi), lo + 1, lo)
            hi = np.where(inside(hi + 1), hi + 1, hi)
            hi = np.where(~inside(hi) & (hi >= lo), hi - 1, hi)
        # One empty row beyond each end, so that row j + 1 and j - 1 always exist.
        self.J = J
        self.lo = np.concatenate([[1], lo, [1]])
        self.hi = np.concatenate([[0], np.maximum(hi, lo - 1), [0]])
        count = self.hi - self.lo + 1
        self.vstart = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
        self.n_vertices = int(self.vstart[-1])
        # Up triangle at (i, j): i, i+1 in row j and i in row j+1; down: i in row j and
        # i, i-1 in row j+1.  Both sets are intervals of i per row.
        nxt = np.arange(1, len(count) + 1).clip(max=len(count) - 1)
        nxt[-1] = 0  # the empty row
        self.up_lo = np.maximum(self.lo, self.lo[nxt])
        self.up_hi = np.minimum(self.hi - 1, self.hi[nxt])
        self.dn_lo = np.maximum(self.lo, self.lo[nxt] + 1)
        self.dn_hi = np.minimum(self.hi, self.hi[nxt])
        n_tri = (np.maximum(self.up_hi - self.up_lo + 1, 0) + np.maximum(self.dn_hi - self.dn_lo + 1, 0))
        self.tstart = np.concatenate([[0], np.cumsum(n_tri)]).astype(np.int64)
        self.n_triangles = int(self.tstart[-1])

    def _row(self, j):
        return np.asarray(j, dtype=np.int64) + self.J + 1

    def vid(self, i, j):
        """Global index of vertex ``(i, j)``, -1 where it is not in the disk (vectorised)."""
        i = np.asarray(i, dtype=np.int64)
        r = np.clip(self._row(j), 0, len(self.lo) - 1)
        ok = (i >= self.lo[r]) & (i <= self.hi[r])
        return np.where(ok, self.vstart[r] + i - self.lo[r], -1)

    def ij(self, g):
        """Axial indices ``(i, j)`` of global vertex indices ``g``."""
        g = np.asarray(g, dtype=np.int64)
        r = np.searchsorted(self.vstart, g, side="right") - 1
        return self.lo[r] + g - self.vstart[r], r - self.J - 1

    def positions(self, i, j):
        """Reference positions of vertices ``(i, j)``, with the arithmetic of :func:`lattice_vertices`."""
        h = self.a * math.sqrt(3.0) / 2.0
        return np.stack([self.a * (i + 0.5 * j), h * j], axis=1)

    def _tri_before(self, i, r):
        """Triangles anchored at the vertices of row ``r`` left of ``i``."""
        n_up = np.clip(i - self.up_lo[r], 0, np.maximum(self.up_hi[r] - self.up_lo[r] + 1, 0))
        n_dn = np.clip(i - self.dn_lo[r], 0, np.maximum(self.dn_hi[r] - self.dn_lo[r] + 1, 0))
        return self.tstart[r] + n_up + n_dn

    def has_up(self, i, j):
        """Whether the up triangle ``(i,j),(i+1,j),(i,j+1)`` is in the disk."""
        i = np.asarray(i, dtype=np.int64)
        r = np.clip(self._row(j), 0, len(self.lo) - 1)
        return (i >= self.up_lo[r]) & (i <= self.up_hi[r])

    def has_dn(self, i, j):
        """Whether the down triangle ``(i,j),(i,j+1),(i-1,j+1)`` is in the disk."""
        i = np.asarray(i, dtype=np.int64)
        r = np.clip(self._row(j), 0, len(self.lo) - 1)
        return (i >= self.dn_lo[r]) & (i <= self.dn_hi[r])

    def tid_up(self, i, j):
        """Global index of the up triangle anchored at ``(i, j)``, -1 if there is none."""
        i = np.asarray(i, dtype=np.int64)
        r = np.clip(self._row(j), 0, len(self.lo) - 1)
        return np.where(self.has_up(i, j), self._tri_before(i, r), -1)

    def tid_dn(self, i, j):
        """Global index of the down triangle anchored at ``(i, j)``, -1 if there is none."""
        i = np.asarray(i, dtype=np.int64)
        r = np.clip(self._row(j), 0, len(self.lo) - 1)
        return np.where(self.has_dn(i, j), self._tri_before(i, r) + self.has_up(i, j), -1)

    def triangles_at(self, g):
        """Global indices and vertex triples of the triangles anchored at vertices ``g``, in global order."""
        g = np.asarray(g, dtype=np.int64)
        i, j = self.ij(g)
        right, up, upleft = self.vid(i + 1, j), self.vid(i, j + 1), self.vid(i - 1, j + 1)
        tri = np.stack([np.stack([g, right, up], axis=1), np.stack([g, up, upleft], axis=1)], axis=1)
        tid = np.stack([self.tid_up(i, j), self.tid_dn(i, j)], axis=1)
        ok = tid >= 0
        return tid[ok], tri[ok]

    def triangle_range(self, lo: int, hi: int):
        """Global indices ``[t0, t1)`` of the triangles anchored at vertices ``[lo, hi)``."""
        def first(g):
            if g >= self.n_vertices:
                return self.n_triangles
            i, j = self.ij(g)
            return int(self._tri_before(i, np.clip(self._row(j), 0, len(self.lo) - 1)))
        return first(lo), first(hi)


@dataclass
class SheetPart:
    """One rank's share of a sheet, in global indices (int64): what it evaluates.

    Attributes
    ----------
    owned : (n,) int array
        Owned vertices, sorted.
    X_owned : (n, 2) float array
    bonds, rest : owned bonds (owner of the lower vertex) and their rest lengths.
    tid_own, tri_own : owned triangles (owner of the lowest vertex): global indices, sorted, and vertex triples.
    tid_ghost, tri_ghost : edge-neighbours of owned triangles owned elsewhere.
    pairs : (P, 2) int array
        Every hinge (lower, higher triangle) that touches an owned triangle.
    theta0 : (P,) float array or None
        The rest dihedral angle of each pair (None: all zero).
    """

    owned: np.ndarray
    X_owned: np.ndarray
    bonds: np.ndarray
    rest: np.ndarray
    tid_own: np.ndarray
    tri_own: np.ndarray
    tid_ghost: np.ndarray
    tri_ghost: np.ndarray
    pairs: np.ndarray
    theta0: Optional[np.ndarray] = None


def lattice_part(rows: LatticeRows, owned: np.ndarray, is_owned, target=None) -> SheetPart:
    """The share of the lattice anchored at the vertices ``owned``, from the analytic numbering.

    The same elements as :func:`build_lattice` builds, found from the axial indices of
    the owned vertices alone (O(len(owned)) memory): bonds to the right, up-left and up
    neighbour, kept when a triangle of the disk holds them; the up and down triangle of
    each vertex; the edge-neighbours of an up triangle ``(i,j)`` are the down triangles
    at ``(i+1,j-1)``, ``(i,j)``, ``(i+1,j)``, those of a down triangle the up triangles at
    ``(i,j)``, ``(i-1,j+1)``, ``(i-1,j)``.

    Parameters
    ----------
    rows : LatticeRows
    owned : (n,) int array
        Global indices of the owned vertices, sorted.
    is_owned : callable
        ``is_owned(g)`` is True where global vertex ``g`` is owned (the partition).
    target : Target, optional
        A curved target (:mod:`petsheet.model.target`): the rest lengths and rest angles
        are its chords and dihedral angles, from the rest positions of the part's own
        vertices and ghosts (they are functions of the axial indices alone).
    """
    owned = np.asarray(owned, dtype=np.int64)
    i, j = rows.ij(owned)
    vid = rows.vid
    right, up, upleft = vid(i + 1, j), vid(i, j + 1), vid(i - 1, j + 1)
    has_up, has_dn = rows.has_up(i, j), rows.has_dn(i, j)
    b = np.stack([right, upleft, up], axis=1)
    keep = np.stack([has_up | rows.has_dn(i + 1, j - 1), has_dn | rows.has_up(i - 1, j), has_up | has_dn], axis=1)
    bonds = np.empty((int(keep.sum()), 2), dtype=np.int64)
    bonds[:, 0] = np.broadcast_to(owned[:, None], keep.shape)[keep]
    bonds[:, 1] = b[keep]
    del b, keep
    t_up, t_dn = rows.tid_up(i, j), rows.tid_dn(i, j)
    tid_own, tri_own = rows.triangles_at(owned)
    # Edge-neighbours: (anchor di, dj) of the three down triangles beside an up one, and back.
    # Each hinge once: from its up triangle when that is owned, else from its (owned) down one.
    pa, pb, ghost = [], [], []
    for (di, dj) in ((1, -1), (0, 0), (1, 0)):
        t = rows.tid_dn(i + di, j + dj)
        sel = has_up & (t >= 0)
        pa.append(t_up[sel]), pb.append(t[sel])
        far = sel & ~is_owned(vid(i + di, j + dj))
        ghost.append((i[far] + di, j[far] + dj, 0, t[far]))  # 0: a down triangle
    for (di, dj) in ((0, 0), (-1, 1), (-1, 0)):
        t = rows.tid_up(i + di, j + dj)
        sel = has_dn & (t >= 0)
        far = sel & ~is_owned(vid(i + di, j + dj))
        pa.append(t_dn[far]), pb.append(t[far])
        ghost.append((i[far] + di, j[far] + dj, 1, t[far]))  # 1: an up triangle
    pa, pb = np.concatenate(pa), np.concatenate(pb)
    pairs = np.stack([np.minimum(pa, pb), np.maximum(pa, pb)], axis=1)
    del pa, pb
    # Ghost triangles: the neighbours whose anchor vertex is owned elsewhere, once each.
    gi, gj, gk, gt = (np.concatenate([np.broadcast_to(np.asarray(a[c]), a[0].shape) for a in ghost])
                      for c in range(4))
    gt, first = np.unique(gt, return_index=True)
    gi, gj, gk = gi[first], gj[first], gk[first]
    av, r_, u_, ul_ = vid(gi, gj), vid(gi + 1, gj), vid(gi, gj + 1), vid(gi - 1, gj + 1)
    tri_ghost = np.where((gk == 1)[:, None], np.stack([av, r_, u_], axis=1), np.stack([av, u_, ul_], axis=1))
    part = SheetPart(owned=owned, X_owned=rows.positions(i, j), bonds=bonds,
                     rest=np.broadcast_to(float(rows.a), (len(bonds),)), tid_own=tid_own, tri_own=tri_own,
                     tid_ghost=gt, tri_ghost=tri_ghost, pairs=pairs)
    if target is not None and not target.flat:
        target.rest_part(rows, part)
    return part



def sheet_part(sheet: Sheet, lo: int, hi: int) -> SheetPart:
    """The share of a whole sheet owned by the vertex block ``[lo, hi)`` (masks, O(N) bytes)."""
    own_b = (sheet.bonds[:, 0] >= lo) & (sheet.bonds[:, 0] < hi)
    tmin = sheet.triangles.min(axis=1)
    own_t = (tmin >= lo) & (tmin < hi)
    del tmin
    H = sheet.hinges
    touch = own_t[H[:, 0]] | own_t[H[:, 1]]
    pairs = np.sort(H[touch], axis=1).astype(np.int64)
    mark = np.zeros(len(sheet.triangles), dtype=bool)
    mark[pairs.ravel()] = True
    tid_ghost = np.flatnonzero(mark & ~own_t)
    del mark
    tid_own = np.flatnonzero(own_t)
    return SheetPart(owned=np.arange(lo, hi, dtype=np.int64), X_owned=np.ascontiguousarray(sheet.X[lo:hi]),
                     bonds=sheet.bonds[own_b].astype(np.int64), rest=np.ascontiguousarray(sheet.rest[own_b]),
                     tid_own=tid_own, tri_own=sheet.triangles[tid_own].astype(np.int64),
                     tid_ghost=tid_ghost, tri_ghost=sheet.triangles[tid_ghost].astype(np.int64), pairs=pairs,
                     theta0=None if sheet.theta0 is None else np.ascontiguousarray(sheet.theta0[touch]))


def check_orientation(sheet: Sheet) -> np.ndarray:
    """Signed doubled areas of all triangles in the reference plane (all > 0)."""
    X, t = sheet.X, sheet.triangles
    e1, e2 = X[t[:, 1]] - X[t[:, 0]], X[t[:, 2]] - X[t[:, 0]]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
