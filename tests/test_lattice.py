"""The lattice: exact counts, orientation, one hinge per interior edge."""
import math

import numpy as np
import pytest

from petsheet.model.sheet import build_lattice, check_orientation, from_triangles, lattice_vertices
from petsheet.errors import PetsheetError
from lattice_reference import brute_force_lattice


def test_paper_vertex_count():
    # The paper's W = 300a sheet has 326,467 vertices.
    ij, X = lattice_vertices(300.0)
    assert len(X) == 326_467


@pytest.mark.parametrize("W", [3.0, 10.0, 30.0])
def test_topology(W):
    s = build_lattice(W)
    X = s.X
    assert np.allclose(X[np.argmin(np.hypot(*X.T))], 0.0)  # one vertex at the centre
    assert np.all(np.hypot(*X.T) <= W * (1 + 1e-12))
    # Every triangle is counter-clockwise with the equilateral area.
    area2 = check_orientation(s)
    assert np.all(area2 > 0)
    assert np.allclose(area2, math.sqrt(3) / 2)
    # Bonds are unit lattice bonds, each once.
    d = X[s.bonds[:, 1]] - X[s.bonds[:, 0]]
    assert np.allclose(np.hypot(*d.T), 1.0)
    assert len(np.unique(s.bonds, axis=0)) == len(s.bonds)
    # Each interior edge (in two triangles) has exactly one hinge; boundary edges none.
    edges = np.sort(np.concatenate([s.triangles[:, [0, 1]], s.triangles[:, [1, 2]],
                                    s.triangles[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    interior = uniq[counts == 2]
    assert counts.max() == 2
    he = np.sort(s.hinge_edges, axis=1)
    assert len(he) == len(interior)
    assert len(np.unique(he, axis=0)) == len(he)
    assert np.array_equal(np.unique(he, axis=0), interior)
    # The two triangles of a hinge share exactly the hinge edge.
    for (ta, tb), e in zip(s.hinges[:50], s.hinge_edges[:50]):
        assert set(s.triangles[ta]) & set(s.triangles[tb]) == set(e)
    # Euler characteristic of a disk: V - E + F = 1.
    assert s.n_vertices - len(s.bonds) + len(s.triangles) == 1


def test_global_order_is_row_major():
    ij, X = lattice_vertices(20.0)
    key = ij[:, 1] * 10_000 + ij[:, 0]
    assert np.all(np.diff(key) > 0)


def test_mesh_reorients_and_rejects_degenerate():
    X = np.array([[0, 0], [1, 0], [0, 1], [1, 1.0]])
    s = from_triangles(X, [[0, 2, 1], [1, 2, 3]])  # first triangle clockwise
    assert np.all(check_orientation(s) > 0)
    assert len(s.hinges) == 1
    assert np.allclose(sorted(s.rest), sorted([1, 1, 1, 1, math.sqrt(2)]))
    Xd = np.array([[0, 0], [1, 0], [2, 0], [0, 1.0]])
    with pytest.raises(PetsheetError, match="zero area"):
        from_triangles(Xd, [[0, 1, 2], [0, 1, 3]])


def test_meshio_import(tmp_path):
    import meshio

    lat = build_lattice(4.0)
    X3 = np.column_stack([lat.X * 1.5, np.zeros(lat.n_vertices)])
    path = str(tmp_path / "sheet.vtu")
    meshio.write(path, meshio.Mesh(X3, [("triangle", lat.triangles)]))
    from petsheet.model.sheet import read_mesh

    s = read_mesh(path)
    assert s.n_vertices == lat.n_vertices
    assert np.allclose(s.rest, 1.5)  # rest lengths from the reference mesh
    assert len(s.hinges) == len(lat.hinges)


@pytest.mark.parametrize("W", [2.0, 6.5, 17.0])
def test_direct_lattice_topology_equals_generic(W):
    # The lattice's index-based tables are exactly those of the generic mesh builder.
    lat = build_lattice(W)
    gen = from_triangles(lat.X, lat.triangles, W=W, a=1.0, uniform_rest=1.0)
    assert np.array_equal(lat.triangles, gen.triangles)
    assert np.array_equal(lat.bonds, gen.bonds)
    key = lambda h, e: sorted(map(tuple, np.concatenate([h, e], axis=1)))  # noqa: E731
    assert key(lat.hinges, lat.hinge_edges) == key(gen.hinges, gen.hinge_edges)


# --- The sheet is the disk of the lattice: every set against a brute-force construction.
def as_sets(sheet):
    tri = {tuple(sorted(t)) for t in sheet.triangles.tolist()}
    hinge = {frozenset(map(tuple, (sorted(sheet.triangles[a]), sorted(sheet.triangles[b]))))
             for a, b in sheet.hinges.tolist()}
    return {tuple(v) for v in np.round(sheet.X, 9).tolist()}, {tuple(b) for b in sheet.bonds.tolist()}, tri, hinge


@pytest.mark.parametrize("W", [1.0, 2.5, 4.0, 7.3, 10.0, 12.6, 17.85])
def test_sheet_is_the_disk_of_the_lattice(W):
    ref = brute_force_lattice(W)
    got = as_sets(build_lattice(W))
    want = as_sets(ref)
    for name, g, w in zip(("vertices", "bonds", "triangles", "hinges"), got, want):
        assert g == w, f"{name}: {len(g)} against {len(w)} (brute force)"
    assert build_lattice(W).n_vertices == len(ref.vertices)
    assert len(build_lattice(W).hinge_edges) == len(ref.hinge_edges)


def triangle_set(X, triangles, op):
    """Triangles as sets of (rounded) transformed vertex positions."""
    Y = np.round(X @ op.T, 6) + 0.0  # + 0.0 folds -0.0
    return {frozenset(map(tuple, Y[t])) for t in triangles}


@pytest.mark.parametrize("W", [6.0, 11.4, 20.0])
def test_triangles_have_the_lattice_symmetry(W):
    s = build_lattice(W)
    c, sn = math.cos(math.pi / 3), math.sin(math.pi / 3)
    ident = triangle_set(s.X, s.triangles, np.eye(2))
    assert triangle_set(s.X, s.triangles, np.array([[c, -sn], [sn, c]])) == ident  # 60 degree rotation
    assert triangle_set(s.X, s.triangles, np.array([[-1.0, 0.0], [0.0, 1.0]])) == ident  # mirror x -> -x
    assert triangle_set(s.X, s.triangles, np.array([[1.0, 0.0], [0.0, -1.0]])) == ident  # mirror y -> -y


@pytest.mark.parametrize("W", [3.0, 9.2, 15.0])
def test_from_triangles_on_brute_force_equals_lattice(W):
    ref = brute_force_lattice(W)
    gen = from_triangles(ref.vertices, ref.triangles, W=W, a=1.0, uniform_rest=1.0)
    assert as_sets(gen) == as_sets(build_lattice(W))
    assert np.array_equal(gen.bonds, build_lattice(W).bonds)


def test_counts_at_the_papers_size():
    # W = 60a and 300a: the counts of the disk of the lattice (the brute force agrees at
    # every W it can reach; these follow from V - E + F = 1 and 3F = 2E_int + E_boundary).
    for W, counts in ((60.0, (13_057, 38_754, 25_698, 38_340)), (300.0, (326_467, 977_322, 650_856, 975_246))):
        s = build_lattice(W)
        assert (s.n_vertices, len(s.bonds), len(s.triangles), len(s.hinges)) == counts
        assert s.n_vertices - len(s.bonds) + len(s.triangles) == 1
        assert 3 * len(s.triangles) == 2 * len(s.hinges) + (len(s.bonds) - len(s.hinges))


# --- Distributed generation: each rank's part from the analytic numbering alone.
@pytest.mark.parametrize("W", [1.0, 2.5, 7.3, 17.85, 40.0])
@pytest.mark.parametrize("p", [1, 2, 3, 7])
def test_lattice_part_is_the_block_of_the_whole_sheet(W, p):
    # Every rank's generated part equals the same block cut from the whole sheet:
    # the same vertices, bonds, triangles (with their global indices), ghosts and hinges.
    from petsheet.model.sheet import LatticeRows, lattice_part, sheet_part

    s, rows = build_lattice(W), LatticeRows(W)
    assert (rows.n_vertices, rows.n_triangles) == (s.n_vertices, len(s.triangles))
    cuts = (np.arange(p + 1) * s.n_vertices) // p
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        want = sheet_part(s, lo, hi)
        got = lattice_part(rows, np.arange(lo, hi), lambda g: (g >= lo) & (g < hi))
        for f in ("owned", "X_owned", "bonds", "rest", "tid_own", "tri_own", "tid_ghost", "tri_ghost"):
            assert np.array_equal(getattr(got, f), getattr(want, f)), f
        assert len(got.pairs) == len(want.pairs)
        assert np.array_equal(np.unique(got.pairs, axis=0), np.unique(want.pairs, axis=0))
        t0, t1 = rows.triangle_range(lo, hi)
        assert np.array_equal(got.tid_own, np.arange(t0, t1))  # owned triangles: a contiguous slab


def test_global_numbering_is_64_bit():
    # W = 30,000a has 3.3e9 vertices, past int32: the last rows' ids, triangles and bonds
    # are still exact (unit bonds, equilateral counter-clockwise triangles, ids round-trip).
    from petsheet.model.sheet import LatticeRows, lattice_part

    rows = LatticeRows(30_000.0)
    N = rows.n_vertices
    assert N > 2**31 and rows.n_triangles > 2**31
    assert N == pytest.approx(math.pi * 30_000.0**2 / (math.sqrt(3) / 2), rel=1e-4)  # area / cell
    own = np.arange(N - 5000, N)
    part = lattice_part(rows, own, lambda g: g >= N - 5000)
    i, j = rows.ij(own)
    assert np.array_equal(rows.vid(i, j), own)
    x = rows.positions(*rows.ij(part.bonds.ravel())).reshape(-1, 2, 2)
    assert np.allclose(np.hypot(*(x[:, 1] - x[:, 0]).T), 1.0)
    t = rows.positions(*rows.ij(part.tri_own.ravel())).reshape(-1, 3, 2)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    assert np.allclose(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0], math.sqrt(3) / 2)
    assert part.tid_own[-1] == rows.n_triangles - 1 and part.bonds.max() == N - 1
