r"""petsheet's own L-BFGS, run by TAO as a solver of type ``python`` (``solver.type = "lbfgs"``).

The direction is the L-BFGS two-loop recursion (Nocedal & Wright, Algorithm 7.4) with the
initial inverse Hessian :math:`H_0 = \operatorname{diag}(h)`:

.. math::

   q = g - \sum_i \alpha_i y_i,\quad \alpha_i = \rho_i\, s_i\cdot q_{(i)},\qquad
   r = h\odot q,\qquad d = -\Big(r + \sum_i (\alpha_i - \beta_i)\, s_i\Big),\quad
   \beta_i = \rho_i\, y_i\cdot r_{(i)},\qquad \rho_i = 1/(s_i\cdot y_i),

evaluated in *coefficient space*: the inner products the recursion needs are kept in the
Gram matrix :math:`S_{ij} = s_i\cdot y_j` (one new column per iteration), so that one
iteration reads the stored pairs three times in fused passes -- the new pair with every
:math:`s_j\cdot g` and :math:`s_j\cdot y`; :math:`r = H_0(g - Y^T\alpha)` with every
:math:`y_j\cdot r`; :math:`d = -(r + S^T c)` -- where PETSc's recursion makes :math:`4m`
separate vector passes plus copies.  The passes read only the rows they need (not the pair
that a new one is about to replace), and the last two copy the iterate and the gradient into
the free slot that keeps them for the next pair, since they read both anyway.  The passes are compiled
(``petsheet/solve/_qnkernel.c``), or numpy in blocks where that is not built (the same
quantities; the tests compare both with the textbook recursion).  :math:`h` is PETSc's diagonal
restricted-Broyden scaling (``-mat_lmvm_scale_type diagonal``, the default of BQNLS) with
PETSc's default parameters (:math:`\theta = 1/8`), rescaled by
:math:`\sigma = s\cdot y / (y\cdot h y)` on the newest pair (PETSc's code rescales on its
oldest stored pair; the newest took 1,953 iterations and 1,987 evaluations to gatol 1e-6 on
the W = 30a reference against 2,007 and 2,362), or the scalar
:math:`h = s\cdot y / y\cdot y` of the newest pair (``scalar``), or 1 (``none``).

TAO runs the iteration (petsc4py's ``TaoSolve_Python_default``): the line search (TAO's
own, More-Thuente by default, ``-tao_ls_*``), the monitors (petsheet's, ``-tao_monitor``),
the convergence tests (``-tao_gatol`` ...), the iteration and evaluation limits and the
reason; this class only fills the step direction.  A pair with :math:`s\cdot y \le
\epsilon\, y\cdot y` is skipped (as PETSc does), and a direction that is not a descent
direction resets the history to a scaled gradient step.  Unbounded problems only (a
stamp is solved by BQNLS).
"""
from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import warnings

import numpy as np
from petsc4py import PETSc

from ..profiling import event

# PETSc's curvature tolerance of an LMVM update (eps^(2/3)).
CURVATURE_EPS = np.finfo(float).eps ** (2.0 / 3.0)
BLOCK = 16384  # elements per block of a fused pass (16 stored rows of it: 2 MB)
THETA = 0.125  # PETSc's convex ratio between the BFGS and DFP diagonal updates
# The class TAO instantiates for -tao_python_type, and the prefix of its options
# (named as PETSc's LMVM matrices name theirs: -tao_lbfgs_mat_lmvm_hist_size, ..._scale_type).
LBFGS_CLASS = "petsheet.solve.lbfgs.LBFGS"
LBFGS_PREFIX = "tao_lbfgs_"
SCALES = ("diagonal", "scalar", "none")
# The default history: as many iterations as 10 (W = 100a, five seeds, to gatol 1e-6: 39,729
# against 39,527; the paper's scene: 48,269 against 49,424), each cheaper, for three fewer
# rows in each of the three passes; 5 took 9 % more iterations (docs/notes/performance.md).
DEFAULT_HISTORY = 7


_QN = None  # the compiled passes (petsheet/solve/_qnkernel.c), once loaded; False without them
QN_INTERFACE = 3  # qn_interface() of the source these bindings are written for


def compiled():
    """The compiled passes through ctypes, or None where the extension is not built, or was
    built from another version of its source (then with a warning: the numpy passes run)."""
    global _QN
    if _QN is None:
        _QN = False
        spec = importlib.util.find_spec("petsheet.solve._qnkernel")
        if spec is not None and spec.origin is not None:
            lib = ctypes.CDLL(spec.origin)
            found = None
            if hasattr(lib, "qn_interface"):
                lib.qn_interface.restype = ctypes.c_int64
                found = int(lib.qn_interface())
            if found != QN_INTERFACE:
                warnings.warn(f"{spec.origin} was built from another version of _qnkernel.c (interface {found}, "
                              f"expected {QN_INTERFACE}): the L-BFGS uses its numpy passes; rebuild with `make setup`",
                              RuntimeWarning, stacklevel=2)
                return None
            P, I, D = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
            lib.qn_pair.argtypes = [I, I, P, P, P, P, I, P, P, P, I]
            lib.qn_pair.restype = None
            lib.qn_diagonal.argtypes = [I, P, P, P, D, D, D, D]
            lib.qn_diagonal.restype = D
            lib.qn_first.argtypes = [I, I, P, P, P, P, D, P, P, P, I, P]
            lib.qn_first.restype = None
            lib.qn_second.argtypes = [I, P, P, P, P, I, P, P]
            lib.qn_second.restype = None
            _QN = lib
    return _QN or None


def _ptr(a: np.ndarray):
    return a.ctypes.data


_BLAS = None  # (get, set) of OpenBLAS's thread count, once looked up; () where there are none


def _blas_threads():
    """OpenBLAS's ``openblas_get/set_num_threads`` from the loaded BLAS, or () without them."""
    global _BLAS
    if _BLAS is None:
        _BLAS = ()
        try:
            with open("/proc/self/maps") as fh:
                paths = sorted({ln.split()[-1] for ln in fh if "blas" in ln and ".so" in ln})
            for path in paths:
                lib = ctypes.CDLL(path)
                if hasattr(lib, "openblas_set_num_threads") and hasattr(lib, "openblas_get_num_threads"):
                    _BLAS = (lib.openblas_get_num_threads, lib.openblas_set_num_threads)
                    break
        except OSError:  # no /proc, or an unloadable path: BLAS left as it is
            pass
    return _BLAS


@contextlib.contextmanager
def one_blas_thread():
    """BLAS on one thread for the block: each MPI rank is already a process of its own
    (threads oversubscribe the cores, measured 7x slower on a loaded machine), and a
    thread count changes a product's summation order, so the iterates would depend on it."""
    fns = _blas_threads()
    if not fns:
        yield
        return
    get, put = fns
    n = get()
    if n != 1:
        put(1)
    try:
        yield
    finally:
        if n != 1:
            put(n)


class LBFGS:
    """The TAO python context: :meth:`step` writes the L-BFGS direction into ``s``.

    Parameters
    ----------
    history : int
        Pairs kept (``m``).
    scale : {"diagonal", "scalar", "none"}
        The initial inverse Hessian :math:`H_0`.
    """

    def __init__(self, history: int = DEFAULT_HISTORY, scale: str = "diagonal", kernel: str = "auto"):
        if kernel not in ("auto", "c", "numpy"):
            raise ValueError(f"kernel {kernel!r}: must be auto, c or numpy")
        # The compiled passes where they are built; the numpy ones (the same quantities, in
        # blocks) are the reference and the fall-back.
        self.lib = compiled() if kernel != "numpy" else None
        if kernel == "c" and self.lib is None:
            raise RuntimeError("petsheet/solve/_qnkernel.c is not built (make setup)")
        if scale not in SCALES:
            raise ValueError(f"scale {scale!r}: must be one of {', '.join(SCALES)}")
        self.m, self.scale = int(history), scale
        self.n_resets = self.n_skipped = 0
        self._n = None
        self.S = np.zeros((0, 0))

    # -- TAO's python-context hooks ------------------------------------------------------
    def setFromOptions(self, tao):
        """``-tao_lbfgs_mat_lmvm_hist_size`` and ``-tao_lbfgs_mat_lmvm_scale_type`` (under the TAO's prefix)."""
        opts = PETSc.Options(tao.getOptionsPrefix() or "")
        self.m = opts.getInt(LBFGS_PREFIX + "mat_lmvm_hist_size", self.m)
        scale = opts.getString(LBFGS_PREFIX + "mat_lmvm_scale_type", self.scale)
        if self.m < 1:
            raise ValueError(f"-{LBFGS_PREFIX}mat_lmvm_hist_size {self.m}: must be >= 1")
        if scale not in SCALES:
            raise ValueError(f"-{LBFGS_PREFIX}mat_lmvm_scale_type {scale!r}: must be one of {', '.join(SCALES)}")
        self.scale = scale

    def setUp(self, tao):
        x = tao.getSolution()
        self.allocate(x.getLocalSize(), x.getComm().tompi4py())

    def allocate(self, n: int, comm):
        """Storage for ``n`` local entries on the mpi4py communicator ``comm``; no pairs yet."""
        if self._n != n or self.S.shape[0] != self.m + 1:
            m = self.m
            # m pairs and one slot that holds the previous iterate and gradient until the
            # next pair is formed in it (s = x - x_prev, y = g - g_prev, in place).
            self.S = np.zeros((m + 1, n))
            self.Y = np.zeros((m + 1, n))
            self.h = np.ones(n)  # the diagonal of H_0, before the factor hscale
            self._n = n
        self.comm = comm
        self.reset()

    def view(self, tao, viewer):
        viewer.printfASCII(f"  petsheet L-BFGS: history {self.m}, H0 {self.scale}, "
                           f"{self.n_resets} resets, {self.n_skipped} skipped pairs\n")

    def reset(self):
        """Forget every pair: the next direction is a scaled gradient step."""
        self.pairs = []  # slots of the stored pairs, oldest first
        self.free = list(range(self.m + 1))
        self.prev = None  # slot holding (x_prev, g_prev)
        self.SY = np.zeros((self.m + 1, self.m + 1))  # SY[i, j] = s_i . y_j for i older than or equal to j
        self.yy = np.zeros(self.m + 1)
        self.hscale = 1.0
        self.h.fill(1.0)

    @event("psQNStep")  # the direction: the fused passes, in -log_view and the floor benchmark
    def step(self, tao, x, g, s):
        with one_blas_thread():
            self._step(tao, x, g, s)

    def _step(self, tao, x, g, s):
        X = x.getArray(readonly=True)
        G = g.getArray(readonly=True)
        d = s.getArray()
        # A step that left the gradient exactly as it was (the line search at the rounding
        # floor) would bring the same direction back for ever: start again from a gradient
        # step, and if that was the last step already, stop (TAO's reason for a line search
        # that cannot make progress).
        stalled = self.prev is not None and self._new_pair(X, G)
        if stalled and not self.pairs:
            tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_LS_FAILURE)
        # This iterate and gradient are kept in a free slot for the next pair; the passes of
        # the direction copy them there on their way, since they read x and g anyway.
        if not stalled and self._direction(X, G, d, self.free[-1]):
            self.prev = self.free.pop()
            return
        if self.pairs:
            self.n_resets += 1  # stalled, or not a descent direction: start again from the gradient
        self.reset()
        self._gradient_step(tao, G, d)
        p = self.free.pop()
        np.copyto(self.S[p], X)
        np.copyto(self.Y[p], G)
        self.prev = p

    # -- the algorithm -------------------------------------------------------------------
    def _sum(self, local):
        return self.comm.allreduce(local)

    def _gradient_step(self, tao, G, d):
        """The first direction: -delta g, delta = 2 max(1, |f|) / |g|^2 (PETSc's LMVM start)."""
        f = tao.getObjectiveValue()
        gg = self._sum(float(G @ G))
        delta = 2.0 * max(1.0, abs(f)) / gg if gg > 0 else 1.0
        if self.scale == "diagonal":
            self.h.fill(delta)  # PETSc's first diagonal (MatSymBrdnSetDelta)
        np.multiply(G, -delta, out=d)

    def _blocks(self):
        """Slices of the local arrays small enough that a block of every stored row stays in
        cache while several operations pass over it (the fused passes)."""
        n = self._n
        return [slice(i, min(i + BLOCK, n)) for i in range(0, n, BLOCK)]

    def _new_pair(self, X, G):
        """Form s_p = x - x_prev, y_p = g - g_prev in the slot that held (x_prev, g_prev); True
        when the gradient did not change at all (the pair is dropped)."""
        p = self.prev
        self.prev = None
        S, Y, h = self.S, self.Y, self.h
        sp, yp = S[p], Y[p]
        m1 = self.m + 1
        # One pass: s_p, y_p, every s_j . g and s_j . y_p, y_p . y_p and s_p . D s_p (D = H_0^-1).
        # With a full history the oldest pair is dropped when this one is kept, so its row is
        # not read (it is, alone, in the rare case the new pair is skipped).
        full = len(self.pairs) == self.m
        rows = np.array(self.pairs[1:] if full else self.pairs, dtype=np.int64)
        rows = np.append(rows, np.int64(p))
        loc = np.zeros(2 * m1 + 2)
        diagonal = self.scale == "diagonal"
        if self.lib is not None:
            self.lib.qn_pair(self._n, m1, _ptr(X), _ptr(G), _ptr(S), _ptr(Y), p,
                             _ptr(h) if diagonal else None, _ptr(loc), _ptr(rows), len(rows))
        for b in (self._blocks() if self.lib is None else ()):
            sb, yb = sp[b], yp[b]
            np.subtract(X[b], sb, out=sb)
            np.subtract(G[b], yb, out=yb)
            Sb = S[rows, b]
            loc[rows] += Sb @ G[b]
            loc[m1 + rows] += Sb @ yb
            loc[-2] += yb @ yb
            if diagonal:
                loc[-1] += (sb * sb) @ (1.0 / h[b])
        tot = np.empty_like(loc)
        self.comm.Allreduce(loc, tot)
        self.sg = tot[:m1]
        sy_col = tot[m1:2 * m1]
        yy, sDs = tot[-2], tot[-1] / self.hscale
        sy = sy_col[p]
        if not sy > CURVATURE_EPS * yy:
            self.n_skipped += 1
            self.free.append(p)
            if yy == 0.0:  # no change of the gradient at all: the caller starts again
                return True
            if full:  # the oldest pair stays: its s . g after all
                old = self.pairs[0]
                self.sg[old] = self._sum(float(S[old] @ G))
            return False
        self.SY[:, p] = sy_col
        self.yy[p] = yy
        self.pairs.append(p)
        if len(self.pairs) > self.m:
            self.free.append(self.pairs.pop(0))
        if self.scale == "scalar":
            self.hscale = sy / yy
        elif diagonal:
            self._update_diagonal(sp, yp, sy, sDs)
        return False

    def _update_diagonal(self, s, y, sy, sDs):
        r"""PETSc's restricted-Broyden diagonal update of :math:`H_0` (``MatSymBrdnComputeJ0Diag``).

        With :math:`D = H_0^{-1}`: :math:`D_B = D + y^2/s\cdot y - (Ds)^2/s\cdot Ds` (BFGS),
        :math:`D_F = D + (1/s\cdot y + s\cdot Ds/(s\cdot y)^2)\,y^2 - 2 (Ds) y / s\cdot y` (DFP),
        :math:`H_0 \leftarrow \sigma\,|1/((1-\theta) D_B + \theta D_F)|`, rescaled by
        :math:`\sigma = s\cdot y / y\cdot H_0 y` on the newest pair.  One pass, in place.
        """
        h = self.h
        hs = self.hscale
        if sDs == 0.0:
            sDs = 1e-8
        a_y = (1.0 - THETA) / sy + THETA * (1.0 / sy + sDs / (sy * sy))  # coefficient of y^2
        a_s = (1.0 - THETA) / sDs  # of (Ds)^2, subtracted
        a_sy = THETA * 2.0 / sy  # of (Ds) y, subtracted
        yHy = 0.0
        if self.lib is not None:
            yHy = self.lib.qn_diagonal(self._n, _ptr(h), _ptr(s), _ptr(y), hs, a_y, a_s, a_sy)
        for b in (self._blocks() if self.lib is None else ()):
            hb, yb = h[b], y[b]
            D = 1.0 / (hs * hb)
            Ds = D * s[b]
            new = D + a_y * (yb * yb) - a_s * (Ds * Ds) - a_sy * (Ds * yb)
            np.reciprocal(new, out=new)
            np.abs(new, out=hb)
            yHy += (yb * yb) @ hb
        tot = self.comm.allreduce(yHy)
        sigma = sy / tot if tot != 0 else 1.0
        self.hscale = sigma if np.isfinite(sigma) and sigma != 0 else 1.0

    def _direction(self, X, G, d, q) -> bool:
        """The two-loop direction into ``d``, copying ``X`` and ``G`` into the free slot ``q`` on
        the way; False when it is not a descent direction (the copies may then be partial)."""
        if not self.pairs:
            return False
        P = self.pairs
        rows = np.array(P, dtype=np.int64)
        SY, sg = self.SY, self.sg
        k, m1 = len(P), self.m + 1
        alpha = np.zeros(m1)
        # Loop 1 (newest to oldest) in coefficients: s_i . q = s_i . g - sum_{j newer} alpha_j s_i . y_j.
        for a in range(k - 1, -1, -1):
            i = P[a]
            sq = sg[i] - sum(alpha[P[b]] * SY[i, P[b]] for b in range(a + 1, k))
            alpha[i] = sq / SY[i, i]
        # One pass: r0 = H_0 (g - Y^T alpha) into d, every y_i . r0, and g . r0.
        S, Y, h, hs = self.S, self.Y, self.h, self.hscale
        loc = np.zeros(m1 + 1)
        if self.lib is not None:
            self.lib.qn_first(self._n, m1, _ptr(G), _ptr(Y), _ptr(alpha), _ptr(h), hs, _ptr(d), _ptr(loc),
                              _ptr(rows), len(rows), _ptr(Y[q]))
        for b in (self._blocks() if self.lib is None else ()):
            Yb, rb = Y[rows, b], d[b]
            Y[q, b] = G[b]
            np.subtract(G[b], alpha[rows] @ Yb, out=rb)
            rb *= h[b]
            if hs != 1.0:
                rb *= hs
            loc[rows] += Yb @ rb
            loc[-1] += G[b] @ rb
        tot = np.empty_like(loc)
        self.comm.Allreduce(loc, tot)
        yr0, gr0 = tot[:m1], tot[-1]
        # Loop 2 (oldest to newest): y_i . r = y_i . r0 + sum_{j older} c_j y_i . s_j.
        c = np.zeros(m1)
        for a in range(k):
            i = P[a]
            yr = yr0[i] + sum(c[P[b]] * SY[P[b], i] for b in range(a))
            c[i] = alpha[i] - yr / SY[i, i]
        # d = -(r0 + S^T c), and g . d = -(g . r0 + c . (S g)).
        gd = -(gr0 + float(c @ sg))
        if self.lib is not None:
            self.lib.qn_second(self._n, _ptr(S), _ptr(c), _ptr(d), _ptr(rows), len(rows), _ptr(X), _ptr(S[q]))
        for b in (self._blocks() if self.lib is None else ()):
            rb = d[b]
            rb += c[rows] @ S[rows, b]
            np.negative(rb, out=rb)
            S[q, b] = X[b]
        return gd < 0.0
