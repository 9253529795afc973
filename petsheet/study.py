r"""The study driver: series of solves along one scene parameter, resumable, and the threshold search on it.

A study is a sequence of *points*, each one solve of the scene with one parameter
set (``key = value``) into one result file ``OUTDIR/NNN_<param>_<value>.h5``.  The
driver (:class:`Study`) owns what happens at a point:

* **Resume.**  Before a point is solved its file is examined (:func:`examine`): none,
  it is solved (from ``restart``: the continuation's previous point, when given); a
  finished one (``converged``/``stopped``) solved for this very scene is skipped and
  logged as done; an interrupted or checkpointed one of this scene resumes from itself.
* **Refusal.**  A file that is unreadable, not a petsheet result, finished but
  incomplete, or solved for another scene (any setting but where it is written and how
  often it reports: :func:`scene_difference`) is refused with one line saying what to
  do, and never overwritten.
* **Outcome.**  Every point gives a :class:`PointOutcome` (typed: its state before,
  the solve's status and iterations, the restart used).

``petsheet sweep`` (:mod:`petsheet.sweep`) runs a list of points on it;
``runs/campaign`` examines its points with :func:`examine` too.

**Threshold** (``petsheet threshold SCENE --param epsilon``, :func:`threshold`): the bare
state (``perturbation = 0``: the solver keeps the lattice's symmetry) is followed along
the parameter by continuation, and :math:`f(p)`, the lowest non-rigid eigenvalue of a
mode with :math:`m \ne 0`, is bracketed where it changes sign and refined by regula
falsi (Illinois) in :math:`\ln p`.  Every point is one result file (with its
``/stability``) and a row of ``threshold.csv``; rerun, the search reads its finished
points back (the state and ``/stability``) instead of solving them again, so it takes
the same steps and leaves their files as they were.
"""
from __future__ import annotations

import enum
import math
import os
from dataclasses import dataclass, field

from .azimuth import BARE_TOL, WRINKLE_GROWTH, WRINKLE_TOL, asymmetry, edge_wrinkles
from .errors import Interrupted, PetsheetError, root_call
from .log import get_logger
from .results import Status

log = get_logger(__name__)


def _status(text: str):
    """A file's ``status`` attribute as a :class:`~petsheet.results.Status` (None if it is none of them)."""
    try:
        return Status(text)
    except ValueError:
        return None


class PointState(enum.Enum):
    """What a point's file holds before the point is taken up."""

    NEW = "new"  # no file: solve the point
    RESUMABLE = "resumable"  # an interrupted or checkpointed solve of this scene: resume from it
    DONE = "done"  # a finished solve of this scene: kept as it is


@dataclass
class PointOutcome:
    """One point of a study, after the driver took it up."""

    index: int
    value: float
    path: str
    state: PointState  # before: NEW, RESUMABLE or DONE (skipped)
    status: Status  # the file's status after
    iterations: int
    restart: str | None = None  # the file the solve started from (None: the scene's own start)

    @property
    def skipped(self) -> bool:
        """True when the point was finished already and nothing was solved."""
        return self.state is PointState.DONE


def param_key(name: str) -> str:
    """``kappa`` -> ``physics.kappa``; dotted names pass through."""
    if "." in name:
        return name
    from .model.scene import SCHEMA

    for sec, keys in SCHEMA.items():
        if sec and name in keys:
            return f"{sec}.{name}"
    raise PetsheetError(f"sweep: unknown parameter {name!r}")


def point_path(outdir, i, key, value):
    """The result file of point ``i`` (``OUTDIR/NNN_<param>_<value>.h5``)."""
    return os.path.join(outdir, f"{i:03d}_{key.split('.')[-1]}_{value:.6g}.h5")


# The quasi-Newton types "auto" has resolved to without the paper's rule (BQNLS everywhere
# before petsheet's L-BFGS became the default without bounds).
AUTO_QUASI_NEWTON = {"bqnls", "lbfgs"}
# The LMVM history a file recorded for the default before the default became 0 (each family's
# measured history): the same request as 0 now.
DEFAULT_HISTORY_BEFORE = 10
# Scene keys that do not change what a point solves (where it is written, how often it reports).
_IRRELEVANT = {("sheet", "restart"), ("solver", "monitor_every"), ("solver", "monitor_seconds"),
               ("output", "path"), ("output", "xdmf"), ("output", "checkpoint_every"),
               ("output", "checkpoint_minutes")}


def scene_difference(recorded: str, scene, ignore=()) -> str | None:
    """The first setting in which the scene a point file recorded differs from ``scene``, or None.

    Parameters
    ----------
    recorded : str
        The ``scene`` attribute of the point file (TOML).
    scene : Scene
    ignore : set of (section, key)
        Keys a study may change between the pieces of one point, on top of those that
        never change what a point solves (where it is written, how often it reports).
    """
    skip = _IRRELEVANT | set(ignore)
    from .model.scene import tomllib

    def flat(doc):
        out = {}
        for k, v in doc.items():
            for kk, vv in (v.items() if isinstance(v, dict) else [(None, v)]):
                if (k, kk) not in skip:
                    out[f"{k}.{kk}" if kk else k] = vv
        return out

    try:
        old = flat(tomllib.loads(recorded))
    except (tomllib.TOMLDecodeError, TypeError):
        return "its recorded scene is unreadable"
    new = flat(tomllib.loads(scene.to_toml()))
    if scene.solver.chosen_by_auto and {old.get("solver.type"), new.get("solver.type")} <= AUTO_QUASI_NEWTON:
        old.pop("solver.type", None)  # what "auto" picked then and now: the same request
        new.pop("solver.type", None)
    if new.get("solver.history") == 0 and old.get("solver.history") == DEFAULT_HISTORY_BEFORE:
        old["solver.history"] = 0  # the default then and now
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            return f"{key} = {old.get(key)!r} in the file, {new.get(key)!r} now"
    return None


def examine(path: str, scene, needs=None, what: str = "sweep point ", fix: str | None = None,
            ignore=()) -> PointState:
    """What the point file ``path`` holds for ``scene`` (one process).

    Raises PetsheetError for a file that cannot be resumed or kept: unreadable, not a
    petsheet result, solved for another scene, or finished but lacking one of ``needs``
    (by default what the analysis reads).  Such a file is never overwritten: the message
    says what to do.  ``ignore``: scene keys this study may change between pieces of a point.
    """
    from .io.reader import ResultFile
    from .post.analysis import NEEDS

    if not os.path.exists(path):
        return PointState.NEW
    fix = fix or "remove it to solve the point again, or use another directory (-o)"
    try:
        with ResultFile(path, what=what) as f:
            attrs = f.attrs
            status, recorded = _status(str(attrs.get("status", ""))), attrs.get("scene", "")
            if status is not None and status.done:
                f.require(*(NEEDS if needs is None else needs))  # what the study reads of a finished point
    except PetsheetError as exc:
        raise PetsheetError(f"{exc}: {fix}") from None
    diff = scene_difference(str(recorded), scene, ignore)
    if diff:
        raise PetsheetError(f"{what}{path!r} was solved for another scene ({diff}): {fix}")
    if status is not None and status.done:
        return PointState.DONE
    if status is not None and status.resumable:
        return PointState.RESUMABLE
    # A solve that ended otherwise (diverged, failed): solved again from its start.
    return PointState.NEW


def make_outdir(outdir):
    """Create a study's directory (one process; a clear error when it cannot be)."""
    try:
        os.makedirs(outdir, exist_ok=True)
    except OSError as exc:
        raise PetsheetError(f"sweep: cannot create the directory {outdir!r}: {exc.strerror}") from None


def file_status(path: str, comm=None) -> tuple:
    """``(status, iterations)`` a point file records (collective over ``comm``: rank 0 reads)."""
    from .io.reader import ResultFile

    def read():
        with ResultFile(path, what="point ") as f:
            a = f.attrs
        return _status(str(a.get("status", ""))), int(a.get("iterations", 0))

    return read() if comm is None else root_call(comm, read)


class Study:
    """Points along ``key`` in ``outdir``, solved, resumed or kept (collective over ``comm``).

    Parameters
    ----------
    key : str
        The dotted scene key the points differ in.
    outdir : str
        The points' directory (created).
    comm : petsc4py communicator, optional
    force : bool
        Passed to the solve (run above the memory estimate).
    what : str
        How messages name a point (``"sweep"``, ``"threshold"``).
    needs : tuple of str, optional
        What a finished point's file must hold (default: what the analysis reads).
    """

    def __init__(self, key: str, outdir: str, comm=None, force: bool = False, what: str = "sweep", needs=None):
        from petsc4py import PETSc

        self.key, self.outdir, self.force, self.what, self.needs = key, outdir, force, what, needs
        self.comm = comm if comm is not None else PETSc.COMM_WORLD
        self.mpi = self.comm.tompi4py()
        root_call(self.mpi, make_outdir, outdir)

    def path(self, index: int, value: float) -> str:
        return point_path(self.outdir, index, self.key, value)

    def examine(self, paths, scenes) -> list:
        """The state of every point file, all checked before anything is solved (rank 0 reads)."""
        return root_call(self.mpi, lambda: [examine(p, s, self.needs, f"{self.what} point ")
                                            for p, s in zip(paths, scenes)])

    def solve(self, index: int, value: float, scene, restart: str | None = None,
              state: PointState | None = None, keep: bool = False):
        """Take up point ``index``: skip it when done, resume it, or solve it from ``restart``.

        Returns the :class:`PointOutcome`, and with ``keep`` also ``(problem, q)`` of the
        point's state: solved, or read back from a finished file (distributed, read only).
        """
        path = self.path(index, value)
        if state is None:
            state = self.examine([path], [scene])[0]
        label = f"{self.what} point {index} ({self.key} = {value:g})"
        if state is PointState.DONE:
            log.info("%s: done already, kept", label)
            status, its = file_status(path, self.mpi)
            out = PointOutcome(index, value, path, state, status, its)
            if not keep:
                return out
            from .post.commands import load_state

            _, problem, q = load_state(path, self.comm)
            return out, problem, q
        if state is PointState.RESUMABLE:
            restart = path
        if restart:
            log.info("%s: starting from %s", label, restart)
        res, problem, q = self._solve(scene, path, restart)
        out = PointOutcome(index, value, path, state, res.status, int(res.iterations), restart)
        return (out, problem, q) if keep else out

    def resolve(self, outcome: PointOutcome, scene, restart: str | None = None):
        """Solve a point this study has just solved once more, over its own file (``keep`` form)."""
        res, problem, q = self._solve(scene, outcome.path, restart)
        out = PointOutcome(outcome.index, outcome.value, outcome.path, outcome.state, res.status,
                           int(res.iterations), restart)
        return out, problem, q

    def _solve(self, scene, path, restart):
        from .api import solve

        res = solve(scene, comm=self.comm, restart=restart, output=path, force=self.force)
        if res.status is Status.INTERRUPTED:
            raise Interrupted(res.reason)
        return res, res._state.problem, res._state.q  # the state, to measure it in place


# --------------------------------------------------------------------------- threshold
THRESHOLD_COLUMNS = ["index", "value", "epsilon_over_chi", "delta_over_t", "lowest", "m", "status", "iterations",
                     "asymmetry", "edge_wrinkles", "bare", "file"]


@dataclass
class Threshold:
    """Where the bare state's lowest non-axisymmetric eigenvalue crosses zero."""

    parameter: str
    value: float  # the crossing, linear in ln p between the last bracket
    bracket: tuple  # (stable side, unstable side)
    m: int  # the azimuthal number of the unstable side's lowest non-axisymmetric mode
    m_stable: int
    epsilon_over_chi: float
    delta_over_t: float
    points: list = field(default_factory=list)  # every row of threshold.csv, in the order solved
    outcomes: list = field(default_factory=list)  # the driver's PointOutcome of every point


def _stored_lowest(path: str, comm):
    """The lowest non-axisymmetric eigenvalue and its m from ``/stability`` of ``path`` (None: none stored)."""
    from .io.stability import read_spectrum
    from .solve.eigen import lowest_nonaxisymmetric

    spec = root_call(comm, read_spectrum, path)
    return None if spec is None else lowest_nonaxisymmetric(spec)


def threshold(scene_path: str, param: str, values=(), outdir: str = "threshold", overrides=(), comm=None,
              k: int = 4, rtol: float = 1e-3, max_refine: int = 16, force: bool = False) -> Threshold:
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
        Finished points of the same scene are read back, not solved again; a point
        file of another scene is refused.
    k : int
        Non-rigid eigenpairs per point.
    rtol : float
        The bracket's relative width at which the refinement stops.

    Returns
    -------
    Threshold
    """
    from .model.scene import load_scene
    from .post.commands import check
    from .solve.eigen import check_options, lowest_nonaxisymmetric

    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise PetsheetError(f"--rtol {rtol:g}: must be between 0 and 1 (the bracket's relative width)")
    from petsc4py import PETSc

    check_options(comm if comm is not None else PETSc.COMM_WORLD)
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
    bad = [v for v in values if not (math.isfinite(v) and v > 0)]
    if bad:
        raise PetsheetError(f"--threshold: --values {bad[0]:g}: the values must be positive and finite "
                            "(the refinement is in ln p)")
    study = Study(key, outdir, comm, force=force, what="threshold",
                  needs=("state/q", "sheet/reference_positions", "parameters"))
    mpi = study.mpi
    rows, outcomes = [], []
    stable = None  # (row, path) of the last point on the stable bare branch

    def measure(scene, problem, q):
        ds = problem.ds
        h = q.getArray(readonly=True)[2::3]
        asym = math.nan if scene.mesh else asymmetry(ds.X_owned, h, ds.mpi)
        wr = math.nan if scene.mesh else edge_wrinkles(ds.X_owned, h, ds.mpi)
        return asym, wr

    def point(v, restart):
        scene = load_scene(scene_path, over + [f"{key}={v!r}"])
        i = len(rows)
        log.info("threshold point %d: %s = %.6g%s", i, key, v, f" (from {restart})" if restart else "")
        out, problem, q = study.solve(i, v, scene, restart, keep=True)
        asym, wr = measure(scene, problem, q)
        ref = stable[0]["edge_wrinkles"] if stable else math.inf
        held = lambda asym, wr: asym <= BARE_TOL and wr <= max(WRINKLE_GROWTH * ref, WRINKLE_TOL)  # noqa: E731
        if not out.skipped and restart and not held(asym, wr):
            # Past the threshold the bare state is a saddle, and the rounding of a state started
            # near it can grow into wrinkles; the flat sheet keeps the lattice's symmetry longer.
            log.info("threshold point %d left the bare state (asymmetry %.2g, edge wrinkles %.2g): solving "
                     "again from the flat sheet", i, asym, wr)
            out, problem, q = study.resolve(out, scene, None)
            asym, wr = measure(scene, problem, q)
        bare = scene.mesh is not None or held(asym, wr)
        if not bare:
            # Not even from the flat sheet: the bare state cannot be held here (it is unstable
            # within the symmetric states, to a wrinkle of m a multiple of 6): past the threshold.
            log.warning("threshold point %d: the bare state cannot be held at %s = %g (asymmetry %.2g, edge "
                        "wrinkles %.2g): counted as past the threshold", i, key, v, asym, wr)
        if out.status is not Status.CONVERGED:
            # An eigenvalue of a state that is not stationary says nothing about the bare
            # state's stability: no threshold is computed from it.
            raise PetsheetError(f"threshold point {i} ({key} = {v:g}) did not converge ({out.status}, "
                                f"{out.iterations} iterations): no threshold from a state that is not "
                                f"stationary (raise solver.max_it; the point's file {out.path!r} is kept)")
        stored = _stored_lowest(out.path, mpi) if out.skipped else None
        if stored is None:  # solved now, or finished without /stability: the eigen-solve stores it
            lam, m = lowest_nonaxisymmetric(check(problem, q, out.path, k))
        else:
            lam, m = stored
            log.info("threshold point %d: /stability read from %s", i, out.path)
        g = scene.groups()
        row = {"index": i, "value": v, "lowest": lam, "m": m, "status": out.status,
               "iterations": out.iterations, "asymmetry": asym, "edge_wrinkles": wr, "bare": bare,
               "file": os.path.basename(out.path), "epsilon_over_chi": g["epsilon_over_chi"],
               "delta_over_t": g.get("delta_over_t", math.nan)}
        rows.append(row)
        outcomes.append(out)
        root_call(mpi, _write_rows, rows, outdir)
        log.info("threshold point %d: %s = %.6g, lowest non-axisymmetric eigenvalue %.4g (m = %d)",
                 row["index"], key, v, lam, m)
        return row, out.path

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
    g = load_scene(scene_path, over + [f"{key}={value!r}"]).groups()
    out = Threshold(parameter=key, value=value, bracket=(a["value"], b["value"]), m=b["m"], m_stable=a["m"],
                    epsilon_over_chi=g["epsilon_over_chi"], delta_over_t=g.get("delta_over_t", math.nan),
                    points=rows, outcomes=outcomes)
    log.info("threshold: %s = %.6g (bracket %.6g .. %.6g, %d points, %d solved), epsilon/chi = %.4g "
             "(ITFT 2^-8 = %.4g), delta/t = %.4g, m = %d", key, value, a["value"], b["value"], len(rows),
             sum(not o.skipped for o in outcomes), out.epsilon_over_chi, 2.0**-8, out.delta_over_t, out.m)
    return out


def _write_rows(rows, outdir):
    """``threshold.csv``, by the route of every result file (:func:`petsheet.io.atomic.atomic_write`)."""
    import csv

    from .io.atomic import atomic_write

    def body(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=THRESHOLD_COLUMNS, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow(r)

    atomic_write(os.path.join(outdir, "threshold.csv"), body, what="threshold table")

