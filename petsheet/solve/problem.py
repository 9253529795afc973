r"""The problem: the sum of the energy terms a scene names, plus its bounds.

.. math::  E(q) = \sum_{\text{terms}} E_t(x(q)), \qquad
           -\delta \le h_\alpha \le \delta \ \text{(stamp only)},

where :math:`q` are the solver coordinates of :mod:`petsheet.discretize.chart`.  Only the
named terms are built; a term whose modulus is zero is dropped (and logged).
One evaluation fills the ghost slots of :math:`q` (a forward exchange of ghost
values only), maps the local form (owned then ghost vertices) to positions,
lets each Cartesian term add its gradient, sums the ghosts' contributions into
their owners (reverse ADD), pulls the sum back through the chart and adds the
chart-space terms.
"""
from __future__ import annotations

import math

import numpy as np
from petsc4py import PETSc

from ..energy import terms as energy
from ..discretize.chart import make_chart
from ..discretize.dmesh import DistributedSheet
from ..errors import PetsheetError
from ..log import get_logger
from ..profiling import event
from ..results import Confinement
from ..model.scene import Scene

log = get_logger(__name__)


def resolve_kernel(scene: Scene, backend: str | None = None) -> str:
    """``"c"`` or ``"numpy"``: ``backend`` if given (``"auto"`` is ``"c"``), else the scene's.

    A missing compiled kernel is an error, never a silent fall-back to the 19x slower
    reference: that one runs only when asked for.
    """
    from ..energy import kernel

    name = backend if backend not in (None, "auto") else scene.kernel
    if name not in ("c", "numpy"):
        raise PetsheetError(f"kernel {name!r}: must be 'c' or 'numpy'")
    if name == "c" and not kernel.available():
        raise PetsheetError("the compiled kernel is not built (`make setup`, or pip install -e .); "
                            "`--kernel numpy` or kernel = \"numpy\" in the scene runs the numpy reference, "
                            "about 19x slower")
    return name


def make_terms(scene: Scene, ds: DistributedSheet, backend: str | None = None):
    """The energy terms the scene names, on the rank's local elements."""
    from ..energy import kernel

    use_c = resolve_kernel(scene, backend) == "c"
    mod = kernel if use_c else energy
    moduli = {"strain": scene.k, "bend": scene.kappa, "substrate": scene.K}
    terms = []
    for name in scene.terms:
        if moduli[name] == 0.0:
            log.info("term '%s' has a zero modulus: dropped", name)
            continue
        if name == "strain":
            terms.append(mod.Strain(scene.k, ds.bonds, ds.rest))
        elif name == "bend":
            extra = (ds.tri_neighbors,) if use_c else ()
            rest = {} if ds.hinge_theta0 is None else (
                {"theta0": ds.hinge_theta0, "nbr_theta0": ds.nbr_theta0} if use_c else {"theta0": ds.hinge_theta0})
            terms.append(mod.Bend(scene.kappa, ds.triangles, ds.hinges, *extra, R=scene.sphere_R, **rest))
        elif name == "substrate":  # radial: evaluated by the chart's pull-back, either back-end
            terms.append(energy.Substrate(scene.K))
    if scene.confinement == Confinement.PENALTY:
        terms.append(energy.PenaltyWall(scene.K_w, scene.delta))
    return terms


class Problem:
    """Energy, gradient and bounds of a scene on a distributed sheet.

    Parameters
    ----------
    scene : Scene
    ds : DistributedSheet
    backend : {None, "c", "numpy"}
        Which implementation of the terms to use (None: the scene's ``kernel``;
        ``"auto"`` is accepted as ``"c"``).
    """

    def __init__(self, scene: Scene, ds: DistributedSheet, backend: str | None = None):
        self.scene, self.ds = scene, ds
        self.kernel = resolve_kernel(scene, backend)
        self.terms = make_terms(scene, ds, self.kernel)
        self.chart = make_chart(scene, compiled=self.kernel == "c")
        self.cart_terms = [t for t in self.terms if t.space == "cartesian"]
        # The Winkler term rides on the pull-back's pass over the owned vertices.
        self._sub = next((t for t in self.terms if t.space == "radial"), None)
        self.chart_terms = [t for t in self.terms if t.space == "chart"]
        self.names = [t.name for t in self.cart_terms] + (["substrate"] if self._sub is not None else []) + [
            t.name for t in self.chart_terms]
        self.bounded = scene.confinement == Confinement.STAMP
        # Work arrays, allocated once: evaluations allocate no large temporaries here.
        self._x = np.empty((ds.n_local, 3))
        self._work = {}  # ghosted copies, only for vectors handed in without ghost slots
        self.n_evals = 0
        self.n_domain_errors = 0
        self.f_ref = None  # the last accepted energy: the reference of a domain error (accept())
        self.last_parts = {}
        # Without a bending term the triangles are still checked for inversion.
        self._bend = next((t for t in self.cart_terms if t.name == "bend"), None)
        # Inverted: normal into the sphere; on a quadric (a graph z(u, v)) N_z <= 0.
        self._inv_R = 0.0 if math.isinf(scene.sphere_R) else 1.0 / scene.sphere_R
        from ..energy import kernel

        self._count_bad = kernel.count_bad if self.kernel == "c" else energy.count_bad

    # ---------------------------------------------------------------------------
    def _ghosted(self, v: PETSc.Vec, name: str) -> PETSc.Vec:
        """``v`` if it has ghost slots (TAO's vectors do), else a ghosted copy of it."""
        if self.ds.is_ghosted(v):
            return v
        if name not in self._work:
            self._work[name] = self.ds.create_global()
        v.copy(self._work[name])
        return self._work[name]

    def evaluate(self, q: PETSc.Vec, g: PETSc.Vec) -> float:
        """Total energy at ``q``; its gradient (solver coordinates) into ``g``: the solver's
        evaluation, counted in ``n_evals``."""
        self.n_evals += 1
        return self._evaluate(q, g)

    @event("psEnergyGrad")
    def _evaluate(self, q: PETSc.Vec, g: PETSc.Vec) -> float:
        """One evaluation, not counted (measurements after a solve use it too)."""
        ds = self.ds
        qv, gv = self._ghosted(q, "q"), self._ghosted(g, "g")
        ds.update_ghosts(qv)
        with qv.localForm() as ql, gv.localForm() as gll:
            qloc = ql.getArray(readonly=True).reshape(-1, 3)
            gl = gll.getArray().reshape(-1, 3)
            x = self.chart.to_cartesian(qloc, out=self._x, zero=gl, keep=True)
            parts = np.zeros(len(self.names) + 1)
            i = 0
            for t in self.cart_terms:
                parts[i] = t.energy_gradient(x, gl)
                i += 1
            # Last slot: degenerate or inverted triangles on this rank (a domain error).
            parts[-1] = self._bend.n_bad if self._bend is not None else self._count_bad(
                self.ds.triangles, x, self._inv_R)
        ds.sum_ghosts(gv)
        if gv is not g:
            gv.copy(g)
        garr = g.getArray().reshape(-1, 3)
        qown = q.getArray(readonly=True).reshape(-1, 3)
        E_sub = self.chart.pullback(qown, garr, K=self._sub.K if self._sub is not None else 0.0, cached=True)
        if self._sub is not None:
            parts[i] = E_sub
            i += 1
        for t in self.chart_terms:
            parts[i] = t.energy_gradient(qown, garr)
            i += 1
        total = np.empty_like(parts)
        ds.mpi.Allreduce(parts, total)  # a buffer reduction (a pickled one costs ~25 us)
        self.last_parts = {name: float(e) for name, e in zip(self.names, total)}
        if total[-1] > 0:
            return self._domain_error(garr)
        E = float(total[:-1].sum())
        if self.f_ref is None:
            self.f_ref = E
        return E

    def accept(self, E: float):
        """The solver accepted an iterate of energy ``E``: the reference for domain errors."""
        self.f_ref = float(E)

    def _domain_error(self, garr):
        """A trial state with degenerate or inverted triangles is outside the domain.

        It gets a finite energy well above the last accepted one and a zero gradient:
        the line search then backs off by interpolation.  (+inf would do the same in
        a backtracking search, but PETSc's More-Thuente interpolates through it and
        yields NaN steps.)  Nothing of this state enters the quasi-Newton history,
        which is updated only at accepted points.
        """
        self.n_domain_errors += 1
        garr[...] = 0.0
        if self.f_ref is None:
            raise PetsheetError("the initial state has degenerate or inverted triangles "
                                "(reduce sheet.perturbation, or check the restart file)")
        ref = self.f_ref if math.isfinite(self.f_ref) else 1.0
        return float(101.0 * abs(ref) + 1e-300)

    def energy_parts(self, q: PETSc.Vec, g: PETSc.Vec | None = None) -> dict:
        """Global energy of each named term at ``q`` (zero for dropped terms).

        The gradient goes into ``g`` when given (one evaluation serves both).
        """
        self._evaluate(q, g if g is not None else q.duplicate())
        parts = {name: 0.0 for name in ("strain", "bend", "substrate", "wall")}
        parts.update(self.last_parts)
        return parts

    def vertex_energies(self, q: PETSc.Vec) -> dict:
        """Per owned vertex energy shares of each term (ghost shares summed in)."""
        ds = self.ds
        qv = self._ghosted(q, "q")
        ds.update_ghosts(qv)
        with qv.localForm() as ql:
            qloc = ql.getArray(readonly=True).reshape(-1, 3)
            x = self.chart.to_cartesian(qloc, out=self._x)
            out = {}
            tmp = ds.create_global()
            for name in ("strain", "bend", "substrate", "wall"):
                term = next((t for t in self.terms if t.name == name), None)
                if term is None:
                    out[name] = np.zeros(ds.n_owned)
                elif term.space in ("chart", "radial"):
                    out[name] = term.vertex_energy(qloc[: ds.n_owned])
                else:
                    with tmp.localForm() as tl:
                        ta = tl.getArray().reshape(-1, 3)
                        ta.fill(0.0)
                        ta[:, 0] = term.vertex_energy(x)
                    ds.sum_ghosts(tmp)
                    out[name] = tmp.getArray(readonly=True).reshape(-1, 3)[:, 0].copy()
        return out

    # ---------------------------------------------------------------------------
    def initial_state(self, restart_q: np.ndarray | None = None) -> PETSc.Vec:
        """The planar sheet projected orthographically onto the sphere; a spherical
        target starts as its own cap (:meth:`~petsheet.model.target.Target.embed`), charted.

        A seeded perturbation of amplitude ``scene.perturbation`` (uniform in
        ``[-1, 1]`` per coordinate, drawn in global vertex order so that it does
        not depend on the rank count) is added; ``restart_q``, the solver
        coordinates of an earlier run (all N rows, or the owned rows), replaces both
        (a restart continues exactly).
        """
        ds, s = self.ds, self.scene
        X = ds.X_owned
        if restart_q is not None:
            rows = restart_q[ds.file_ids] if len(restart_q) == ds.n_global else restart_q
            q = np.array(rows)  # continue exactly: no new perturbation
        else:
            target = s.target
            q = self.chart.from_cartesian(target.embed(X)) if target.kind == "sphere" else self.chart.project_plane(X)
            if s.perturbation > 0:
                q += s.perturbation * ds.from_file_block(_global_uniform(s.seed, ds.lo, ds.hi))
        if self.bounded:
            q[:, 2] = np.clip(q[:, 2], -s.delta, s.delta)
        v = ds.create_global()
        v.getArray()[:] = q.ravel()
        return v

    def bounds(self):
        """TAO variable bounds ``(lb, ub)``: ``-delta <= h <= delta``; None if unbounded."""
        if not self.bounded:
            return None
        lb, ub = self.ds.create_global(), self.ds.create_global()
        inf = PETSc.INFINITY
        la, ua = lb.getArray().reshape(-1, 3), ub.getArray().reshape(-1, 3)
        la[:, :2], ua[:, :2] = -inf, inf
        la[:, 2], ua[:, 2] = -self.scene.delta, self.scene.delta
        return lb, ub

    def contact(self, q: PETSc.Vec, g: PETSc.Vec):
        """Shell contact of the owned vertices: ``(active, reaction, normal)``.

        ``active`` is -1 on the bottom shell, +1 on the top shell, 0 off both.
        ``reaction`` is the radial force of the shells on each vertex (> 0 from the
        bottom shell, < 0 from the top).  For exact bounds it is the KKT multiplier,
        the energy gradient ``dE/dh`` at an active bound (``g`` must be the gradient
        at ``q``); for penalty walls it is the wall force ``-K_w`` times the
        penetration.  ``normal`` is the shells' unit normal (3-vectors): radial on the
        sphere, the surface normal n(u, v) on a quadric.
        """
        qa = q.getArray(readonly=True).reshape(-1, 3)
        h = qa[:, 2]
        n = len(h)
        active = np.zeros(n, dtype=np.int8)
        reaction = np.zeros(n)
        normal = self.chart.normals(qa)
        s = self.scene
        if s.confinement == Confinement.STAMP:
            gh = g.getArray(readonly=True).reshape(-1, 3)[:, 2]
            tol = 1e-12 * max(1.0, s.delta)
            bottom = (h <= -s.delta + tol) & (gh > 0)
            top = (h >= s.delta - tol) & (gh < 0)
            active[bottom], active[top] = -1, 1
            reaction[bottom | top] = gh[bottom | top]
        elif s.confinement == Confinement.PENALTY:
            pen = np.maximum(0.0, h - s.delta) - np.maximum(0.0, -s.delta - h)
            active[pen < 0], active[pen > 0] = -1, 1
            reaction = -s.K_w * pen
        return active, reaction, normal

    def positions(self, q: PETSc.Vec) -> np.ndarray:
        """Owned Cartesian positions, sphere centre at the origin (flat: plane z = 0; quadric: the apex)."""
        return self.chart.absolute(self.chart.to_cartesian(q.getArray(readonly=True).reshape(-1, 3)))


def _global_uniform(seed: int, lo: int, hi: int) -> np.ndarray:
    """Rows ``lo:hi`` of a seeded (N, 3) uniform [-1, 1] field, without building all N.

    Chunks of 4096 vertices each get their own stream, so any rank draws its
    rows in O(hi - lo) and the field is the same for every rank count.
    """
    chunk = 4096
    out = np.empty((hi - lo, 3))
    for c in range(lo // chunk, (hi - 1) // chunk + 1 if hi > lo else lo // chunk):
        rng = np.random.default_rng([seed, c])
        block = rng.uniform(-1.0, 1.0, size=(chunk, 3))
        a, b = max(lo, c * chunk), min(hi, (c + 1) * chunk)
        out[a - lo:b - lo] = block[a - c * chunk:b - c * chunk]
    return out
