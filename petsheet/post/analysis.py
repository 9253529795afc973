r"""Analysis of a result file: the paper's observables, from HDF5 only.

Following the appendix *Simulation analysis*:

* **Shape.** :math:`\Delta\zeta_\alpha = |x_\alpha| - R`, the arc radius
  :math:`r_\alpha = R\arccos(\hat x_\alpha\cdot\hat z)` and the azimuth
  :math:`\theta_\alpha`, after rotating the sheet's mean direction to the pole
  (the Winkler energy leaves rigid rotations on the sphere free).
* **Wrinkles.** In annuli of width 0.04 W the number of wrinkles :math:`m(r)` is
  the peak of the azimuthal Fourier spectrum of the detrended :math:`\Delta\zeta`
  (a zero-crossing count is reported beside it); a peak that does not stand out
  of the spectrum (noise) or is tiny is "no wrinkle".  :math:`\lambda(r) = 2\pi r/m(r)`.
* **Core radius L.** (1) the radius of the largest second derivative of the
  radially averaged bending-energy density, with the full width at half maximum
  of that peak as its error bar, used where :math:`L \lesssim 0.85W`; (2) else the
  extrapolation of the wrinkle envelope :math:`f(r)` to zero.
* **Stress.** The virial stress
  :math:`\sigma_{ij}(\alpha) = \frac{1}{2A_\alpha}\sum_\beta [x_i(\alpha)-x_i(\beta)] f_j(\alpha,\beta)`,
  :math:`f = k(|x_\alpha - x_\beta| - \ell)\hat x_{\alpha\beta}`, with the reference
  area per vertex :math:`A_\alpha`, projected on the local radial and hoop directions
  and binned, normalised by :math:`Y(W/R)^2`.
* **Theory.** ITFT and bare-state predictions beside each measured value.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from . import theory as T
from ..errors import PetsheetError
from ..io.groups import store_group, write_group

ANNULUS = 0.04  # annulus width in units of W (the paper's)


@dataclass
class Result:
    """What the analyser reads from a result file."""

    path: str
    X: np.ndarray
    x: np.ndarray
    dz: np.ndarray
    triangles: np.ndarray
    e_bend: np.ndarray
    energy: dict
    params: dict
    attrs: dict
    active: np.ndarray = field(default=None, repr=False)
    reaction: np.ndarray = field(default=None, repr=False)


def load(path: str) -> Result:
    """Read a petsheet result; a clear error for anything else."""
    import h5py

    from ..io.output import check_schema

    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise PetsheetError(f"{path!r}: cannot read HDF5 ({exc})") from None
    with f:
        check_schema(f, path)
        try:
            r = Result(path=path, X=f["sheet/reference_positions"][...], x=f["state/positions"][...],
                       dz=f["state/deflection"][...], triangles=f["sheet/triangles"][...],
                       e_bend=f["vertex/bend"][...], energy=dict(f["energy"].attrs),
                       params={k: float(v) for k, v in f["parameters"].attrs.items()},
                       attrs={k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()})
            if "vertex/active" in f:
                r.active = f["vertex/active"][...]
                r.reaction = f["vertex/reaction"][...]
        except KeyError as exc:
            raise PetsheetError(f"{path!r}: incomplete petsheet file (missing {exc})") from None
    return r


# ---------------------------------------------------------------------------------------
def polar_coordinates(x: np.ndarray, R: float):
    """Arc radius and azimuth of positions ``x`` (sphere centre at the origin).

    The sheet's mean direction is rotated to the pole first.  Flat: plain polar
    coordinates about the centroid.
    """
    if math.isinf(R):
        c = x[:, :2] - x[:, :2].mean(axis=0)
        return np.hypot(c[:, 0], c[:, 1]), np.arctan2(c[:, 1], c[:, 0]), x
    d = x.mean(axis=0)
    d /= np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(d, z)
    s, c = np.linalg.norm(v), float(d @ z)
    if s > 1e-15:  # Rodrigues rotation taking d onto z
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
        Rm = np.eye(3) + s * K + (1 - c) * K @ K
        x = x @ Rm.T
    rho = np.linalg.norm(x, axis=1)
    r = R * np.arccos(np.clip(x[:, 2] / rho, -1.0, 1.0))
    return r, np.arctan2(x[:, 1], x[:, 0]), x


def count_wrinkles(theta, dz, m_max=None, snr=6.0, min_amp=1e-3, r=None):
    """Number of wrinkles around one annulus, from the azimuthal spectrum of ``dz``.

    ``dz`` is detrended first: its mean, or with ``r`` its quadratic trend across the
    annulus (the cap's own shape, which the lattice would alias into 6-fold modes).
    Returns ``(m, amplitude, m_zero_crossings)``; ``m = 0`` when no mode stands out
    (peak below ``snr`` times the median spectral amplitude, or below ``min_amp``).
    """
    n = len(theta)
    m_max = m_max or n // 2
    if n < 16 or m_max < 6:  # too few points or modes to tell a peak from noise
        return 0, 0.0, 0
    d = detrend(r, dz) if r is not None else dz - dz.mean()
    modes = np.arange(1, m_max + 1)
    amp = np.abs(np.exp(-1j * np.outer(modes, theta)) @ d) * 2.0 / n
    # Modes 1-2 are tilt and ovality of the whole sheet, not wrinkles.
    amp_w = amp.copy()
    amp_w[:2] = 0.0
    k = int(np.argmax(amp_w))
    peak = amp_w[k]
    noise = float(np.median(amp_w[2:]))
    # Zero crossings of the signal with the low modes removed.
    o = np.argsort(theta)
    low = sum(amp[j] * np.cos(modes[j] * theta - np.angle(np.exp(-1j * modes[j] * theta) @ d))
              for j in range(min(2, len(modes))))
    s = np.sign((d - low)[o])
    s = s[s != 0]
    zc = int(np.count_nonzero(s != np.roll(s, 1)) // 2)
    if peak < min_amp or peak < snr * max(noise, 1e-300):
        return 0, float(peak), zc
    return int(modes[k]), float(peak), zc


def detrend(r, dz):
    """``dz`` less its quadratic trend in ``r`` (fewer distinct radii: a lower degree)."""
    deg = min(2, len(np.unique(np.round(r, 9))) - 1)
    if deg < 1:
        return dz - dz.mean()
    t = (r - r.mean()) / np.ptp(r)
    return dz - np.polyval(np.polyfit(t, dz, deg), t)


def annuli(W, width=ANNULUS):
    """Edges of the annuli of the given width (units of W) covering [0, W]."""
    n = int(round(1.0 / width))
    return np.linspace(0.0, W, n + 1)


def wrinkle_profile(r, theta, dz, W, a=1.0, width=ANNULUS, min_amp=None):
    """Per annulus: centre radius, m, lambda, amplitude, zero-crossing count."""
    edges = annuli(W, width)
    rows = []
    min_amp = 1e-3 * a if min_amp is None else min_amp
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (r >= lo) & (r < hi)
        rc = 0.5 * (lo + hi)
        m_max = max(3, int(math.pi * rc / a))  # lambda >= 2a: the lattice's Nyquist limit
        m, amp, zc = count_wrinkles(theta[sel], dz[sel], m_max=min(m_max, sel.sum() // 2), min_amp=min_amp,
                                    r=r[sel])
        lam = 2 * math.pi * rc / m if m else math.nan
        half = 0.0
        if sel.sum() > 3:
            d = detrend(r[sel], dz[sel])
            half = 0.5 * float(np.percentile(d, 98) - np.percentile(d, 2))
        rows.append((rc, m, lam, amp, zc, int(sel.sum()), half))
    return np.array(rows, dtype=float).reshape(-1, 7)


def radial_profile(r, values, W, nbins=50, weights=None):
    """Mean of ``values`` in ``nbins`` equal annuli; returns centres and means."""
    edges = np.linspace(0.0, W, nbins + 1)
    idx = np.clip(np.digitize(r, edges) - 1, 0, nbins - 1)
    cnt = np.bincount(idx, minlength=nbins)
    tot = np.bincount(idx, weights=values, minlength=nbins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = tot / cnt
    return 0.5 * (edges[1:] + edges[:-1]), mean


def core_radius_from_bending(rc, density, W, smooth=0.03, r_max=0.9):
    """L at the largest second derivative of the bending-energy density profile.

    The binned profile is interpolated onto a fine grid and smoothed with a
    Gaussian of width ``smooth * W`` (it removes the bin noise, not the onset),
    then differentiated twice; the search stops at ``r_max * W``, short of the
    free edge, where the density drops.  The error bar is the full width at half
    maximum of the second-derivative peak.  Returns ``(L, fwhm)`` or ``(nan, nan)``.
    """
    ok = np.isfinite(density)
    if ok.sum() < 8:
        return math.nan, math.nan
    grid = np.linspace(0.0, W, 2001)
    h = grid[1] - grid[0]
    d = np.interp(grid, rc[ok], density[ok])
    sig = smooth * W / h
    kx = np.arange(-int(4 * sig), int(4 * sig) + 1)
    ker = np.exp(-0.5 * (kx / sig) ** 2)
    ker /= ker.sum()
    pad = len(kx) // 2
    ds = np.convolve(np.pad(d, pad, mode="edge"), ker, mode="valid")
    d2 = np.gradient(np.gradient(ds, h), h)
    inside = (grid > 0.05 * W) & (grid < r_max * W)
    idx = np.flatnonzero(inside)
    i = idx[int(np.argmax(d2[idx]))]
    if d2[i] <= 0:
        return math.nan, math.nan
    half = d2[i] / 2
    lo = i
    while lo > 0 and d2[lo] > half:
        lo -= 1
    hi = i
    while hi < len(grid) - 1 and d2[hi] > half:
        hi += 1
    return float(grid[i]), float(grid[hi] - grid[lo])


def core_radius_from_envelope(profile, W):
    """L from the wrinkle envelope f(r), extrapolated linearly to f = 0."""
    rc, m, amp = profile[:, 0], profile[:, 1], profile[:, 3]
    wr = m > 0
    if wr.sum() < 2:
        return math.nan
    # The outer, wrinkled annuli (excluding the edge annulus, where the free edge acts).
    sel = np.flatnonzero(wr)
    sel = sel[sel < len(rc) - 1] if len(sel) > 2 else sel
    if len(sel) < 2:
        return math.nan
    p = np.polyfit(rc[sel], amp[sel], 1)
    if p[0] <= 0:
        return math.nan
    return float(np.clip(-p[1] / p[0], 0.0, W))


# ---------------------------------------------------------------------------------------
def lattice_bonds(triangles):
    """Unique bonds of a triangulation (sorted pairs)."""
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def vertex_areas(X, triangles):
    """Reference area per vertex: a third of the adjacent triangles' areas."""
    e1 = X[triangles[:, 1]] - X[triangles[:, 0]]
    e2 = X[triangles[:, 2]] - X[triangles[:, 0]]
    A = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return np.bincount(triangles.ravel(), weights=np.repeat(A / 3.0, 3), minlength=len(X))


def virial_stress(x, X, triangles, k, rest=None, area=None):
    r"""Per-vertex virial stress tensors (N, 3, 3).

    :math:`\sigma_{ij}(\alpha) = \frac{1}{2A_\alpha}\sum_\beta [x_i(\alpha) - x_i(\beta)]
    f_j(\alpha,\beta)`, with :math:`f = k(|x_\alpha - x_\beta| - \ell)\hat x_{\alpha\beta}`.
    ``rest`` defaults to the reference bond lengths; ``area`` to the reference area per vertex.
    """
    b = lattice_bonds(triangles)
    d = x[b[:, 0]] - x[b[:, 1]]
    length = np.linalg.norm(d, axis=1)
    if rest is None:
        rest = np.linalg.norm(X[b[:, 0]] - X[b[:, 1]], axis=1)
    t = k * (length - rest) / length  # f = t d
    outer = t[:, None, None] * d[:, :, None] * d[:, None, :]  # (x_a - x_b)_i f_j, same for both ends
    n = len(x)
    s = np.zeros((n, 9))
    o = outer.reshape(-1, 9)
    for c in range(9):
        s[:, c] = np.bincount(b[:, 0], o[:, c], n) + np.bincount(b[:, 1], o[:, c], n)
    if area is None:
        area = vertex_areas(X, triangles)
    return (s / (2.0 * area[:, None])).reshape(n, 3, 3)


def project_stress(sigma, x, R):
    """Radial and hoop components of stress tensors at positions ``x`` (pole frame)."""
    if math.isinf(R):
        c = x[:, :2] - x[:, :2].mean(axis=0)
        phi = np.arctan2(c[:, 1], c[:, 0])
        er = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
        et = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1)
    else:
        p = x / np.linalg.norm(x, axis=1)[:, None]
        phi = np.arctan2(p[:, 1], p[:, 0])
        th = np.arccos(np.clip(p[:, 2], -1, 1))
        er = np.stack([np.cos(phi) * np.cos(th), np.sin(phi) * np.cos(th), -np.sin(th)], axis=1)
        et = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1)
    srr = np.einsum("ni,nij,nj->n", er, sigma, er)
    stt = np.einsum("ni,nij,nj->n", et, sigma, et)
    return srr, stt


# ---------------------------------------------------------------------------------------
def theory(p: dict) -> dict:
    """ITFT and bare-state predictions for the parameters ``p`` of a result file (:mod:`petsheet.post.theory`)."""
    return T.winkler(p["Y"], p["B"], p["K_sub"], p["R"], p["W"])


# ---------------------------------------------------------------------------------------
def analyze(res: Result) -> dict:
    """All observables of one result, with the theory beside them."""
    p = res.params
    R, W, a, k = p["R"], p["W"], p["a"], p["k"]
    r, theta, xr = polar_coordinates(res.x, R)
    dz = res.dz
    prof = wrinkle_profile(r, theta, dz, W, a)
    m = prof[:, 1]
    wrinkled = m > 0
    # Wrinkled only if the outer annuli carry them (a stray mode deep inside is not a pattern).
    outer = prof[:, 0] > 0.5 * W
    has_wrinkles = bool(wrinkled[outer].sum() >= 2)
    out = {"file": os.path.abspath(res.path), "W": W, "R": R, "a": a,
           "status": res.attrs.get("status"), "has_wrinkles": has_wrinkles}
    edge = np.flatnonzero(wrinkled & (prof[:, 0] < W))
    if has_wrinkles and len(edge):
        j = edge[-1]
        out["m_edge"], out["wavelength_edge"] = int(prof[j, 1]), float(prof[j, 2])
        # The edge annulus is the outermost one with wrinkles.
    else:
        out["m_edge"], out["wavelength_edge"] = 0, math.nan
    # Core radius.
    area = vertex_areas(res.X, res.triangles)
    rc_b, dens = radial_profile(r, res.e_bend / area, W, nbins=int(min(50, max(10, W / a))))
    out["bending_profile"] = {"r": rc_b.tolist(), "density": dens.tolist()}
    L_b, L_err = core_radius_from_bending(rc_b, dens, W) if has_wrinkles else (math.nan, math.nan)
    L_env = core_radius_from_envelope(prof, W) if has_wrinkles else math.nan
    if not has_wrinkles:
        out["core_radius"], out["core_radius_error"], out["core_radius_method"] = math.nan, math.nan, "no wrinkles"
    elif math.isfinite(L_b) and L_b <= 0.85 * W:
        out["core_radius"], out["core_radius_error"], out["core_radius_method"] = L_b, L_err, "bending-curvature"
    else:
        out["core_radius"], out["core_radius_error"], out["core_radius_method"] = L_env, math.nan, "envelope"
    out["core_radius_bending"], out["core_radius_envelope"] = L_b, L_env
    # Stresses.
    sigma = virial_stress(xr, res.X, res.triangles, k, area=area)
    srr, stt = project_stress(sigma, xr, R)
    scale = p["Y"] * (W / R) ** 2 if math.isfinite(R) else 1.0
    nb = int(round(1 / ANNULUS))
    rc_s, srr_p = radial_profile(r, srr / scale, W, nbins=nb)
    _, stt_p = radial_profile(r, stt / scale, W, nbins=nb)
    out["stress_profile"] = {"r": rc_s.tolist(), "sigma_rr": srr_p.tolist(), "sigma_tt": stt_p.tolist(),
                             "normalisation": "Y (W/R)^2"}
    out["wrinkle_profile"] = {"r": prof[:, 0].tolist(), "m": prof[:, 1].astype(int).tolist(),
                              "wavelength": prof[:, 2].tolist(), "amplitude": prof[:, 3].tolist(),
                              "zero_crossings": prof[:, 4].astype(int).tolist()}
    # Energies.
    e = res.energy
    U_bare = p["U_bare"]
    en = {k2: float(e.get(k2, 0.0)) for k2 in ("strain", "bend", "substrate", "total")}
    for k2 in list(en):
        en[k2 + "_over_U_bare"] = en[k2] / U_bare if U_bare > 0 else math.nan
    bs = en["bend"] + en["substrate"]
    en["strain_over_bend_plus_sub"] = en["strain"] / bs if bs > 0 else math.nan
    out["energies"] = en
    out["theory"] = theory(p)
    out["parameters"] = {k2: p[k2] for k2 in ("epsilon", "chi", "W_over_R", "Y", "B", "K_sub", "U_bare")}
    out["wrinkle_profile"]["half_height"] = prof[:, 6].tolist()
    if res.active is not None:
        z = stamp_zones(r, res.active, prof, W)
        th_s = theory_stamp(p)
        # Axisymmetric pressure (sigma_rr + sigma_tt)/R of the membrane, per annulus.
        press = (np.array(srr_p) + np.array(stt_p)) * scale / R if math.isfinite(R) else np.zeros(len(srr_p))
        neg = np.flatnonzero(press < 0)
        z["pressure"] = press.tolist()
        z["pressure_sign_change"] = float(rc_s[neg[0]]) if len(neg) else math.nan
        rr = prof[:, 0]
        with np.errstate(divide="ignore"):
            z["wavelength_gap_itft"] = T.wavelength_gap(rr, p["delta"], R).tolist()
        z["theory"] = th_s
        out["stamp"] = z
        e = res.energy
        out["stamp"]["reaction_top"] = float(e.get("reaction_top", math.nan))
        out["stamp"]["reaction_bottom"] = float(e.get("reaction_bottom", math.nan))
        out["stamp"]["contact_fraction_top"] = float(e.get("contact_fraction_top", math.nan))
        out["stamp"]["contact_fraction_bottom"] = float(e.get("contact_fraction_bottom", math.nan))
    return out


def stamp_zones(r, active, profile, W, frac=0.01):
    """Zones of a stamped sheet per annulus, and the radii L1 and L2.

    An annulus is *gap-limited* when it touches both shells (at least ``frac`` of its
    vertices on each), *curvature-limited* when it is wrinkled but touches only the
    bottom shell, and *core* when it is not wrinkled.  L1 is the inner radius of the
    outermost run of gap-limited annuli (W if there is none), L2 that of the outermost
    run of wrinkled annuli (W if none).
    """
    edges = annuli(W)
    zones, top, bot = [], [], []
    for j, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        sel = (r >= lo) & (r < hi)
        n = max(int(sel.sum()), 1)
        ft, fb = float((active[sel] == 1).sum()) / n, float((active[sel] == -1).sum()) / n
        top.append(ft)
        bot.append(fb)
        wrinkled = profile[j, 1] > 0
        zones.append("gap" if (ft >= frac and fb >= frac) else ("curvature" if wrinkled else "core"))

    def inner_edge(ok):
        j = len(ok)
        while j > 0 and ok[j - 1]:
            j -= 1
        # Allow the free-edge annulus itself to differ.
        if j == len(ok) and len(ok) > 1:
            j2 = len(ok) - 1
            while j2 > 0 and ok[j2 - 1]:
                j2 -= 1
            j = j2 if j2 < len(ok) - 1 else j
        return float(edges[j])

    L1 = inner_edge([z == "gap" for z in zones])
    L2 = inner_edge([z in ("gap", "curvature") for z in zones])
    return {"zones": zones, "top_fraction": top, "bottom_fraction": bot, "L1": L1, "L2": L2}


def theory_stamp(p: dict) -> dict:
    """The paper's stamping scalings for the parameters ``p`` (:mod:`petsheet.post.theory`)."""
    return T.stamp(p["W"], p["R"], p["delta"], p["thickness"])


def write_analysis(path: str, out: dict):
    """Store the results in ``/analysis`` of the file (atomic; :mod:`petsheet.io.groups`)."""
    write_group(path, "analysis", out)


def store_analysis(path: str, out: dict):
    """Store ``/analysis`` in ``path`` unless the file is read-only (None, or why not)."""
    return store_group(path, "analysis", out)


def _ratio(a: float, b: float) -> float:
    """``a / b``, nan when ``b`` is zero (a flat sheet has no U_bare)."""
    return a / b if b else math.nan


def table(out: dict) -> str:
    """A short human-readable summary, headed by the file's status."""
    th = out["theory"]
    en = out["energies"]

    def f(v, fmt="{:.4g}"):
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)

    W = out["W"]
    U_bare = out["parameters"]["U_bare"]
    status = str(out.get("status"))
    lines = [f"{'quantity':<28}{'measured':>14}{'ITFT':>14}",
             f"{'status':<28}{status:>14}"]
    if status != "converged":
        lines.append(f"  (a {status} state, not a converged one: its measurements are provisional)")
    lines += [f"{'wrinkled':<28}{str(out['has_wrinkles']):>14}",
             f"{'m at edge':<28}{out['m_edge']:>14d}",
             f"{'lambda/W (edge)':<28}{f(out['wavelength_edge'] / W):>14}{f(th.get('wavelength', math.nan) / W):>14}",
             f"{'L/W (' + out['core_radius_method'] + ')':<28}{f(out['core_radius'] / W):>14}"
             f"{f(th.get('core_radius', math.nan) / W):>14}",
             f"{'  error bar (FWHM)/W':<28}{f(out['core_radius_error'] / W):>14}",
             f"{'U_strain/U_bare':<28}{f(en['strain_over_U_bare']):>14}"
             f"{f(_ratio(th.get('U_strain', math.nan), U_bare)):>14}",
             f"{'(U_bend+U_sub)/U_bare':<28}{f(en['bend_over_U_bare'] + en['substrate_over_U_bare']):>14}"
             f"{f(_ratio(th.get('U_bend_plus_sub', math.nan), U_bare)):>14}",
             f"{'U_total/U_bare':<28}{f(en['total_over_U_bare']):>14}",
             f"{'U_strain/(U_bend+U_sub)':<28}{f(en['strain_over_bend_plus_sub']):>14}"]
    st = out.get("stamp")
    if st:
        ts = st["theory"]
        lines += [f"{'stamp: L1/W':<28}{f(st['L1'] / W):>14}{f(ts.get('L1', math.nan) / W):>14}",
                  f"{'stamp: L2/W':<28}{f(st['L2'] / W):>14}{f(ts.get('L2_scaling', math.nan) / W):>14}",
                  f"{'stamp: reaction top':<28}{f(st['reaction_top']):>14}",
                  f"{'stamp: contact top/bottom':<28}{f(st['contact_fraction_top']) + '/' + f(st['contact_fraction_bottom']):>14}",
                  f"{'stamp: pressure sign r/W':<28}{f(st['pressure_sign_change'] / W):>14}{f(1 / math.sqrt(2)):>14}",
                  f"{'stamp: delta/t':<28}{f(ts.get('delta_over_t', math.nan)):>14}"]
    return "\n".join(lines)


def to_json(out: dict) -> str:
    """JSON with non-finite numbers as null."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v
    return json.dumps(clean(out), indent=1)
