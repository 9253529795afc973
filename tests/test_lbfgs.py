"""petsheet's L-BFGS (solve.lbfgs): the direction against the dense BFGS recursion, a
quadratic's minimum, and the minima of BQNLS on a Winkler scene.

References are independent of the coefficient-space recursion under test: the dense
inverse-Hessian update :math:`H \\leftarrow (I - \\rho s y^T) H (I - \\rho y s^T) + \\rho s s^T`
built from the stored pairs, the analytic minimum :math:`A^{-1} b` of a quadratic, and
PETSc's BQNLS converged at a tighter tolerance.
"""
import os

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from conftest import solve
from petsheet.solve.lbfgs import LBFGS


class _Tao:
    """The one TAO query the first (gradient) step makes."""

    def __init__(self, f):
        self.f = f

    def getObjectiveValue(self):
        return self.f


def pair(ctx, p):
    """Slot p's pair as stored (in either precision), in double."""
    return ctx.S[p].astype(np.float64), ctx.Y[p].astype(np.float64)


def dense_direction(ctx, g):
    """-H g with H built densely from ctx's pairs (oldest first) and its H_0."""
    n = len(g)
    H = np.diag(ctx.hscale * ctx.h)
    for p in ctx.pairs:
        s, y = pair(ctx, p)
        rho = 1.0 / (s @ y)
        V = np.eye(n) - rho * np.outer(y, s)
        H = V.T @ H @ V + rho * np.outer(s, s)
    return -H @ g


def two_loop_direction(ctx, g):
    """-H g by the textbook two-loop recursion on vectors (Nocedal & Wright, Algorithm 7.4)."""
    q = g.copy()
    alphas = []
    for p in reversed(ctx.pairs):
        s, y = pair(ctx, p)
        a = (s @ q) / (s @ y)
        q -= a * y
        alphas.append(a)
    r = ctx.hscale * ctx.h * q
    for p, a in zip(ctx.pairs, reversed(alphas)):
        s, y = pair(ctx, p)
        r += (a - (y @ r) / (s @ y)) * s
    return -r


@pytest.mark.parametrize("n", [14, 5000])  # 5000: several blocks of the compiled passes
@pytest.mark.parametrize("kernel", ["numpy", "c"])
@pytest.mark.parametrize("scale", ["none", "scalar", "diagonal"])
@pytest.mark.parametrize("pairs", ["double", "single"])
def test_direction_is_the_bfgs_inverse_applied_to_the_gradient(scale, kernel, n, pairs):
    # Steps of random lengths on a random SPD quadratic (diagonal plus rank 5), more than the
    # history holds: every pair has s.y = s^T A s > 0, and the ring buffer has wrapped.
    rng = np.random.default_rng(7)
    m = 4
    U = rng.standard_normal((n, 5)) / np.sqrt(n)  # eigenvalues of A in [0.5, ~25]: rounding stays ~1e-13
    a = rng.uniform(0.5, 20.0, n)
    b = rng.standard_normal(n)
    ctx = LBFGS(history=m, scale=scale, kernel=kernel, pairs=pairs)  # "c": the compiled passes must be built
    ctx.allocate(n, MPI.COMM_SELF)
    x, g, d = (PETSc.Vec().createSeq(n) for _ in range(3))
    x.getArray()[:] = rng.standard_normal(n)
    for it in range(9):
        X = x.getArray()
        AX = a * X + U @ (U.T @ X)
        g.getArray()[:] = AX - b
        G = g.getArray().copy()
        ctx.step(_Tao(0.5 * X @ AX - b @ X), x, g, d)
        if it > 0:
            assert len(ctx.pairs) == min(it, m)
            # H_0 as the context now holds it: the scalar is s.y / y.y of the newest pair.
            if scale == "scalar":
                s, y = pair(ctx, ctx.pairs[-1])
                assert ctx.hscale * ctx.h == pytest.approx(np.full(n, (s @ y) / (y @ y)), rel=1e-12)
            ref = dense_direction(ctx, G) if n < 100 else two_loop_direction(ctx, G)
            assert d.getArray() == pytest.approx(ref, rel=1e-9, abs=1e-12 * np.abs(ref).max())
            # The pairs are stored in the precision asked for, and are the steps taken, rounded.
            s, y = pair(ctx, ctx.pairs[-1])
            assert ctx.S.dtype == (np.float32 if pairs == "single" else np.float64)
            assert s == pytest.approx(X - X_prev, rel=1e-7 if pairs == "single" else 1e-15)
            assert y == pytest.approx(G - G_prev, rel=1e-7 if pairs == "single" else 1e-15)
        X_prev, G_prev = X.copy(), G
        x.getArray()[:] = x.getArray() + rng.uniform(0.3, 1.0) * d.getArray()


@pytest.mark.parametrize("kernel", ["numpy", "c"])
@pytest.mark.parametrize("pairs", ["double", "single"])
def test_a_skipped_pair_keeps_the_full_history_exact(kernel, pairs):
    """A pair of negative curvature is skipped with the history full: the oldest pair stays,
    and the direction is still the two-loop recursion's on the pairs kept (the passes leave
    the pair about to be replaced unread, so its s . g must be taken after all)."""
    rng = np.random.default_rng(3)
    n, m = 5000, 4
    a = rng.uniform(0.5, 20.0, n)
    ctx = LBFGS(history=m, scale="diagonal", kernel=kernel, pairs=pairs)
    ctx.allocate(n, MPI.COMM_SELF)
    x, g, d = (PETSc.Vec().createSeq(n) for _ in range(3))
    x.getArray()[:] = rng.standard_normal(n)
    X_prev = G_prev = None
    for it in range(8):
        X = x.getArray().copy()
        G = a * X - 1.0
        if it == 6:  # y = -(x - x_prev): s . y < 0, the pair is skipped
            G = G_prev - (X - X_prev)
        g.getArray()[:] = G
        kept = list(ctx.pairs)
        ctx.step(_Tao(1.0), x, g, d)
        if it == 6:
            assert ctx.n_skipped == 1 and ctx.pairs == kept and len(kept) == m
            ref = two_loop_direction(ctx, G)
            assert d.getArray() == pytest.approx(ref, rel=1e-9, abs=1e-12 * np.abs(ref).max())
        X_prev, G_prev = X, G
        x.getArray()[:] = X + 0.5 * d.getArray()


class _StopTao(_Tao):
    """A TAO stand-in that records the converged reason the context sets."""

    reason = None

    def setConvergedReason(self, reason):
        self.reason = reason


@pytest.mark.parametrize("kernel", ["numpy", "c"])
def test_a_step_that_moves_nothing_restarts_then_stops(kernel):
    """When the line search leaves x (so g) exactly as it was, the same direction would come
    back for ever: the context starts again from the gradient step, and when that step too
    moves nothing it tells TAO to stop (DIVERGED_LS_FAILURE)."""
    rng = np.random.default_rng(5)
    n = 3000
    a = rng.uniform(0.5, 20.0, n)
    ctx = LBFGS(history=4, scale="diagonal", kernel=kernel)
    ctx.allocate(n, MPI.COMM_SELF)
    x, g, d = (PETSc.Vec().createSeq(n) for _ in range(3))
    x.getArray()[:] = rng.standard_normal(n)
    tao = _StopTao(1.0)
    for _ in range(4):  # a history of pairs
        g.getArray()[:] = a * x.getArray() - 1.0
        ctx.step(tao, x, g, d)
        x.getArray()[:] += 0.5 * d.getArray()
    g.getArray()[:] = a * x.getArray() - 1.0
    ctx.step(tao, x, g, d)
    assert ctx.pairs and ctx.n_resets == 0
    ctx.step(tao, x, g, d)  # nothing moved: a restart, the direction a scaled gradient step
    assert ctx.n_resets == 1 and not ctx.pairs and tao.reason is None
    G = g.getArray()
    assert np.allclose(d.getArray() / -G, (d.getArray() / -G)[0], rtol=1e-12) and (d.getArray() / -G)[0] > 0
    ctx.step(tao, x, g, d)  # the gradient step moved nothing either: stop
    assert tao.reason == PETSc.TAO.Reason.DIVERGED_LS_FAILURE


def quadratic_tao(A, b, gatol, options=()):
    n = len(b)
    x = PETSc.Vec().createSeq(n)
    g = x.duplicate()
    opts = PETSc.Options()
    for k, v in options:
        opts[k] = v

    def objgrad(tao, X, G):
        xa = X.getArray(readonly=True)
        G.getArray()[:] = A @ xa - b
        return 0.5 * xa @ A @ xa - b @ xa

    tao = PETSc.TAO().create(comm=PETSc.COMM_SELF)
    tao.setType("python")
    tao.setPythonContext(LBFGS())
    tao.setObjectiveGradient(objgrad, g)
    tao.setTolerances(gatol=gatol, grtol=0.0, gttol=0.0)
    tao.setFromOptions()
    for k, _ in options:
        opts.delValue(k)
    tao.setSolution(x)
    return tao, x


@pytest.mark.parametrize("pairs", ["default", "single"])
def test_quadratic_minimum_within_the_gradient_bound(pairs):
    # |x - A^-1 b| <= |g| / lambda_min(A) for a quadratic: the stop at gatol bounds the error,
    # also with the pairs rounded to single precision (the gradient is double).
    rng = np.random.default_rng(3)
    n = 60
    Q = rng.standard_normal((n, n))
    A = Q @ Q.T / n + np.diag(rng.uniform(0.1, 10.0, n))
    b = rng.standard_normal(n)
    tau = 1e-9
    tao, x = quadratic_tao(A, b, tau, [("tao_lbfgs_pairs", "single")] if pairs == "single" else [])
    tao.solve()
    assert tao.getConvergedReason() == PETSc.TAO.Reason.CONVERGED_GATOL
    lam = np.linalg.eigvalsh(A)[0]
    err = np.linalg.norm(x.getArray() - np.linalg.solve(A, b))
    assert err <= tau / lam
    ctx = tao.getPythonContext()
    if pairs == "single":
        assert ctx.S.dtype == np.float32
    else:
        # with the default history, and no restart on the way
        assert ctx.m == 7 and ctx.n_resets == 0
        # ... the pairs in double, and the line search fused with the direction
        assert ctx.S.dtype == np.float64 and ctx.solve is not None and ctx.n_trials > 0
    tao.destroy()


def test_history_and_scaling_are_read_from_the_options():
    A, b = np.diag([1.0, 2.0, 3.0]), np.ones(3)
    tao, _ = quadratic_tao(A, b, 1e-10, [("tao_lbfgs_mat_lmvm_hist_size", "3"),
                                         ("tao_lbfgs_mat_lmvm_scale_type", "scalar"),
                                         ("tao_lbfgs_pairs", "single"), ("tao_lbfgs_line_search", "tao")])
    ctx = tao.getPythonContext()
    assert (ctx.m, ctx.scale, ctx.pairs_precision, ctx.line_search) == (3, "scalar", "single", "tao")
    tao.destroy()


def _rosenbrock_tao(n, options=(), prefix="", max_it=None, pairs="double"):
    """TAO python with the L-BFGS on an extended Rosenbrock function with a stiffness of its
    own in each pair of variables (its minimum is x = 1; from the classic start its line
    searches need more than the first trial now and then).  Returns (tao, x, evaluations)."""
    x = PETSc.Vec().createSeq(n)
    g = x.duplicate()
    x.getArray()[0::2] = -1.2
    x.getArray()[1::2] = 1.0
    c = np.random.default_rng(11).uniform(5.0, 20.0, n // 2)
    opts = PETSc.Options()
    for k, v in options:
        opts[prefix + k] = v
    evals = [0]

    def objgrad(tao, X, G):
        evals[0] += 1
        z = X.getArray(readonly=True)
        a, b = z[0::2], z[1::2]
        r1, r2 = c * (b - a * a), 1.0 - a
        gg = G.getArray()
        gg[0::2] = -4.0 * c * a * r1 - 2.0 * r2
        gg[1::2] = 2.0 * c * r1
        return float(r1 @ r1 + r2 @ r2)

    tao = PETSc.TAO().create(comm=PETSc.COMM_SELF)
    tao.setOptionsPrefix(prefix)
    tao.setType("python")
    tao.setPythonContext(LBFGS(pairs=pairs))
    tao.setObjectiveGradient(objgrad, g)
    tao.setTolerances(gatol=1e-10, grtol=0.0, gttol=0.0)
    if max_it is not None:
        tao.setMaximumIterations(max_it)
    tao.setFromOptions()
    for k, _ in options:
        opts.delValue(prefix + k)
    tao.setSolution(x)
    return tao, x, evals


@pytest.mark.parametrize("kernel", ["numpy", "c"])
@pytest.mark.parametrize("pairs", ["double", "single"])
@pytest.mark.parametrize("case", ["default", "prefix and gtol", "max_it"])
def test_the_fused_line_search_takes_the_steps_of_tao_s(kernel, pairs, case):
    """The fused iteration (the first trial in the direction's pass, TAO's More-Thuente where it
    fails) against TAO's own loop with TAO's line search: the same iterates, step by step, the
    same reason, and one evaluation more for each trial handed to TAO."""
    prefix, options, max_it = "", [], None
    if case == "prefix and gtol":  # petsheet's TAOs have a prefix; a line-search option under it
        prefix, options = "sheet_", [("tao_ls_gtol", "0.5")]
    elif case == "max_it":
        max_it = 25
    runs = {}
    for ls in ("fused", "tao"):
        tao, x, evals = _rosenbrock_tao(5000, options + [("tao_lbfgs_line_search", ls)], prefix, max_it, pairs)
        ctx = tao.getPythonContext()
        if kernel == "numpy":
            ctx.lib = None
        else:
            assert ctx.lib is not None  # the compiled passes must be built
        path = []
        tao.setMonitor(lambda t: path.append(t.getSolutionStatus()[:5]))
        tao.solve()
        runs[ls] = (tao.getConvergedReason(), np.array(path), x.getArray().copy(), ctx.n_trials, ctx.n_handed,
                    evals[0], ctx._ls_options)
        tao.destroy()
    (r1, p1, x1, trials, handed, e1, lso), (r2, p2, x2, *_, e2, _) = runs["fused"], runs["tao"]
    assert r1 == r2 == (PETSc.TAO.Reason.DIVERGED_MAXITS if max_it else PETSc.TAO.Reason.CONVERGED_GATOL)
    assert lso == ((1e-4, 0.5) if prefix else (1e-4, 0.9))
    assert trials > handed > 0  # both paths of the fused line search ran
    assert e1 == e2 + handed
    assert len(p1) == len(p2) and np.array_equal(p1[:, 0], p2[:, 0])
    # Energies, gradient norms and steps to rounding (the same points; the slopes are summed
    # in another order, and |g| is a square root of a dot, not a BLAS norm).
    for k in (1, 2, 4):
        assert np.allclose(p1[:, k], p2[:, k], rtol=1e-10, atol=1e-300)
    assert np.allclose(x1, x2, rtol=0, atol=1e-9)
    if not max_it:
        assert np.allclose(x1, 1.0, atol=1e-8)


@pytest.mark.parametrize("options", [[("tao_ls_type", "armijo")], [("tao_ls_stepinit", "0.5")],
                                     [("tao_lbfgs_line_search", "tao")], [("tao_view_stepdirection", "")]])
def test_a_line_search_the_fused_one_does_not_reproduce_is_left_to_tao(options):
    tao, x, _ = _rosenbrock_tao(20, options)
    tao.solve()
    ctx = tao.getPythonContext()
    assert ctx.solve is None and ctx.n_trials == ctx.n_handed == 0
    assert tao.getConvergedReason() > 0 and np.allclose(x.getArray(), 1.0, atol=1e-6)
    tao.destroy()


SCENE = """
[sheet]
W = 6.0
perturbation = 0.05
[physics]
R = 40.0
epsilon = 1e-3
chi_inv = 10
[solver]
type = "{ttype}"
gatol = {gatol}
"""


def test_winkler_minimum_is_bqnls_minimum():
    # BQNLS at gatol 1e-10 is the reference.  Near a minimum E - E* <= |g|^2 / (2 mu), mu the
    # smallest curvature across the sheet's symmetry (the sphere's 3 rotations cost nothing and
    # the gradient has no component along them): the bound of each run, plus the energy's
    # summation roundoff (~1e-15 relative over these terms, 10x margin).
    from petsheet.energy.hessian import Hessian

    ref, P, q, _ = solve(SCENE.format(ttype="bqnls", gatol=1e-10))
    res, *_ = solve(SCENE.format(ttype="lbfgs", gatol=1e-7))
    assert res.status == "converged" and ref.status == "converged"
    assert res.unused_options == []
    H = Hessian(P)
    H.assemble(q, H.mat)
    mu = np.linalg.eigvalsh(H.mat.convert("dense").getDenseArray())[3]
    H.destroy()
    assert mu > 0
    tol = (res.gnorm ** 2 + ref.gnorm ** 2) / (2 * mu) + 1e-14 * abs(ref.energy)
    assert abs(res.energy - ref.energy) <= tol


def test_a_stamp_is_solved_by_bqnls(caplog):
    text = SCENE.format(ttype="lbfgs", gatol=1e-6).replace("[sheet]", 'confinement = "stamp"\nterms = ["strain", "bend"]\n[sheet]')
    text = text.replace("chi_inv = 10", "delta = 0.1\nkappa = 0.01").replace("epsilon = 1e-3\n", "")
    res, *_ = solve(text)
    assert res.status == "converged"
    assert any("bounded twin 'bqnls'" in r.getMessage() for r in caplog.records)


def test_a_kernel_built_from_another_source_is_not_called(monkeypatch):
    """An editable install whose _qnkernel was built from an older source takes other
    arguments, which ctypes would pass without complaint: the bindings check its interface
    number and fall back to the numpy passes, with a warning."""
    import ctypes

    from petsheet.solve import lbfgs

    assert lbfgs.compiled() is not None  # the library built from this source: its interface matches

    class Stale:  # an older build: the functions, but no qn_interface
        qn_pair = qn_first = qn_second = qn_diagonal = object()

    monkeypatch.setattr(lbfgs, "_QN", None)
    monkeypatch.setattr(ctypes, "CDLL", lambda path: Stale())
    with pytest.warns(RuntimeWarning, match="another version of _qnkernel.c"):
        assert lbfgs.compiled() is None
    assert LBFGS(kernel="auto").lib is None  # the numpy passes


def _every_pass(lib, t, n, nrows, seed=7):
    """Every output of every compiled pass, on random data with rows of type ``t`` ("d" or
    "f"), as bytes: the pair with and without the diagonal, the diagonal, the two halves of
    the direction (with the trial step), and the trial's dots."""
    from petsheet.solve.lbfgs import _ptr

    rng = np.random.default_rng(seed)
    m1, p = 8, 7
    dt = np.float64 if t == "d" else np.float32
    S, Y = (rng.standard_normal((m1, n)).astype(dt) for _ in range(2))
    x, g, xp, gp = (rng.standard_normal(n) for _ in range(4))
    h = 1.0 + rng.random(n)
    d = np.zeros(n)
    rows = np.arange(nrows, dtype=np.int64)
    alpha = rng.standard_normal(m1)
    out = [np.zeros(2 * m1 + 2), np.zeros(2 * m1 + 2), np.zeros(m1 + 1), np.zeros(2)]
    pair = getattr(lib, f"qn_pair_{t}")
    pair(n, m1, _ptr(x), _ptr(g), _ptr(xp), _ptr(gp), _ptr(S), _ptr(Y), p, None, _ptr(out[0]), _ptr(rows), nrows)
    pair(n, m1, _ptr(x), _ptr(g), _ptr(xp), _ptr(gp), _ptr(S), _ptr(Y), p, _ptr(h), _ptr(out[1]), _ptr(rows), nrows)
    yhy = getattr(lib, f"qn_diagonal_{t}")(n, _ptr(h), _ptr(S[p]), _ptr(Y[p]), 1.3, 0.2, 0.1, 0.05)
    getattr(lib, f"qn_first_{t}")(n, m1, _ptr(g), _ptr(Y), _ptr(alpha), _ptr(h), 1.1, _ptr(d), _ptr(out[2]),
                                  _ptr(rows), nrows, _ptr(gp))
    getattr(lib, f"qn_second_{t}")(n, _ptr(S), _ptr(alpha), _ptr(d), _ptr(rows), nrows, _ptr(x), _ptr(xp), 1)
    lib.qn_dots(n, _ptr(g), _ptr(d), _ptr(out[3]))
    return b"".join(a.tobytes() for a in (S, Y, x, xp, gp, h, d, *out, np.array([yhy])))


def _cc():
    """A C compiler (``$CC``, cc, gcc or clang), or None."""
    import shutil

    return next((c for c in (os.environ.get("CC"), "cc", "gcc", "clang") if c and shutil.which(c)), None)


def _has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            return any(ln.startswith("flags") and " avx2" in ln for ln in fh)
    except OSError:
        return False


def test_the_compiled_passes_give_the_bits_of_plain_builds(tmp_path):
    """The installed passes (on a machine with AVX2 the loader picks their AVX2 clones) give,
    bit for bit, what the same source gives built plainly, -O0 without clones (each operation
    as written), and so do -O3 builds without clones for baseline x86-64 and for AVX2 (each
    clone's code, which the loader alone can pick): every pass, both row types, odd and even
    numbers of rows, whole blocks, tails and a row shorter than one vector.  So the iterates
    do not depend on the machine or on how the library was compiled."""
    import platform
    import subprocess

    from petsheet.solve import lbfgs

    lib = lbfgs.compiled()
    assert lib is not None  # the compiled passes must be built
    src = os.path.join(os.path.dirname(lbfgs.__file__), "_qnkernel.c")
    cc = _cc()
    if (cc is None or not os.path.exists(src)) and not os.environ.get("CI"):
        pytest.skip("no C compiler, or the kernel's source is not beside the package")

    def build(name, *flags):
        so = str(tmp_path / f"{name}.so")
        subprocess.run([cc, "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", "-DQN_NO_CLONES", *flags, "-o",
                        so, src, "-lm"], check=True)
        return lbfgs.load_passes(so)

    plain = build("plain", "-O0")
    others = {"installed": lib, "O3": build("O3", "-O3")}
    if platform.machine() in ("x86_64", "AMD64") and _has_avx2():
        others["O3-avx2"] = build("O3-avx2", "-O3", "-mavx2")
    for t in ("d", "f"):
        for n in (3, 13, 2 * 2048 + 7):
            for nrows in (0, 1, 6, 7):
                want = _every_pass(plain, t, n, nrows)
                for name, other in others.items():
                    assert _every_pass(other, t, n, nrows) == want, (name, t, n, nrows)


def _lane_dot(a, b) -> float:
    """a . b in the order the compiled passes document: lane j sums the entries i = j mod 4
    of the whole groups of four, in order; the tail goes to lane 0; then (0 + 1) + (2 + 3).
    Python floats: IEEE double, one rounding per operation."""
    a, b = [float(v) for v in a], [float(v) for v in b]
    p = [0.0] * 4
    n4 = len(a) // 4 * 4
    for i in range(0, n4, 4):
        for j in range(4):
            p[j] += a[i + j] * b[i + j]
    for i in range(n4, len(a)):
        p[0] += a[i] * b[i]
    return (p[0] + p[1]) + (p[2] + p[3])


@pytest.mark.parametrize("n", [13, 2 * 2048 + 7])
def test_the_compiled_dot_products_sum_in_their_documented_order(n):
    """The trial's dots (qn_dots) and the pair's (qn_pair: every s_j . g and s_j . y_p,
    y_p . y_p and s_p . s_p / h) equal, bit for bit, a scalar sum over the blocks of 2048 in
    the documented lane order: the order the previous, scalar code summed in, so iterates do
    not move when the passes are rewritten."""
    from petsheet.solve.lbfgs import _ptr

    lib = LBFGS(kernel="c").lib
    assert lib is not None  # the compiled passes must be built
    rng = np.random.default_rng(3)
    m1, p, nrows = 8, 7, 5
    S, Y = rng.standard_normal((m1, n)), rng.standard_normal((m1, n))
    x, g, xp, gp = (rng.standard_normal(n) for _ in range(4))
    h = 1.0 + rng.random(n)
    blocks = [slice(i, min(i + 2048, n)) for i in range(0, n, 2048)]

    def blocked(a, b):
        tot = 0.0
        for blk in blocks:
            tot += _lane_dot(a[blk], b[blk])
        return tot

    got = np.zeros(2)
    lib.qn_dots(n, _ptr(g), _ptr(x), _ptr(got))
    assert got.tolist() == [blocked(g, x), blocked(g, g)]
    out = np.zeros(2 * m1 + 2)
    rows = np.arange(nrows, dtype=np.int64)
    lib.qn_pair_d(n, m1, _ptr(x), _ptr(g), _ptr(xp), _ptr(gp), _ptr(S), _ptr(Y), p, _ptr(h), _ptr(out),
                  _ptr(rows), nrows)
    sp, yp = x - xp, g - gp  # (one rounding each, as in C)
    assert S[p].tolist() == sp.tolist() and Y[p].tolist() == yp.tolist()
    want = np.zeros(2 * m1 + 2)
    for r in range(nrows):
        want[r], want[m1 + r] = blocked(S[r], g), blocked(S[r], yp)
    want[2 * m1], want[2 * m1 + 1] = blocked(yp, yp), blocked(sp, sp / h)
    assert out.tolist() == want.tolist()
    out = np.zeros(2 * m1 + 2)  # without the diagonal: y_p . y_p alone (one dot, not two at once)
    lib.qn_pair_d(n, m1, _ptr(x), _ptr(g), _ptr(xp), _ptr(gp), _ptr(S), _ptr(Y), p, None, _ptr(out),
                  _ptr(rows), nrows)
    want[2 * m1 + 1] = 0.0
    assert out.tolist() == want.tolist()
