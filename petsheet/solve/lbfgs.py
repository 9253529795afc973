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
that a new one is about to replace), and the last two copy the iterate and the gradient to
where they wait for the next pair (the free slot it is formed in, or buffers of their own
with single-precision pairs), since they read both anyway.  The passes are compiled
(``petsheet/solve/_qnkernel.c``), or numpy in blocks where that is not built (the same
quantities; the tests compare both with the textbook recursion).  :math:`h` is PETSc's diagonal
restricted-Broyden scaling (``-mat_lmvm_scale_type diagonal``, the default of BQNLS) with
PETSc's default parameters (:math:`\theta = 1/8`), rescaled by
:math:`\sigma = s\cdot y / (y\cdot h y)` on the newest pair (PETSc's code rescales on its
oldest stored pair; the newest took 1,953 iterations and 1,987 evaluations to gatol 1e-6 on
the W = 30a reference against 2,007 and 2,362), or the scalar
:math:`h = s\cdot y / y\cdot y` of the newest pair (``scalar``), or 1 (``none``).

The iteration is TAO's (petsc4py's ``TaoSolve_Python_default``): its monitors (petsheet's,
``-tao_monitor``), convergence tests (``-tao_gatol`` ...), limits, reasons and its line
search (More-Thuente by default, ``-tao_ls_*``).  With More-Thuente
(``-tao_lbfgs_line_search fused``, the default) this context runs that loop itself
(:meth:`LBFGS._solve`) so that the line search's first trial, :math:`x + d`, is taken in the
direction's last pass and tested with one fused pass for :math:`g\cdot d` and :math:`|g|`;
where More-Thuente would not accept it (2-3 % of the iterations) the iterate is put back and
TAO's line search runs as it would have, its first trial evaluated again.  The iterates are
TAO's; what goes are the line search's two copies of :math:`x`, its two dot products and its
step's own pass, and the norm: about 6 % of an iteration at W = 300a.  What differs: the
slope :math:`g\cdot d` of the trial's test is the recursion's (TAO's is a dot product: the
same to rounding); the evaluations, and so ``-tao_max_funcs``, count the trials evaluated
again; no ``TaoSetUpdate`` routine is called (petsheet sets none).  ``-tao_lbfgs_line_search
tao``, another line-search type, a first step other than 1, ``-tao_ls_monitor``,
``-tao_view_stepdirection`` and ``-tao_draw_step`` leave the loop to TAO.
A pair with :math:`s\cdot y \le \epsilon\, y\cdot y` is skipped (as PETSc does), and a direction that is not a descent
direction resets the history to a scaled gradient step.  Unbounded problems only (a
stamp is solved by BQNLS).
"""
from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import math
import warnings

import numpy as np
from petsc4py import PETSc

from ..energy.hessian import libpetsc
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
KERNELS = ("auto", "c", "numpy")  # the compiled passes where built, always, or the numpy ones
# How a step length is found: "fused" runs TAO's iteration in this context (_solve) and tries
# the More-Thuente line search's first trial inside the direction's last pass, handing the
# line search to TAO only where that trial fails; "tao" leaves the iteration to TAO
# (TaoSolve_Python_default), which calls step() and then TAO's line search.
LINE_SEARCHES = ("fused", "tao")
# More-Thuente's defaults (TaoLineSearchCreate) and the slack its sufficient-decrease test
# allows (PETSC_SMALL times |f|).
MT_FTOL, MT_GTOL, MT_STEPINIT, MT_MAX_FUNCS = 1e-4, 0.9, 1.0, 30
PETSC_SMALL = 1e-10
# TAO's loop takes any line-search reason >= 0 (TAOLINESEARCH_CONTINUE_ITERATING) as a step,
# a halt included (More-Thuente at the rounding floor); a negative one (FAILED_*) stops it.
LS_CONTINUE = 0
# The precision the pairs are stored in: every product is still taken in double, of the
# stored values (so the recursion is exact for the pairs it stores), and the previous iterate
# and gradient stay double; single halves the rows the three passes read.
PAIRS = ("single", "double")
DEFAULT_PAIRS = "double"
# The default history: as many iterations as 10 (W = 100a, five seeds, to gatol 1e-6: 39,729
# against 39,527; the paper's scene: 48,269 against 49,424), each cheaper, for three fewer
# rows in each of the three passes; 5 took 9 % more iterations (docs/notes/performance.md).
DEFAULT_HISTORY = 7


_QN = None  # the compiled passes (petsheet/solve/_qnkernel.c), once loaded; False without them
QN_INTERFACE = 5  # qn_interface() of the source these bindings are written for


def load_passes(path: str, stacklevel: int = 2):
    """The passes of the library at ``path`` through ctypes, their arguments declared; None
    where it was built from another version of _qnkernel.c (then with a warning, attributed
    as :func:`warnings.warn`'s ``stacklevel``: 2 is the caller)."""
    lib = ctypes.CDLL(path)
    found = None
    if hasattr(lib, "qn_interface"):
        lib.qn_interface.restype = ctypes.c_int64
        found = int(lib.qn_interface())
    if found != QN_INTERFACE:
        warnings.warn(f"{path} was built from another version of _qnkernel.c (interface {found}, "
                      f"expected {QN_INTERFACE}): the L-BFGS uses its numpy passes; rebuild with `make setup`",
                      RuntimeWarning, stacklevel=stacklevel)
        return None
    P, I, D = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    for t in ("d", "f"):  # the passes over stored rows of doubles, and of floats
        getattr(lib, f"qn_pair_{t}").argtypes = [I, I, P, P, P, P, P, P, I, P, P, P, I]
        getattr(lib, f"qn_pair_{t}").restype = None
        getattr(lib, f"qn_diagonal_{t}").argtypes = [I, P, P, P, D, D, D, D]
        getattr(lib, f"qn_diagonal_{t}").restype = D
        getattr(lib, f"qn_first_{t}").argtypes = [I, I, P, P, P, P, D, P, P, P, I, P]
        getattr(lib, f"qn_first_{t}").restype = None
        getattr(lib, f"qn_second_{t}").argtypes = [I, P, P, P, P, I, P, P, I]
        getattr(lib, f"qn_second_{t}").restype = None
    lib.qn_dots.argtypes = [I, P, P, P]
    lib.qn_dots.restype = None
    return lib


def compiled():
    """The compiled passes through ctypes (:func:`load_passes` of the built extension), or
    None where the extension is not built, or was built from another version of its source
    (then with a warning: the numpy passes run)."""
    global _QN
    if _QN is None:
        _QN = False
        spec = importlib.util.find_spec("petsheet.solve._qnkernel")
        if spec is not None and spec.origin is not None:
            _QN = load_passes(spec.origin, stacklevel=3) or False
    return _QN or None


def _one_of(name: str, value: str, choices) -> str:
    """``value``, or a ValueError naming ``name`` where it is not one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} {value!r}: must be one of {', '.join(choices)}")
    return value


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
    kernel : {"auto", "c", "numpy"}
        The compiled passes where they are built (``auto``), or always (``c``), or the numpy ones.
    line_search : {"fused", "tao"}
        ``fused``: this context runs TAO's iteration (:meth:`_solve`) with the line search's
        first trial in the direction's last pass (:data:`LINE_SEARCHES`); ``tao``: TAO's.
    pairs : {"single", "double"}
        The precision the pairs are stored in (:data:`PAIRS`).
    """

    def __init__(self, history: int = DEFAULT_HISTORY, scale: str = "diagonal", kernel: str = "auto",
                 line_search: str = "fused", pairs: str = DEFAULT_PAIRS):
        _one_of("kernel", kernel, KERNELS)
        # The compiled passes where they are built; the numpy ones (the same quantities, in
        # blocks) are the reference and the fall-back.
        self.lib = compiled() if kernel != "numpy" else None
        if kernel == "c" and self.lib is None:
            raise RuntimeError("petsheet/solve/_qnkernel.c is not built (make setup)")
        self.m = int(history)
        self.scale = _one_of("scale", scale, SCALES)
        self.line_search = _one_of("line_search", line_search, LINE_SEARCHES)
        self.pairs_precision = _one_of("pairs", pairs, PAIRS)
        self.n_resets = self.n_skipped = 0
        self.n_trials = self.n_handed = 0  # fused: first trials accepted, line searches handed to TAO
        self._n = None
        self.S = np.zeros((0, 0))
        self._mt = self._ls = self._d = None
        self._ls_options = (MT_FTOL, MT_GTOL)  # until setFromOptions reads the line search's
        self.solve = None  # TAO's own iteration unless setUp finds the fused one applies

    # -- TAO's python-context hooks ------------------------------------------------------
    def setFromOptions(self, tao):
        """``-tao_lbfgs_mat_lmvm_hist_size``, ``-tao_lbfgs_mat_lmvm_scale_type``, ``-tao_lbfgs_line_search``
        and ``-tao_lbfgs_pairs`` (under the TAO's prefix)."""
        opts = PETSc.Options(tao.getOptionsPrefix() or "")

        def choice(key, value, choices):
            return _one_of(f"-{LBFGS_PREFIX}{key}", opts.getString(LBFGS_PREFIX + key, value), choices)

        self.m = opts.getInt(LBFGS_PREFIX + "mat_lmvm_hist_size", self.m)
        if self.m < 1:
            raise ValueError(f"-{LBFGS_PREFIX}mat_lmvm_hist_size {self.m}: must be >= 1")
        self.scale = choice("mat_lmvm_scale_type", self.scale, SCALES)
        self.line_search = choice("line_search", self.line_search, LINE_SEARCHES)
        self.pairs_precision = choice("pairs", self.pairs_precision, PAIRS)
        # TAO reads the line search's options after this (TaoSetFromOptions): here they are
        # read from the database, under the prefix the line search takes (the TAO's).
        self._ls_options = self._more_thuente_options(opts)

    def setUp(self, tao):
        x = tao.getSolution()
        self.allocate(x.getLocalSize(), x.getComm().tompi4py())
        # TaoSolve_Python looks the context's solve up when the solve starts: set, it runs the
        # iteration; None, TAO's own loop does, calling step().
        self._mt = self._more_thuente(tao)
        if self._mt is None:
            self.solve = None
        else:
            if self._d is None or self._d.getLocalSize() != x.getLocalSize():
                self._d = x.duplicate()  # the direction (TAO allocates its own only for its loop)
            self.solve = self._solve

    def destroy(self, tao):
        if self._d is not None:
            self._d.destroy()
            self._d = None

    def allocate(self, n: int, comm):
        """Storage for ``n`` local entries on the mpi4py communicator ``comm``; no pairs yet."""
        dtype = np.float32 if self.pairs_precision == "single" else np.float64
        if self._n != n or self.S.shape[0] != self.m + 1 or self.S.dtype != dtype:
            m = self.m
            # m pairs and a free slot the next pair is formed in (s = x - xp, y = g - gp), so
            # that the oldest pair survives a new pair that is skipped.  The previous iterate
            # and gradient (xp, gp) are double: in double precision they wait in that free
            # slot (the pair is formed in place), in single in buffers of their own (s is a
            # small difference of iterates, which single precision could not resolve).
            self.S = np.zeros((m + 1, n), dtype=dtype)
            self.Y = np.zeros((m + 1, n), dtype=dtype)
            self._own = (np.zeros(n), np.zeros(n)) if dtype != np.float64 else None
            self.h = np.ones(n)  # the diagonal of H_0, before the factor hscale
            self._n = n
        self._k = None
        if self.lib is not None:  # the compiled passes for this precision
            t = "f" if dtype == np.float32 else "d"
            self._k = {name: getattr(self.lib, f"qn_{name}_{t}") for name in ("pair", "diagonal", "first", "second")}
        self.comm = comm
        self.reset()

    def view(self, tao, viewer):
        viewer.printfASCII(f"  petsheet L-BFGS: history {self.m}, H0 {self.scale}, pairs in {self.pairs_precision} "
                           f"precision, {self.n_resets} resets, {self.n_skipped} skipped pairs\n")
        if self._mt is not None:
            viewer.printfASCII(f"  line search fused with the direction: {self.n_trials} first trials "
                               f"accepted, {self.n_handed} handed to TAO's More-Thuente\n")
        else:
            viewer.printfASCII("  line search: TAO's (TaoSolve_Python_default)\n")

    def reset(self):
        """Forget every pair: the next direction is a scaled gradient step."""
        self.pairs = []  # slots of the stored pairs, oldest first
        self.free = list(range(self.m + 1))
        self.prev = False  # whether xp and gp hold the previous iterate and gradient
        self._hold()
        self.SY = np.zeros((self.m + 1, self.m + 1))  # SY[i, j] = s_i . y_j for i older than or equal to j
        self.yy = np.zeros(self.m + 1)
        self.hscale = 1.0
        self.h.fill(1.0)

    def _hold(self):
        """Point ``xp`` and ``gp`` at where this iterate and gradient are kept for the next pair:
        the free slot that pair will be formed in (double), or their own buffers (single)."""
        if self._own is None:
            q = self.free[-1]
            self.xp, self.gp = self.S[q], self.Y[q]
        else:
            self.xp, self.gp = self._own

    def step(self, tao, x, g, s):
        with one_blas_thread():
            self._step(tao, x, g, s)

    @event("psQNStep")  # the direction: the fused passes, in -log_view and the floor benchmark
    def _step(self, tao, x, g, s, trial: bool = False) -> bool:
        """The direction into ``s`` (:attr:`gd` its slope ``g . s``); with ``trial``, ``x`` is
        also moved to the line search's first trial ``x + s`` where ``s`` descends (then True)."""
        X = x.getArray(readonly=not trial)
        G = g.getArray(readonly=True)
        d = s.getArray()
        # A step that left the gradient exactly as it was (the line search at the rounding
        # floor) would bring the same direction back for ever: start again from a gradient
        # step, and if that was the last step already, stop (TAO's reason for a line search
        # that cannot make progress).
        stalled = self.prev and self._new_pair(X, G)
        if stalled and not self.pairs:
            tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_LS_FAILURE)
        # This iterate and gradient are kept (xp, gp) for the next pair; the passes of the
        # direction copy them there on their way, since they read x and g anyway.
        self._hold()
        if not stalled and self._direction(X, G, d, trial):
            self.prev = True
            return trial
        if self.pairs:
            self.n_resets += 1  # stalled, or not a descent direction: start again from the gradient
        self.reset()
        self._gradient_step(tao, G, d)
        np.copyto(self.xp, X)  # (reset pointed xp and gp at their place)
        np.copyto(self.gp, G)
        self.prev = True
        if trial and self.gd < 0.0:
            np.add(X, d, out=X)
            return True
        return False

    # -- the iteration, when the line search is fused with the direction -----------------
    @staticmethod
    def _more_thuente_options(opts):
        """``(ftol, gtol)`` of a More-Thuente line search set by the options ``opts`` whose first
        trial the fused iteration reproduces (at step 1, no line-search monitor, valid
        parameters: TAO reports a bad one); None otherwise."""
        if opts.getString("tao_ls_type", "more-thuente") != "more-thuente":
            return None
        ftol, gtol = opts.getReal("tao_ls_ftol", MT_FTOL), opts.getReal("tao_ls_gtol", MT_GTOL)
        rtol, lo, hi = (opts.getReal(f"tao_ls_{k}", v) for k, v in (("rtol", 1e-10), ("stepmin", 1e-20),
                                                                      ("stepmax", 1e20)))
        # The step-direction viewers read TAO's own direction vector, which only its loop makes.
        if (opts.hasName("tao_ls_monitor") or opts.hasName("tao_view_stepdirection") or opts.hasName("tao_draw_step")
                or opts.getReal("tao_ls_stepinit", MT_STEPINIT) != 1.0
                or opts.getInt("tao_ls_max_funcs", MT_MAX_FUNCS) < 1
                or min(ftol, gtol, rtol, lo) < 0.0 or hi < lo):
            return None
        return ftol, gtol

    def _more_thuente(self, tao):
        """``(ftol, gtol)`` where the fused iteration runs: ``line_search = "fused"``, and the
        TAO's line search is the More-Thuente its options described; None otherwise (and where
        libpetsc cannot be reached), for TAO's own loop."""
        lib = libpetsc() if self.line_search == "fused" and self._ls_options else None
        if lib is None:
            return None
        ls, name = ctypes.c_void_p(), ctypes.c_char_p()
        if (lib.TaoGetLineSearch(ctypes.c_void_p(tao.handle), ctypes.byref(ls))
                or lib.TaoLineSearchGetType(ls, ctypes.byref(name)) or name.value != b"more-thuente"):
            return None
        self._ls = ls
        # Through PyDLL, which keeps the GIL and raises what a python callback inside the line
        # search raised (the objective, a monitor), where CDLL would leave it pending.
        self._apply = ctypes.PyDLL(lib._name).TaoLineSearchApply
        return self._ls_options

    def _converged(self, tao):
        """TAO's convergence test (``TaoConverged``): the default, then a python one if set."""
        check = getattr(tao, "checkConverged", None)  # petsc4py >= 3.20
        if check is not None:
            check()
            return
        libpetsc().TaoDefaultConvergenceTest(ctypes.c_void_p(tao.handle), None)
        user = tao.getConvergenceTest()
        if user:
            # As petsc4py's TAO_Converged: None keeps the reason, True/False converge/diverge.
            converged, args, kargs = user
            reason = converged(tao, *args, **kargs)
            if reason is not None:
                tao.setConvergedReason(PETSc.TAO.Reason.CONVERGED_USER if reason is True or reason == 1
                                       else PETSc.TAO.Reason.DIVERGED_USER if reason is False or reason == -1
                                       else reason)

    def _tao_line_search(self, tao, x, f, g, d):
        """TAO's line search from ``x`` along ``d`` (``TaoLineSearchApply``, the TAO's own
        object with its options and counts): the new energy, the step, and False where it
        failed (a negative reason; TAO's loop then stops after this iteration)."""
        cf, step, reason = ctypes.c_double(f), ctypes.c_double(0.0), ctypes.c_int(0)
        ierr = self._apply(self._ls, ctypes.c_void_p(x.handle), ctypes.byref(cf), ctypes.c_void_p(g.handle),
                           ctypes.c_void_p(d.handle), ctypes.byref(step), ctypes.byref(reason))
        if ierr:
            raise PETSc.Error(ierr)
        self.n_handed += 1
        return cf.value, step.value, reason.value >= LS_CONTINUE

    @event("psQNLineSearch")  # what the fused line search adds: this pass, and a rare restore
    def _trial_dots(self, g, d):
        """``g . d`` and ``g . g`` in one pass, summed over the ranks."""
        G, D = g.getArray(readonly=True), d.getArray(readonly=True)
        loc = np.zeros(2)
        if self.lib is not None:  # (double vectors only: the same function for either precision)
            self.lib.qn_dots(self._n, _ptr(G), _ptr(D), _ptr(loc))
        else:
            with one_blas_thread():
                for b in self._blocks():
                    loc[0] += G[b] @ D[b]
                    loc[1] += G[b] @ G[b]
        tot = np.empty_like(loc)
        self.comm.Allreduce(loc, tot)
        return float(tot[0]), float(tot[1])

    @event("psQNLineSearch")
    def _restore(self, x, g):
        """``x`` and ``g`` back to the iterate the trial left (kept in ``xp`` and ``gp``)."""
        np.copyto(x.getArray(), self.xp)
        np.copyto(g.getArray(), self.gp)

    def _solve(self, tao):
        r"""TAO's iteration (``TaoSolve_Python_default``) with the line search's first trial
        fused into the direction.

        The direction's last pass also moves :math:`x` to :math:`x + d`; one evaluation and
        one pass for :math:`g\cdot d` and :math:`|g|` decide More-Thuente's test at step 1
        (sufficient decrease :math:`f \le f_0 + \mathrm{ftol}\, g_0\cdot d`, up to
        ``PETSC_SMALL`` :math:`|f_0|`, and :math:`|g\cdot d| \le \mathrm{gtol}\,|g_0\cdot d|`),
        exactly as its first trial does.  Accepted, that is the step, with none of TAO's
        copies of :math:`x` or its dots.  Otherwise :math:`x` and :math:`g` are put back and TAO's
        line search runs from there as it would have (its first trial evaluated again): the
        iterates are TAO's.  Monitors, convergence tests and reasons are TAO's (what differs:
        the module's docstring).
        """
        X, G, D = tao.getSolution(), tao.getGradient()[0], self._d
        ftol, gtol = self._mt
        f = tao.computeObjectiveGradient(X, G)
        gnorm = G.norm()
        # TaoMonitor refuses a non-finite energy or norm, as TAO's own loop does before it.
        tao.monitor(its=0, f=f, res=gnorm, cnorm=0.0, step=1.0)
        self._converged(tao)
        its = 0
        while its < tao.getMaximumIterations() and not tao.getConvergedReason():
            with one_blas_thread():
                moved = self._step(tao, X, G, D, trial=True)
            accepted = False
            if moved:
                f0, gd0 = f, self.gd
                f = tao.computeObjectiveGradient(X, G)
                gd, gg = self._trial_dots(G, D)
                accepted = (math.isfinite(f) and math.isfinite(gd) and f - (f0 + ftol * gd0) <= PETSC_SMALL * abs(f0)
                            and abs(gd) + gtol * gd0 <= 0.0)
                if accepted:
                    self.n_trials += 1
                    step, ok, gnorm = 1.0, True, math.sqrt(gg)
                else:
                    self._restore(X, G)
                    f = f0
            if not accepted:
                f, step, ok = self._tao_line_search(tao, X, f, G, D)
                gnorm = G.norm()
            if not ok:  # as TAO's loop: the reason set, the iteration still counted and monitored
                tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_LS_FAILURE)
            if not (math.isfinite(f) and math.isfinite(gnorm)):
                # TAO's loop refuses them before it counts the iteration (TaoCheckReals);
                # TaoMonitor refuses them with the same error.
                tao.monitor(its=its, f=f, res=gnorm, cnorm=0.0, step=step)
            its += 1
            tao.setIterationNumber(its)
            tao.monitor(its=its, f=f, res=gnorm, cnorm=0.0, step=step)
            self._converged(tao)
        if its == tao.getMaximumIterations() and tao.getConvergedReason() <= 0:
            tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_MAXITS)

    # -- the algorithm -------------------------------------------------------------------
    def _sum(self, local: float) -> float:
        """The sum over ranks of one float (a buffer reduction: a pickled one costs ~25 us)."""
        tot = np.empty(1)
        self.comm.Allreduce(np.array([local], dtype=np.float64), tot)
        return float(tot[0])

    def _gradient_step(self, tao, G, d):
        """The first direction: -delta g, delta = 2 max(1, |f|) / |g|^2 (PETSc's LMVM start)."""
        f = tao.getObjectiveValue()
        gg = self._sum(float(G @ G))
        delta = 2.0 * max(1.0, abs(f)) / gg if gg > 0 else 1.0
        if self.scale == "diagonal":
            self.h.fill(delta)  # PETSc's first diagonal (MatSymBrdnSetDelta)
        np.multiply(G, -delta, out=d)
        self.gd = -delta * gg

    def _blocks(self):
        """Slices of the local arrays small enough that a block of every stored row stays in
        cache while several operations pass over it (the fused passes)."""
        n = self._n
        return [slice(i, min(i + BLOCK, n)) for i in range(0, n, BLOCK)]

    def _new_pair(self, X, G):
        """Form s_p = x - xp, y_p = g - gp in a free slot p (rounded to the pairs' precision: every
        product below is of the stored values, in double); True when the gradient did not
        change at all (the pair is dropped)."""
        self.prev = False
        p = self.free.pop()  # in double, the slot xp and gp are: the pair is formed in place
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
        if self._k is not None:
            self._k["pair"](self._n, m1, _ptr(X), _ptr(G), _ptr(self.xp), _ptr(self.gp), _ptr(S), _ptr(Y), p,
                            _ptr(h) if diagonal else None, _ptr(loc), _ptr(rows), len(rows))
        for b in (self._blocks() if self._k is None else ()):
            sp[b] = X[b] - self.xp[b]
            yp[b] = G[b] - self.gp[b]
            sb, yb = np.asarray(sp[b], dtype=np.float64), np.asarray(yp[b], dtype=np.float64)
            Sb = S[rows, b].astype(np.float64, copy=False)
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
                self.sg[old] = self._sum(float(S[old].astype(np.float64, copy=False) @ G))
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
        if self._k is not None:
            yHy = self._k["diagonal"](self._n, _ptr(h), _ptr(s), _ptr(y), hs, a_y, a_s, a_sy)
        for b in (self._blocks() if self._k is None else ()):
            hb, yb = h[b], np.asarray(y[b], dtype=np.float64)
            D = 1.0 / (hs * hb)
            Ds = D * s[b]
            new = D + a_y * (yb * yb) - a_s * (Ds * Ds) - a_sy * (Ds * yb)
            np.reciprocal(new, out=new)
            np.abs(new, out=hb)
            yHy += (yb * yb) @ hb
        tot = self._sum(yHy)
        sigma = sy / tot if tot != 0 else 1.0
        self.hscale = sigma if np.isfinite(sigma) and sigma != 0 else 1.0

    def _direction(self, X, G, d, trial: bool = False) -> bool:
        """The two-loop direction into ``d``, copying ``X`` and ``G`` into ``xp`` and ``gp`` on the
        way, and with ``trial`` moving ``X`` to ``X + d`` in the last pass where ``d`` descends;
        False when it does not (the copies may then be partial)."""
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
        if self._k is not None:
            self._k["first"](self._n, m1, _ptr(G), _ptr(Y), _ptr(alpha), _ptr(h), hs, _ptr(d), _ptr(loc),
                             _ptr(rows), len(rows), _ptr(self.gp))
        for b in (self._blocks() if self._k is None else ()):
            Yb, rb = Y[rows, b].astype(np.float64, copy=False), d[b]
            self.gp[b] = G[b]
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
        gd = self.gd = -(gr0 + float(c @ sg))
        step = trial and gd < 0.0
        if self._k is not None:
            self._k["second"](self._n, _ptr(S), _ptr(c), _ptr(d), _ptr(rows), len(rows), _ptr(X), _ptr(self.xp),
                              int(step))
        for b in (self._blocks() if self._k is None else ()):
            rb = d[b]
            rb += c[rows] @ S[rows, b].astype(np.float64, copy=False)
            np.negative(rb, out=rb)
            self.xp[b] = X[b]
            if step:
                X[b] += rb
        return gd < 0.0
