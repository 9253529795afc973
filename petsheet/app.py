"""Run a scene end to end: sheet -> distributed mesh -> problem -> TAO -> HDF5.

This is the one place where the stages meet; each stage knows nothing of the
ones after it.
"""
from __future__ import annotations

import math
import time

from .discretize.dmesh import build_sheet, distribute_scene  # noqa: F401  (the run's set-up; kept importable here)
from .errors import PetsheetError
from .log import get_logger

log = get_logger(__name__)


def describe(scene) -> list:
    """Lines reporting both parameter forms and the ITFT predictions."""
    g = scene.groups()
    lines = [
        f"scene '{scene.name}': terms {', '.join(scene.terms)}; confinement {scene.confinement}",
        f"lattice: k = {g['k']:.6g}, kappa = {g['kappa']:.6g}, K = {g['K']:.6g}, R = {g['R']:.6g}, "
        f"W = {g['W']:.6g}, a = {g['a']:.6g}" + (f", delta = {g['delta']:.6g}" if "delta" in g else ""),
        f"moduli: Y = {g['Y']:.6g}, B = {g['B']:.6g}, K_sub = {g['K_sub']:.6g}, t = {g['thickness']:.6g}",
        f"groups: epsilon = {g['epsilon']:.6g}, chi = {g['chi']:.6g} (chi^-1 = {g['chi_inv']:.6g}), "
        f"epsilon/chi = {g['epsilon_over_chi']:.6g}, "
        f"W/R = {g['W_over_R']:.6g}, U_bare = {g['U_bare']:.6g}",
    ]
    t = scene.target
    if not t.flat:
        lines.append(f"target: {t.kind}" + (f", R_target = {t.R_target:.6g}" if t.kind == "sphere" else
                                            f", charge {t.charge:+d} ({t.n_sectors}-fold centre)"))
    if scene.quadric:
        lines.append(f"topography: quadric z = x^2/(2 R1) + y^2/(2 R2), R1 = {scene.R1:.6g}, R2 = {scene.R2:.6g} "
                     f"(G_sub = {scene.G_sub:.6g} at the apex; the groups' R = {scene.R:.6g}; "
                     f"focal distance min|R_i| = {min(abs(scene.R1), abs(scene.R2)):.6g})")
    if "chi_inv_stamp" in g:
        lines.append(f"stamp: chi^-1 = ((W^2/2R)/delta)^2 = {g['chi_inv_stamp']:.6g}, "
                     f"epsilon^-1 = ((W^2/2R)/t)^2 = {g['epsilon_inv_stamp']:.6g}")
    lam, L = scene.wavelength, scene.core_radius
    if not math.isnan(lam):
        lines.append(f"ITFT: lambda = 2 pi (B/K_eff)^(1/4) = {lam:.4g} a (lambda/a = {lam / scene.a:.3g}), "
                     f"L = 2^(4/3) (epsilon/chi)^(1/6) W = {L:.4g} (L/W = {L / scene.W:.3g})")
    elif not scene.itft_scales:
        lam = scene.wavelength_bed
        why = "a curved target (its mismatch is its own)" if not t.flat else "this topography (a sphere or R1 = R2 only)"
        lines.append(f"ITFT: does not apply to {why}" + (
            f"; the bed's wavelength 2 pi (B/K_sub)^(1/4) = {lam:.4g} a (lambda/a = {lam / scene.a:.3g})"
            if not math.isnan(lam) else ""))
    return lines


def resolution_warning(scene):
    """A warning when the lattice cannot resolve the predicted wavelength (lambda/a < 10)."""
    lam = scene.wavelength  # nan where ITFT has no wavelength: then the bed's own
    lam = scene.wavelength_bed if math.isnan(lam) else lam
    if not math.isnan(lam) and lam / scene.a < 10:
        return (f"warning: the lattice cannot resolve the predicted wavelength: lambda/a = "
                f"{lam / scene.a:.3g} < 10 (the paper asks for lambda/a >~ 10)")
    return None


def vertex_count(scene) -> int:
    """The scene's vertex count, without building the sheet."""
    from .model.sheet import count_lattice_vertices

    if scene.mesh:
        return scene.mesh_vertices
    n = count_lattice_vertices(scene.W, scene.a)
    # The disk is six-fold symmetric about its centre vertex: a disclination keeps n of six sectors.
    return n if scene.target.kind != "disclination" else 1 + (n - 1) // 6 * scene.target.n_sectors


# Peak resident memory per vertex, measured (docs/notes/performance.md, W = 300a on 2 ranks)
# less the 72 MiB each process holds before any data: blmvm 1612 B at
# history 10 and 992 B at history 5 (so 124 B per history pair), bqnls 145 B more,
# bncg 1015 B.  The set-up: each rank generates its own part of the lattice, 577 B per
# vertex in all (measured at W = 1,000a on 1 rank, docs/notes/scale.md); an imported mesh is
# held whole by rank 0 (520 B per vertex, measured with the whole lattice, W = 300a).
PROCESS_BYTES = 72 * 2**20
SETUP_BYTES, WHOLE_SHEET_BYTES = 577, 520
_LMVM_BASE, _LMVM_PER_HISTORY, _BQNLS_EXTRA, _CG_BYTES = 372, 124, 145, 1015
# petsheet's L-BFGS (TAO type python): m + 1 slots of s and y, 3 doubles per vertex each
# (48 B per slot), on top of the sheet, TAO's and the line search's vectors: 1,084 B per
# vertex measured at history 10 (W = 300a, 2 ranks, 100 iterations), so 556 B besides the pairs.
_LBFGS_BASE, _LBFGS_PER_SLOT = 556, 48


def solver_bytes_per_vertex(ttype: str, history: int, n_vertices: int) -> float:
    """Estimated peak bytes per vertex of a solve with the TAO type ``ttype``.

    Nelder-Mead keeps a simplex of 3N + 1 points of 3N coordinates: quadratic in N.
    """
    from .solve.minimizer import QUASI_NEWTON

    if ttype == "python":
        return _LBFGS_BASE + _LBFGS_PER_SLOT * (history + 1)
    if ttype in QUASI_NEWTON:
        extra = 0 if ttype in ("lmvm", "blmvm") else _BQNLS_EXTRA
        return _LMVM_BASE + _LMVM_PER_HISTORY * history + extra
    if ttype == "nm":
        return _CG_BYTES + 8.0 * (3 * n_vertices + 1) * 3
    return _CG_BYTES


# A Newton stage's peak bytes per vertex, summed over ranks (measured: docs/notes/newton.md):
# MUMPS's Cholesky factor of the shifted Hessian, with the Hessian and its shifted copy
# (peak resident: W = 100a hybrid 32.5 kB, W = 300a Newton 31.7 kB per vertex on 2 ranks);
# block-Jacobi ICC(0): H, P and the factor (1.39 + 1.39 + 0.71 kB) plus the vectors.
_NEWTON_FACTOR_BYTES, _NEWTON_ICC_BYTES = 33_000, 4_500


def newton_bytes_per_vertex(settings) -> float:
    """Peak bytes per vertex of the Newton stage that ``settings`` will run (0 if none)."""
    from petsc4py import PETSc

    from .solve.minimizer import HYBRID, NEWTON_OPTIONS, NEWTON_TYPES, chosen_tao_type, stage_prefixes
    from .solve.options import spellings

    if settings.type != HYBRID and chosen_tao_type(settings) not in NEWTON_TYPES:
        return 0.0
    key = "tao_bnk_pc_type"
    opts = {k.lstrip("-"): v for k, v in settings.options.items()}
    current = PETSc.Options().getAll()  # the Newton stage's most specific spelling, then the table's
    given = [name for name in spellings(key, stage_prefixes(settings)[-1]) if name in current]
    pc = str(current[given[0]]) if given else str(opts.get(key, NEWTON_OPTIONS.get(key, "")))
    return _NEWTON_FACTOR_BYTES if pc in ("cholesky", "lu") else _NEWTON_ICC_BYTES


def memory_estimate(scene, ttype: str, nprocs: int, eigen: bool = False) -> float:
    """Estimated peak bytes (summed over ``nprocs`` ranks) of solving ``scene`` with ``ttype``
    (and the Newton stage of a hybrid, whose factor is the largest object of a run).

    With ``eigen`` the eigen-solve's MUMPS factor of the shifted Hessian counts too
    (``--check-stability``, ``--escape``, ``petsheet stability``): the same factor as a
    Newton stage's, so the same measured bytes per vertex.
    """
    from .solve.minimizer import lmvm_history

    n = vertex_count(scene)
    setup = SETUP_BYTES + (WHOLE_SHEET_BYTES if scene.mesh else 0)
    per_vertex = max(solver_bytes_per_vertex(ttype, lmvm_history(scene.solver, ttype), n), setup,
                     newton_bytes_per_vertex(scene.solver), _NEWTON_FACTOR_BYTES if eigen else 0)
    return nprocs * PROCESS_BYTES + n * per_vertex


def available_memory():
    """Bytes of memory available to new allocations (Linux ``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def memory_line(scene, ttype: str, nprocs: int) -> str:
    """One line: the estimated memory of the run and what the machine has available."""
    need, have = memory_estimate(scene, ttype, nprocs), available_memory()
    avail = f"{have / 2**30:.3g} GiB available" if have is not None else "available memory unknown"
    return f"memory: about {need / 2**30:.3g} GiB for {ttype} on {nprocs} rank(s) ({avail})"


def check_memory(scene, ttype: str, nprocs: int, force: bool = False, eigen: bool = False):
    """Refuse (PetsheetError) a run whose estimated memory exceeds the available memory.

    Parameters
    ----------
    scene : Scene
    ttype : str
        The TAO type that will run.
    nprocs : int
    force : bool
        Run anyway (``--force``), with a warning.
    eigen : bool
        An eigen-solve follows (or precedes) the solve: its factor counts.
    """
    need, have = memory_estimate(scene, ttype, nprocs, eigen), available_memory()
    if have is None or need <= have:
        return
    msg = (f"the run needs about {need / 2**30:.3g} GiB ({vertex_count(scene)} vertices, {ttype}, "
           f"{nprocs} rank(s)) but {have / 2**30:.3g} GiB are available")
    if not force:
        raise PetsheetError(msg + " (a smaller sheet, another solver, or --force to try anyway)")
    log.warning("%s: --force given, trying anyway", msg)


def solve_scene(scene, comm=None, output=None, restart=None, backend=None, write=True, force=False,
                escape=False):
    """:func:`run_scene` with the older return value ``(result, totals, problem, q)``.

    ``result`` is the minimizer's record (:class:`petsheet.solve.minimizer.Result`),
    ``totals`` the ``/energy`` attributes written (None unless ``write``).  New code
    takes :func:`run_scene`'s typed :class:`~petsheet.results.Result`.
    """
    res = run_scene(scene, comm=comm, output=output, restart=restart, backend=backend, write=write,
                    force=force, escape=escape)
    st = res._state
    return st.solver_result, st.totals, st.problem, st.q


class SolvedState:
    """The state a solve reached, behind :class:`petsheet.results.Result`'s ``save`` and
    ``positions``: the scene, the problem (its distributed sheet), the solver
    coordinates ``q`` and the minimizer's record.

    Parameters
    ----------
    scene : Scene
    problem : Problem
    q : PETSc.Vec
    solver_result : petsheet.solve.minimizer.Result
    attrs : dict
        The solver's root attributes of the result file (``Minimizer.result_attrs``).
    totals : dict or None
        The ``/energy`` attributes, once written.
    """

    def __init__(self, scene, problem, q, solver_result, attrs, totals=None):
        self.scene, self.problem, self.q = scene, problem, q
        self.solver_result, self.attrs, self.totals = solver_result, dict(attrs), totals
        self.path = None

    def write(self, path, xdmf):
        """Write the state's result file at ``path`` (collective); returns the ``/energy`` totals."""
        from .io.output import write_result
        from .solve.observables import observe

        obs = observe(self.problem, self.q)
        # The name written: ``path``, or the working directory's file when its directory vanished.
        self.path = write_result(path, self.scene, self.problem, self.q, self.solver_result, obs,
                                 dict(self.attrs), xdmf=xdmf)
        self.totals = obs.totals
        return self.totals

    def save(self, path, result, xdmf=False):
        """:meth:`petsheet.results.Result.save`: checked first, then written."""
        from .io.output import check_writable

        check_writable(path, self.problem.ds.mpi, protect=(self.scene.file, self.scene.mesh), xdmf=xdmf)
        self.write(path, xdmf)
        log.info("wrote %s", self.path)

    def positions(self, root=0):
        """:meth:`petsheet.results.Result.positions`: the whole array on ``root``, or the owned
        rows in file order (``root`` None)."""
        ds = self.problem.ds
        owned = self.problem.positions(self.q)
        return ds.to_file_block(owned) if root is None else ds.gather_rows(owned, root)

    def release(self):
        """Drop the vectors and the sheet."""
        self.q.destroy()
        self.problem = self.q = None


def energies_of(totals):
    """:class:`~petsheet.results.Energies` of a totals mapping (``/energy``)."""
    from .results import Energies

    return Energies.from_totals(totals)


def run_scene(scene, comm=None, output=None, restart=None, backend=None, write=True, force=False,
              escape=False):
    """Minimise a scene and (with ``write``) write its result: the one solve path.

    The command line (``petsheet run``), the Python API (:func:`petsheet.solve`), the
    sweeps and the threshold searches all solve through here.  Everything that can be
    checked is checked before the sheet is built: the TAO type, the output path (a
    file is created there) and the memory the run needs (refused above the
    available memory unless ``force``).  With ``escape`` the restart state is pushed
    along its lowest negative Hessian mode first (``run --escape``).

    Parameters
    ----------
    scene : Scene
    comm : PETSc.Comm, optional
        The ranks that solve together (default ``PETSc.COMM_WORLD``).
    output : str, optional
        The result file (default ``scene.output``); checkpoints go there too.
    restart : str, optional
        An earlier result whose state the solve starts from (default ``scene.restart``).
    backend : {"c", "numpy"}, optional
        The energy kernel (default the scene's).
    write : bool
        Write the result file (and checkpoints); without, nothing is written.
    force : bool
        Run above the estimated available memory.
    escape : bool
        Push the restart state off its saddle first.

    Returns
    -------
    petsheet.results.Result
        Its ``save`` and ``positions`` reach the solved state.
    """
    from petsc4py import PETSc

    import numpy as np

    from .errors import root_call
    from .results import Confinement, Result as Outcome, Status
    from .solve.handlers import Handler
    from .solve.minimizer import Minimizer, Result, resolve_tao_type
    from .solve.observables import observe
    from .io.output import check_writable, write_result
    from .io.reader import read_state
    from .solve.problem import Problem
    from .profiling import stage

    comm = comm if comm is not None else PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    output = scene.output if output is None else output
    ttype, _ = resolve_tao_type(scene.solver, scene.confinement == Confinement.STAMP)
    if escape and not (restart or scene.restart):
        raise PetsheetError("--escape pushes a saddle off: give it with --restart SADDLE.h5")
    if write:
        check_writable(output, mpi, protect=(scene.file, scene.mesh), xdmf=scene.xdmf)
    root_call(mpi, check_memory, scene, ttype, mpi.size, force)
    for line in describe(scene):
        log.info("%s", line)
    warn = resolution_warning(scene)
    if warn:
        log.warning("%s", warn)
    t0 = time.perf_counter()
    with stage("petsheet: set-up"):
        ds = distribute_scene(scene, comm)
        restart = restart or scene.restart
        q_restart = (ds.from_file_block(read_state(restart, ds.to_file_block(ds.X_owned), scene.R, scene.a,
                                                   lo=ds.lo, n=ds.n_global, comm=mpi, target=scene.target,
                                                   R1=scene.R1, R2=scene.R2))
                     if restart else None)
        counts = mpi.allreduce(np.array([len(ds.bonds), len(ds.hinges)]))
        log.info("sheet: %d vertices, %d triangles, %d bonds, %d hinges on %d ranks (balance %.4f); "
                 "set-up %.2f s", ds.n_global, ds.n_triangles, counts[0], counts[1], mpi.size, ds.balance(),
                 time.perf_counter() - t0)
        _release_heap()
        problem = Problem(scene, ds, backend=backend)
        log.info("kernel: %s", "c (compiled)" if problem.kernel == "c" else "numpy (the reference, ~19x slower)")
        q = problem.initial_state(q_restart)
        if escape:
            from .solve.escape import escape as push_off

            push_off(problem, q, restart)

    def checkpoint(x, iteration):
        partial = Result(status=Status.RUNNING, reason="CHECKPOINT", iterations=iteration,
                         n_evals=problem.n_evals, wall=time.perf_counter() - t_solve, energy=math.nan,
                         gnorm=math.nan, history=np.array(minimizer.history).reshape(-1, 4))
        where = write_result(output, scene, problem, x, partial, observe(problem, x), minimizer.result_attrs(),
                             xdmf=False)
        log.info("checkpoint at iteration %d written to %s", iteration, where)

    try:
        handlers = [Handler(checkpoint, scene.checkpoint_every, 60.0 * scene.checkpoint_minutes, "checkpoint")] \
            if write and (scene.checkpoint_every or scene.checkpoint_minutes) else []
        minimizer = Minimizer(problem, scene.solver, handlers=handlers)
    except PETSc.Error as exc:
        from .solve.minimizer import petsc_message

        raise PetsheetError(f"bad solver settings or PETSc options: {petsc_message(exc)}") from None
    t_solve = time.perf_counter()
    with stage("petsheet: solve"):
        result = minimizer.solve(q)
    minimizer.destroy()  # TAO's work vectors go before the output buffers come
    state = SolvedState(scene, problem, q, result, minimizer.result_attrs(result))
    if write:
        with stage("petsheet: output"):
            totals = state.write(output, scene.xdmf)
        log.info("energies: " + ", ".join(f"{k} = {v:.10g}" for k, v in totals.items() if np.ndim(v) == 0))
        log.info("wrote %s", state.path)
    else:
        parts = problem.energy_parts(q)
        totals = {**parts, "total": float(sum(parts.values()))}
    return Outcome(status=result.status, reason=result.reason, iterations=result.iterations,
                   evaluations=result.n_evals, wall_time=result.wall, energies=energies_of(totals),
                   paper_gradient_sum=result.paper_gsum, gnorm=result.gnorm, tao_type=minimizer.ttype,
                   path=state.path if write else None, scene=scene, history=result.history,
                   n_hessians=result.n_hessians, n_krylov=result.n_krylov, _state=state)


def _release_heap():
    """Hand the freed set-up temporaries (the global sheet) back to the system.

    glibc keeps freed heap memory for reuse; trimming it lowers the resident
    memory that TAO's vectors come on top of.  Elsewhere this does nothing.
    """
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
