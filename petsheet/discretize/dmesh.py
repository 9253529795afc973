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

import math

import numpy as np
from petsc4py import PETSc

from ..profiling import event
from ..errors import PetsheetError
from ..model.sheet import LatticeRows, Sheet, SheetPart, lattice_part, sheet_part

INT32_MAX = 2**31 - 1


def check_petsc_size(n: int):
    """Refuse a global size that PETSc's index type cannot number (32-bit PetscInt)."""
    if n > np.iinfo(PETSc.IntType).max:
        raise PetsheetError(f"the sheet needs {n} global unknowns, more than this PETSc's "
                            f"{np.dtype(PETSc.IntType).itemsize * 8}-bit indices number "
                            "(a PETSc configured --with-64-bit-indices)")


def local_index_type(n: int):
    """int32 for the local tables (the compiled kernel's type) while ``n`` allows, else int64.

    The compiled kernel takes int32 and says so when handed more (:mod:`petsheet.energy.kernel`).
    """
    return np.int32 if n <= INT32_MAX else np.int64


def ownership_ranges(n: int, size: int) -> np.ndarray:
    """Start of every rank's block, with ``n`` appended (balanced to one vertex)."""
    return (np.arange(size + 1, dtype=np.int64) * n) // size


def _locate(sorted_ids: np.ndarray, ids: np.ndarray):
    """Positions of ``ids`` in ``sorted_ids`` and whether each is there."""
    pos = np.searchsorted(sorted_ids, ids)
    found = pos < len(sorted_ids)
    found[found] = sorted_ids[pos[found]] == ids[found]
    return pos, found


def hilbert_key(x: np.ndarray, y: np.ndarray, order: int) -> np.ndarray:
    """Index along the Hilbert curve of the integer points ``(x, y)`` in ``[0, 2**order)^2`` (vectorised)."""
    x, y = np.array(x, dtype=np.int64), np.array(y, dtype=np.int64)
    n = np.int64(1) << order
    d = np.zeros(len(x), dtype=np.int64)
    s = n >> 1
    while s > 0:
        rx, ry = (x & s) > 0, (y & s) > 0
        d += s * s * ((3 * rx.astype(np.int64)) ^ ry.astype(np.int64))
        flip = ~ry & rx  # rotate the quadrant so that the curve stays continuous
        x, y = np.where(flip, n - 1 - x, x), np.where(flip, n - 1 - y, y)
        x, y = np.where(~ry, y, x), np.where(~ry, x, y)
        s >>= 1
    return d


def lattice_curve_key(rows: LatticeRows, g: np.ndarray) -> np.ndarray:
    """Hilbert keys of lattice vertices ``g``: the curve through the cells ``(floor(i + j/2), j)``.

    The cells are a x (sqrt3/2) a, nearly square, and hold one vertex each, so a
    contiguous run of the curve is a compact patch of the sheet.
    """
    i, j = rows.ij(g)
    x = (2 * i + j) // 2 + rows.J + 2  # floor(i + j/2), shifted to >= 0
    y = j + rows.J
    order = int(max(math.ceil(rows.W / rows.a) + 2 * rows.J + 4, 2 * rows.J + 1)).bit_length()  # the whole sheet's
    return hilbert_key(x, y, order)


def _MAX():
    from mpi4py import MPI

    return MPI.MAX


def _MIN():
    from mpi4py import MPI

    return MPI.MIN


def curve_positions(rows: LatticeRows) -> np.ndarray:
    """Every vertex's place along the lattice's Hilbert curve (O(N); tools and tests)."""
    N = rows.n_vertices
    pos = np.empty(N, dtype=np.int64)
    pos[np.argsort(lattice_curve_key(rows, np.arange(N, dtype=np.int64)), kind="stable")] = np.arange(N)
    return pos


def curve_owner(rows: LatticeRows, size: int) -> np.ndarray:
    """Owner of every vertex when contiguous blocks of the Hilbert order go to the ranks (O(N); tools)."""
    return ((curve_positions(rows) * size) // rows.n_vertices).astype(np.int32)


class DistributedSheet:
    """The sheet split across the ranks of ``comm``, with ghosts and a DMShell.

    Three ways to make one, all giving the same local tables: from a sheet every rank
    holds (``DistributedSheet(sheet, comm)``, for tests and small sheets), from the
    lattice's analytic numbering, each rank generating only its own rows and the ghost
    layer (:meth:`from_lattice`), or from a sheet that rank 0 alone read and scatters
    (:meth:`from_root`, imported meshes).

    Attributes
    ----------
    lo, hi : int
        Owned block ``[lo, hi)`` of the global vertex order.
    n_owned, n_local : int
        Owned vertices; owned plus ghost vertices.
    local_to_global : (n_local,) int64 array
        Global index of each local vertex (owned first, then ghosts, sorted).
    bonds, rest : local bond table and rest lengths (owned bonds only).
    triangles : (T, 3) local vertex triples: ``n_tri_owned`` owned triangles, then ghost ones.
    hinges : (H, 2) indices into ``triangles`` of owned hinges.
    tri_neighbors : (n_tri_owned, 3) edge-neighbours of owned triangles, -1 at the boundary.
    hinge_theta0, nbr_theta0 : rest dihedral angles of the owned hinges and of each owned
        triangle's neighbour slots (None: a flat sheet, all zero).
    local_file_ids : (n_local,) int64 global vertex order (the files') of each local vertex.
    X_owned : reference positions of the owned vertices.
    tri_range, tri_slab : this rank's contiguous share of the global triangle list (for output).
    dm : PETSc.DMShell

    The global sheet is not kept: after set-up a rank holds only its own part.
    Global indices are int64; the local tables are int32 while the local sizes allow.
    """

    @event("psDistribute")
    def __init__(self, sheet: Sheet, comm=None):
        self._init_comm(comm)
        N, T = sheet.n_vertices, len(sheet.triangles)
        lo, hi = self._own(N)
        t0, t1 = (T * self.mpi.rank) // self.mpi.size, (T * (self.mpi.rank + 1)) // self.mpi.size
        self._setup(sheet_part(sheet, lo, hi), N, T, (t0, t1), np.array(sheet.triangles[t0:t1]),
                    sheet.W, sheet.a)

    @classmethod
    @event("psDistribute")
    def from_lattice(cls, W: float, a: float = 1.0, comm=None, partition: str | None = None,
                     target=None) -> "DistributedSheet":
        """Each rank generates its own part of the lattice and its ghost layer (O(N/p) memory).

        The row counts are analytic (:class:`~petsheet.model.sheet.LatticeRows`), so the
        global indices, and the global order, are those of :func:`~petsheet.model.sheet.build_lattice`.

        Parameters
        ----------
        partition : {"rows", "curve"}, optional
            ``rows``: blocks of the global order (bands of rows; the ghosts are about two
            rows, ~4W/a, whatever p).  ``curve``: blocks of the lattice's Hilbert order,
            compact patches whose ghosts are ~ their perimeter, ~sqrt(N/p).  Default: the
            PETSc option ``-petsheet_partition``, else ``rows``.
        target : Target, optional
            A curved target: each rank computes its own rest lengths and rest angles
            (:func:`~petsheet.model.sheet.lattice_part`).
        """
        self = cls.__new__(cls)
        self._init_comm(comm)
        partition = partition or PETSc.Options().getString("petsheet_partition", "rows")
        if partition not in ("rows", "curve"):
            raise PetsheetError(f"-petsheet_partition {partition!r}: choose rows or curve")
        rows = LatticeRows(W, a)
        N = rows.n_vertices
        lo, hi = self._own(N)  # the file block; with "rows" also the owned set
        if partition == "rows":
            owned, is_owned = np.arange(lo, hi, dtype=np.int64), (lambda g: (g >= lo) & (g < hi))
        else:
            owned, is_owned = self._curve_blocks(rows, lo, hi)
        part = lattice_part(rows, owned, is_owned, target)
        t0, t1 = rows.triangle_range(lo, hi)  # the triangles anchored in the file block: its slab
        tri_slab = part.tri_own if partition == "rows" else rows.triangles_at(np.arange(lo, hi))[1]
        self._setup(part, N, rows.n_triangles, (t0, t1), tri_slab, float(W), float(a))
        return self

    def _curve_blocks(self, rows: LatticeRows, lo: int, hi: int):
        """Owned vertices (global indices) and the ownership test of the Hilbert-order blocks.

        Rank r owns the vertices of ranks ``[rN/p, (r+1)N/p)`` in the curve's order: the
        cut keys are found by bisection over the key range with global counts (keys are
        unique), then each rank sends the vertices of its file block to their owners.
        """
        mpi = self.mpi
        keys = np.sort(lattice_curve_key(rows, np.arange(lo, hi, dtype=np.int64)))
        target = self.ranges[1:-1]
        a_ = np.zeros(len(target), dtype=np.int64)
        b_ = np.full(len(target), int(mpi.allreduce(int(keys[-1]) if len(keys) else 0, op=_MAX())) + 1,
                     dtype=np.int64)
        while True:  # smallest c with #(keys < c) >= target: then exactly target
            if mpi.allreduce(int(np.any(a_ < b_)), op=_MAX()) == 0:
                break
            mid = (a_ + b_) // 2
            below = mpi.allreduce(np.searchsorted(keys, mid, side="left"))
            ok = below >= target
            b_, a_ = np.where(ok, mid, b_), np.where(ok, a_, mid + 1)
        cuts = a_
        rank = mpi.rank

        def owner(g):
            return np.searchsorted(cuts, lattice_curve_key(rows, g), side="right")

        block = np.arange(lo, hi, dtype=np.int64)
        dest = owner(block)
        self._file_dest = dest
        order = np.argsort(dest, kind="stable")
        parts = np.split(block[order], np.cumsum(np.bincount(dest, minlength=mpi.size))[:-1])
        owned = np.sort(np.concatenate(mpi.alltoall(parts)))
        self._owner_of = owner
        return owned, (lambda g: owner(g) == rank)

    @classmethod
    @event("psDistribute")
    def from_root(cls, sheet, comm=None) -> "DistributedSheet":
        """Rank 0 holds the whole ``sheet`` (None elsewhere) and sends each rank its part.

        For imported meshes: the file is read once, and only rank 0 ever holds it all.
        """
        self = cls.__new__(cls)
        self._init_comm(comm)
        mpi = self.mpi
        head = (sheet.n_vertices, len(sheet.triangles), sheet.W, sheet.a) if mpi.rank == 0 else None
        N, T, W, a = mpi.bcast(head, root=0)
        ranges = ownership_ranges(N, mpi.size)
        mine = None
        if mpi.rank == 0:
            for r in range(mpi.size - 1, -1, -1):
                t0, t1 = (T * r) // mpi.size, (T * (r + 1)) // mpi.size
                msg = (sheet_part(sheet, int(ranges[r]), int(ranges[r + 1])), (t0, t1),
                       np.array(sheet.triangles[t0:t1]))
                if r:
                    mpi.send(msg, dest=r, tag=16)
                else:
                    mine = msg
        else:
            mine = mpi.recv(source=0, tag=16)
        self._own(N)
        self._setup(mine[0], N, T, mine[1], mine[2], W, a)
        return self

    def _init_comm(self, comm):
        self.comm = comm if comm is not None else PETSc.COMM_WORLD
        self.mpi = self.comm.tompi4py()

    def _own(self, N: int):
        """Row bands: rank r owns the block ``[rN/p, (r+1)N/p)`` of the global order."""
        check_petsc_size(3 * N)  # before anything is allocated
        self.n_global = N
        self.ranges = ownership_ranges(N, self.mpi.size)
        lo, hi = int(self.ranges[self.mpi.rank]), int(self.ranges[self.mpi.rank + 1])
        self.lo, self.hi, self.n_owned = lo, hi, hi - lo
        return lo, hi

    def _setup(self, part: SheetPart, N: int, T: int, tri_range, tri_slab, W: float, a: float):
        """Local tables from this rank's part (global indices), then the PETSc layout."""
        self.n_tri_owned = len(part.tid_own)
        tids = (part.tid_own, part.tid_ghost)

        def tri_local(t):
            pos, own = _locate(tids[0], t)
            return np.where(own, pos, self.n_tri_owned + np.searchsorted(tids[1], t))

        gtri = np.concatenate([part.tri_own, part.tri_ghost])
        refs = np.unique(np.concatenate([part.bonds.ravel(), gtri.ravel()]))
        _, own = _locate(part.owned, refs)
        self.ghosts = refs[~own]
        del refs, own
        self.file_ids = part.owned
        self.contiguous = len(part.owned) == self.n_owned and (
            self.n_owned == 0 or (part.owned[0] == self.lo and part.owned[-1] == self.hi - 1))
        self.contiguous = bool(self.mpi.allreduce(int(self.contiguous), op=_MIN()))
        self.local_to_global = np.concatenate([part.owned, self.ghosts]).astype(np.int64)
        self.n_local = len(self.local_to_global)

        def to_local(g):
            pos, own = _locate(part.owned, g)
            return np.where(own, pos, self.n_owned + np.searchsorted(self.ghosts, g))

        idx = local_index_type(max(self.n_local, len(gtri)))
        self.bonds = to_local(part.bonds).astype(idx)
        self.rest = np.ascontiguousarray(part.rest)
        self.triangles = to_local(gtri).astype(idx)
        del gtri
        Ht = tri_local(part.pairs)
        # Hinges: each is evaluated by the owner of its lower triangle (hinge-wise reference).
        mine = Ht[:, 0] < self.n_tri_owned
        self.hinges = Ht[mine].astype(idx)
        # Each owned triangle's edge-neighbours fill its slots 0, 1, 2 in hinge order.
        a_ = np.concatenate([Ht[:, 0], Ht[:, 1]])
        b_ = np.concatenate([Ht[:, 1], Ht[:, 0]])
        del Ht
        sel = a_ < self.n_tri_owned
        a_, b_ = a_[sel], b_[sel]
        order = np.argsort(a_, kind="stable")
        a_, b_ = a_[order], b_[order]
        first = np.searchsorted(a_, a_)
        nbr = np.full((self.n_tri_owned, 3), -1, dtype=idx)
        nbr[a_, np.arange(len(a_)) - first] = b_
        self.tri_neighbors = nbr
        # Rest dihedral angles (None: all zero): per owned hinge, and per owned triangle's slot.
        self.hinge_theta0 = self.nbr_theta0 = None
        if part.theta0 is not None:
            self.hinge_theta0 = np.ascontiguousarray(part.theta0[mine])
            self.nbr_theta0 = np.zeros((self.n_tri_owned, 3))
            self.nbr_theta0[a_, np.arange(len(a_)) - first] = np.concatenate([part.theta0, part.theta0])[sel][order]
        del order, sel
        self.X_owned = np.ascontiguousarray(part.X_owned)
        self.n_triangles = T
        self.tri_range = (int(tri_range[0]), int(tri_range[1]))
        self.tri_slab = np.ascontiguousarray(tri_slab, dtype=np.int64)
        self.W, self.a = W, a
        self.local_file_ids = self.local_to_global.copy()  # global vertex order (files) of each local vertex
        if not self.contiguous:  # from here on the global (PETSc) indices are the curve's
            self.ghosts = self._petsc_index(self.ghosts)
            self.local_to_global = np.concatenate([np.arange(self.lo, self.hi, dtype=np.int64), self.ghosts])
        self._build_petsc()

    def _route(self, dest, ids, rows):
        """Send ``(ids[i], rows[i])`` to rank ``dest[i]``; what this rank receives, and from whom."""
        order = np.argsort(dest, kind="stable")
        cut = np.cumsum(np.bincount(dest, minlength=self.mpi.size))[:-1]
        got = self.mpi.alltoall(list(zip(np.split(ids[order], cut), np.split(rows[order], cut))))
        src = np.repeat(np.arange(self.mpi.size), [len(g[0]) for g in got])
        return np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got]), src

    def _petsc_index(self, g):
        """Global (PETSc) index of the distinct vertices ``g``: their owner's offset plus their place there."""
        ids, _, src = self._route(self._owner_of(g), g, np.zeros(len(g)))
        ans_ids, ans, _ = self._route(src, ids, self.lo + np.searchsorted(self.file_ids, ids))
        order = np.argsort(ans_ids)
        return ans[order][np.searchsorted(ans_ids[order], g)].astype(np.int64)

    def to_file_block(self, owned_rows: np.ndarray) -> np.ndarray:
        """Rows of the owned vertices rearranged as this rank's block ``[lo, hi)`` of the global order (for files)."""
        if self.contiguous:
            return owned_rows
        owned_rows = np.asarray(owned_rows)
        ids, rows, _ = self._route(np.searchsorted(self.ranges, self.file_ids, side="right") - 1, self.file_ids,
                                   owned_rows)
        out = np.empty((self.n_owned,) + owned_rows.shape[1:], dtype=owned_rows.dtype)
        out[ids - self.lo] = rows
        return out

    def from_file_block(self, block_rows: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_file_block`: rows of the global block ``[lo, hi)`` to the owned vertices."""
        if self.contiguous:
            return block_rows
        block_rows = np.asarray(block_rows)
        ids, rows, _ = self._route(self._file_dest, np.arange(self.lo, self.hi, dtype=np.int64), block_rows)
        out = np.empty((self.n_owned,) + block_rows.shape[1:], dtype=block_rows.dtype)
        out[np.searchsorted(self.file_ids, ids)] = rows
        return out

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
        v.getArray()[:] = np.asarray(full[self.file_ids], dtype=float).ravel()
        return v

    def gather(self, v: PETSc.Vec, root: int = 0):
        """The whole (N, 3) array on ``root`` (None elsewhere); for tests and small sheets."""
        return self.gather_rows(v.getArray(readonly=True).reshape(-1, 3).copy(), root)

    def gather_rows(self, owned: np.ndarray, root: int = 0):
        """The rows of the owned vertices of every rank, as one (N, 3) array in global order on
        ``root`` (None elsewhere; collective)."""
        parts = self.mpi.gather((self.file_ids, owned), root=root)
        if parts is None:
            return None
        out = np.empty((self.n_global, 3))
        for ids, rows in parts:
            out[ids] = rows
        return out

    def balance(self) -> float:
        """Max over mean of owned vertices per rank."""
        counts = np.diff(self.ranges)
        return float(counts.max() / counts.mean())


# --------------------------------------------------------------------------- a scene's sheet
def _check_mesh(scene, sheet):
    if not math.isinf(scene.sphere_R) and sheet.W >= scene.R:
        raise PetsheetError(f"mesh {scene.mesh!r}: radius {sheet.W:g} must be < R = {scene.R:g}")
    return sheet


@event("psSheet")
def build_sheet(scene):
    """The scene's whole sheet: the lattice, or the meshio file it names (one process)."""
    return _whole_sheet(scene)


def _whole_sheet(scene):
    """:func:`build_sheet`, outside the profiling event (the distributed set-up nests it)."""
    from ..model.sheet import build_lattice, read_mesh
    from ..model.target import apply_target, build_disclination

    target = scene.target
    if target.kind == "disclination":
        return build_disclination(scene.W, scene.a, target.charge)
    if scene.mesh:
        return apply_target(_check_mesh(scene, read_mesh(scene.mesh)), target)
    return apply_target(build_lattice(scene.W, scene.a), target)


@event("psSheet")
def distribute_scene(scene, comm):
    """The scene's distributed sheet, without any rank holding the whole lattice (``psSheet`` in -log_view).

    The lattice: every rank generates its own rows and their ghosts
    (:meth:`DistributedSheet.from_lattice`).  A mesh file is
    read once, on rank 0, which sends every rank its part
    (:meth:`DistributedSheet.from_root`).  A spherical target's rest lengths and angles are
    computed by each rank for its own part; the disclinated disk is not a disk of the
    lattice, so it is built whole on rank 0 (O(N), as a mesh) and scattered the same way.
    """
    from ..errors import agree

    if not scene.mesh and scene.target.kind != "disclination":
        return DistributedSheet.from_lattice(scene.W, scene.a, comm, target=scene.target)
    mpi = comm.tompi4py()
    sheet = agree(mpi, lambda: _whole_sheet(scene) if mpi.rank == 0 else None)
    return DistributedSheet.from_root(sheet, comm)
