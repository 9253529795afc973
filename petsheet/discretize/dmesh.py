r"""The distributed sheet: ownership, ghosts and the PETSc DM.

Rank :math:`r` of :math:`p` owns the contiguous block of the global vertex order
:math:`[\lfloor rN/p\rfloor, \lfloor (r+1)N/p\rfloor)`, so owned counts differ by
at most one vertex and every output slab is contiguous.  Because the global
order runs along lattice rows, each block is a band of rows and its ghosts are
the one or two rows beside it.

Each element is evaluated by exactly one rank: a bond :math:`(lo, hi)` by the
owner of :math:`lo`, a triangle by the owner of its lowest vertex, a hinge by
the owner of its lower-numbered triangle.  The owned triangles, their
edge-neighbours (ghost triangles, whose normals are computed redundantly) and
all vertices of these elements make the local set; the vertices not owned are
the ghosts.

The PETSc side is a ``DMShell`` whose global vector is ghosted (``VecCreateGhost``)
with block size 3: the solver coordinates of each owned vertex, and slots for
the ghosts.  Its local form holds owned vertices followed by ghosts in the same
memory, so the exchange moves only ghost values: a forward INSERT fills the
ghosts of ``q``; a reverse ADD sums the ghosts' gradient contributions into
their owners.
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from ..profiling import event
from ..model.sheet import Sheet


def ownership_ranges(n: int, size: int) -> np.ndarray:
    """Start of every rank's block, with ``n`` appended (balanced to one vertex)."""
    return (np.arange(size + 1, dtype=np.int64) * n) // size


class DistributedSheet:
    """The sheet split across the ranks of ``comm``, with ghosts and a DMShell.

    Attributes
    ----------
    lo, hi : int
        Owned block ``[lo, hi)`` of the global vertex order.
    n_owned, n_local : int
        Owned vertices; owned plus ghost vertices.
    local_to_global : (n_local,) int array
        Global index of each local vertex (owned first, then ghosts, sorted).
    bonds, rest : local bond table and rest lengths (owned bonds only).
    triangles : (T, 3) local vertex triples: ``n_tri_owned`` owned triangles, then ghost ones.
    hinges : (H, 2) indices into ``triangles`` of owned hinges.
    tri_neighbors : (n_tri_owned, 3) edge-neighbours of owned triangles, -1 at the boundary.
    X_owned : reference positions of the owned vertices.
    tri_range, tri_slab : this rank's even share of the global triangle list (for output).
    dm : PETSc.DMShell

    The global sheet is not kept: after set-up a rank holds only its own part.
    """

    @event("psDistribute")
    def __init__(self, sheet: Sheet, comm=None):
        self.comm = comm if comm is not None else PETSc.COMM_WORLD
        self.mpi = self.comm.tompi4py()
        size, rank = self.mpi.size, self.mpi.rank
        N = sheet.n_vertices
        self.n_global = N
        self.ranges = ownership_ranges(N, size)
        lo, hi = int(self.ranges[rank]), int(self.ranges[rank + 1])
        self.lo, self.hi, self.n_owned = lo, hi, hi - lo

        own_b = (sheet.bonds[:, 0] >= lo) & (sheet.bonds[:, 0] < hi)
        gbonds = sheet.bonds[own_b]
        # Triangles belong to the owner of their lowest vertex; the local triangles are
        # the owned ones followed by their edge-neighbours owned elsewhere (ghosts).
        # Masks over the global index ranges, not sorts: O(N) bytes of temporaries.
        tmin = sheet.triangles.min(axis=1)
        own_t = (tmin >= lo) & (tmin < hi)
        del tmin
        tri_own = np.flatnonzero(own_t)
        H = sheet.hinges
        touch = own_t[H[:, 0]] | own_t[H[:, 1]]
        Ht_global = H[touch]
        mark = np.zeros(len(sheet.triangles), dtype=bool)
        mark[Ht_global.ravel()] = True
        tri_ghost = np.flatnonzero(mark & ~own_t)
        del mark
        self.n_tri_owned = len(tri_own)
        it = np.int32 if max(N, len(sheet.triangles)) < 2**31 else np.int64
        tri_map = np.full(len(sheet.triangles), -1, dtype=it)
        tri_map[tri_own] = np.arange(len(tri_own))
        tri_map[tri_ghost] = len(tri_own) + np.arange(len(tri_ghost))

        def tri_local(t):
            return tri_map[t]

        gtri = sheet.triangles[np.concatenate([tri_own, tri_ghost])]
        vmark = np.zeros(N, dtype=bool)
        vmark[gbonds.ravel()] = True
        vmark[gtri.ravel()] = True
        vmark[lo:hi] = False
        ghosts = np.flatnonzero(vmark)
        del vmark
        self.ghosts = ghosts
        self.local_to_global = np.concatenate([np.arange(lo, hi), ghosts]).astype(np.int64)
        self.n_local = len(self.local_to_global)
        vmap = np.full(N, -1, dtype=it)
        vmap[self.local_to_global] = np.arange(self.n_local)

        def to_local(gidx):
            return vmap[gidx]

        idx = np.int32 if self.n_local < 2**31 else np.int64
        self.bonds = to_local(gbonds).astype(idx)
        self.rest = np.ascontiguousarray(sheet.rest[own_b])
        self.triangles = to_local(gtri).astype(idx)
        # Hinges: each is evaluated by the owner of its lower triangle (hinge-wise reference).
        self.hinges = tri_local(H[own_t[H[:, 0]]]).astype(idx)
        # Edge-neighbours of each owned triangle (-1: boundary), for the triangle-wise kernel.
        Ht = tri_local(Ht_global)
        del Ht_global
        # Each owned triangle's neighbours fill its slots 0, 1, 2 in hinge order.
        a = np.concatenate([Ht[:, 0], Ht[:, 1]])
        b = np.concatenate([Ht[:, 1], Ht[:, 0]])
        del Ht
        sel = a < self.n_tri_owned
        a, b = a[sel], b[sel]
        order = np.argsort(a, kind="stable")
        a, b = a[order], b[order]
        del order, sel
        first = np.searchsorted(a, a)
        nbr = np.full((self.n_tri_owned, 3), -1, dtype=idx)
        nbr[a, np.arange(len(a)) - first] = b
        del a, b, first
        self.tri_neighbors = nbr
        # Keep only this rank's slices of the global sheet: what output and restarts need.
        self.X_owned = np.ascontiguousarray(sheet.X[lo:hi])
        T = len(sheet.triangles)
        self.n_triangles = T
        self.tri_range = ((T * rank) // size, (T * (rank + 1)) // size)
        self.tri_slab = np.array(sheet.triangles[self.tri_range[0]:self.tri_range[1]])
        self.W, self.a = sheet.W, sheet.a
        self._build_petsc()

    def _build_petsc(self):
        bs = 3
        # A ghosted global vector: its local form is the owned block followed by the
        # ghosts in the same memory, so an exchange moves only the ghost values.
        self.gvec = PETSc.Vec().createGhost(self.ghosts.astype(PETSc.IntType),
                                            (bs * self.n_owned, bs * self.n_global),
                                            bsize=bs, comm=self.comm)
        dm = PETSc.DMShell().create(comm=self.comm)
        dm.setGlobalVector(self.gvec)  # DM vectors are duplicates: ghosted too
        self.dm = dm

    # ---------------------------------------------------------------------------
    def create_global(self) -> PETSc.Vec:
        """A new global vector (block size 3, owned vertices, ghost slots)."""
        return self.dm.createGlobalVec()

    @staticmethod
    def is_ghosted(v: PETSc.Vec) -> bool:
        """True when ``v`` has the ghost slots of this layout (TAO's duplicates do)."""
        with v.localForm() as lf:
            return bool(lf)

    @staticmethod
    @event("psGhostFwd")
    def update_ghosts(v: PETSc.Vec):
        """Fill the ghost slots of ``v`` from their owners (INSERT, forward)."""
        v.ghostUpdate(PETSc.InsertMode.INSERT_VALUES, PETSc.ScatterMode.FORWARD)

    @staticmethod
    @event("psGhostRev")
    def sum_ghosts(v: PETSc.Vec):
        """Add the ghost slots of ``v`` into their owners (ADD, reverse)."""
        v.ghostUpdate(PETSc.InsertMode.ADD_VALUES, PETSc.ScatterMode.REVERSE)

    def from_global_array(self, full: np.ndarray) -> PETSc.Vec:
        """A global vector holding the owned rows of a full (N, 3) array."""
        v = self.create_global()
        v.getArray()[:] = np.asarray(full[self.lo:self.hi], dtype=float).ravel()
        return v

    def gather(self, v: PETSc.Vec, root: int = 0):
        """The whole (N, 3) array on ``root`` (None elsewhere); for tests and small sheets."""
        parts = self.mpi.gather(v.getArray(readonly=True).reshape(-1, 3).copy(), root=root)
        return np.concatenate(parts) if parts is not None else None

    def balance(self) -> float:
        """Max over mean of owned vertices per rank."""
        counts = np.diff(self.ranges)
        return float(counts.max() / counts.mean())
