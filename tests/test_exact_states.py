r"""Energies of exactly known states, against references built independently of the code.

Every reference here comes from the scene's *dimensionless* inputs through the paper's
definitions (:math:`Y = 2k/\sqrt3`, :math:`B = \sqrt3\kappa/2`,
:math:`K_\mathrm{sub} = 2K/(\sqrt3 a^2)`, :math:`\epsilon = BR^2/(YW^4)`,
:math:`\chi = Y/(K_\mathrm{sub}R^2)`) and from a brute-force lattice built from
coordinates (:mod:`lattice_reference`), so that a modulus wrong by any factor, a wrong
conversion or a missing element fails:

* a flat sheet dilated uniformly by :math:`1+s`: :math:`E_\mathrm{strain} = \tfrac k2 M (sa)^2`;
* a sheet lifted uniformly by :math:`c`: :math:`E_\mathrm{sub} = \tfrac K2 N c^2`;
* the lattice mapped onto a sphere of radius :math:`\rho`: the normal of a triangle
  inscribed in a sphere points from the sphere's centre to the triangle's circumcentre
  (the plane's foot of the perpendicular), so
  :math:`E_\mathrm{bend} = \tfrac\kappa2\sum_\mathrm{hinges}|\hat c_\alpha - \hat c_\beta|^2`
  exactly, and :math:`\approx \tfrac\kappa2 H a^2/(3\rho^2)` for :math:`a \ll \rho`
  (the circumcentres of two adjacent equilateral triangles are :math:`a/\sqrt3` apart).
"""
import math

import numpy as np
import pytest
from petsc4py import PETSc

from lattice_reference import brute_force_lattice
from petsheet.discretize.dmesh import DistributedSheet
from petsheet.solve.problem import Problem
from petsheet.model.scene import parse_scene
from petsheet.model.sheet import build_lattice

W, R = 9.5, 95.0
SCENE = """
terms = {terms}
[sheet]
W = {W}
[physics]
W_over_R = {WR}
epsilon = 2e-4
chi_inv = 50
"""


def build(terms):
    s = parse_scene(SCENE.format(terms=list(terms), W=W, WR=W / R))
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_SELF)
    return s, ds, Problem(s, ds)


def moduli(k=1.0, a=1.0):
    """kappa and K from the scene's epsilon and chi_inv, by the paper's definitions."""
    Y = 2 * k / math.sqrt(3)
    B = 2e-4 * Y * W**4 / R**2  # epsilon = B R^2 / (Y W^4)
    K_sub = Y / (R**2 / 50)  # chi = Y / (K_sub R^2)
    return 2 * B / math.sqrt(3), math.sqrt(3) * a**2 * K_sub / 2


def energy_at(P, ds, x):
    """Energy parts at Cartesian positions ``x`` (measured from the pole)."""
    return P.energy_parts(ds.from_global_array(P.chart.from_cartesian(x)))


@pytest.fixture(scope="module")
def ref():
    return brute_force_lattice(W)


def test_moduli_from_dimensionless_inputs():
    s, _, _ = build(["strain", "bend", "substrate"])
    kappa, K = moduli()
    assert s.kappa == pytest.approx(kappa, rel=1e-12)
    assert s.K == pytest.approx(K, rel=1e-12)


@pytest.mark.parametrize("stretch", [1e-3, -2e-3])
def test_strain_of_a_uniformly_dilated_sheet(ref, stretch):
    s, ds, P = build(["strain"])
    x = np.column_stack([(1 + stretch) * ds.X_owned, np.zeros(ds.n_owned)])
    exact = 0.5 * 1.0 * len(ref.bonds) * stretch**2
    assert energy_at(P, ds, x)["strain"] == pytest.approx(exact, rel=1e-9)


def test_winkler_energy_of_a_uniformly_lifted_sheet(ref):
    s, ds, P = build(["substrate"])
    c = 0.03
    q = P.chart.project_plane(ds.X_owned)
    q[:, 2] = c
    _, K = moduli()
    exact = 0.5 * K * len(ref.vertices) * c**2
    assert P.energy_parts(ds.from_global_array(q))["substrate"] == pytest.approx(exact, rel=1e-12)


def sphere_map(X, rho):
    """Azimuthal-equidistant map of the plane onto the sphere of radius ``rho`` tangent
    at the pole (centre ``(0, 0, -rho)``); positions measured from the pole."""
    r = np.hypot(*X.T)
    th = np.arctan2(X[:, 1], X[:, 0])
    s = np.sin(r / rho)
    return np.column_stack([rho * s * np.cos(th), rho * s * np.sin(th), rho * (np.cos(r / rho) - 1)])


def circumcentre_normals(x, triangles, centre):
    """Unit vectors from ``centre`` to each triangle's circumcentre (3D formula)."""
    A, B, C = (x[triangles[:, i]] for i in range(3))
    a, b = A - C, B - C
    axb = np.cross(a, b)
    cc = C + np.cross(np.einsum("ij,ij->i", a, a)[:, None] * b - np.einsum("ij,ij->i", b, b)[:, None] * a,
                      axb) / (2 * np.einsum("ij,ij->i", axb, axb))[:, None]
    d = cc - centre
    return d / np.linalg.norm(d, axis=1)[:, None]


@pytest.mark.parametrize("rho", [40.0, 400.0])
def test_bending_of_the_lattice_on_a_sphere(ref, rho):
    s, ds, P = build(["bend"])
    kappa, _ = moduli()
    # The reference maps the brute-force lattice (its own vertices and triangles).
    xr = sphere_map(ref.vertices, rho)
    n = circumcentre_normals(xr, ref.triangles, np.array([0.0, 0.0, -rho]))
    ta, tb = ref.hinges.T
    exact = 0.5 * kappa * np.sum((n[ta] - n[tb]) ** 2)
    # Its small-triangle limit: H hinges, circumcentres a/sqrt(3) apart.
    assert exact == pytest.approx(0.5 * kappa * len(ref.hinges) / (3 * rho**2), rel=2 * (W / rho) ** 2)
    # The two lattices share the vertex order (row-major), so the positions are the same.
    assert np.allclose(ds.X_owned, ref.vertices)
    assert energy_at(P, ds, sphere_map(ds.X_owned, rho))["bend"] == pytest.approx(exact, rel=1e-9)
