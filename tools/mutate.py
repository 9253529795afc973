#!/usr/bin/env python3
"""Mutation check: each deliberate fault must make at least one test fail.

Each fault is a textual edit of one spot of the package, applied to a scratch copy
of the repository (``git ls-files``); the compiled kernel is rebuilt there when the
fault is in C.  The suite then runs on the copy, fast files first, stopping at the
first failure (``pytest -x``).  A fault whose edit no longer matches exactly one
spot is an error: the table must describe the code as it is.

Usage: ``python tools/mutate.py [--only NAME ...] [--doc FILE]`` (``make mutate``); ``--doc``
replaces the table between the ``mutation:begin``/``mutation:end`` markers of FILE.
Exit status 1 when a fault survives.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# (name, file, old, new): `old` must occur exactly once in `file`.
FAULTS = [
    ("kappa x 2", "petsheet/solve/problem.py", "mod.Bend(scene.kappa,", "mod.Bend(2 * scene.kappa,"),
    ("K x 2", "petsheet/solve/problem.py", "energy.Substrate(scene.K)", "energy.Substrate(2 * scene.K)"),
    ("k x 2", "petsheet/solve/problem.py", "mod.Strain(scene.k,", "mod.Strain(2 * scene.k,"),
    ("one boundary triangle dropped", "petsheet/model/sheet.py",
     "    has_dn = (up >= 0) & (upleft >= 0)\n",
     "    has_dn = (up >= 0) & (upleft >= 0)\n    has_dn[np.flatnonzero(has_dn)[-1]] = False\n"),
    ("the last down triangle of every row dropped (distributed generation)", "petsheet/model/sheet.py",
     "return (i >= self.dn_lo[r]) & (i <= self.dn_hi[r])", "return (i >= self.dn_lo[r]) & (i < self.dn_hi[r])"),
    ("stamp bounds swapped", "petsheet/solve/problem.py",
     "la[:, 2], ua[:, 2] = -self.scene.delta, self.scene.delta",
     "la[:, 2], ua[:, 2] = self.scene.delta, -self.scene.delta"),
    ("chart Jacobian transposed (C pull-back computes J g, not J^T g)", "petsheet/energy/_ckernel.c",
     "        gi[0] = f * (gi[0] - nis * u);\n        gi[1] = f * (gi[1] - nis * v);\n        gi[2] = ng + K * h;\n",
     "        const double gu = gi[0], gv = gi[1], gh = gi[2], w = f * (u * gu + v * gv) * is * is;\n"
     "        gi[0] = f * gu - w * u + u * is * gh;\n        gi[1] = f * gv - w * v + v * is * gh;\n"
     "        gi[2] = -w * R + R * is * gh + K * h;\n"),
    ("TAO capped at 2 iterations", "petsheet/solve/minimizer.py",
     '"tao_max_it": settings.max_it,', '"tao_max_it": 2,'),
    ("the hybrid's Newton cap ignored", "petsheet/solve/minimizer.py",
     "max_it=settings.newton_max_it or settings.max_it", "max_it=settings.max_it"),
    ("LMVM history under each BQNK type's own prefix", "petsheet/solve/minimizer.py",
     'return "tao_bqnk_" if ttype.startswith("bqnk") else f"tao_{ttype}_"', 'return f"tao_{ttype}_"'),
    ("scene options removed before the solve", "petsheet/solve/minimizer.py",
     "                with manager.inserted():\n                    tao.solve()\n",
     "                tao.solve()\n"),
    ("plain command-line -tao_* options not put under the TAO's prefix", "petsheet/solve/options.py",
     "        if self.prefix:  # the command line's own tao_* keys", "        if False:  # the command line's own tao_* keys"),
    ("the active-set estimate left on", "petsheet/solve/minimizer.py",
     '    if ttype in ACTIVE_SET_TYPES:\n        table["tao_bnk_as_type"] = "none"\n', ''),
    ("the default solver without bounds is BQNLS", "petsheet/model/scene.py",
     '("bqnls" if bounded else SolverType.LBFGS.value)', '"bqnls"'),
    ("the hybrid's two stages under one prefix", "petsheet/solve/minimizer.py",
     "                    HYBRID_PREFIXES[1]))", "                    HYBRID_PREFIXES[0]))"),
    ("a hybrid's stages deaf to -sheet_tao_*", "petsheet/solve/options.py",
     "    if prefix != SHEET_PREFIX and prefix.startswith(SHEET_PREFIX):", "    if False:"),
    ("a bond owned by two ranks (mesh scatter)", "petsheet/model/sheet.py",
     "own_b = (sheet.bonds[:, 0] >= lo) & (sheet.bonds[:, 0] < hi)",
     "own_b = (sheet.bonds[:, 0] >= lo) & (sheet.bonds[:, 0] <= hi)"),
    ("Winkler sign of h flipped (C pull-back)", "petsheet/energy/_ckernel.c",
     "        gi[2] = ng + K * h;\n", "        gi[2] = ng - K * h;\n"),
    ("rest angles of a curved target sign-flipped", "petsheet/model/target.py",
     'return np.arctan2(np.einsum("ij,ij->i", d, np.cross(na, nb)),',
     'return np.arctan2(-np.einsum("ij,ij->i", d, np.cross(na, nb)),'),
    ("Newton's MUMPS factor without null-pivot detection", "petsheet/solve/newton.py",
     '                prefix + "mat_mumps_icntl_24": 1}', "}"),
    ("ITFT applies to a curved target", "petsheet/theory.py",
     'return math.isfinite(R) and (R1 is None or R1 == R2) and target == "flat"',
     'return math.isfinite(R) and (R1 is None or R1 == R2)'),
    ("analysis frame about the centroid, not a curved target's defect", "petsheet/post/analysis.py",
     'anchor = target_anchor(res.X, res.x, res.attrs.get("target", "flat"), comm)', "anchor = None"),
    ("rest angle's sine dropped (C bend kernel)", "petsheet/energy/_ckernel.c",
     "const double c = c0[3 * t + k], sn = s0[3 * t + k];", "const double c = c0[3 * t + k], sn = 0.0 * s0[3 * t + k];"),
    ("quadric chart: the pull-back's normal-offset term dropped (C)", "petsheet/energy/_ckernel.c",
     "        gi[0] = gx + au * gz - hp * a * (gx + au * pgh);\n", "        gi[0] = gx + au * gz;\n"),
    ("a saddle sweep's figures draw the ITFT lines", "petsheet/post/plots.py",
     "    itft = itft_applies(rows)\n", "    itft = True\n"),
    ("the apex offset counts one vertex too few", "petsheet/post/analysis.py",
     "c = tot[:2] / max(tot[2], 1.0)", "c = tot[:2] / max(tot[2] - 1.0, 1.0)"),
    ("quadric chart: the Hessian's curvature term loses h n_uu", "petsheet/discretize/chart.py",
     "C[:, 0, 0] = a * g[:, 2] + h * (2.0 * gNu * phu + Ng * phuu)", "C[:, 0, 0] = a * g[:, 2]"),
    ("L-BFGS: the second loop's correction sign flipped", "petsheet/solve/lbfgs.py",
     "            c[i] = alpha[i] - yr / SY[i, i]\n", "            c[i] = alpha[i] + yr / SY[i, i]\n"),
    ("L-BFGS: a skipped pair leaves the oldest pair's s . g untaken", "petsheet/solve/lbfgs.py",
     "                self.sg[old] = self._sum(float(S[old] @ G))\n", "                pass\n"),
    ("L-BFGS: no restart when a step moves nothing (the same direction for ever)", "petsheet/solve/lbfgs.py",
     "        stalled = self.prev is not None and self._new_pair(X, G)\n",
     "        stalled = self.prev is not None and self._new_pair(X, G) and False\n"),
    ("L-BFGS: a compiled kernel of another source version called anyway", "petsheet/solve/lbfgs.py",
     "            if found != QN_INTERFACE:\n", "            if False:\n"),
    ("the hybrid's switch moved by the scene's gatol under the paper's rule", "petsheet/solve/minimizer.py",
     "switch = settings.switch_gatol if self.paper_tol > 0 else max(settings.switch_gatol, settings.gatol)",
     "switch = max(settings.switch_gatol, settings.gatol)"),
    ("one default history for every quasi-Newton family", "petsheet/solve/minimizer.py",
     "    return LBFGS_HISTORY if ttype == \"python\" else LMVM_HISTORY\n", "    return LMVM_HISTORY\n"),
    ("a point file of the earlier default history taken as another scene", "petsheet/study.py",
     "        old[\"solver.history\"] = 0  # the default then and now\n", "        pass\n"),
    ("the fused line search without the curvature condition", "petsheet/solve/lbfgs.py",
     "                            and abs(gd) + gtol * gd0 <= 0.0)", "                            )"),
    ("the fused line search hands TAO the failed trial point", "petsheet/solve/lbfgs.py",
     "                    self._restore(X, G)\n", "                    pass\n"),
    ("single-precision pairs stored in double", "petsheet/solve/lbfgs.py",
     "dtype = np.float32 if self.pairs_precision == \"single\" else np.float64", "dtype = np.float64"),
    ("single-precision pairs: products summed in single (the numpy passes)", "petsheet/solve/lbfgs.py",
     "sb, yb = np.asarray(sp[b], dtype=np.float64), np.asarray(yp[b], dtype=np.float64)", "sb, yb = sp[b], yp[b]"),
    ("the compiled L-BFGS passes built with -ffast-math and FMA", "setup.py",
     '"-fno-math-errno", "-ffp-contract=off"]', '"-fno-math-errno", "-ffast-math", "-mfma"]'),
    ("a paired dot product of the compiled passes takes the wrong vector", "petsheet/solve/_qnkernel.c",
     "            q += LC(c + i) * LE(e + i);", "            q += LC(c + i) * LB(b + i);"),
    ("the compiled passes' paired dot products combine their lanes in another order", "petsheet/solve/_qnkernel.c",
     "        *ab += (p0 + p[1]) + (p[2] + p[3]);", "        *ab += ((p0 + p[1]) + p[2]) + p[3];"),
    ("stamping zones: the excess-length test dropped", "petsheet/post/profile.py",
     "if not (x > 0) or not (e >= EXCESS_TAKEN_MIN):", "if not (x > 0):"),
    ("a study's finished point solved again (resume check dropped)", "petsheet/study.py",
     "        if state is PointState.DONE:\n", "        if state is None:\n"),
]

# Fast, physics-heavy files first: a surviving fault costs the whole suite.
ORDER = ["test_exact_states.py", "test_options.py", "test_lbfgs.py", "test_target.py", "test_lattice.py", "test_energy.py",
         "test_chart.py", "test_topography.py", "test_physics.py",
         "test_mpi.py", "test_stamping.py", "test_analysis.py", "test_robustness.py", "test_scene.py",
         "test_properties.py", "test_sweep.py"]


def scratch_copy(dest):
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        os.makedirs(os.path.join(dest, os.path.dirname(f)), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, f), os.path.join(dest, f))


def apply(dest, path, old, new):
    p = os.path.join(dest, path)
    text = open(p).read()
    n = text.count(old)
    if n != 1:
        raise SystemExit(f"mutate: fault spot in {path} occurs {n} times (expected once): {old!r}")
    open(p, "w").write(text.replace(old, new))


def build(dest):
    subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=dest, check=True,
                   capture_output=True)


def run_suite(dest):
    tests = [os.path.join("tests", t) for t in ORDER]
    rest = sorted(f for f in os.listdir(os.path.join(dest, "tests"))
                  if f.startswith("test_") and f.endswith(".py") and f not in ORDER)
    tests += [os.path.join("tests", t) for t in rest]
    env = dict(os.environ, PYTHONPATH=dest)
    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                       cwd=dest, env=env, capture_output=True, text=True)
    failed = [ln.split(" ")[1] for ln in r.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
    return r.returncode, failed, time.time() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="run only faults whose name contains one of these")
    ap.add_argument("--doc", help="put the result table between the markers of this markdown file")
    args = ap.parse_args(argv)
    faults = [f for f in FAULTS if not args.only or any(o in f[0] for o in args.only)]
    # The control: unmutated, the same run must pass, or no failure below means anything.
    with tempfile.TemporaryDirectory(prefix="petsheet-control-") as dest:
        scratch_copy(dest)
        build(dest)
        rc, failed, dt = run_suite(dest)
    print(f"{'control (no fault)':66s} {'passed' if rc == 0 else 'FAILED':8s} ({dt:.0f} s)", flush=True)
    if rc != 0:
        raise SystemExit(f"mutate: the unmutated suite fails ({failed}): fix it first")
    rows, survived = [("control (no fault)", "-", "passed", "(none)", f"{dt:.0f}")], 0
    for name, path, old, new in faults:
        with tempfile.TemporaryDirectory(prefix="petsheet-mutant-") as dest:
            scratch_copy(dest)
            apply(dest, path, old, new)
            build(dest)
            rc, failed, dt = run_suite(dest)
        # A suite killed by a signal (a mutant's illegal instruction, say) failed too.
        caught = rc != 0 and (failed or rc < 0)
        survived += not caught
        first = failed[0] if failed else (f"(killed by signal {-rc})" if rc < 0 else "(none)")
        rows.append((name, path, "caught" if caught else "SURVIVED", first, f"{dt:.0f}"))
        print(f"{name:66s} {rows[-1][2]:8s} {first}  ({dt:.0f} s)", flush=True)
    table = ["| fault | file | result | first failing test | s |", "|---|---|---|---|---|"]
    table += [f"| {n} | `{p}` | {r} | `{t}` | {s} |" for n, p, r, t, s in rows]
    if args.doc:
        # A user page: it says how to rebuild the table, not when or at which commit it ran.
        stamp = "Rebuilt by `make mutate` (`tools/mutate.py --doc docs/robustness.md`)."
        begin, end = "<!-- mutation:begin -->", "<!-- mutation:end -->"
        doc = open(args.doc).read()
        i, j = doc.index(begin) + len(begin), doc.index(end)
        open(args.doc, "w").write(doc[:i] + "\n" + stamp + "\n\n" + "\n".join(table) + "\n" + doc[j:])
    print("\n".join(table))
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
