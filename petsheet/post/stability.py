r"""Stability of a state: the lowest eigenpairs of the Hessian, with SLEPc.

At a stationary point :math:`q^*` of :math:`E(q)` (solver coordinates
:math:`q = (u, v, h)` per vertex) the state is a minimum when the Hessian
:math:`H = \partial^2 E/\partial q^2` has no negative eigenvalue on the directions
the sheet may move in, and a saddle otherwise:

.. math::  H v_i = \lambda_i v_i, \qquad \lambda_1 \le \lambda_2 \le \dots

* **Bounds.**  For a stamp the modes live in the subspace of free coordinates: the
  :math:`h` of a vertex at an active bound is held (its multiplier is positive, so
  moving into the shell is forbidden and moving off it costs energy at first order),
  and :math:`H` is restricted to the other coordinates.
* **Rigid motions.**  The rotations about the sphere's centre leave every bond
  length, every normal difference and every :math:`|x_\alpha|` unchanged, so they are
  exact null modes of the Winkler and the stamp energy (flat: the two in-plane
  translations and the rotation about the normal).  They are deflated from the
  eigensolve (SLEPc's deflation space) and reported apart, with their Rayleigh
  quotients :math:`r^\mathsf{T} H r / r^\mathsf{T} r` (zero at a stationary point).
* **Verdict.**  ``minimum`` when the lowest non-rigid eigenvalue is at least
  :math:`-\tau`, ``saddle`` otherwise, with :math:`\tau = 10^{-8}\,\|H\|_\infty`
  (rounding of the assembled matrix, far below the eigenvalues that matter).
* **Azimuthal number** of a mode: the :math:`m \ge 0` that maximises
  :math:`|\sum_\alpha \delta h_\alpha e^{-i m\theta_\alpha}|`, with :math:`\theta` the
  reference azimuth (-1 for the rigid modes, which move no vertex off its sphere).

The eigensolver is SLEPc's.  By default (when PETSc has MUMPS) it is **shift and
invert**: Krylov--Schur on :math:`(H - \sigma I)^{-1}`, factored once by MUMPS
(Cholesky, :math:`LDL^\mathsf{T}` for an indefinite matrix), with a target
:math:`\sigma = -10^{-6}\|H\|_\infty` just below zero.  The eigenvalues
nearest :math:`\sigma` are the lowest ones exactly when none lies below :math:`\sigma`
unfound; Sylvester's law of inertia settles it: the factor's inertia counts the
eigenvalues below :math:`\sigma`, and while they are more than the eigensolver found
:math:`\sigma` is moved down (ten times, or to twice the lowest found) and the solve repeated.  (Krylov--Schur
on :math:`H` itself, ``-stability_st_type shift -stability_eps_smallest_real``, needs
~20,000 restarts on these clustered spectra: docs/notes/stability.md.)

The lattice's symmetry makes many eigenvalues degenerate (the pairs :math:`\pm m` of
the hexagonal group's two-dimensional representations), and a Krylov method sees one
vector of each eigenspace, so it may list a degenerate eigenvalue once; a block method
(``-stability_eps_type lobpcg -stability_st_type precond``) lists every copy.  Every
EPS option can be given under the prefix ``stability_``.

**Escape** (``petsheet run --restart SADDLE.h5 --escape``): the state is pushed along
the lowest non-rigid mode :math:`v` of a negative eigenvalue, :math:`q \to q + \alpha v`,
with :math:`\alpha` the largest of :math:`\alpha_0 2^{-j}` (:math:`\alpha_0` a radial
amplitude of :math:`0.1a`) that lowers the energy, and solved again; the energy then
stays below the saddle's, so the solve cannot return to it.

**Threshold** (``petsheet stability --threshold SCENE --param epsilon``): the bare
state (``perturbation = 0``: the solver keeps the lattice's symmetry) is followed along
the parameter by continuation, and :math:`f(p)`, the lowest non-rigid eigenvalue of a
mode with :math:`m \ne 0`, is bracketed where it changes sign and refined by regula
falsi (Illinois) in :math:`\ln p`.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from ..errors import PetsheetError
from ..log import get_logger

log = get_logger(__name__)

#: How far below zero a non-rigid eigenvalue must be, relative to ||H||_inf, for a saddle.
NEGATIVE_TOL = 1e-8
#: The shift-and-invert target, -SHIFT ||H||_inf: just below zero, near the wrinkling eigenvalues
#: (|lambda| ~ 1e-6 .. 1e-5 ||H||), which a farther target would crowd together (60 restarts
#: at 1e-4 against 15 at 1e-6, W = 100a); the inertia check moves it down at a saddle.
SHIFT = 1e-6


def slepc():
    """slepc4py's SLEPc module, initialised (a clear error when it is not installed)."""
    try:
        import slepc4py

        slepc4py.init()
        from slepc4py import SLEPc
    except ImportError:
        raise PetsheetError("stability needs slepc4py (Debian: python3-slepc4py; `make setup` installs it; "
                            "SLEPC_DIR must name the SLEPc build)") from None
    return SLEPc


@dataclass
class Stability:
    """The lowest eigenpairs of a state's Hessian (rigid modes first)."""

    eigenvalues: np.ndarray  # (K,)
    modes: list  # K arrays (n_owned, 3), unit norm over the whole sheet, zero on held coordinates
    rigid: np.ndarray  # (K,) bool
    m: np.ndarray  # (K,) azimuthal number of each mode
    verdict: str  # "minimum" or "saddle"
    lowest: float  # the lowest non-rigid eigenvalue
    tolerance: float  # tau: below -tau is negative
    n_free: int  # free coordinates
    n_held: int  # coordinates held at an active bound
    iterations: int
    n_converged: int
    method: str = ""  # EPS type / ST type
    shift: float = math.nan  # the shift-and-invert target (nan without one)
    below_shift: int = -1  # eigenvalues below the target, from the factor's inertia (-1: not known)
    attempts: int = 1  # eigensolves (the target moved down while the inertia found more below it)
    wall: float = 0.0  # seconds, assembly included


def free_coordinates(problem, q: PETSc.Vec) -> np.ndarray:
    """Global indices of the free coordinates of the owned vertices (all of u, v; h off the bounds)."""
    ds = problem.ds
    n = ds.n_owned
    free = np.ones((n, 3), dtype=bool)
    if problem.bounded:
        g = q.duplicate()
        problem.energy_parts(q, g)
        active, _, _ = problem.contact(q, g)
        free[:, 2] = active == 0
    idx = 3 * ds.lo + np.flatnonzero(free.ravel())
    return idx.astype(PETSc.IntType)


def rigid_modes(hessian, q: PETSc.Vec, is_free: PETSc.IS) -> list:
    """The rigid motions the scene allows, restricted to the free coordinates, orthonormal."""
    out = []
    for v in hessian.rotation_modes(q):
        w = v.getSubVector(is_free)
        r = w.copy()
        v.restoreSubVector(is_free, w)
        for b in out:
            r.axpy(-b.dot(r), b)
        nr = r.norm()
        if nr > 1e-12 * math.sqrt(max(r.getSize(), 1)):
            r.scale(1.0 / nr)
            out.append(r)
    return out


def _fourier(X: np.ndarray, f: np.ndarray, comm, ms: np.ndarray) -> np.ndarray:
    """``sum_alpha f_alpha exp(-i m theta_alpha)`` over the whole sheet, the centre left out (its
    azimuth is undefined: it would add its value to every m) (collective)."""
    off = np.hypot(X[:, 0], X[:, 1]) > 1e-9 * max(float(np.abs(X).max(initial=0.0)), 1.0)
    th = np.arctan2(X[off, 1], X[off, 0])
    c = np.exp(-1j * np.outer(ms, th)) @ f[off] if off.any() else np.zeros(len(ms), dtype=complex)
    return comm.allreduce(c)


def azimuthal_number(X: np.ndarray, dh: np.ndarray, comm, m_max: int = 200) -> int:
    """The m >= 0 maximising |sum dh exp(-i m theta)| over the whole sheet (collective)."""
    ms = np.arange(m_max + 1)
    return int(ms[np.argmax(np.abs(_fourier(X, dh, comm, ms)))])


#: A bare state's largest azimuthal component the lattice's symmetry forbids, relative to sum |h|.
BARE_TOL = 1e-6


def asymmetry(X: np.ndarray, h: np.ndarray, comm, m_max: int = 200) -> float:
    r"""How far ``h`` breaks the hexagonal lattice's symmetry (C6v): 0 for the bare state (collective).

    A function invariant under the rotations by 60 degrees has azimuthal components
    :math:`c_m = \sum h\,e^{-im\theta}` only at multiples of 6, and one invariant under the
    reflection :math:`y \to -y` has them real.  Returned: the largest :math:`|c_m|` (m not a
    multiple of 6) or :math:`|\mathrm{Im}\,c_m|` (a multiple), over :math:`\sum |h|`.  On
    the lattice the *bare* state is the symmetric one, not an axisymmetric one: the cut
    disk's six-fold edge forces the multiples of 6 (strongly near a threshold).
    """
    ms = np.arange(1, m_max + 1)
    c = _fourier(X, h, comm, ms)
    total = comm.allreduce(float(np.abs(h).sum()))
    broken = np.where(ms % 6 == 0, np.abs(c.imag), np.abs(c))
    return float(broken.max() / total) if total > 0 else 0.0


#: Edge wrinkles (:func:`edge_wrinkles`) count as a departure from the bare branch above
#: max(WRINKLE_GROWTH x those of the last bare point, WRINKLE_TOL).  On small sheets the
#: lattice's own six-fold edge keeps them at 0.35-0.8 on the bare branch, and the test is inert.
WRINKLE_TOL = 0.1
WRINKLE_GROWTH = 3.0


def edge_wrinkles(X: np.ndarray, h: np.ndarray, comm, m_max: int = 200) -> float:
    """The largest ``|sum h exp(-i m theta)|`` over m = 7..m_max at the edge (r > 0.8 r_max), over
    ``sum |h|`` there (collective): wrinkles the symmetry allows (m a multiple of 6, the cosine)
    show here and not in :func:`asymmetry` (0.68 at m = 42 for such a state at W = 100a, against
    <= 0.014 on the bare branch)."""
    from mpi4py import MPI

    r = np.hypot(X[:, 0], X[:, 1])
    r_max = comm.allreduce(float(r.max(initial=0.0)), op=MPI.MAX)
    edge = r > 0.8 * r_max
    ms = np.arange(7, m_max + 1)
    c = _fourier(X[edge], h[edge], comm, ms)
    total = comm.allreduce(float(np.abs(h[edge]).sum()))
    return float(np.abs(c).max() / total) if total > 0 else 0.0


def _mumps() -> bool:
    return bool(PETSc.Sys.hasExternalPackage("mumps"))


def _configure(eps, SLEPc, sigma: float | None):
    """Shift and invert about ``sigma`` with a MUMPS Cholesky factor (None: smallest real on H)."""
    opts = PETSc.Options()
    if sigma is None:
        eps.setWhichEigenpairs(SLEPc.EPS.Which.SMALLEST_REAL)
        return
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    eps.setTarget(sigma)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_REAL)
    ksp = st.getKSP()
    ksp.setType(PETSc.KSP.Type.PREONLY)
    pc = ksp.getPC()
    pc.setType(PETSc.PC.Type.CHOLESKY)
    pc.setFactorSolverType("mumps")
    # The factor's inertia needs MUMPS's null-pivot detection (24) and, in parallel, no
    # ScaLAPACK root (13): both set unless given.
    for icntl in ("24", "13"):
        name = f"stability_st_mat_mumps_icntl_{icntl}"
        if not opts.hasName(name):
            opts.setValue(name, 1)


def _inertia(eps) -> int | None:
    """The number of eigenvalues below the shift, from the factor of ``H - sigma I`` (or None)."""
    try:
        st = eps.getST()
        if st.getType() != "sinvert":
            return None
        nneg, _, _ = st.getKSP().getPC().getFactorMatrix().getInertia()
        return int(nneg)
    except PETSc.Error:
        return None


def analyse(problem, q: PETSc.Vec, k: int = 6, tol: float = 1e-9, max_it: int = 100_000,
            hessian=None) -> Stability:
    """The ``k`` lowest non-rigid eigenpairs of the Hessian at ``q`` and the rigid modes (collective)."""
    SLEPc = slepc()
    from ..energy.hessian import Hessian

    t0 = time.perf_counter()
    ds = problem.ds
    comm = ds.mpi
    H = hessian if hessian is not None else Hessian(problem)
    A = H.assemble(q)
    norm = A.norm(PETSc.NormType.INFINITY)
    free = free_coordinates(problem, q)
    is_free = PETSc.IS().createGeneral(free, comm=ds.comm)
    Af = A.createSubMatrix(is_free, is_free)
    n_free = Af.getSize()[0]
    n_held = 3 * ds.n_global - n_free
    rigid = rigid_modes(H, q, is_free)
    k = int(min(k, max(n_free - len(rigid) - 1, 1)))
    sigma = -SHIFT * norm if _mumps() else None
    for attempt in range(8):
        eps = SLEPc.EPS().create(comm=ds.comm)
        eps.setOperators(Af)
        eps.setProblemType(SLEPc.EPS.ProblemType.HEP)
        eps.setDimensions(nev=k)
        eps.setTolerances(tol=tol, max_it=max_it)
        if rigid:
            eps.setDeflationSpace(rigid)
        eps.setOptionsPrefix("stability_")
        _configure(eps, SLEPc, sigma)
        eps.setFromOptions()
        eps.solve()
        nconv = eps.getConverged()
        vals, vecs = [], []
        vr = Af.createVecRight()
        for i in range(min(nconv, k)):
            lam = eps.getEigenpair(i, vr)
            vals.append(float(lam.real))
            vecs.append(vr.copy())
        its = eps.getIterationNumber()
        method = f"{eps.getType()}/{eps.getST().getType()}"
        below = _inertia(eps)
        target = eps.getTarget() if eps.getST().getType() == "sinvert" else None
        eps.destroy()
        # Every eigenvalue below the target found: the ones nearest it are the lowest.
        if below is None or below <= sum(v < target for v in vals) or sigma is None:
            break
        sigma = min(10.0 * sigma, 2.0 * min(vals, default=sigma))
        log.info("stability: %d eigenvalues below the target %.3g, %d found: target moved to %.3g",
                 below, target, sum(v < target for v in vals), sigma)
    if nconv < k:
        log.warning("stability: %d of %d eigenpairs converged (raise -stability_eps_max_it)", nconv, k)
    # The rigid modes, with their Rayleigh quotients.
    w = Af.createVecRight()
    rigid_vals = []
    for r in rigid:
        Af.mult(r, w)
        rigid_vals.append(float(r.dot(w)))

    def full(v_free):  # back to (n_owned, 3) with zeros on the held coordinates
        x = q.duplicate()
        x.set(0.0)
        sub = x.getSubVector(is_free)
        v_free.copy(sub)
        x.restoreSubVector(is_free, sub)
        return x.getArray(readonly=True).reshape(-1, 3).copy()

    order = np.argsort(vals) if vals else np.array([], dtype=int)
    modes = [full(r) for r in rigid] + [full(vecs[i]) for i in order]
    eig = np.array(rigid_vals + [vals[i] for i in order])
    is_rigid = np.array([True] * len(rigid) + [False] * len(order))
    # A rigid rotation keeps every |x| (no h): its m is meaningless and reported as -1.
    m = np.array([-1 if rg else azimuthal_number(ds.X_owned, md[:, 2], comm)
                  for md, rg in zip(modes, is_rigid)], dtype=int)
    tau = NEGATIVE_TOL * norm
    lowest = float(eig[~is_rigid].min()) if (~is_rigid).any() else math.nan
    # Nothing converged: no verdict (never a minimum by default).
    verdict = "saddle" if lowest < -tau else ("minimum" if math.isfinite(lowest) else "unknown")
    for v in [is_free, Af, w, vr] + vecs:
        v.destroy()
    return Stability(eigenvalues=eig, modes=modes, rigid=is_rigid, m=m, verdict=verdict, lowest=lowest,
                     tolerance=float(tau), n_free=int(n_free), n_held=int(n_held), iterations=int(its),
                     n_converged=int(nconv), method=method, shift=math.nan if target is None else float(target),
                     below_shift=-1 if below is None else below, attempts=attempt + 1,
                     wall=time.perf_counter() - t0)


def to_group(st: Stability, ds) -> dict:
    """``/stability`` as a mapping for the group writer, the modes gathered in global vertex order (rank 0)."""
    modes = [ds.mpi.gather(md, root=0) for md in st.modes]
    if ds.mpi.rank != 0:
        return {}
    return {"eigenvalues": st.eigenvalues, "modes": np.array([np.concatenate(p) for p in modes]),
            "rigid": st.rigid.astype(np.int8), "m": st.m, "verdict": st.verdict, "lowest": st.lowest,
            "tolerance": st.tolerance, "n_free": st.n_free, "n_held": st.n_held,
            "iterations": st.iterations, "n_converged": st.n_converged, "method": st.method,
            "shift": st.shift, "below_shift": st.below_shift, "wall_time": st.wall}


def load_state(path: str, comm):
    """The scene, problem and state ``q`` stored in a result file (collective)."""
    import h5py

    from ..app import build_sheet
    from ..discretize.dmesh import DistributedSheet
    from ..io.output import check_schema, read_state
    from ..model.scene import parse_scene
    from ..solve.problem import Problem

    def scene_text():
        try:
            with h5py.File(path, "r") as f:
                check_schema(f, path)
                return f.attrs["scene"]
        except OSError as exc:
            raise PetsheetError(f"{path!r}: cannot read HDF5: {exc}") from None

    from ..errors import root_call

    scene = parse_scene(root_call(comm.tompi4py(), scene_text), origin=path)
    sheet = build_sheet(scene)
    q_file = read_state(path, sheet.X, scene.R, scene.a)
    ds = DistributedSheet(sheet, comm)
    del sheet
    problem = Problem(scene, ds)
    return scene, problem, problem.initial_state(q_file)


def top_views(st: Stability, modes: np.ndarray, X: np.ndarray, outdir: str, count: int = 4) -> list:
    """PNG top views of the radial component of the lowest non-rigid modes (rank 0, whole sheet)."""
    from .plots import _plt, _save

    plt = _plt()
    os.makedirs(outdir, exist_ok=True)
    paths = []
    idx = [i for i in range(len(st.eigenvalues)) if not st.rigid[i]][:count]
    for n, i in enumerate(idx):
        dh = modes[i][:, 2]
        fig, ax = plt.subplots(figsize=(4.2, 4.0), dpi=120)
        lim = np.abs(dh).max() or 1.0
        sc = ax.scatter(X[:, 0], X[:, 1], c=dh, s=2, cmap="RdBu_r", vmin=-lim, vmax=lim)
        ax.set_aspect("equal")
        ax.set_title(f"mode {n + 1}: λ = {st.eigenvalues[i]:.3g}, m = {st.m[i]}", fontsize=9)
        fig.colorbar(sc, ax=ax, label="δh")
        paths.append(_save(fig, os.path.join(outdir, f"stability_mode{n + 1}.png")))
    return paths


def check(problem, q: PETSc.Vec, path: str | None, k: int = 6, plots: str | None = None) -> Stability:
    """Analyse the state ``q``, store ``/stability`` in ``path`` (when given), draw and log the verdict."""
    from ..errors import root_call
    from ..io.groups import store_group

    st = analyse(problem, q, k=k)
    ds = problem.ds
    group = to_group(st, ds)  # the modes in global vertex order, on rank 0
    X = ds.mpi.gather(ds.X_owned, root=0) if plots else None

    def on_root():
        why = store_group(path, "stability", group) if path else None
        figs = top_views(st, group["modes"], np.concatenate(X), plots) if plots else []
        return why, figs

    why, figs = root_call(ds.mpi, on_root)
    nonrigid = [(lam, m) for lam, m, rg in zip(st.eigenvalues, st.m, st.rigid) if not rg]
    log.info("stability: %d rigid modes (Rayleigh quotients %s); lowest non-rigid eigenvalues %s",
             int(st.rigid.sum()), ", ".join(f"{v:.2e}" for v in st.eigenvalues[st.rigid]),
             ", ".join(f"{lam:.4g} (m = {m})" for lam, m in nonrigid))
    log.info("stability: %s, %d iterations, %.2f s%s", st.method, st.iterations, st.wall,
             "" if st.below_shift < 0 else f"; {st.below_shift} eigenvalue(s) below the target {st.shift:.3g}")
    for p in figs:
        log.info("wrote %s", p)
    if why:
        log.warning("/stability was not stored in %s: %s", path, why)
    log.info("verdict: %s (lowest non-rigid eigenvalue %.4g, tolerance %.2g; %d free coordinates, %d held "
             "at a bound)", st.verdict, st.lowest, st.tolerance, st.n_free, st.n_held)
    return st


def run(path: str, k: int, comm, plots: str | None = None) -> Stability:
    """``petsheet stability OUT.h5``: analyse, store ``/stability``, draw, give the verdict."""
    scene, problem, q = load_state(path, comm)
    return check(problem, q, path, k, plots)


def summary_line(path: str) -> str | None:
    """One line on the ``/stability`` a result file holds, None when it holds none (rank 0)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if "stability" not in f:
                return None
            a = f["stability"].attrs
            return (f"stability: {a['verdict']} (lowest non-rigid eigenvalue {float(a['lowest']):.4g}, "
                    f"tolerance {float(a['tolerance']):.2g})")
    except (OSError, KeyError):
        return None


# --------------------------------------------------------------------------- escape
#: The escape push's first radial amplitude, in units of a (halved until the energy falls).
ESCAPE_AMPLITUDE = 0.1


def negative_mode(problem, q: PETSc.Vec, path: str | None, k: int = 2):
    """The lowest non-rigid mode of a negative eigenvalue, owned rows (n_owned, 3), and its eigenvalue.

    From ``/stability`` of ``path`` when it holds one (computed at this very state: a
    restart continues exactly), computed otherwise.  ``(None, lowest)`` at a minimum.
    """
    import h5py

    ds = problem.ds
    stored = None
    if path:
        try:
            with h5py.File(path, "r") as f:
                if "stability" in f and "modes" in f["stability"]:
                    g = f["stability"]
                    lam, rigid = g["eigenvalues"][...], g["rigid"][...].astype(bool)
                    tau = float(g.attrs["tolerance"])
                    neg = [i for i in np.argsort(lam) if not rigid[i] and lam[i] < -tau]
                    stored = (g["modes"][neg[0], ds.lo:ds.hi, :], float(lam[neg[0]])) if neg else \
                        (None, float(g.attrs["lowest"]))
        except (OSError, KeyError) as exc:
            raise PetsheetError(f"--escape: cannot read /stability of {path!r}: {exc}") from None
    if stored is not None:
        log.info("escape: the mode from /stability of %s", path)
        return stored
    st = analyse(problem, q, k=k)
    if st.verdict != "saddle":
        return None, st.lowest
    i = int(np.flatnonzero(~st.rigid)[0])
    return st.modes[i], float(st.eigenvalues[i])


def escape(problem, q: PETSc.Vec, path: str | None, k: int = 2) -> bool:
    """Push ``q`` (in place) along the lowest negative non-rigid mode; False at a minimum (collective)."""
    mode, lam = negative_mode(problem, q, path, k)
    if mode is None:
        log.warning("escape: the state is a minimum (lowest non-rigid eigenvalue %.4g): solving from it as it is",
                    lam)
        return False
    v = q.duplicate()
    v.getArray()[:] = mode.ravel()
    peak = ds_max(problem.ds.mpi, np.abs(mode[:, 2]))
    alpha = ESCAPE_AMPLITUDE * problem.scene.a / max(peak, 1e-300)
    g = q.duplicate()
    e0 = problem.evaluate(q, g)
    trial = q.duplicate()
    bounds = problem.bounds()

    def pushed(step):  # q + step v, inside the stamp's gap
        q.copy(trial)
        trial.axpy(step, v)
        if bounds:
            trial.pointwiseMax(trial, bounds[0])
            trial.pointwiseMin(trial, bounds[1])
        return trial

    for _ in range(40):
        best = None
        for sign in (1.0, -1.0):  # the mode's sign is arbitrary: the side that falls further
            e = problem.evaluate(pushed(sign * alpha), g)
            if e < e0 and (best is None or e < best[0]):
                best = (e, sign)
        if best is not None:
            pushed(best[1] * alpha).copy(q)
            log.info("escape: pushed along the mode of eigenvalue %.4g by %.3g (peak radial %.3g a): "
                     "energy %.10g -> %.10g", lam, alpha, alpha * peak / problem.scene.a, e0, best[0])
            break
        alpha *= 0.5
    else:
        log.warning("escape: no push along the mode lowers the energy (eigenvalue %.4g): solving as it is", lam)
        return False
    for w in [v, g, trial] + list(bounds or ()):
        w.destroy()
    return True


def ds_max(comm, a: np.ndarray) -> float:
    from mpi4py import MPI

    return float(comm.allreduce(float(a.max()) if len(a) else 0.0, op=MPI.MAX))


# --------------------------------------------------------------------------- threshold
THRESHOLD_COLUMNS = ["index", "value", "epsilon_over_chi", "delta_over_t", "lowest", "m", "status", "iterations",
                     "asymmetry", "edge_wrinkles", "bare", "file"]


def lowest_nonaxisymmetric(st: Stability):
    """The lowest non-rigid eigenvalue of a mode with m != 0, and its m (nan, -1 when none was found)."""
    idx = [i for i in np.argsort(st.eigenvalues) if not st.rigid[i] and st.m[i] != 0]
    return (float(st.eigenvalues[idx[0]]), int(st.m[idx[0]])) if idx else (math.nan, -1)


def threshold(scene_path: str, param: str, values=(), outdir: str = "threshold", overrides=(), comm=None,
              k: int = 4, rtol: float = 1e-3, max_refine: int = 16, force: bool = False) -> dict:
    """Where the bare state's lowest non-axisymmetric eigenvalue crosses zero along ``param`` (collective).

    Parameters
    ----------
    scene_path : str
        The scene; its ``sheet.perturbation`` is set to 0 (the bare state).
    param : str
        The scene key to follow (``epsilon``, ``delta``, or any, dotted or not).
    values : sequence of float
        The scan, from the stable side towards the unstable one; by default the
        scene's value times 2^-j, j = 0..11 (2^j for ``delta``: a wider gap frees the
        sheet, a narrower one holds it on the shells).
    outdir : str
        One result file per point (with its ``/stability``) and ``threshold.csv``.
    k : int
        Non-rigid eigenpairs per point.
    rtol : float
        The bracket's relative width at which the refinement stops.

    Returns
    -------
    dict
        ``value`` (the crossing, linear in ln p between the last bracket), ``bracket``,
        ``m``, ``epsilon_over_chi``, ``delta_over_t``, ``points`` (every row).
    """
    from ..app import solve_scene
    from ..errors import root_call
    from ..model.scene import load_scene
    from ..sweep import _make_outdir, param_key, point_path

    comm = comm if comm is not None else PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    key = param_key(param)
    name = key.split(".")[-1]
    over = list(overrides) + ["sheet.perturbation=0"]
    base = load_scene(scene_path, over)
    if not values:
        p0 = base.groups().get(name)
        if p0 is None or not p0 > 0:
            raise PetsheetError(f"--threshold: the scene has no positive {name!r}: give --values")
        step = 2.0 if name == "delta" else 0.5
        values = [p0 * step**j for j in range(12)]
    values = [float(v) for v in values]
    if any(not v > 0 for v in values):
        raise PetsheetError("--threshold: the values must be positive (the refinement is in ln p)")
    root_call(mpi, _make_outdir, outdir)
    rows = []
    stable = None  # (row, path) of the last point on the stable bare branch

    def solve_bare(scene, path, restart):
        res, _, problem, q = solve_scene(scene, comm=comm, output=path, restart=restart, force=force)
        if res.status == "interrupted":
            raise KeyboardInterrupt
        ds = problem.ds
        h = q.getArray(readonly=True)[2::3]
        asym = math.nan if scene.mesh else asymmetry(ds.X_owned, h, ds.mpi)
        wr = math.nan if scene.mesh else edge_wrinkles(ds.X_owned, h, ds.mpi)
        return res, problem, q, asym, wr

    def point(v, restart):
        scene = load_scene(scene_path, over + [f"{key}={v!r}"])
        path = point_path(outdir, len(rows), key, v)
        log.info("threshold point %d: %s = %.6g%s", len(rows), key, v, f" (from {restart})" if restart else "")
        res, problem, q, asym, wr = solve_bare(scene, path, restart)
        ref = stable[0]["edge_wrinkles"] if stable else math.inf
        held = lambda asym, wr: asym <= BARE_TOL and wr <= max(WRINKLE_GROWTH * ref, WRINKLE_TOL)  # noqa: E731
        if restart and not held(asym, wr):
            # Past the threshold the bare state is a saddle, and the rounding of a state started
            # near it can grow into wrinkles; the flat sheet keeps the lattice's symmetry longer.
            log.info("threshold point %d left the bare state (asymmetry %.2g, edge wrinkles %.2g): solving "
                     "again from the flat sheet", len(rows), asym, wr)
            res, problem, q, asym, wr = solve_bare(scene, path, None)
        bare = scene.mesh is not None or held(asym, wr)
        if not bare:
            # Not even from the flat sheet: the bare state cannot be held here (it is unstable
            # within the symmetric states, to a wrinkle of m a multiple of 6): past the threshold.
            log.warning("threshold point %d: the bare state cannot be held at %s = %g (asymmetry %.2g, edge "
                        "wrinkles %.2g): counted as past the threshold", len(rows), key, v, asym, wr)
        if res.status != "converged":
            log.warning("threshold point %d did not converge (%s): its eigenvalues are not those of a "
                        "stationary state", len(rows), res.status)
        st = check(problem, q, path, k)
        lam, m = lowest_nonaxisymmetric(st)
        g = scene.groups()
        row = {"index": len(rows), "value": v, "lowest": lam, "m": m, "status": res.status,
               "iterations": res.iterations, "asymmetry": asym, "edge_wrinkles": wr, "bare": bare,
               "file": os.path.basename(path),
               "epsilon_over_chi": g["epsilon"] / g["chi"] if 0 < g["chi"] < math.inf else math.nan,
               "delta_over_t": g["delta"] / g["thickness"] if "delta" in g and g["thickness"] > 0 else math.nan}
        rows.append(row)
        root_call(mpi, _write_rows, rows, outdir)
        log.info("threshold point %d: %s = %.6g, lowest non-axisymmetric eigenvalue %.4g (m = %d)",
                 row["index"], key, v, lam, m)
        return row, path

    unstable = None
    for v in values:
        row, path = point(v, stable[1] if stable else None)
        if math.isnan(row["lowest"]) and row["bare"]:
            raise PetsheetError(f"--threshold: no mode with m != 0 among the {k} lowest at {key} = {v:g} "
                                "(raise -k)")
        if row["bare"] and row["lowest"] >= 0:
            stable = (row, path)
            continue
        unstable = (row, path)
        break
    if stable is None:
        raise PetsheetError(f"--threshold: the bare state is unstable already at {key} = {values[0]:g}: "
                            "start the values on the stable side")
    if unstable is None:
        raise PetsheetError(f"--threshold: the bare state stays stable over {values[0]:g} .. {values[-1]:g}")

    def crossing(a, b):  # the zero of f, linear in ln p, between rows a (f >= 0) and b (f < 0)
        xa, xb = math.log(a["value"]), math.log(b["value"])
        if not b["bare"]:  # no bare-state eigenvalue at b: bisection
            return math.exp(0.5 * (xa + xb))
        fa, fb = a["lowest"] * a.get("_w", 1.0), b["lowest"] * b.get("_w", 1.0)
        return math.exp(xa + fa / (fa - fb) * (xb - xa))

    side = None
    for _ in range(max_refine):
        a, b = stable[0], unstable[0]
        if abs(math.log(a["value"] / b["value"])) < rtol:
            break
        v = crossing(a, b)
        row, path = point(v, stable[1])
        if row["bare"] and row["lowest"] >= 0:
            stable = (row, path)
            if side == "stable":  # Illinois: the end that stayed keeps half its weight
                unstable[0]["_w"] = 0.5 * unstable[0].get("_w", 1.0)
            side = "stable"
        else:
            unstable = (row, path)
            if side == "unstable":
                stable[0]["_w"] = 0.5 * stable[0].get("_w", 1.0)
            side = "unstable"
    for r in (stable[0], unstable[0]):
        r.pop("_w", None)
    a, b = stable[0], unstable[0]
    value = crossing(a, b)
    scene = load_scene(scene_path, over + [f"{key}={value!r}"])
    g = scene.groups()
    out = {"parameter": key, "value": value, "bracket": (a["value"], b["value"]), "m": b["m"], "m_stable": a["m"],
           "epsilon_over_chi": g["epsilon"] / g["chi"] if 0 < g["chi"] < math.inf else math.nan,
           "delta_over_t": g["delta"] / g["thickness"] if "delta" in g and g["thickness"] > 0 else math.nan,
           "points": rows}
    log.info("threshold: %s = %.6g (bracket %.6g .. %.6g, %d solves), epsilon/chi = %.4g (ITFT 2^-8 = %.4g), "
             "delta/t = %.4g, m = %d", key, value, a["value"], b["value"], len(rows), out["epsilon_over_chi"],
             2.0**-8, out["delta_over_t"], out["m"])
    return out


def _write_rows(rows, outdir):
    import csv

    path = os.path.join(outdir, "threshold.csv")
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=THRESHOLD_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, path)
