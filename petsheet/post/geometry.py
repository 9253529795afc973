r"""The sheet's own frame: the pole rotation and the polar coordinates every post-processing step shares.

On the sphere the Winkler energy leaves rigid rotations free, so the sheet's mean
direction :math:`\hat d` is rotated onto the pole :math:`\hat z` (Rodrigues) before the
arc radius :math:`r = R\arccos(\hat x\cdot\hat z)` and the azimuth
:math:`\theta = \operatorname{atan2}(y, x)` are taken; flat, plain polar coordinates
about the in-plane centroid.  Collective (sums over the ranks); the analysis and the
figures both take their geometry from here.
"""
from __future__ import annotations

import math

import numpy as np

from ..azimuth import azimuth


def comm_or_self(comm):
    """``comm``, or MPI.COMM_SELF when it is None (one process)."""
    if comm is None:
        from mpi4py import MPI

        return MPI.COMM_SELF
    return comm


def reduce_array(mpi, a, op="sum"):
    """Elementwise sum (min, max) of the array ``a`` over the ranks."""
    from mpi4py import MPI

    a = np.ascontiguousarray(a, dtype=float)
    if mpi.size == 1:
        return a
    out = np.empty_like(a)
    mpi.Allreduce(a, out, op={"sum": MPI.SUM, "min": MPI.MIN, "max": MPI.MAX}[op])
    return out


def pole_frame(x: np.ndarray, R: float, comm=None):
    """The map to the sheet's own frame (collective): positions in, positions out.

    On the sphere, the rotation taking the sheet's mean direction to the pole (the
    Winkler energy leaves rigid rotations free); flat, the identity.  Returns
    ``(to_pole, centre)``, ``centre`` the in-plane centroid (flat) or zero.
    """
    mpi = comm_or_self(comm)
    tot = reduce_array(mpi, np.append(x.sum(axis=0), len(x)))
    mean = tot[:3] / max(tot[3], 1.0)
    if math.isinf(R):
        return (lambda y: y), mean[:2]
    d = mean / np.linalg.norm(mean)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(d, z)
    s, c = np.linalg.norm(v), float(d @ z)
    Rm = np.eye(3)
    if s > 1e-15:  # Rodrigues rotation taking d onto z
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
        Rm = np.eye(3) + s * K + (1 - c) * K @ K
    return (lambda y: y @ Rm.T), np.zeros(2)


def polar_coordinates(x: np.ndarray, R: float, comm=None):
    """Arc radius, azimuth and pole-frame positions of ``x`` (sphere centre at the origin; collective).

    The sheet's mean direction is rotated to the pole first.  Flat: plain polar
    coordinates about the centroid.
    """
    to_pole, centre = pole_frame(x, R, comm)
    xr = to_pole(x)
    if math.isinf(R):
        c = xr[:, :2] - centre
        return np.hypot(c[:, 0], c[:, 1]), azimuth(c[:, 0], c[:, 1]), xr
    rho = np.linalg.norm(xr, axis=1)
    r = R * np.arccos(np.clip(xr[:, 2] / rho, -1.0, 1.0))
    return r, azimuth(xr[:, 0], xr[:, 1]), xr
