"""Ghost fraction and balance of the partitions themselves, no solve: ``python benchmarks/partition_table.py W [W ...] [--p=2,4,...]``.

For each W and p = 2, 4, ..., 1024 and both orders (row bands: contiguous blocks of
the global row-major order; curve: contiguous blocks of the Hilbert order,
:func:`petsheet.discretize.dmesh.curve_owner`), every vertex's owner is computed, then
the ghosts of each rank exactly as :class:`~petsheet.discretize.dmesh.DistributedSheet`
takes them: the vertices, owned elsewhere, of its owned bonds (owner of the lower
vertex), of its owned triangles (owner of the lowest vertex) and of their
edge-neighbours.  A vertex ``v`` is a ghost of the owners of the anchors of the
elements around it, a fixed stencil of lattice offsets, so the count runs in chunks
of vertices in O(chunk) memory.  Prints one JSON line per (W, order, p) with the
largest and mean ghost count over owned count, the owned-vertex balance and the
owned-triangle balance (max over mean).
"""
import json
import sys
import time

import numpy as np

from petsheet.discretize.dmesh import curve_positions
from petsheet.model.sheet import LatticeRows

# Triangles holding vertex (i, j): up triangles anchored at (0,0), (-1,0), (0,-1);
# down triangles anchored at (0,0), (0,-1), (1,-1).  Neighbours: of up(a) the downs at
# a+(1,-1), a, a+(1,0); of down(a) the ups at a, a+(-1,1), a+(-1,0).
UP_AT = [(0, 0), (-1, 0), (0, -1)]
DN_AT = [(0, 0), (0, -1), (1, -1)]
NB_OF_UP = [(1, -1), (0, 0), (1, 0)]
NB_OF_DN = [(0, 0), (-1, 1), (-1, 0)]


def anchors(rows, i, j):
    """(anchor vertex id or -1) columns: the owners of these need vertex (i, j)."""
    cols = []
    for kind, at in (("up", UP_AT), ("dn", DN_AT)):
        for di, dj in at:
            ai, aj = i + di, j + dj
            has = (rows.has_up if kind == "up" else rows.has_dn)(ai, aj)
            cols.append(np.where(has, rows.vid(ai, aj), -1))
            for ni, nj in (NB_OF_UP if kind == "up" else NB_OF_DN):
                bi, bj = ai + ni, aj + nj
                nb = (rows.has_dn if kind == "up" else rows.has_up)(bi, bj)
                cols.append(np.where(has & nb, rows.vid(bi, bj), -1))
    # Bonds (lo, v): lo to the left (bond right), down-right (bond up-left), below (bond up),
    # each kept where a triangle holds it.
    for (di, dj), held in (((-1, 0), rows.has_up(i - 1, j) | rows.has_dn(i, j - 1)),
                           ((1, -1), rows.has_dn(i + 1, j - 1) | rows.has_up(i, j - 1)),
                           ((0, -1), rows.has_up(i, j - 1) | rows.has_dn(i, j - 1))):
        cols.append(np.where(held, rows.vid(i + di, j + dj), -1))
    return np.stack(cols, axis=1)


def _ghosts_in_chunk(a, owner_of_anchor, mine, p):
    o = np.where(a >= 0, owner_of_anchor, -1)
    o = np.where(o == mine[:, None], -1, o)
    o = o[(o >= 0).any(axis=1)]  # most vertices are needed by their owner alone
    o.sort(axis=1)
    new = (o >= 0) & np.concatenate([np.ones((len(o), 1), bool), o[:, 1:] != o[:, :-1]], axis=1)
    return np.bincount(o[new], minlength=p)


def ghost_counts(rows, owner, p, chunk=1_000_000):
    """Ghosts of every rank under ``owner`` (one owner array)."""
    return table_counts(rows, {p: owner}, chunk)[p][0]


def table_counts(rows, owners, chunk=1_000_000):
    """``{key: (ghosts per rank, owned triangles per rank)}`` for several owner arrays in one pass.

    The stencil of a chunk of vertices is computed once and read under every partition.
    """
    N = rows.n_vertices
    out = {key: (np.zeros(int(o.max()) + 1, dtype=np.int64), np.zeros(int(o.max()) + 1)) for key, o in owners.items()}
    for g0 in range(0, N, chunk):
        g = np.arange(g0, min(N, g0 + chunk), dtype=np.int64)
        i, j = rows.ij(g)
        a = anchors(rows, i, j)
        a0 = np.maximum(a, 0)
        ntri = rows.has_up(i, j).astype(float) + rows.has_dn(i, j)
        for key, owner in owners.items():
            gh, tri = out[key]
            gh += _ghosts_in_chunk(a, owner[a0], owner[g], len(gh))
            tri += np.bincount(owner[g], weights=ntri, minlength=len(tri))
    return out


def main(Ws, ps=tuple(2**k for k in range(1, 11))):
    for W in Ws:
        t0 = time.perf_counter()
        rows = LatticeRows(W)
        N = rows.n_vertices
        pos = curve_positions(rows)
        owners = {}
        for p in ps:
            owners[("rows", p)] = ((np.arange(N, dtype=np.int64) * p) // N).astype(np.int16)
            owners[("curve", p)] = ((pos * p) // N).astype(np.int16)
        del pos
        counts = table_counts(rows, owners)
        for (name, p), (gh, tri) in counts.items():
            owned = np.bincount(owners[(name, p)], minlength=p)
            print(json.dumps({"W": W, "n_vertices": N, "order": name, "p": p,
                              "ghost_over_owned_max": float((gh / owned).max()),
                              "ghost_over_owned_mean": float(gh.sum() / owned.sum()),
                              "ghost_max": int(gh.max()), "owned_mean": float(owned.mean()),
                              "vertex_balance": float(owned.max() / owned.mean()),
                              "triangle_balance": float(tri.max() / tri.mean()),
                              "seconds_for_W": round(time.perf_counter() - t0, 1)}), flush=True)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--p=")]
    ps = [a for a in sys.argv[1:] if a.startswith("--p=")]
    main([float(w) for w in args], *([tuple(int(p) for p in ps[0][4:].split(","))] if ps else []))
