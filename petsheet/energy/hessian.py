r"""The exact Hessian of the energy in the solver coordinates, assembled in parallel.

The energy is :math:`E(q) = E_x(x(q)) + E_q(q)`: the Cartesian terms (strain,
bend) of the positions :math:`x` and the chart-space terms (Winkler, walls) of
:math:`q = (u, v, h)`.  By the chain rule, per pair of vertices :math:`a, b`,

.. math::  H^q_{ab} = J_a^\mathsf{T} H^x_{ab} J_b
           + \delta_{ab}\Big(\sum_i g_{a,i}\,\frac{\partial^2 x_{a,i}}{\partial q_a^2}
           + \frac{\partial^2 E_q}{\partial q_a^2}\Big),

with :math:`J_a = \partial x_a/\partial q_a` the chart's Jacobian and
:math:`g_a = \partial E_x/\partial x_a` the *total* Cartesian gradient (summed over
ranks).  The pieces, each vectorised over its elements:

**Chart** (:mod:`petsheet.discretize.chart`): :math:`x = (R+h)\hat n - R\hat z`,
:math:`\hat n = p/s`, :math:`p = (u, v, R)`, :math:`s = |p|`. With
:math:`\partial_a \hat n = (e_a - \hat n\,\hat n_a)/s` for :math:`a \in \{u, v\}`,

.. math::  x_{,a} = (R+h)\,\partial_a\hat n,\quad x_{,h} = \hat n,\quad
           x_{,ah} = \partial_a \hat n,\quad x_{,hh} = 0,\quad
           x_{,ab} = \frac{R+h}{s^2}\big(3\hat n\,\hat n_a\hat n_b - e_a\hat n_b - e_b\hat n_a
           - \delta_{ab}\hat n\big).

Flat (:math:`R = \infty`): :math:`J = I` and no curvature term.

**Strain**, per bond :math:`d = x_b - x_a`, :math:`L = |d|`, :math:`\hat d = d/L`:
the 6x6 block is :math:`\begin{pmatrix} K & -K\\ -K & K\end{pmatrix}` with
:math:`K = k\,[\hat d\hat d^\mathsf{T} + (1 - \ell/L)(I - \hat d\hat d^\mathsf{T})]`.

**Bend**, per hinge of triangles :math:`\alpha, \beta` (four vertices, 12x12):
with :math:`\Delta = n_\alpha - n_\beta`,

.. math::  H = \kappa\,(D_\alpha - D_\beta)^\mathsf{T}(D_\alpha - D_\beta)
           + \kappa \sum_c \Delta_c\,(\nabla^2 n_{\alpha,c} - \nabla^2 n_{\beta,c}),

where :math:`D = \partial n/\partial X` (3x9 per triangle).  For a triangle
:math:`N = \sum_{\rm cyc} x_i\times x_{i+1}`, :math:`n = N/|N|`,
:math:`\partial N/\partial x_i = A_i = [x_{i+2} - x_{i+1}]_\times`,
:math:`D = P A` with :math:`P = (I - nn^\mathsf{T})/|N|`, and the contraction of the
second derivative with a weight :math:`w`,

.. math::  \sum_c w_c \nabla^2 n_c = A^\mathsf{T} M A + Z,\qquad
           M = \frac{3(w\cdot n)\,nn^\mathsf{T} - wn^\mathsf{T} - nw^\mathsf{T} - (w\cdot n) I}{|N|^2},

where :math:`Z` holds :math:`z = Pw` through the second derivatives of the cross
product: blocks :math:`Z_{i,i+1} = -[z]_\times`, :math:`Z_{i+1,i} = [z]_\times`
(indices cyclic), zero diagonal blocks.

The *Gauss-Newton* matrix, a positive semi-definite preconditioner for the
indefinite Hessian of a wrinkling sheet, keeps only :math:`\kappa D^\mathsf{T} D` of
each hinge, drops the transverse term of compressed bonds (:math:`\ell > L`) and the
chart's curvature term.

**Winkler** :math:`K/2\,h^2`: :math:`K` on the :math:`hh` entry.
**Penalty walls**: :math:`K_w` on the :math:`hh` entry where :math:`|h| > \delta`.

The matrix is a parallel AIJ with block size 3 (one block per vertex pair),
preallocated exactly from the distributed sheet: each rank computes the block
pairs of its own elements, sends the pairs of rows it does not own to their
owners, and every rank preallocates its rows from the union.  An assembly sums
each rank's element blocks into its pairs (locally), adds them through the
ghosted local-to-global map, and PETSc moves the ghost rows to their owners.
"""
from __future__ import annotations

import functools
import math
import time

import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc

from ..discretize.chart import Chart
from ..profiling import event


# --- the chart ------------------------------------------------------------------
# The chart's derivatives are the chart's own (:mod:`petsheet.discretize.chart`: the
# sphere's here above, the quadric's in QuadricChart); these name the sphere's by R.
def chart_jacobian(R: float, q: np.ndarray) -> np.ndarray:
    """``J[v, i, j] = dx_i/dq_j`` per vertex of the sphere's chart, shape (n, 3, 3)."""
    return Chart(R, compiled=False).jacobian(q)


def chart_curvature(R: float, q: np.ndarray, g: np.ndarray) -> np.ndarray:
    r"""``C[v] = sum_i g_i d^2 x_i/dq^2`` per vertex of the sphere's chart, (n, 3, 3) (zero when flat)."""
    return Chart(R, compiled=False).curvature(q, g)


def chart_velocity(R: float, q: np.ndarray, xdot: np.ndarray) -> np.ndarray:
    """The solver-coordinate velocity ``qdot = J^-1 xdot`` of a Cartesian velocity field."""
    return Chart(R, compiled=False).velocity(q, xdot)


# --- the Cartesian terms ----------------------------------------------------------
def strain_blocks(term, x: np.ndarray, gauss_newton: bool = False) -> np.ndarray:
    """Per bond the 3x3 block ``K`` of its 6x6 Hessian ``[[K, -K], [-K, K]]``.

    ``gauss_newton``: compressed bonds lose their (negative) transverse term."""
    d = x[term.b1] - x[term.b0]
    L = np.sqrt(np.einsum("ij,ij->i", d, d))
    dd = np.einsum("ij,ik->ijk", d, d) / (L * L)[:, None, None]
    t = 1.0 - term.rest / L  # the tension's share, transverse to the bond
    if gauss_newton:
        t = np.maximum(t, 0.0)
    K = dd * (1.0 - t)[:, None, None]
    K += t[:, None, None] * np.eye(3)
    return term.k * K


def _cross_matrix(z):
    """``[z]_x`` per row of ``z``: ``[z]_x b = z x b``."""
    m = np.zeros(z.shape + (3,))
    m[:, 0, 1], m[:, 0, 2] = -z[:, 2], z[:, 1]
    m[:, 1, 0], m[:, 1, 2] = z[:, 2], -z[:, 0]
    m[:, 2, 0], m[:, 2, 1] = -z[:, 1], z[:, 0]
    return m


def triangle_normals(x: np.ndarray, tri: np.ndarray):
    """Unit normals ``n``, ``|N|``, ``A = dN/dX`` (T, 3, 9) and ``D = dn/dX`` (T, 3, 9)."""
    p = [x[tri[:, i]] for i in range(3)]
    N = np.cross(p[1] - p[0], p[2] - p[0])
    area2 = np.sqrt(np.einsum("ij,ij->i", N, N))
    n = N / area2[:, None]
    A = np.concatenate([_cross_matrix(p[(i + 2) % 3] - p[(i + 1) % 3]) for i in range(3)], axis=2)
    P = (np.eye(3) - np.einsum("ij,ik->ijk", n, n)) / area2[:, None, None]
    return n, area2, A, P, P @ A


def normal_second(n, area2, A, P, w) -> np.ndarray:
    r"""``sum_c w_c d^2 n_c / dX^2`` per triangle (T, 9, 9) for weights ``w`` (T, 3)."""
    wn = np.einsum("ij,ij->i", w, n)
    M = 3.0 * wn[:, None, None] * np.einsum("ij,ik->ijk", n, n)
    wnT = np.einsum("ij,ik->ijk", w, n)
    M -= wnT + wnT.transpose(0, 2, 1)
    M -= wn[:, None, None] * np.eye(3)
    M /= (area2 * area2)[:, None, None]
    S = np.einsum("tki,tkl,tlj->tij", A, M, A, optimize=True)
    zx = _cross_matrix(np.einsum("tij,tj->ti", P, w))
    for i in range(3):
        j = (i + 1) % 3
        S[:, 3 * i:3 * i + 3, 3 * j:3 * j + 3] -= zx
        S[:, 3 * j:3 * j + 3, 3 * i:3 * i + 3] += zx
    return S


def hinge_vertices(tri: np.ndarray, ha: np.ndarray, hb: np.ndarray):
    """The four vertices of each hinge (``alpha``'s three, then ``beta``'s apex) and
    the slots (0..3) of ``beta``'s vertices among them."""
    ta, tb = tri[ha], tri[hb]
    eq = tb[:, :, None] == ta[:, None, :]
    shared = eq.any(axis=2)
    slot = np.where(shared, eq.argmax(axis=2), 3)
    apex = tb[~shared]
    if len(apex) != len(ha):
        raise ValueError("every hinge must join two triangles sharing exactly one edge")
    return np.column_stack([ta, apex]), slot


def bend_blocks(term, x: np.ndarray, slot: np.ndarray, gauss_newton: bool = False) -> np.ndarray:
    """Per hinge the 12x12 Hessian of ``kappa/2 |n_alpha - n_beta|^2`` (vertex order
    of :func:`hinge_vertices`); ``gauss_newton``: the first term only.  With rest angles
    (``term.theta0``): :func:`bend_rest_blocks`."""
    if getattr(term, "theta0", None) is not None:
        return bend_rest_blocks(term, x, slot, gauss_newton)
    n, area2, A, P, D = triangle_normals(x, term.tri)
    ha, hb = term.ha, term.hb
    nh = len(ha)
    delta = n[ha] - n[hb]
    # Scalar columns of beta's nine coordinates among the hinge's twelve.
    cols_b = (3 * slot[:, :, None] + np.arange(3)).reshape(nh, 9)
    rows = np.arange(nh)[:, None]
    Dd = np.zeros((nh, 3, 12))
    Dd[:, :, :9] = D[ha]
    Dd[rows[:, :, None], np.arange(3)[None, :, None], cols_b[:, None, :]] -= D[hb]
    H = np.einsum("hki,hkj->hij", Dd, Dd)
    if gauss_newton:
        return term.kappa * H
    H[:, :9, :9] += normal_second(n[ha], area2[ha], A[ha], P[ha], delta)
    Sb = normal_second(n[hb], area2[hb], A[hb], P[hb], delta)
    H[rows[:, :, None], cols_b[:, :, None], cols_b[:, None, :]] -= Sb
    return term.kappa * H


def _sym(Xa, B, Xb):
    """``Xa^T B Xb + (Xa^T B Xb)^T`` per hinge (Xa, Xb: (H, 3, 12); B: (H, 3, 3) or (3, 3))."""
    M = np.einsum("hki,hkl,hlj->hij", Xa, np.broadcast_to(B, (len(Xa), 3, 3)), Xb, optimize=True)
    return M + M.transpose(0, 2, 1)


def bend_rest_blocks(term, x: np.ndarray, slot: np.ndarray, gauss_newton: bool = False) -> np.ndarray:
    r"""Per hinge the 12x12 Hessian of :math:`\kappa[1 - c_0\, n_\alpha\cdot n_\beta
    - s_0\, \hat e\cdot(n_\alpha\times n_\beta)]` (rest angles; vertex order of :func:`hinge_vertices`).

    With :math:`u = n_\alpha`, :math:`v = n_\beta`, :math:`w = \hat e` and their Jacobians
    :math:`D_u, D_v, D_w` (3x12; :math:`D_w = P_e (\partial e/\partial X)`,
    :math:`P_e = (I - \hat e\hat e^\mathsf{T})/|e|`), the triple product
    :math:`T = u\cdot(v\times w)` has :math:`\partial^2 T/\partial u\,\partial v = -[w]_\times`,
    :math:`\partial^2 T/\partial v\,\partial w = -[u]_\times`,
    :math:`\partial^2 T/\partial w\,\partial u = -[v]_\times`, so

    .. math::  H/\kappa = -c_0\,\mathrm{sym}(D_u^\mathsf{T} D_v)
               - s_0\,\mathrm{sym}\big(D_u^\mathsf{T}(-[w]_\times)D_v + D_v^\mathsf{T}(-[u]_\times)D_w
               + D_w^\mathsf{T}(-[v]_\times)D_u\big)
               - S_u(c_0 v + s_0\, v\times w) - S_v(c_0 u + s_0\, w\times u) - S_w(s_0\, u\times v),

    :math:`\mathrm{sym}(M) = M + M^\mathsf{T}`, :math:`S_u(y) = \sum_c y_c\nabla^2 u_c`
    (:func:`normal_second`; for :math:`\hat e = e/|e|` the same :math:`M` with :math:`|e|`, on
    the blocks :math:`\pm` of the edge's two ends).  ``gauss_newton``: :math:`\kappa J^\mathsf{T}J`
    of the square form :math:`\frac\kappa2|F|^2`, :math:`F = u - c_0 v - s_0\, v\times w`,
    :math:`J = D_u - c_0 D_v + s_0([w]_\times D_v - [v]_\times D_w)`.
    """
    n, area2, A, P, D = triangle_normals(x, term.tri)
    ha, hb = term.ha, term.hb
    nh = len(ha)
    rows = np.arange(nh)[:, None]
    cols_b = (3 * slot[:, :, None] + np.arange(3)).reshape(nh, 9)
    Du = np.zeros((nh, 3, 12))
    Du[:, :, :9] = D[ha]
    Dv = np.zeros((nh, 3, 12))
    Dv[rows[:, :, None], np.arange(3)[None, :, None], cols_b[:, None, :]] = D[hb]
    ta = term.tri[ha]
    se = [np.argmax(ta == term.edge[:, c][:, None], axis=1) for c in range(2)]  # the edge's slots in alpha
    d = x[term.edge[:, 1]] - x[term.edge[:, 0]]
    L = np.sqrt(np.einsum("ij,ij->i", d, d))
    e = d / L[:, None]
    Pe = (np.eye(3) - np.einsum("ij,ik->ijk", e, e)) / L[:, None, None]
    Dw = np.zeros((nh, 3, 12))
    for c in range(3):
        Dw[np.arange(nh), :, 3 * se[1] + c] += Pe[:, :, c]
        Dw[np.arange(nh), :, 3 * se[0] + c] -= Pe[:, :, c]
    u, v = n[ha], n[hb]
    c0, s0 = term.c0[:, None, None], term.s0[:, None, None]
    if gauss_newton:
        J = Du - c0 * Dv + s0 * (_cross_matrix(e) @ Dv - _cross_matrix(v) @ Dw)
        return term.kappa * np.einsum("hki,hkj->hij", J, J)
    H = -c0 * _sym(Du, np.eye(3), Dv)
    H -= s0 * (_sym(Du, -_cross_matrix(e), Dv) + _sym(Dv, -_cross_matrix(u), Dw) + _sym(Dw, -_cross_matrix(v), Du))
    c0v, s0v = term.c0[:, None], term.s0[:, None]
    H[:, :9, :9] -= normal_second(u, area2[ha], A[ha], P[ha], c0v * v + s0v * np.cross(v, e))
    Sb = normal_second(v, area2[hb], A[hb], P[hb], c0v * u + s0v * np.cross(e, u))
    H[rows[:, :, None], cols_b[:, :, None], cols_b[:, None, :]] -= Sb
    y = s0v * np.cross(u, v)  # the edge direction's second derivative, weight y
    yn = np.einsum("ij,ij->i", y, e)
    M = 3.0 * yn[:, None, None] * np.einsum("ij,ik->ijk", e, e)
    ye = np.einsum("ij,ik->ijk", y, e)
    M -= ye + ye.transpose(0, 2, 1) + yn[:, None, None] * np.eye(3)
    M /= (L * L)[:, None, None]
    for p_, q_, sign in ((se[0], se[0], 1.0), (se[1], se[1], 1.0), (se[0], se[1], -1.0), (se[1], se[0], -1.0)):
        for i in range(3):
            for j in range(3):
                H[np.arange(nh), 3 * p_ + i, 3 * q_ + j] -= sign * M[:, i, j]
    return term.kappa * H


# --- chart-space terms -----------------------------------------------------------
def chart_term_diagonal(term, q: np.ndarray) -> np.ndarray:
    """``d^2 E / dh^2`` per owned vertex of a chart-space term (Winkler or walls)."""
    h = q[:, 2]
    if term.name == "substrate":
        return np.full(len(h), term.K)
    if term.name == "wall":
        return np.where(np.abs(h) > term.delta, term.K_w, 0.0)
    raise ValueError(f"no Hessian for the chart-space term {term.name!r}")


# --- parallel assembly ----------------------------------------------------------
class Hessian:
    """The exact Hessian of a :class:`~petsheet.solve.problem.Problem` as a PETSc matrix.

    Parameters
    ----------
    problem : Problem
    compiled : bool or None
        Compute the blocks with the compiled kernel (default: when it is built);
        False: the numpy reference of this module.

    Attributes
    ----------
    mat : PETSc.Mat
        Parallel AIJ, block size 3, rows of the owned vertices; :meth:`assemble` fills it.
    n_assemblies : int
    time : float
        Seconds spent in :meth:`assemble`.
    """

    def __init__(self, problem, compiled: bool | None = None):
        from . import kernel

        self.compiled = kernel.available() if compiled is None else bool(compiled)
        self.problem = problem
        ds = self.ds = problem.ds
        self.R = problem.chart.R
        self.n_assemblies = 0
        self.time = 0.0
        nloc, nown = ds.n_local, ds.n_owned
        # Element blocks as (row, col) local vertex pairs, in the order the values come.
        rows, cols = [], []
        self._strain = next((t for t in problem.cart_terms if t.name == "strain"), None)
        self._bend = next((t for t in problem.cart_terms if t.name == "bend"), None)
        if self._strain is not None:
            b = np.column_stack([self._strain.b0, self._strain.b1]).astype(np.int64)
            rows.append(np.repeat(b, 2, axis=1).ravel())
            cols.append(np.tile(b, (1, 2)).ravel())
        if self._bend is not None:
            self._hv, self._slot = hinge_vertices(self._bend.tri, self._bend.ha, self._bend.hb)
            hv = self._hv.astype(np.int64)
            rows.append(np.repeat(hv, 4, axis=1).ravel())
            cols.append(np.tile(hv, (1, 4)).ravel())
        own = np.arange(nown, dtype=np.int64)
        rows.append(own)  # every owned vertex has its diagonal block (chart, Winkler, PCs)
        cols.append(own)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        key, inverse = np.unique(rows * nloc + cols, return_inverse=True)
        self.pr, self.pc = key // nloc, key % nloc  # the local pairs, sorted by row
        npairs = len(key)
        if not self.compiled:  # the reference sums element blocks into pairs by a sparse product
            self._sum = sp.csr_matrix((np.ones(len(rows)), (inverse, np.arange(len(rows)))),
                                      shape=(npairs, len(rows)))
        self._diag = inverse[-nown:]
        n_strain = 4 * len(self._strain.b0) if self._strain is not None else 0
        if self.compiled:  # contiguous copies of the tables, and each element block's pair
            st, bt = self._strain, self._bend
            self._c_strain = None if st is None else (
                np.ascontiguousarray(np.column_stack([st.b0, st.b1]), dtype=np.int32), st.rest, st.k)
            # Rest-angle hinges (a curved target) have a C loop of their own.
            self._rest_bend = bt is not None and getattr(bt, "theta0", None) is not None
            tables = None if bt is None else (
                np.ascontiguousarray(bt.tri, dtype=np.int32), np.ascontiguousarray(bt.ha, dtype=np.int32),
                np.ascontiguousarray(bt.hb, dtype=np.int32), np.ascontiguousarray(self._slot, dtype=np.int32))
            self._c_bend = None if bt is None or self._rest_bend else tables + (bt.kappa,)
            self._c_bend_rest = None if not self._rest_bend else tables + (
                np.ascontiguousarray(bt.c0), np.ascontiguousarray(bt.s0), bt.kappa)
            self._pb = np.ascontiguousarray(inverse[:n_strain], dtype=np.int64)
            self._ph = np.ascontiguousarray(inverse[n_strain:len(inverse) - nown], dtype=np.int64)
            self._pr64, self._pc64 = self.pr.astype(np.int64), self.pc.astype(np.int64)
        # Local block CSR (petsc4py takes its values as consecutive 3x3 blocks).
        counts = np.bincount(self.pr, minlength=nloc)
        self._ia = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        self._ja = self.pc.astype(PETSc.IntType)
        self.mat = self._create_matrix()
        self._writers = {}  # Mat handle -> _DirectWriter (None: MatSetValues is used)
        self._gx = ds.create_global()  # the Cartesian gradient, summed over ranks

    def _create_matrix(self) -> PETSc.Mat:
        ds = self.ds
        l2g = ds.local_to_global
        grow, gcol = l2g[self.pr], l2g[self.pc]
        mpi = ds.mpi
        owner = np.searchsorted(ds.ranges, grow, side="right") - 1
        mine = owner == mpi.rank
        # Rows owned elsewhere: their pairs go to the owners for the preallocation.
        send = [np.stack([grow[owner == r], gcol[owner == r]]) if r != mpi.rank else None
                for r in range(mpi.size)]
        recv = mpi.alltoall(send)
        pairs = [np.stack([grow[mine], gcol[mine]])] + [p for p in recv if p is not None]
        allp = np.concatenate(pairs, axis=1)
        N = ds.n_global
        key = np.unique(allp[0] * N + allp[1])
        brow, bcol = key // N - ds.lo, key % N
        nown = ds.n_owned
        bcount = np.bincount(brow, minlength=nown)
        bia = np.concatenate([[0], np.cumsum(bcount)])
        # Scalar CSR: each block row gives three rows, each block column three columns.
        ia = np.concatenate([[0], np.cumsum(np.repeat(3 * bcount, 3))]).astype(PETSc.IntType)
        ja = np.empty(9 * len(key), dtype=PETSc.IntType)
        ecol = (3 * bcol[:, None] + np.arange(3)).ravel()
        seg = np.repeat(np.arange(nown), 3 * bcount)  # block row of each entry of ecol
        within = np.arange(len(ecol)) - 3 * bia[seg]
        for r3 in range(3):  # scalar row 3r + r3 repeats block row r's columns
            ja[ia[3 * seg + r3] + within] = ecol
        M = PETSc.Mat().createAIJ(((3 * nown, 3 * N), (3 * nown, 3 * N)), bsize=3,
                                  csr=(ia, ja), comm=ds.comm)
        lgmap = PETSc.LGMap().create(ds.local_to_global.astype(PETSc.IntType), bsize=3, comm=ds.comm)
        M.setLGMap(lgmap, lgmap)
        M.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        M.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        M.setOption(PETSc.Mat.Option.SYMMETRY_ETERNAL, True)
        return M

    # ---------------------------------------------------------------------------
    def cartesian_gradient(self, x: np.ndarray) -> np.ndarray:
        """The Cartesian gradient of the Cartesian terms at the owned vertices (all ranks' shares)."""
        ds = self.ds
        with self._gx.localForm() as lf:
            gl = lf.getArray().reshape(-1, 3)
            gl.fill(0.0)
            for t in self.problem.cart_terms:
                t.energy_gradient(x, gl)
        ds.sum_ghosts(self._gx)
        return self._gx.getArray(readonly=True).reshape(-1, 3)

    def pair_blocks(self, q_local: np.ndarray, gauss_newton: bool = False) -> np.ndarray:
        """The 3x3 blocks of every local pair in solver coordinates, this rank's share (P, 3, 3)."""
        x = self.problem.chart.to_cartesian(q_local)
        J = self.problem.chart.jacobian(q_local)
        if self.compiled:
            from . import kernel

            Hx = np.zeros((len(self.pr), 3, 3))
            kernel.hessian_cartesian(self._c_strain, self._c_bend, self._pb, self._ph, x, Hx, gauss_newton)
            if self._rest_bend:
                kernel.hessian_bend_rest(self._c_bend_rest, self._ph, x, Hx, gauss_newton)
            Hq = np.empty_like(Hx)
            kernel.hessian_pullback(self._pr64, self._pc64, J, Hx, Hq)
        else:
            Hq = self._pair_blocks_numpy(x, J, gauss_newton)
        nown = self.ds.n_owned
        qown = q_local[:nown]
        dg = Hq[self._diag]
        if self.problem.cart_terms and not gauss_newton:
            dg += self.problem.chart.curvature(qown, self.cartesian_gradient(x))
        for t in self.problem.terms:
            if t.space in ("chart", "radial"):
                dg[:, 2, 2] += chart_term_diagonal(t, qown)
        Hq[self._diag] = dg
        return Hq

    def _pair_blocks_numpy(self, x, J, gauss_newton):
        """The reference: element blocks, summed into pairs, pulled back through ``J``."""
        parts = []
        if self._strain is not None:
            K = strain_blocks(self._strain, x, gauss_newton)
            parts.append(np.stack([K, -K, -K, K], axis=1).reshape(-1, 9))
        if self._bend is not None:
            Hh = bend_blocks(self._bend, x, self._slot, gauss_newton)
            parts.append(Hh.reshape(-1, 4, 3, 4, 3).transpose(0, 1, 3, 2, 4).reshape(-1, 9))
        nown = self.ds.n_owned
        parts.append(np.zeros((nown, 9)))
        Hx = (self._sum @ np.concatenate(parts)).reshape(-1, 3, 3)
        return np.einsum("pki,pkl,plj->pij", J[self.pr], Hx, J[self.pc], optimize=True)

    def gauss_newton_matrix(self) -> PETSc.Mat:
        """A second matrix of the same pattern, for :meth:`assemble` with ``gauss_newton``."""
        return self.mat.duplicate(copy=False)

    @event("psHessian")
    def assemble(self, q: PETSc.Vec, mat: PETSc.Mat | None = None, gauss_newton: bool = False) -> PETSc.Mat:
        """Fill ``mat`` (default :attr:`mat`) with the Hessian at ``q``, or with its
        Gauss-Newton part (a positive semi-definite preconditioner)."""
        t0 = time.perf_counter()
        mat = self.mat if mat is None else mat
        qv = self.problem._ghosted(q, "q")
        self.ds.update_ghosts(qv)
        with qv.localForm() as ql:
            qloc = ql.getArray(readonly=True).reshape(-1, 3)
            Hq = self.pair_blocks(qloc, gauss_newton)
        writer = self._writers.get(mat.handle)
        if writer is None:
            writer = self._writers[mat.handle] = _DirectWriter.create(self, mat)
        if writer is not None:
            writer.write(Hq)
        else:
            mat.zeroEntries()
            mat.setValuesBlockedLocalCSR(self._ia, self._ja, Hq.ravel(), PETSc.InsertMode.ADD_VALUES)
        mat.assemble()
        self.n_assemblies += 1
        self.time += time.perf_counter() - t0
        return mat

    # ---------------------------------------------------------------------------
    def rotation_modes(self, q: PETSc.Vec) -> list:
        """The three rotations about the sphere's centre as solver-coordinate vectors.

        Flat: the in-plane translations and the rotation about the normal.  They
        are exact symmetries of the energy (strain and bend are rigid-invariant,
        the Winkler term depends only on ``|x|``), so at a stationary point
        ``H r = 0``.  Not normalised.
        """
        qa = q.getArray(readonly=True).reshape(-1, 3)
        out = []
        chart = self.problem.chart
        if chart.kind == "quadric":  # the surface's own isometries (none on a saddle)
            for xdot in chart.symmetries(chart.absolute(chart.to_cartesian(qa))):
                v = q.duplicate()
                v.getArray().reshape(-1, 3)[:] = chart.velocity(qa, xdot)
                out.append(v)
            return out
        if math.isinf(self.R):
            for e in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]):
                v = q.duplicate()
                v.getArray().reshape(-1, 3)[:] = e
                out.append(v)
            v = q.duplicate()
            va = v.getArray().reshape(-1, 3)
            va[:, 0], va[:, 1], va[:, 2] = -qa[:, 1], qa[:, 0], 0.0
            out.append(v)
            return out
        y = self.problem.chart.absolute(self.problem.chart.to_cartesian(qa))
        for axis in np.eye(3):
            v = q.duplicate()
            v.getArray().reshape(-1, 3)[:] = self.problem.chart.velocity(qa, np.cross(axis, y))
            out.append(v)
        return out

    def translation_modes(self, q: PETSc.Vec) -> list:
        """The three Cartesian translations as solver-coordinate vectors (not normalised)."""
        qa = q.getArray(readonly=True).reshape(-1, 3)
        out = []
        for e in np.eye(3):
            v = q.duplicate()
            v.getArray().reshape(-1, 3)[:] = self.problem.chart.velocity(qa, np.broadcast_to(e, qa.shape))
            out.append(v)
        return out

    def set_near_null_space(self, q: PETSc.Vec, rigid: bool = True, mats=()):
        """Attach the rotations (and, with ``rigid``, the translations) as near-null space.

        The translations are not null modes of the Winkler energy, but the substrate
        is soft against the springs, so for the preconditioner (GAMG) they are
        near-null.  The vectors are orthonormalised, as PETSc requires.
        """
        curved = not math.isinf(self.R) or self.problem.chart.kind == "quadric"
        vecs = self.rotation_modes(q) + (self.translation_modes(q) if rigid and curved else [])
        basis = []
        for v in vecs:  # modified Gram-Schmidt, twice for safety
            for _ in range(2):
                for b in basis:
                    v.axpy(-b.dot(v), b)
            nv = v.norm()
            if nv > 1e-10 * math.sqrt(v.getSize()):
                v.scale(1.0 / nv)
                basis.append(v)
        ns = PETSc.NullSpace().create(vectors=basis, comm=self.ds.comm)
        for m in (self.mat,) + tuple(mats):
            m.setNearNullSpace(ns)
        return ns

    def destroy(self):
        self.mat.destroy()


# --- writing a fixed pattern's values in place ------------------------------------
@functools.lru_cache(maxsize=1)
def libpetsc():
    """The PETSc library petsc4py runs on, for ctypes (None where it cannot be found): for
    the calls petsc4py 3.18 does not wrap (the AIJ arrays, the trust-region radius)."""
    import ctypes
    import os

    try:
        with open("/proc/self/maps") as fh:
            paths = {ln.split()[-1] for ln in fh if "/libpetsc" in ln}
    except OSError:
        return None
    for path in sorted(paths):
        if os.path.isfile(path):
            try:
                return ctypes.CDLL(path)
            except OSError:
                pass
    return None


class _DirectWriter:
    r"""Writes the owned rows' blocks straight into an AIJ matrix's value arrays.

    The pattern is fixed (exact preallocation), so the position of every entry in the
    diagonal and off-diagonal parts (``MatMPIAIJGetSeqAIJ``; a sequential matrix is
    its own diagonal part) is found once; an assembly then zeroes the arrays and
    scatters the blocks into them (``MatSeqAIJGetArray``, which also marks the matrix
    changed, so preconditioners refactor).  Only the rows this rank holds as ghosts go
    through ``MatSetValuesBlockedLocal`` and PETSc's stash to their owners.  Measured at
    W = 100a on 1 rank: docs/notes/newton.md.  Where libpetsc cannot be reached by ctypes,
    or the matrix is not (MPI)AIJ, :meth:`create` returns None and MatSetValues is used.
    """

    @classmethod
    def create(cls, hess, mat):
        lib = libpetsc()
        if lib is None or mat.getType() not in ("seqaij", "mpiaij"):
            return None
        try:
            return cls(hess, mat, lib)
        except (AttributeError, ValueError):
            return None

    def __init__(self, hess, mat, lib):
        import ctypes

        self.lib, self.mat = lib, mat
        ds = hess.ds
        c_int = np.ctypeslib.as_ctypes_type(PETSc.IntType)
        self._ct = ctypes
        mp = ctypes.c_void_p(mat.handle)
        if mat.getType() == "mpiaij":
            A, B, colmap = ctypes.c_void_p(), ctypes.c_void_p(), ctypes.POINTER(c_int)()
            if lib.MatMPIAIJGetSeqAIJ(mp, ctypes.byref(A), ctypes.byref(B), ctypes.byref(colmap)):
                raise ValueError("MatMPIAIJGetSeqAIJ")
            parts = [A, B]
        else:
            parts, colmap = [mp], None
        csr = [self._row_ij(p, c_int) for p in parts]
        nown = ds.n_owned
        own = hess.pr < nown
        pr, pc = hess.pr[own], hess.pc[own]
        gcol = ds.local_to_global[pc].astype(np.int64)
        # Scalar (row, column) of every entry of every owned block, in Hq's order.
        i3 = np.arange(3)
        rows = (3 * pr[:, None, None] + i3[None, :, None]).repeat(3, axis=2).ravel()
        cols = (3 * gcol[:, None, None] + i3[None, None, :]).repeat(3, axis=1).ravel()
        lo, hi = 3 * ds.lo, 3 * ds.hi
        in_a = (cols >= lo) & (cols < hi) if colmap is not None else np.ones(len(cols), bool)
        self._pos = []
        for k, (ia, ja) in enumerate(csr):
            sel = in_a if k == 0 else ~in_a
            if colmap is not None and k == 0:
                c = cols[sel] - lo
            elif colmap is not None:
                gmap = np.ctypeslib.as_array(colmap, shape=(int(ja.max()) + 1 if len(ja) else 0,)).astype(np.int64)
                c = np.searchsorted(gmap, cols[sel])
                if np.any(c >= len(gmap)) or np.any(gmap[np.minimum(c, len(gmap) - 1)] != cols[sel]):
                    raise ValueError("an owned entry outside the off-diagonal pattern")
            else:
                c = cols[sel]
            r = rows[sel]
            nc = int(max(ja.max() if len(ja) else 0, c.max() if len(c) else 0)) + 1
            key = np.repeat(np.arange(len(ia) - 1, dtype=np.int64), np.diff(ia)) * nc + ja
            want = r * nc + c
            at = np.searchsorted(key, want)
            if np.any(at >= len(key)) or np.any(key[np.minimum(at, len(key) - 1)] != want):
                raise ValueError("an owned entry outside the pattern")
            # One gather per part: storage position -> entry of the owned blocks (-1: an
            # entry only other ranks contribute to, zeroed here).
            src = np.full(len(key), -1, dtype=np.int64)
            src[at] = np.flatnonzero(sel)
            missing = np.flatnonzero(src < 0)
            src[missing] = 0
            self._pos.append((src, missing))
        self._parts = parts
        self._own_blocks = np.flatnonzero(own)
        if not np.array_equal(self._own_blocks, np.arange(len(self._own_blocks))):
            raise ValueError("the owned rows' pairs do not come first")
        # The ghost rows' blocks: a local CSR with the owned rows empty.
        ghost = ~own
        counts = np.bincount(hess.pr[ghost], minlength=ds.n_local)
        self._gia = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        self._gja = hess.pc[ghost].astype(PETSc.IntType)
        self._ghost_blocks = np.flatnonzero(ghost)
        self._ptr = ctypes.POINTER(ctypes.c_double)

    def _row_ij(self, part, c_int):
        ct = self._ct
        n, ia, ja, done = c_int(), ct.POINTER(c_int)(), ct.POINTER(c_int)(), ct.c_int()
        args = (part, c_int(0), ct.c_int(0), ct.c_int(0), ct.byref(n), ct.byref(ia), ct.byref(ja), ct.byref(done))
        if self.lib.MatGetRowIJ(*args) or not done.value:
            raise ValueError("MatGetRowIJ")
        ia_np = np.ctypeslib.as_array(ia, shape=(n.value + 1,)).astype(np.int64)
        ja_np = np.ctypeslib.as_array(ja, shape=(int(ia_np[-1]),)).astype(np.int64) if ia_np[-1] else \
            np.zeros(0, np.int64)
        self.lib.MatRestoreRowIJ(*args)
        return ia_np, ja_np

    def write(self, Hq):
        ct = self._ct
        n_own = len(self._own_blocks)  # the owned rows' pairs come first (sorted by local row)
        vals = Hq[:n_own].reshape(-1)
        for part, (src, missing) in zip(self._parts, self._pos):
            arr = self._ptr()
            if self.lib.MatSeqAIJGetArray(part, ct.byref(arr)):
                raise PETSc.Error(1)
            a = np.ctypeslib.as_array(arr, shape=(len(src),))
            np.take(vals, src, out=a)
            a[missing] = 0.0
            self.lib.MatSeqAIJRestoreArray(part, ct.byref(arr))
        if len(self._gja):
            self.mat.setValuesBlockedLocalCSR(self._gia, self._gja, Hq[self._ghost_blocks].ravel(),
                                              PETSc.InsertMode.ADD_VALUES)
