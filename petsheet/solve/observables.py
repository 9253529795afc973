r"""The post-solve step: everything measured on a state, computed once, before it is written.

For the owned vertices of a state :math:`q`:

* the energy of each term and its per-vertex shares (each element's energy split
  among its vertices: a bond half to each end, a hinge half to each triangle and a
  third of that to each corner; Winkler :math:`K h_\alpha^2/2`; penalty walls
  :math:`K_w\,\mathrm{pen}_\alpha^2/2`), in units of :math:`k a^2`;
* the gradient :math:`\partial E/\partial(u, v, h)`;
* for a confined sheet, the contact: which shell each vertex touches and the radial
  reaction of the shells on it, :math:`\partial E/\partial h` at an active bound (the
  KKT multiplier, > 0 from the bottom shell) or :math:`-K_w\,\mathrm{pen}` for penalty
  walls, in units of :math:`k a`; each shell's total normal reaction, its force vector
  and its contact fraction;
* a per-rank table of the owned shares.

The evaluation here is a measurement, not a solver step: it is not counted among the
solver's function evaluations.  The writer (:mod:`petsheet.io.output`) only writes this.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..results import Confinement


@dataclass
class Observables:
    """What is measured on one state (owned vertices; totals over all ranks)."""

    parts: dict
    vertex: dict
    gradient: np.ndarray
    positions: np.ndarray
    confined: bool
    active: np.ndarray
    reaction: np.ndarray
    normal: np.ndarray
    totals: dict = field(default_factory=dict)
    ranks: np.ndarray | None = None


def observe(problem, q) -> Observables:
    """Measure the state ``q`` of ``problem`` (collective)."""
    ds = problem.ds
    comm = ds.mpi
    g = ds.create_global()
    parts = problem.energy_parts(q, g)
    vertex = problem.vertex_energies(q)
    active, reaction, normal = problem.contact(q, g)
    confined = Confinement(problem.scene.confinement).confined
    totals = dict(parts)
    totals["total"] = float(sum(parts.values()))
    bottom, top = np.where(reaction > 0, reaction, 0.0), np.where(reaction < 0, -reaction, 0.0)
    if confined:
        N = ds.n_global
        totals["reaction_bottom"] = float(comm.allreduce(bottom.sum()))
        totals["reaction_top"] = float(comm.allreduce(top.sum()))
        totals["force_bottom"] = np.asarray(comm.allreduce((bottom[:, None] * normal).sum(axis=0)), dtype=float)
        totals["force_top"] = np.asarray(comm.allreduce((-top[:, None] * normal).sum(axis=0)), dtype=float)
        totals["contact_fraction_bottom"] = comm.allreduce(int((active == -1).sum())) / N
        totals["contact_fraction_top"] = comm.allreduce(int((active == 1).sum())) / N
    local = np.array([comm.rank, ds.n_owned, vertex["strain"].sum(), vertex["bend"].sum(),
                      vertex["substrate"].sum(), vertex["wall"].sum(), bottom.sum(), top.sum()])
    return Observables(parts=parts, vertex=vertex, gradient=g.getArray(readonly=True).reshape(-1, 3).copy(),
                       positions=problem.positions(q), confined=confined, active=active, reaction=reaction,
                       normal=normal, totals=totals, ranks=np.array(comm.allgather(local)))
