r"""Scene files: what a run models, validated into one typed :class:`Scene`.

A scene is a TOML document.  It names the energy terms and the confinement, the
sheet, the physical parameters and the solver settings.  Parameters come either
as lattice constants or as the paper's dimensionless groups; each form is
converted to the other:

.. math::

    Y = \frac{2k}{\sqrt 3},\quad B = \frac{\sqrt 3}{2}\kappa,\quad
    K_\mathrm{sub} = \frac{2K}{\sqrt 3 a^2},\quad
    \epsilon = \frac{B R^2}{Y W^4},\quad \chi = \frac{Y}{K_\mathrm{sub} R^2},

and the sheet thickness :math:`t = \sqrt{12(1-\nu^2) B / Y}` with the lattice's
:math:`\nu = 1/3`.  The predictions a scene reports (the bare energy, ITFT's wavelength
and core radius) come from :mod:`petsheet.theory`.

Every problem is a :class:`~petsheet.errors.PetsheetError` whose message names
the key and the allowed range.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

from .. import theory
from ..errors import PetsheetError
from ..results import Confinement, SolverType

TERMS = ("strain", "bend", "substrate")
CONFINEMENTS = Confinement.values()
NU_LATTICE = 1.0 / 3.0
#: The implementations of the energy terms: the compiled kernel and the numpy reference.
KERNELS = ("c", "numpy")
#: The substrate's shapes (``[topography] kind``): the sphere of radius R (R = inf: flat),
#: the plane, and the quadric z = x^2/(2 R1) + y^2/(2 R2) through the apex.
TOPOGRAPHIES = ("sphere", "plane", "quadric")

@dataclass(frozen=True)
class Key:
    """One row of the scene schema: a key's type, default, allowed values and meaning.

    Validation is generated from the row (:meth:`check`): the type (an integer is a
    float, a bool is neither), then NaN, the range (``minimum``, ``exclusive``,
    ``maximum``, ``infinite``) and the ``choices``.  Each failure is one line naming
    the key and the allowed values.
    """

    type: type
    default: Any
    meaning: str
    minimum: Optional[float] = None
    exclusive: bool = False  # the minimum itself is out of range (> rather than >=)
    maximum: Optional[float] = None  # exclusive (W_over_R < 1)
    infinite: bool = False  # inf is in range
    choices: Optional[tuple] = None
    unit: str = ""

    @property
    def allowed(self) -> str:
        """The allowed values, as the messages and ``petsheet keys`` state them."""
        if self.choices is not None:
            return f"one of {', '.join(map(str, self.choices))}"
        if self.type in (float, int) and self.minimum is not None:
            lo = f"{'>' if self.exclusive else '>='} {self.minimum:g}"
            if self.maximum is not None:
                lo = f"in {'(' if self.exclusive else '['}{self.minimum:g}, {self.maximum:g})"
            return lo + (", or inf" if self.infinite else "") + (f", in units of {self.unit}" if self.unit else "")
        return {str: "a string", bool: "true or false", dict: "a table", list: "a list",
                int: "an integer", float: "a number"}[self.type]

    def check(self, where: str, value):
        """Raise the one-line PetsheetError of a value this row does not allow."""
        typ = self.type
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)) if typ is float else (
            isinstance(value, int) and not isinstance(value, bool)) if typ is int else isinstance(value, typ)
        if not ok:
            _fail(f"'{where}' = {value!r} has the wrong type: must be {self.allowed}")
        if typ is float and math.isnan(value):
            _fail(f"'{where}' is nan: must be {self.allowed}")
        if self.choices is not None and value not in self.choices:
            _fail(f"'{where}' = {value!r} is invalid: must be one of {list(self.choices)}")
        if typ in (float, int) and self.minimum is not None:
            bad = value < self.minimum or (self.exclusive and value == self.minimum) or (
                self.maximum is not None and value >= self.maximum) or (math.isinf(value) and not self.infinite)
            if bad:
                _fail(f"'{where}' = {value!r} is out of range: must be {self.allowed}")

    def describe(self) -> str:
        """The default, as ``petsheet keys`` prints it."""
        return "(none)" if self.default is None else _toml_value(self.default)


_TABLE = Key(dict, None, "a table")
_SOLVER_TYPE = ("a TAO type such as bqnls, blmvm, lmvm, bncg, bntr, or 'lbfgs' (petsheet's L-BFGS; bqnls on a "
                "stamp), 'newton' (petsheet's Newton-Krylov configuration) or 'hybrid' (lbfgs, or bqnls on a stamp, then newton), "
                "or 'auto' (lbfgs; bqnls on a stamp; hybrid when paper_gtol > 0)")

# The schema of a scene document: section -> key -> its row.  Validation, the defaults
# and ``petsheet keys`` (the reference docs' table) are generated from it.  A section or
# key is added here, with its range and meaning, and build_scene reads it.
SCHEMA: Dict[str, Dict[str, Key]] = {
    "": {
        "name": Key(str, "scene", "the scene's name, for the log and the result file"),
        "terms": Key(list, list(TERMS), f"the energy terms, a list drawn from {list(TERMS)}"),
        "confinement": Key(str, "none", "none, a stamp (two shells, needs physics.delta) or penalty walls "
                           "(physics.delta, physics.K_w)", choices=CONFINEMENTS),
        "kernel": Key(str, "c", "the energy kernel: c (compiled) or numpy (the reference, about 19x slower)",
                      choices=KERNELS),
        "sheet": _TABLE, "topography": _TABLE, "physics": _TABLE, "solver": _TABLE, "output": _TABLE,
    },
    "sheet": {
        "W": Key(float, 40.0, "the stencil radius (default 40 a; a mesh's W is its own radius)", minimum=0,
                 exclusive=True, unit="a"),
        "a": Key(float, 1.0, "the lattice spacing", minimum=0, exclusive=True),
        "mesh": Key(str, None, "a path to a triangulated planar sheet meshio reads (instead of the lattice)"),
        "perturbation": Key(float, 0.0, "the amplitude of the seeded uniform noise on the initial state",
                            minimum=0, unit="a"),
        "seed": Key(int, 0, "the noise's seed", minimum=0),
        "restart": Key(str, None, "a path to an earlier petsheet result file to start from"),
        "target": Key(str, "flat", "the sheet's rest geometry: flat, sphere or disclination"),
        "R_target": Key(float, None, "the target sphere's signed radius, |R_target| > W (target = 'sphere')"),
        "charge": Key(int, None, "+1 (five-fold: a 60 degree wedge removed) or -1 (seven-fold: one inserted) "
                      "(target = 'disclination')"),
    },
    "topography": {
        # kind's choices are checked by _topography, which names the closest one
        "kind": Key(str, "sphere", f"the substrate's shape, one of {list(TOPOGRAPHIES)}"),
        "R": Key(float, None, "the sphere's radius, > W, or inf for a flat substrate (kind = 'sphere'; "
                 "physics.R is its shorthand)", minimum=0, exclusive=True, infinite=True),
        "R1": Key(float, None, "a signed principal radius, nonzero, or +-inf (kind = 'quadric')"),
        "R2": Key(float, None, "a signed principal radius, nonzero, or +-inf (kind = 'quadric')"),
    },
    "physics": {
        "k": Key(float, 1.0, "the spring constant", minimum=0, exclusive=True),
        "kappa": Key(float, 0.0, "the hinge stiffness (0 drops the bending term); or epsilon", minimum=0),
        "epsilon": Key(float, None, "the bendability B R^2 / (Y W^4); or kappa", minimum=0, exclusive=True),
        "K": Key(float, 0.0, "the Winkler stiffness per vertex (0 drops the substrate term); or chi, chi_inv",
                 minimum=0),
        "chi": Key(float, None, "the confinement Y / (K_sub R^2); or K, chi_inv", minimum=0, exclusive=True),
        "chi_inv": Key(float, None, "1/chi; or K, chi", minimum=0, exclusive=True),
        "R": Key(float, math.inf, "the sphere's radius, > W (inf: a flat substrate); or W_over_R", minimum=0,
                 exclusive=True, infinite=True),
        "W_over_R": Key(float, None, "W/R (0: flat); or R", minimum=0, maximum=1),
        "delta": Key(float, None, "half the stamp's gap (confinement stamp or penalty)", minimum=0,
                     exclusive=True, unit="a"),
        "K_w": Key(float, None, "the penalty walls' stiffness (confinement penalty)", minimum=0, exclusive=True),
    },
    "solver": {
        "type": Key(str, "auto", _SOLVER_TYPE),
        "switch_gatol": Key(float, 1e-6, "where 'hybrid' switches from its quasi-Newton stage to newton", minimum=0, unit="k a"),
        "newton_max_it": Key(int, 0, "at most this many steps of the hybrid's Newton stage (0: max_it)",
                             minimum=0),
        "gatol": Key(float, 1e-6, "TAO's gradient 2-norm tolerance", minimum=0, unit="k a"),
        "grtol": Key(float, 0.0, "TAO's relative gradient tolerance", minimum=0),
        "gttol": Key(float, 0.0, "TAO's gradient tolerance relative to the initial gradient", minimum=0),
        "paper_gtol": Key(float, 0.0, "the paper's rule: sum over vertices of |dE/dx| below this (0: off)",
                          minimum=0, unit="k a"),
        "max_it": Key(int, 1_000_000, "at most this many iterations", minimum=1),
        "max_funcs": Key(int, 10_000_000, "at most this many energy evaluations", minimum=1),
        "history": Key(int, 0, "the LMVM history size (0: the measured default, 7 for petsheet's L-BFGS, "
                        "10 for PETSc's LMVM types)", minimum=0),
        "scale_type": Key(str, "auto", "the LMVM initial-Hessian scaling (auto: diagonal down to gatol 5e-8, "
                          "scalar below)", choices=("auto", "none", "scalar", "diagonal")),
        "pc_matrix": Key(str, "auto", "the Newton preconditioner's matrix (auto = shifted)",
                         choices=("auto", "shifted", "hessian", "gauss_newton")),
        "refactor_every": Key(int, 4, "Newton steps one factorization of the preconditioner serves", minimum=1),
        "near_null": Key(bool, True, "rigid motions as GAMG's near-null space"),
        "monitor_every": Key(int, 5000, "a progress line every this many iterations", minimum=1),
        "monitor_seconds": Key(float, 10.0, "a progress line at least every this many seconds too", minimum=0),
        "options": Key(dict, {}, "a table of raw PETSc options (the command line wins)"),
    },
    "output": {
        "path": Key(str, "petsheet.h5", "the result file (.h5)"),
        "xdmf": Key(bool, True, "write the XDMF sidecar ParaView opens"),
        "checkpoint_every": Key(int, 0, "a checkpoint every this many iterations (0: off)", minimum=0),
        "checkpoint_minutes": Key(float, 0.0, "a checkpoint every this many minutes too (0: off)", minimum=0),
    },
}


def _default(section: str, key: str):
    """A key's default, from its schema row (a fresh copy of a mutable one)."""
    d = SCHEMA[section][key].default
    return field(default_factory=lambda: type(d)(d)) if isinstance(d, (dict, list)) else d


def key_table() -> List[Dict[str, str]]:
    """Every scene key with its type, default, allowed values and meaning, one row each
    (``petsheet keys``; the reference docs are generated from it).

    Returns
    -------
    list of dict
        Rows with ``key`` (``section.key``), ``type`` (its name), ``default`` (the value, None
        without one), ``default_toml`` (as TOML), ``allowed`` (the range or choices, as the
        messages state them) and ``meaning``.
    """
    rows = []
    for sec, keys in SCHEMA.items():
        for name, row in keys.items():
            if row is _TABLE:
                continue
            rows.append({"key": f"{sec}.{name}" if sec else name, "type": row.type.__name__,
                         "default": row.default, "default_toml": row.describe(), "allowed": row.allowed,
                         "meaning": row.meaning})
    return rows


@dataclass
class SolverSettings:
    """TAO settings; they go into the PETSc options database (command line wins).

    The defaults are the ``[solver]`` rows of ``SCHEMA``.
    """

    type: str = _default("solver", "type")
    gatol: float = _default("solver", "gatol")
    grtol: float = _default("solver", "grtol")
    gttol: float = _default("solver", "gttol")
    paper_gtol: float = _default("solver", "paper_gtol")
    max_it: int = _default("solver", "max_it")
    max_funcs: int = _default("solver", "max_funcs")
    history: int = _default("solver", "history")
    scale_type: str = _default("solver", "scale_type")
    near_null: bool = _default("solver", "near_null")
    pc_matrix: str = _default("solver", "pc_matrix")
    refactor_every: int = _default("solver", "refactor_every")
    switch_gatol: float = _default("solver", "switch_gatol")
    newton_max_it: int = _default("solver", "newton_max_it")  # the hybrid's Newton stage: a cap of its own
    monitor_every: int = _default("solver", "monitor_every")
    monitor_seconds: float = _default("solver", "monitor_seconds")
    options: Dict[str, Any] = _default("solver", "options")
    # Whether ``type`` was resolved from "auto" (not a scene key: the file records the type that
    # ran), so that a study takes a point solved by an earlier "auto" for the same request.
    chosen_by_auto: bool = field(default=False, repr=False, compare=False)


@dataclass
class Scene:
    """A validated scene: lattice parameters, derived groups and settings.

    All lengths are in the same unit as ``a``; energies in units of ``k a^2``.
    """

    name: str = "scene"
    terms: List[str] = field(default_factory=lambda: list(TERMS))
    confinement: Confinement = Confinement.NONE
    kernel: str = "c"
    W: float = 40.0
    a: float = 1.0
    mesh: Optional[str] = None
    perturbation: float = 0.0
    seed: int = 0
    restart: Optional[str] = None
    target_kind: str = "flat"  # [sheet] target: the rest geometry (petsheet.model.target)
    R_target: Optional[float] = None
    charge: Optional[int] = None
    k: float = 1.0
    kappa: float = 0.0
    K: float = 0.0
    R: float = math.inf
    topography: str = "sphere"  # [topography] kind; "plane" is the sphere's R = inf
    R1: float = math.inf  # the quadric's signed principal radii (kind = "quadric")
    R2: float = math.inf
    delta: Optional[float] = None
    K_w: Optional[float] = None
    solver: SolverSettings = field(default_factory=SolverSettings)
    output: str = "petsheet.h5"
    xdmf: bool = True
    checkpoint_every: int = 0  # [output]: a checkpoint every this many iterations (0: off)
    checkpoint_minutes: float = 0.0  # [output]: ... and every this many minutes (0: off)
    file: Optional[str] = None  # the scene file it was read from (an input no output may overwrite)
    mesh_vertices: Optional[int] = None  # the mesh's vertex count (mesh scenes)

    # --- derived moduli and groups -------------------------------------------------
    @property
    def target(self):
        """The sheet's rest geometry, a ``petsheet.model.target.Target``."""
        from .target import Target

        return Target(self.target_kind, self.R_target, self.charge)

    @property
    def flat(self) -> bool:
        """True for a flat substrate (R = inf)."""
        return math.isinf(self.R)

    @property
    def quadric(self) -> bool:
        """True for the quadric topography (its chart is ``petsheet.discretize.chart.QuadricChart``)."""
        return self.topography == "quadric"

    @property
    def sphere_R(self) -> float:
        """The radius of the sphere the solver's gnomonic chart uses (inf: flat chart, or a quadric)."""
        return math.inf if self.quadric else self.R

    @property
    def G_sub(self) -> float:
        """The substrate's Gaussian curvature at the apex: 1/R^2, 1/(R1 R2), or 0."""
        if self.quadric:
            return (0.0 if math.isinf(self.R1) else 1.0 / self.R1) * (0.0 if math.isinf(self.R2) else 1.0 / self.R2)
        return 0.0 if self.flat else 1.0 / self.R**2

    @property
    def itft(self) -> bool:
        """True where the paper's ITFT predictions (L, lambda, the stress profiles) apply
        (:func:`petsheet.theory.itft_applies`): a flat target on a sphere, or on the quadric's
        umbilic paraboloid R1 = R2.  The saddle, the cylinder and a curved target have no such
        theory: nothing is compared there."""
        quad = (self.R1, self.R2) if self.quadric else (None, None)
        return theory.itft_applies(self.R, *quad, target=self.target.kind)

    @property
    def Y(self) -> float:
        """Stretching modulus ``2k/sqrt(3)`` (:func:`petsheet.theory.stretching_modulus`)."""
        return theory.stretching_modulus(self.k)

    @property
    def B(self) -> float:
        """Bending modulus ``sqrt(3) kappa / 2`` (:func:`petsheet.theory.bending_modulus`)."""
        return theory.bending_modulus(self.kappa)

    @property
    def K_sub(self) -> float:
        """Substrate stiffness per area ``2K/(sqrt(3) a^2)`` (:func:`petsheet.theory.substrate_stiffness`)."""
        return theory.substrate_stiffness(self.K, self.a)

    @property
    def epsilon(self) -> float:
        """Bendability ``B R^2/(Y W^4)`` (inf when flat)."""
        return theory.bendability(self.B, self.Y, self.R, self.W)

    @property
    def chi(self) -> float:
        """Confinement ``Y/(K_sub R^2)`` (inf without a substrate, 0 when flat)."""
        return theory.confinement(self.Y, self.K_sub, self.R)

    @property
    def U_bare(self) -> float:
        """Bare energy ``pi Y W^6 G^2/384`` of the disk forced onto the substrate (linear FvK:
        the bare stress is sourced by the Gaussian curvature G alone; ``pi Y W^6/(384 R^4)``
        on the sphere, 0 on a cylinder or a plane)."""
        if self.quadric:
            G = self.G_sub
            return theory.U_bare(self.Y, self.W, abs(G) ** -0.5) if G != 0 else 0.0
        return theory.U_bare(self.Y, self.W, self.R)

    @property
    def thickness(self) -> float:
        """Sheet thickness ``sqrt(12 (1 - nu^2) B / Y)`` with nu = 1/3."""
        return math.sqrt(12.0 * (1.0 - NU_LATTICE**2) * self.B / self.Y)

    @property
    def itft_scales(self) -> bool:
        """Whether ITFT's wavelength and core radius are quoted: where ITFT applies, and for a
        flat sheet on the plane (K_eff = K_sub: the bed's wavelength)."""
        return self.itft or (self.flat and self.target.flat)

    @property
    def wavelength(self) -> float:
        """ITFT wrinkle wavelength ``2 pi (B/K_eff)^(1/4)``, ``K_eff = K_sub + Y/R^2`` (nan without B, K_sub)."""
        return theory.wavelength(self.B, self.K_sub, self.Y, self.R) if self.itft_scales else math.nan

    @property
    def wavelength_bed(self) -> float:
        """The Winkler bed's own wrinkle wavelength ``2 pi (B/K_sub)^(1/4)`` (nan without B, K_sub):
        the scale a lattice must resolve where ITFT does not apply."""
        return theory.wavelength_leading(self.B, self.K_sub)

    @property
    def core_radius(self) -> float:
        """ITFT unwrinkled core ``L = 2^(4/3) (epsilon/chi)^(1/6) W``."""
        return theory.core_radius(self.epsilon, self.chi, self.W) if self.itft_scales else math.nan

    def groups(self) -> Dict[str, float]:
        """Every parameter, lattice and dimensionless, as one flat mapping."""
        d = {
            "k": self.k, "kappa": self.kappa, "K": self.K, "R": self.R, "W": self.W,
            "a": self.a, "Y": self.Y, "B": self.B, "K_sub": self.K_sub,
            "epsilon": self.epsilon, "chi": self.chi,
            "epsilon_over_chi": theory.epsilon_over_chi(self.epsilon, self.chi),
            "chi_inv": 1.0 / self.chi if self.chi not in (0.0, math.inf) else (math.inf if self.chi == 0 else 0.0),
            "W_over_R": self.W / self.R, "U_bare": self.U_bare, "thickness": self.thickness,
            "wavelength_itft": self.wavelength, "core_radius_itft": self.core_radius,
        }
        if self.quadric:
            d.update(R1=self.R1, R2=self.R2, G_sub=self.G_sub)
        if self.K_w is not None:
            d["K_w"] = self.K_w
        if self.delta is not None:
            d["delta"] = self.delta
            d["delta_over_t"] = self.delta / self.thickness if self.thickness > 0 else math.nan
            if not self.flat and not self.quadric:
                depth = self.W**2 / (2.0 * self.R)
                d["chi_inv_stamp"] = (depth / self.delta) ** 2
                d["epsilon_inv_stamp"] = (depth / self.thickness) ** 2 if self.thickness > 0 else math.inf
        return d

    def to_toml(self) -> str:
        """The resolved scene as a TOML document (lattice form: it reloads exactly)."""
        doc = {
            "name": self.name, "terms": list(self.terms), "confinement": self.confinement, "kernel": self.kernel,
            # A mesh's W is its radius, not a setting: it reloads from the mesh.
            "sheet": {k: v for k, v in (("W", None if self.mesh else self.W), ("a", self.a), ("mesh", self.mesh),
                      ("perturbation", self.perturbation), ("seed", self.seed),
                      ("restart", self.restart),
                      ("target", None if self.target_kind == "flat" else self.target_kind),
                      ("R_target", self.R_target), ("charge", self.charge)) if v is not None},
            "physics": {k: v for k, v in (("k", self.k), ("kappa", self.kappa), ("K", self.K),
                        ("R", None if self.quadric else self.R), ("delta", self.delta), ("K_w", self.K_w))
                        if v is not None},
            **({"topography": {"kind": "quadric", "R1": self.R1, "R2": self.R2}} if self.quadric else {}),
            "solver": {k: v for k, v in dataclasses.asdict(self.solver).items() if k != "chosen_by_auto"},
            "output": {"path": self.output, "xdmf": self.xdmf,
                       "checkpoint_every": self.checkpoint_every,
                       "checkpoint_minutes": self.checkpoint_minutes},
        }
        return dumps_toml(doc)


# --------------------------------------------------------------------------------------
def _fail(msg: str):
    raise PetsheetError(f"scene: {msg}")


def _check_keys(table: dict, section: str):
    allowed = SCHEMA[section]
    for key, value in table.items():
        where = f"{section}.{key}" if section else key
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
            if not close:  # a key placed in the wrong table is a common slip
                for sec, keys in SCHEMA.items():
                    if sec and key in keys:
                        close = [f"{sec}.{key}"]
            if close and "." not in close[0] and section:
                close = [f"{section}.{close[0]}"]
            hint = f" (did you mean '{close[0]}'?)" if close else f" (allowed: {', '.join(allowed)})"
            _fail(f"unknown key '{where}'{hint}")
        allowed[key].check(where, value)


def _target(s: Scene, sheet: dict):
    """``sheet.target`` and its parameters (``R_target`` for a sphere, ``charge`` for a disclination)."""
    from .target import TARGETS

    s.target_kind = sheet.get("target", "flat")
    if s.target_kind not in TARGETS:
        _fail(f"'sheet.target' = {s.target_kind!r} is invalid: must be one of {list(TARGETS)}")
    needs = {"sphere": "R_target", "disclination": "charge"}
    for key in ("R_target", "charge"):
        if key in sheet and needs.get(s.target_kind) != key:
            _fail(f"'sheet.{key}' is given but sheet.target is {s.target_kind!r}")
    key = needs.get(s.target_kind)
    if key is not None and key not in sheet:
        _fail(f"'sheet.{key}' is required for sheet.target = '{s.target_kind}' "
              f"(must be {SCHEMA['sheet'][key].meaning.split(' (')[0]})")
    if s.target_kind == "disclination" and s.mesh is not None:
        _fail("'sheet.target' = 'disclination' builds its own lattice: it cannot take sheet.mesh")
    if s.target_kind == "sphere":
        s.R_target = float(sheet["R_target"])
        if not (math.isfinite(s.R_target) and abs(s.R_target) > s.W):
            _fail(f"'sheet.R_target' = {s.R_target!r} is out of range: must be finite with |R_target| > W = {s.W!r}")
    if s.target_kind == "disclination":
        s.charge = sheet["charge"]
        if s.charge not in (1, -1):
            _fail(f"'sheet.charge' = {s.charge!r} is out of range: must be +1 or -1")


def parse_scene(text: str, overrides: Optional[List[str]] = None, origin: str = "scene",
                base: Optional[str] = None) -> Scene:
    """Parse and validate a scene document.

    Parameters
    ----------
    text : str
        The TOML document.
    overrides : list of str, optional
        ``section.key=value`` strings (``--set``); values are TOML literals or bare strings.
    origin : str
        Where the text came from, for messages.
    base : str, optional
        The directory relative paths in the scene (mesh, restart) refer to, when
        they do not exist relative to the working directory.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PetsheetError(f"{origin}: malformed TOML: {exc}") from None
    for item in overrides or []:
        apply_override(doc, item)
    return build_scene(doc, base)


def apply_override(doc: dict, item: str):
    """Apply one ``section.key=value`` override to a raw scene document."""
    if "=" not in item:
        raise PetsheetError(f"--set {item!r}: expected key=value")
    key, _, raw = item.partition("=")
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    parts = key.split(".")
    if not all(parts):
        raise PetsheetError(f"--set {item!r}: bad key {key!r}")
    table = doc
    for p in parts[:-1]:
        table = table.setdefault(p, {})
        if not isinstance(table, dict):
            raise PetsheetError(f"--set {item!r}: '{p}' is not a table")
    # Setting one form of a parameter pair replaces the other form.
    for pair in _PAIRS:
        if parts[-1] in pair:
            for other in pair:
                if other != parts[-1]:
                    table.pop(other, None)
    table[parts[-1]] = value


_PAIRS = (("R", "W_over_R"), ("kappa", "epsilon"), ("K", "chi", "chi_inv"))


def _resolve(path: Optional[str], base: Optional[str]) -> Optional[str]:
    """A scene's path: as given if it exists (or there is no base), else relative to ``base``."""
    if path and base and not os.path.isabs(path) and not os.path.exists(path):
        return os.path.join(base, path)
    return path


def build_scene(doc: dict, base: Optional[str] = None) -> Scene:
    """Validate a raw scene mapping into a :class:`Scene` (``base``: see :func:`parse_scene`)."""
    if not isinstance(doc, dict):
        _fail("the document must be a table")
    _check_keys(doc, "")
    for sec in ("sheet", "topography", "physics", "solver", "output"):
        _check_keys(doc.get(sec, {}), sec)
    sheet, phys = doc.get("sheet", {}), doc.get("physics", {})
    solver_doc, out = doc.get("solver", {}), doc.get("output", {})

    s = Scene()
    s.name = doc.get("name", "scene")
    terms = doc.get("terms", list(TERMS))
    for t in terms:
        if t not in TERMS:
            close = difflib.get_close_matches(str(t), TERMS, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            _fail(f"'terms' has unknown term {t!r}{hint}: must be drawn from {list(TERMS)}")
    if len(set(terms)) != len(terms):
        _fail(f"'terms' = {terms!r} names a term twice")
    s.terms = list(terms)
    s.confinement = Confinement(doc.get("confinement", SCHEMA[""]["confinement"].default))
    s.kernel = doc.get("kernel", SCHEMA[""]["kernel"].default)

    s.a = float(sheet.get("a", SCHEMA["sheet"]["a"].default))
    s.mesh = _resolve(sheet.get("mesh") or None, base)
    if s.mesh is not None:
        if "W" in sheet:
            _fail("'sheet.W' is given with 'sheet.mesh': a mesh sheet's W is the mesh's own radius")
        from .sheet import mesh_extent

        s.W, s.mesh_vertices = mesh_extent(s.mesh)
    else:
        s.W = float(sheet.get("W", SCHEMA["sheet"]["W"].default * s.a))
    if not s.W > 0:  # a mesh's own radius
        _fail(f"'sheet.W' = {s.W!r} is out of range: must be {SCHEMA['sheet']['W'].allowed}")
    if s.mesh is None and s.a > s.W:
        _fail(f"'sheet.a' = {s.a!r} is out of range: the lattice spacing must not exceed sheet.W = {s.W!r}")
    s.perturbation = float(sheet.get("perturbation", SCHEMA["sheet"]["perturbation"].default))
    s.seed = int(sheet.get("seed", SCHEMA["sheet"]["seed"].default))
    s.restart = _resolve(sheet.get("restart") or None, base)
    _target(s, sheet)

    # Parameters: each pair accepts one form, lattice or dimensionless.
    for pair in _PAIRS:
        given = [k for k in pair if k in phys]
        if len(given) > 1:
            _fail(f"'physics' gives both {' and '.join(given)}: give one form only")
    s.k = float(phys.get("k", SCHEMA["physics"]["k"].default))
    if "R" in phys:
        s.R = float(phys["R"])
    elif "W_over_R" in phys:
        wr = float(phys["W_over_R"])
        s.R = s.W / wr if wr > 0 else math.inf
    _topography(s, doc.get("topography"), phys)
    if not s.quadric and s.R <= s.W:
        _fail(f"'physics.R' = {s.R!r} is out of range: must be > W = {s.W!r} (W >= R is not a cap)")
    Y = theory.stretching_modulus(s.k)
    if "epsilon" in phys:
        eps = float(phys["epsilon"])
        if s.flat:
            _fail("'physics.epsilon' needs a finite R: give kappa for a flat substrate")
        B = eps * Y * s.W**4 / s.R**2
        s.kappa = theory.hinge_stiffness(B)
    else:
        s.kappa = float(phys.get("kappa", SCHEMA["physics"]["kappa"].default))
    if "chi" in phys or "chi_inv" in phys:
        key = "chi" if "chi" in phys else "chi_inv"
        val = float(phys[key])
        if s.flat:
            _fail(f"'physics.{key}' needs a finite R: give K for a flat substrate")
        chi = val if key == "chi" else 1.0 / val
        K_sub = Y / (chi * s.R**2)
        s.K = theory.vertex_stiffness(K_sub, s.a)
    else:
        s.K = float(phys.get("K", SCHEMA["physics"]["K"].default))
    if "delta" in phys:
        s.delta = float(phys["delta"])
    if "K_w" in phys:
        s.K_w = float(phys["K_w"])
    if s.confinement.confined and s.delta is None:
        _fail(f"'physics.delta' is required for confinement = '{s.confinement}' (must be > 0)")
    if s.delta is not None and s.quadric and s.delta >= min(abs(s.R1), abs(s.R2)):
        _fail(f"'physics.delta' = {s.delta!r} is out of range: must be < min(|R1|, |R2|) = "
              f"{min(abs(s.R1), abs(s.R2))!r} (the surface's smallest focal distance, at the apex: "
              "beyond it the normal offset |h| <= delta is not one-to-one)")
    if s.delta is not None and not s.flat and not s.quadric and s.delta >= s.R:
        _fail(f"'physics.delta' = {s.delta!r} is out of range: must be < R = {s.R!r} "
              "(the inner shell's radius R - delta must be positive)")
    if s.confinement is Confinement.NONE and s.delta is not None:
        _fail("'physics.delta' is given but confinement is 'none'")
    if s.confinement is Confinement.PENALTY and s.K_w is None:
        _fail("'physics.K_w' is required for confinement = 'penalty' (must be > 0)")
    if s.confinement is not Confinement.PENALTY and s.K_w is not None:
        _fail("'physics.K_w' is given but confinement is not 'penalty'")
    if "substrate" in s.terms and s.confinement is Confinement.STAMP:
        pass  # a Winkler bed inside a stamp is allowed, if unusual

    st = SolverSettings()
    for key, value in solver_doc.items():
        setattr(st, key, dict(value) if key == "options" else value)
    for key, value in st.options.items():
        if not isinstance(value, (str, int, float, bool)):
            _fail(f"'solver.options.{key}' = {value!r} has the wrong type: must be a string, number or boolean")
    auto = st.type == SolverType.AUTO
    if auto:
        # Measured (docs/notes/performance.md, docs/notes/newton.md): to gatol 1e-6 petsheet's
        # L-BFGS takes BQNLS's iteration count at 1.2-1.4x less per iteration without bounds;
        # a stamp's bounds need BQNLS; the paper's rule the quasi-Newton types do not reach at
        # W >= 100a, where the hybrid does in minutes.
        bounded = s.confinement is Confinement.STAMP
        st.type = SolverType.HYBRID.value if st.paper_gtol > 0 else ("bqnls" if bounded else SolverType.LBFGS.value)
    st.chosen_by_auto = auto
    s.solver = st
    o = SCHEMA["output"]
    s.output = out.get("path", o["path"].default)
    s.xdmf = bool(out.get("xdmf", o["xdmf"].default))
    s.checkpoint_every = int(out.get("checkpoint_every", o["checkpoint_every"].default))
    s.checkpoint_minutes = float(out.get("checkpoint_minutes", o["checkpoint_minutes"].default))
    return s


def _topography(s: Scene, topo: Optional[dict], phys: dict):
    r"""Resolve ``[topography]`` (validated keys) into ``s.topography``, ``s.R``, ``s.R1``, ``s.R2``.

    Without the table the substrate is the sphere of ``physics.R`` (or ``W_over_R``; none:
    flat).  A scene names one topography: a sphere's radius is given once (``physics.R``
    is the shorthand of ``topography.R``), and the plane and the quadric take no
    ``physics.R``.  For the quadric ``s.R`` is the radius of the dimensionless groups
    (epsilon, chi): :math:`|G_\mathrm{sub}|^{-1/2}` at the apex, or on a cylinder its
    one finite radius.
    """
    if topo is None:
        s.topography = "plane" if s.flat else "sphere"
        return
    kind = topo.get("kind", "sphere")
    if kind not in TOPOGRAPHIES:
        close = difflib.get_close_matches(str(kind), TOPOGRAPHIES, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        _fail(f"'topography.kind' = {kind!r} is invalid{hint}: must be one of {list(TOPOGRAPHIES)}")
    given = [k for k in ("R", "W_over_R") if k in phys]
    if kind != "sphere" and given:
        _fail(f"'physics.{given[0]}' is given with topography.kind = '{kind}': it is the sphere's radius "
              "(a scene names one topography)")
    for key in ("R", "R1", "R2"):
        needs = "sphere" if key == "R" else "quadric"
        if key in topo and kind != needs:
            _fail(f"'topography.{key}' is given with kind = '{kind}': it belongs to kind = '{needs}'")
    s.topography = kind
    if kind == "plane":
        s.R = math.inf
    elif kind == "sphere":
        if "R" in topo:
            if given:
                _fail(f"'topography.R' and 'physics.{given[0]}' are both given: give the sphere's radius once")
            s.R = float(topo["R"])
            if not (s.R > 0):
                _fail(f"'topography.R' = {s.R!r} is out of range: must be {SCHEMA['topography']['R'].allowed}")
        if math.isinf(s.R):
            s.topography = "plane"
    else:
        for key in ("R1", "R2"):
            if key not in topo:
                _fail(f"'topography.{key}' is required for kind = 'quadric' "
                      f"(must be {SCHEMA['topography'][key].meaning})")
            val = float(topo[key])
            if val == 0:
                _fail(f"'topography.{key}' = {val!r} is out of range: must be {SCHEMA['topography'][key].meaning}")
        s.R1, s.R2 = float(topo["R1"]), float(topo["R2"])
        if math.isinf(s.R1) and math.isinf(s.R2):
            _fail("'topography.R1' and 'topography.R2' are both infinite: that is kind = 'plane'")
        s.R = abs(s.G_sub) ** -0.5 if s.G_sub != 0 else min(abs(s.R1), abs(s.R2))


def load_scene(path: str, overrides: Optional[List[str]] = None) -> Scene:
    """Read and validate a scene file."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise PetsheetError(f"cannot read scene {path!r}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PetsheetError(f"{path}: not a UTF-8 text file") from None
    # Paths in a scene are relative to the scene file.
    scene = parse_scene(text, overrides, origin=path, base=os.path.dirname(os.path.abspath(path)))
    scene.file = path
    return scene


def default_scene_text() -> str:
    """The embedded default scene (a small Winkler sheet that wrinkles)."""
    from importlib import resources

    return resources.files("petsheet").joinpath("data/default.toml").read_text()


# --------------------------------------------------------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def dumps_toml(doc: dict) -> str:
    """Write a two-level mapping (scalars, then tables of scalars) as TOML."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_toml_key(k)}]")
            lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(lines) + "\n"
