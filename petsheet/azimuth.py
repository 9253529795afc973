r"""Azimuthal measures of a field on the sheet: the bin of an azimuth and Fourier sums over vertices.

For vertices at reference positions :math:`X_\alpha` (the sheet's centre at the origin)
with azimuths :math:`\theta_\alpha = \operatorname{atan2}(Y_\alpha, X_\alpha)`:

* the bin of :math:`\theta` among :math:`n` equal bins, :math:`\lfloor(\theta + \pi)\,n/2\pi\rfloor`
  (periodic, with a point on a bin's edge sent to the bin above it: :func:`azimuth_bin`);
* the Fourier sum :math:`c_m = \sum_\alpha f_\alpha e^{-im\theta_\alpha}` over the whole
  sheet, the centre left out (:func:`fourier`), and from it the azimuthal number of a
  mode, the bare state's symmetry breaking and the edge wrinkles.

The sums are collective over ``comm`` (an mpi4py communicator: anything with
``allreduce``/``allgather``).  This module imports numpy only: the eigen-solve, the
threshold study and the analysis all take their azimuths from here.
"""
from __future__ import annotations

import math

import numpy as np


def azimuth(x, y) -> np.ndarray:
    """The azimuth ``atan2(y, x)`` in (-pi, pi] of points about the origin: the one every measure here takes."""
    return np.arctan2(y, x)


#: A point within this fraction of a bin of a bin's edge is on the edge: round-off in the
#: azimuth is ~1e-16 rad, i.e. <= 1e-13 of a bin for the 4096 bins of a W = 300a annulus.
EDGE_TOL = 1e-9


def azimuth_bin(theta, n):
    """The bin ``floor((theta + pi) / (2 pi) n)`` of each azimuth, periodic, and fixed on an edge.

    A symmetric state puts vertices exactly on the lattice's mirror lines (theta = 0,
    +-pi/2, pi lie on bin edges), where ulp-level differences in theta would pick the
    bin: numpy's ``arctan2`` takes its SIMD or its C-library path depending on where the
    output lands in memory (the two differ by up to 2 ulp), and a reduction's order
    depends on the rank count.  So a point goes to the bin above an edge it lies on
    within :data:`EDGE_TOL`, and theta = pi and -pi to the same bin 0.
    """
    u = (np.asarray(theta, dtype=float) + math.pi) / (2 * math.pi) * n
    k = np.rint(u)
    u = np.where(np.abs(u - k) <= EDGE_TOL, k, u)
    return np.mod(np.floor(u).astype(np.int64), n)


def fourier(X: np.ndarray, f: np.ndarray, comm, ms: np.ndarray) -> np.ndarray:
    """``sum_alpha f_alpha exp(-i m theta_alpha)`` over the whole sheet, the centre left out (collective).

    The centre's azimuth is undefined (it would add its value to every m).  No bin-edge
    guard is needed here, unlike :func:`azimuth_bin`: the sum is continuous in theta, so
    the ulp-level differences of ``arctan2`` move ``c_m`` by as little, where a bin index
    jumps by one.
    """
    off = np.hypot(X[:, 0], X[:, 1]) > 1e-9 * max(float(np.abs(X).max(initial=0.0)), 1.0)
    th = azimuth(X[off, 0], X[off, 1])
    c = np.exp(-1j * np.outer(ms, th)) @ f[off] if off.any() else np.zeros(len(ms), dtype=complex)
    return comm.allreduce(c)


def azimuthal_number(X: np.ndarray, dh: np.ndarray, comm, m_max: int = 200) -> int:
    """The m >= 0 maximising |sum dh exp(-i m theta)| over the whole sheet (collective)."""
    ms = np.arange(m_max + 1)
    return int(ms[np.argmax(np.abs(fourier(X, dh, comm, ms)))])


#: A bare state's largest azimuthal component the lattice's symmetry forbids, relative to sum |h|.
BARE_TOL = 1e-6


def asymmetry(X: np.ndarray, h: np.ndarray, comm, m_max: int = 200) -> float:
    r"""How far ``h`` breaks the hexagonal lattice's symmetry (C6v): 0 for the bare state (collective).

    A function invariant under the rotations by 60 degrees has azimuthal components
    :math:`c_m = \sum h\,e^{-im\theta}` only at multiples of 6, and one invariant under the
    reflection :math:`y \to -y` has them real.  Returned: the largest :math:`|c_m|` (m not a
    multiple of 6) or :math:`|\mathrm{Im}\,c_m|` (a multiple), over :math:`\sum |h|`.  On
    the lattice the *bare* state is the symmetric one, not an axisymmetric one: the cut
    disk's six-fold edge forces the multiples of 6 (strongly near a threshold).
    """
    ms = np.arange(1, m_max + 1)
    c = fourier(X, h, comm, ms)
    total = comm.allreduce(float(np.abs(h).sum()))
    broken = np.where(ms % 6 == 0, np.abs(c.imag), np.abs(c))
    return float(broken.max() / total) if total > 0 else 0.0


#: Edge wrinkles (:func:`edge_wrinkles`) count as a departure from the bare branch above
#: max(WRINKLE_GROWTH x those of the last bare point, WRINKLE_TOL).  On small sheets the
#: lattice's own six-fold edge keeps them at 0.35-0.8 on the bare branch, and the test is inert.
WRINKLE_TOL = 0.1
WRINKLE_GROWTH = 3.0


def edge_wrinkles(X: np.ndarray, h: np.ndarray, comm, m_max: int = 200) -> float:
    """The largest ``|sum h exp(-i m theta)|`` over m = 7..m_max at the edge (r > 0.8 r_max), over
    ``sum |h|`` there (collective): wrinkles the symmetry allows (m a multiple of 6, the cosine)
    show here and not in :func:`asymmetry` (0.68 at m = 42 for such a state at W = 100a, against
    <= 0.014 on the bare branch)."""
    r = np.hypot(X[:, 0], X[:, 1])
    r_max = max(comm.allgather(float(r.max(initial=0.0))))
    edge = r > 0.8 * r_max
    ms = np.arange(7, m_max + 1)
    c = fourier(X[edge], h[edge], comm, ms)
    total = comm.allreduce(float(np.abs(h[edge]).sum()))
    return float(np.abs(c).max() / total) if total > 0 else 0.0
