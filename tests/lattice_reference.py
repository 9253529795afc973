"""A brute-force disk of the triangular lattice, built from coordinates only.

Nothing here uses axial indices or petsheet: the vertices are the lattice points
``a (i + j/2, j sqrt(3)/2)`` within ``W``; bonds are the pairs at distance ``a``
(all pairs compared); triangles are the triples of mutually bonded vertices; hinges
are the pairs of triangles that share two vertices.  It is O(N^2) and meant for
sheets of a few thousand vertices.
"""
from dataclasses import dataclass
from itertools import combinations

import numpy as np


@dataclass
class Reference:
    vertices: np.ndarray  # (N, 2), row-major: by y, then x
    bonds: np.ndarray  # (M, 2) sorted pairs, sorted
    triangles: np.ndarray  # (T, 3) counter-clockwise
    hinges: np.ndarray  # (H, 2) triangle pairs
    hinge_edges: np.ndarray  # (H, 2) sorted vertex pairs

    @property
    def X(self):
        return self.vertices


def brute_force_lattice(W, a=1.0):
    n = int(2 * W / a) + 3
    pts = [(a * (i + j / 2), a * j * np.sqrt(3) / 2) for j in range(-n, n + 1) for i in range(-2 * n, 2 * n + 1)]
    pts = [p for p in pts if p[0] ** 2 + p[1] ** 2 <= W * W * (1 + 1e-12)]
    pts.sort(key=lambda p: (round(p[1] / a, 6), p[0]))
    X = np.array(pts)
    d = np.hypot(X[:, None, 0] - X[None, :, 0], X[:, None, 1] - X[None, :, 1])
    nb = np.abs(d - a) < 1e-6 * a
    bonds = np.array(sorted((i, j) for i, j in zip(*np.nonzero(nb)) if i < j), dtype=np.int64).reshape(-1, 2)
    adj = [set(np.flatnonzero(row)) for row in nb]
    tris = sorted({tuple(sorted((i, j, k))) for i, j in bonds for k in adj[i] & adj[j]})
    T = np.array(tris, dtype=np.int64).reshape(-1, 3)
    e1, e2 = X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    T[cw] = T[cw][:, [0, 2, 1]]
    by_edge = {}
    for t, tri in enumerate(T):
        for u, v in combinations(sorted(tri), 2):
            by_edge.setdefault((u, v), []).append(t)
    pairs = sorted((tuple(ts), e) for e, ts in by_edge.items() if len(ts) == 2)
    hinges = np.array([p for p, _ in pairs], dtype=np.int64).reshape(-1, 2)
    hinge_edges = np.array([e for _, e in pairs], dtype=np.int64).reshape(-1, 2)
    return Reference(X, bonds, T, hinges, hinge_edges)
