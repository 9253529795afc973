r"""The compiled energy kernel: the same terms as :mod:`petsheet.energy.terms`, in C.

:math:`E_\mathrm{strain} = \frac{k}{2}\sum (|x_a-x_b|-\ell_{ab})^2` and
:math:`E_\mathrm{bend} = \frac{\kappa}{2}\sum |n_\alpha-n_\beta|^2` with their
exact gradients (with rest dihedral angles, a curved target: ``ps_bend_rest``), plus the chart map of :mod:`petsheet.discretize.chart`, computed in
``petsheet/energy/_ckernel.c``.  pip compiles it when the package is installed; it is
loaded with ctypes, so nothing is compiled at run time.  Work arrays are
allocated once per term, so an evaluation allocates nothing large.
"""
from __future__ import annotations

import ctypes
import importlib.util

import numpy as np

from . import terms as energy

_lib = None


def _load():
    global _lib
    if _lib is None:
        spec = importlib.util.find_spec("petsheet.energy._ckernel")
        if spec is None or spec.origin is None:
            _lib = False
            return _lib
        lib = ctypes.CDLL(spec.origin)
        P, I, D = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
        lib.ps_strain.argtypes = [I, P, P, D, P, P]
        lib.ps_strain.restype = D
        lib.ps_bend.argtypes = [I, P, I, P, D, P, P, P, P, D, P]
        lib.ps_bend_rest.argtypes = [I, P, I, P, P, P, D, P, P, P, P, D, P]
        lib.ps_bend_rest.restype = D
        lib.ps_count_bad.argtypes = [I, P, P, P, P, D]
        lib.ps_count_bad.restype = I
        lib.ps_bend.restype = D
        lib.ps_chart_map.argtypes = [I, D, P, P, P, P]
        lib.ps_chart_map.restype = None
        lib.ps_chart_pullback.argtypes = [I, D, P, P, D, P]
        lib.ps_chart_pullback.restype = D
        lib.ps_quadric_map.argtypes = [I, D, D, P, P, P, P]
        lib.ps_quadric_map.restype = None
        lib.ps_quadric_pullback.argtypes = [I, D, D, P, P, D, P]
        lib.ps_quadric_pullback.restype = D
        lib.ps_hessian_cartesian.argtypes = [I, P, P, D, P, I, P, P, P, P, D, P, P, ctypes.c_int, P]
        lib.ps_hessian_cartesian.restype = None
        lib.ps_hessian_bend_rest.argtypes = [I, P, P, P, P, P, P, D, P, P, ctypes.c_int, P]
        lib.ps_hessian_bend_rest.restype = None
        lib.ps_hessian_pullback.argtypes = [I, P, P, P, P, P]
        lib.ps_hessian_pullback.restype = None
        _lib = lib
    return _lib


def available() -> bool:
    """True when the compiled kernel is built and loadable."""
    return bool(_load())


def _ptr(a: np.ndarray):
    return a.ctypes.data


def _check(x, g):
    """The C loops read ``x`` and write ``g`` as packed (n, 3) doubles: anything else is refused."""
    for name, a in (("positions", x), ("gradient", g)):
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous
                and a.ndim == 2 and a.shape[1] == 3):
            raise TypeError(f"compiled kernel: the {name} must be a C-contiguous float64 (n, 3) array, "
                            f"got {getattr(a, 'dtype', type(a))} {getattr(a, 'shape', '')}")
    if g.shape[0] < x.shape[0]:
        raise ValueError(f"compiled kernel: gradient has {g.shape[0]} rows for {x.shape[0]} positions")


INT32_MAX = 2**31 - 1


def _indices(a, what):
    """``a`` as the kernel's C ``int`` indices: refused, not wrapped, past 2^31 - 1."""
    a = np.asarray(a)
    if a.size and (a.max() > INT32_MAX or a.min() < -1):
        raise ValueError(f"compiled kernel: {what} index {int(a.max())} does not fit the kernel's 32-bit "
                         "indices; use the numpy reference (kernel = \"numpy\")")
    return np.ascontiguousarray(a, dtype=np.int32)


class Strain(energy.Strain):
    """:class:`petsheet.energy.terms.Strain` evaluated by the compiled kernel."""

    def __init__(self, k, bonds, rest):
        super().__init__(k, _indices(bonds, "bond"), rest)

    def energy_gradient(self, x, g):
        _check(x, g)
        return _load().ps_strain(len(self.bonds), _ptr(self.bonds), _ptr(self.rest), self.k, _ptr(x), _ptr(g))


class Bend(energy.Bend):
    """:class:`petsheet.energy.terms.Bend` evaluated triangle-wise by the compiled kernel.

    Each owned triangle takes half of each of its hinges (``neighbors``: its
    edge-neighbours, -1 at the boundary), so the sum over ranks is the hinge sum.
    """

    def __init__(self, kappa, triangles, hinges, neighbors, R=float("inf"), theta0=None, nbr_theta0=None):
        super().__init__(kappa, _indices(triangles, "triangle"), hinges, R, theta0)
        self.tri32 = self.tri
        self.nbr = _indices(neighbors, "triangle-neighbour")
        nt = len(self.tri32)
        self._n = np.empty((nt, 3))
        self._a = np.empty(nt)
        self._bad = ctypes.c_int64(0)
        if (theta0 is None) != (nbr_theta0 is None):
            raise ValueError("compiled Bend: rest angles per hinge and per neighbour slot go together")
        if nbr_theta0 is not None:  # cos and sin of each neighbour slot's rest angle
            self._c0 = np.ascontiguousarray(np.cos(nbr_theta0), dtype=float)
            self._s0 = np.ascontiguousarray(np.sin(nbr_theta0), dtype=float)

    def energy_gradient(self, x, g):
        _check(x, g)
        if self.theta0 is None:
            E = _load().ps_bend(len(self.tri32), _ptr(self.tri32), len(self.nbr), _ptr(self.nbr),
                                self.kappa, _ptr(x), _ptr(self._n), _ptr(self._a), _ptr(g),
                                self.inv_R, ctypes.byref(self._bad))
        else:
            E = _load().ps_bend_rest(len(self.tri32), _ptr(self.tri32), len(self.nbr), _ptr(self.nbr),
                                     _ptr(self._c0), _ptr(self._s0), self.kappa, _ptr(x), _ptr(self._n),
                                     _ptr(self._a), _ptr(g), self.inv_R, ctypes.byref(self._bad))
        self.n_bad = int(self._bad.value)
        return E


def count_bad(triangles, x, inv_R, work=None):
    """Degenerate or inverted triangles (compiled); see :func:`petsheet.energy.terms.count_bad`."""
    tri = np.ascontiguousarray(triangles, dtype=np.int32)
    n, a = (np.empty((len(tri), 3)), np.empty(len(tri))) if work is None else work
    return int(_load().ps_count_bad(len(tri), _ptr(tri), _ptr(x), _ptr(n), _ptr(a), inv_R))


def chart_map(R: float, q: np.ndarray, x: np.ndarray, zero: np.ndarray | None = None,
              inv_s: np.ndarray | None = None):
    """``x = chart(q)`` for a finite ``R``, in C; zeroes ``zero`` (same shape) on the way
    and keeps ``1/s`` per vertex in ``inv_s`` (for :func:`chart_pullback`) when given."""
    _load().ps_chart_map(len(q), R, _ptr(q), _ptr(x), None if zero is None else _ptr(zero),
                         None if inv_s is None else _ptr(inv_s))


def chart_pullback(R: float, q: np.ndarray, g: np.ndarray, K: float = 0.0,
                   inv_s: np.ndarray | None = None) -> float:
    """Pull ``g`` back to solver coordinates in place; with ``K`` add K/2 h^2 (returned).

    ``inv_s``: the ``1/s`` that :func:`chart_map` kept at the same ``q`` (or None)."""
    return _load().ps_chart_pullback(len(q), R, _ptr(q), _ptr(g), K, None if inv_s is None else _ptr(inv_s))


def quadric_map(a: float, b: float, q: np.ndarray, x: np.ndarray, zero: np.ndarray | None = None,
                inv_w: np.ndarray | None = None):
    """``x = chart(q)`` of the quadric chart (curvatures ``a = 1/R1``, ``b = 1/R2``), in C;
    ``zero`` and ``inv_w`` (``1/|N|`` kept per vertex) as in :func:`chart_map`."""
    _load().ps_quadric_map(len(q), a, b, _ptr(q), _ptr(x), None if zero is None else _ptr(zero),
                           None if inv_w is None else _ptr(inv_w))


def quadric_pullback(a: float, b: float, q: np.ndarray, g: np.ndarray, K: float = 0.0,
                     inv_w: np.ndarray | None = None) -> float:
    """The quadric chart's pull-back of ``g`` in place; with ``K`` add K/2 h^2 (returned)."""
    return _load().ps_quadric_pullback(len(q), a, b, _ptr(q), _ptr(g), K, None if inv_w is None else _ptr(inv_w))


def hessian_cartesian(strain, bend, pb, ph, x, Hx, gauss_newton=False):
    """Add the strain and bend Hessian blocks into their pair slots ``Hx`` (P, 3, 3), in C.

    ``strain``/``bend``: ``(bonds, rest, k)`` and ``(tri, ha, hb, slot, kappa)`` as
    contiguous int32/float64 arrays, or None; ``pb``/``ph``: int64 pair index of each
    element block (see :class:`petsheet.energy.hessian.Hessian`); ``gauss_newton``: the
    positive semi-definite part only."""
    z = np.zeros(1, dtype=np.int32)
    bonds, rest, k = strain if strain is not None else (z, np.zeros(1), 0.0)
    tri, ha, hb, slot, kappa = bend if bend is not None else (z, z, z, z, 0.0)
    nb = len(rest) if strain is not None else 0
    nh = len(ha) if bend is not None else 0
    _load().ps_hessian_cartesian(nb, _ptr(bonds), _ptr(rest), k, _ptr(pb), nh, _ptr(tri), _ptr(ha), _ptr(hb),
                                 _ptr(slot), kappa, _ptr(ph), _ptr(x), int(gauss_newton), _ptr(Hx))


def hessian_bend_rest(bend, ph, x, Hx, gauss_newton=False):
    """Add the Hessian blocks of bending with rest angles into their pair slots ``Hx``, in C.

    ``bend``: ``(tri, ha, hb, slot, c0, s0, kappa)`` contiguous int32/float64 arrays (``c0``,
    ``s0``: cosine and sine of each hinge's rest angle); ``ph``: see :func:`hessian_cartesian`."""
    tri, ha, hb, slot, c0, s0, kappa = bend
    _load().ps_hessian_bend_rest(len(ha), _ptr(tri), _ptr(ha), _ptr(hb), _ptr(slot), _ptr(c0), _ptr(s0), kappa,
                                 _ptr(ph), _ptr(x), int(gauss_newton), _ptr(Hx))


def hessian_pullback(pr, pc, J, Hx, Hq):
    """``Hq[p] = J[pr[p]]^T Hx[p] J[pc[p]]`` for every pair, in C."""
    _load().ps_hessian_pullback(len(pr), _ptr(pr), _ptr(pc), _ptr(J), _ptr(Hx), _ptr(Hq))
