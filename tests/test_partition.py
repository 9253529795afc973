"""Partitions: the Hilbert order, and the ghost counts the partition table is computed from."""
import os
import sys

import numpy as np
import pytest

from conftest import ROOT
from petsheet.discretize.dmesh import curve_owner, hilbert_key
from petsheet.model.sheet import LatticeRows, lattice_part


@pytest.mark.parametrize("order", [1, 2, 5])
def test_hilbert_curve_is_a_path_through_every_cell(order):
    # The defining properties: a bijection of the 2^k x 2^k cells onto 0 .. 4^k - 1, and
    # cells of consecutive index share a side.
    n = 2**order
    x, y = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    d = hilbert_key(x.ravel(), y.ravel(), order)
    assert np.array_equal(np.sort(d), np.arange(n * n))
    o = np.argsort(d)
    step = np.abs(np.diff(x.ravel()[o])) + np.abs(np.diff(y.ravel()[o]))
    assert np.all(step == 1)


def _partition_table():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import partition_table

    return partition_table


@pytest.mark.parametrize("W", [7.3, 30.0])
@pytest.mark.parametrize("p", [2, 3, 8])
@pytest.mark.parametrize("order", ["rows", "curve"])
def test_table_counts_the_ghosts_the_distributed_sheet_takes(W, p, order):
    # The stencil count of benchmarks/partition_table.py against each rank's part built
    # from its owned set (lattice_part): the same ghosts, rank by rank.
    rows = LatticeRows(W)
    N = rows.n_vertices
    owner = ((np.arange(N) * p) // N).astype(np.int32) if order == "rows" else curve_owner(rows, p)
    assert np.bincount(owner, minlength=p).max() - np.bincount(owner, minlength=p).min() <= 1
    got = _partition_table().ghost_counts(rows, owner, p, chunk=97)
    for r in range(p):
        part = lattice_part(rows, np.flatnonzero(owner == r), lambda g: owner[g] == r)
        refs = np.unique(np.concatenate([part.bonds.ravel(), part.tri_own.ravel(), part.tri_ghost.ravel()]))
        assert got[r] == int((owner[refs] != r).sum())


def test_curve_blocks_have_fewer_ghosts_at_many_ranks():
    # At p = 64 on W = 60a (200 owned vertices per rank), row bands' ghosts reach the
    # owned count while compact patches stay near their perimeter.
    rows = LatticeRows(60.0)
    N, p = rows.n_vertices, 64
    pt = _partition_table()
    band = pt.ghost_counts(rows, ((np.arange(N) * p) // N).astype(np.int32), p)
    curve = pt.ghost_counts(rows, curve_owner(rows, p), p)
    assert band.max() > 0.9 * N / p
    assert curve.max() < 0.6 * band.max()
