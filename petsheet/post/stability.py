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
:math:`\sigma = -10^{-4}\|H\|_\infty` below the spectrum's low end.  The eigenvalues
nearest :math:`\sigma` are the lowest ones exactly when none lies below :math:`\sigma`
unfound; Sylvester's law of inertia settles it: the factor's inertia counts the
eigenvalues below :math:`\sigma`, and while they are more than the eigensolver found
:math:`\sigma` is moved ten times further down and the solve repeated.  (Krylov--Schur
on :math:`H` itself, ``-stability_st_type shift -stability_eps_smallest_real``, needs
~20,000 restarts on these clustered spectra: docs/stability.md.)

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
import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from ..errors import PetsheetError
from ..log import get_logger

log = get_logger(__name__)

#: How far below zero a non-rigid eigenvalue must be, relative to ||H||_inf, for a saddle.
NEGATIVE_TOL = 1e-8
#: The shift-and-invert target, -SHIFT ||H||_inf: below the wrinkling eigenvalues (|lambda| ~ 1e-5 ||H||).
SHIFT = 1e-4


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


def azimuthal_number(X: np.ndarray, dh: np.ndarray, comm, m_max: int = 200) -> int:
    """The m >= 0 maximising |sum dh exp(-i m theta)| over the whole sheet (collective)."""
    th = np.arctan2(X[:, 1], X[:, 0])
    ms = np.arange(m_max + 1)
    c = np.exp(-1j * np.outer(ms, th)) @ dh if len(dh) else np.zeros(len(ms), dtype=complex)
    c = comm.allreduce(c)
    return int(ms[np.argmax(np.abs(c))])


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
        log.info("stability: %d eigenvalues below the target %.3g, %d found: target moved to %.3g",
                 below, target, sum(v < target for v in vals), 10 * sigma)
        sigma *= 10.0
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
    verdict = "saddle" if lowest < -tau else "minimum"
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
    import os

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


def run(path: str, k: int, comm, plots: str | None = None) -> Stability:
    """``petsheet stability OUT.h5``: analyse, store ``/stability``, draw, give the verdict."""
    from ..errors import root_call
    from ..io.groups import store_group

    scene, problem, q = load_state(path, comm)
    st = analyse(problem, q, k=k)
    ds = problem.ds
    group = to_group(st, ds)  # the modes in global vertex order, on rank 0
    X = ds.mpi.gather(ds.X_owned, root=0)

    def on_root():
        why = store_group(path, "stability", group)
        figs = top_views(st, group["modes"], np.concatenate(X), plots) if plots else []
        return why, figs

    why, figs = root_call(ds.mpi, on_root)
    nonrigid = [(lam, m) for lam, m, rg in zip(st.eigenvalues, st.m, st.rigid) if not rg]
    log.info("stability: %d rigid modes (Rayleigh quotients %s); lowest non-rigid eigenvalues %s",
             int(st.rigid.sum()), ", ".join(f"{v:.2e}" for v in st.eigenvalues[st.rigid]),
             ", ".join(f"{lam:.4g} (m = {m})" for lam, m in nonrigid))
    for p in figs:
        log.info("wrote %s", p)
    if why:
        log.warning("/stability was not stored in %s: %s", path, why)
    log.info("verdict: %s (lowest non-rigid eigenvalue %.4g, tolerance %.2g; %d free coordinates, %d held "
             "at a bound)", st.verdict, st.lowest, st.tolerance, st.n_free, st.n_held)
    return st
