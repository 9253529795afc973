"""Property-based: the command line's own surface, beyond scenes (issue 15).

Hypothesis draws output paths (extensions, trailing slashes, existing directories,
the input's own path), export targets, TAO types and restart files, and runs the
real command in a fresh copy of a small directory of inputs.  Every command must
exit 0 or 2 without a traceback, and no file that existed before may change
unless it is the command's named output (a run's output includes its sidecar).
"""
import hashlib
import os
import shutil

import h5py
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import run_cli

SCENE = """
[sheet]
W = 4
perturbation = 0.01
[physics]
W_over_R = 0.1
chi_inv = 10
epsilon = 1e-3
[solver]
gatol = 1e-5
max_it = 30
"""

# Names that exist in the inputs directory, and some that do not.
EXISTING = ["w.toml", "good.h5", "good.xdmf", "other.h5", "damaged.h5", "text.txt", "adir"]
TARGETS = EXISTING + ["out.h5", "out.xdmf", "out.xmf", "out.vtu", "out.vtk", "out.txt", "out", "adir/",
                      "adir/out.h5", "nodir/x.h5", "nodir/", "out.h5/", "", ".", "..", "good.vtu"]
paths = st.one_of(st.sampled_from(TARGETS), st.text(alphabet="ab./_-", max_size=6))


def _tao_types():
    from petsheet.solve.minimizer import TAO_TYPES

    return TAO_TYPES + ["nonsense"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    (d / "w.toml").write_text(SCENE)
    (d / "o.toml").write_text(SCENE.replace("W = 4", "W = 5"))
    for scene, out in (("w.toml", "good.h5"), ("o.toml", "other.h5")):
        r = run_cli("run", scene, "-o", out, cwd=str(d))
        assert r.returncode == 0, r.stderr[-2000:]
    os.remove(d / "o.toml")
    os.remove(d / "other.xdmf")
    shutil.copy(d / "good.h5", d / "damaged.h5")
    with h5py.File(d / "damaged.h5", "a") as f:
        del f["state/q"], f["vertex/bend"]
    (d / "text.txt").write_text("not a result\n")
    (d / "adir").mkdir()
    return d


def snapshot(d):
    out = {}
    for root, dirs, files in os.walk(d):
        for name in files:
            p = os.path.join(root, name)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, d)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def named_outputs(argv):
    """The files a command may change: its named (or default) output, and a run's sidecar.

    Never the scene or the file exported, even when named as the output.
    """
    if argv[0] == "export":
        out = argv[argv.index("-o") + 1] if "-o" in argv else os.path.splitext(argv[1])[0] + ".vtu"
        outs = {out}
    else:
        out = argv[argv.index("-o") + 1]
        outs = {out, os.path.splitext(out)[0] + ".xdmf"}
    return {os.path.normpath(p) for p in outs if p} - {os.path.normpath(argv[1])}


commands = st.one_of(
    st.builds(lambda o, restart, ttype: ["run", "w.toml", "-o", o]
              + (["--restart", restart] if restart else []) + (["-tao_type", ttype] if ttype else []),
              paths, st.one_of(st.none(), st.sampled_from(EXISTING + ["missing.h5"])),
              st.one_of(st.none(), st.sampled_from(_tao_types()))),
    st.builds(lambda src, o: ["export", src] + (["-o", o] if o is not None else []),
              st.sampled_from(EXISTING + ["missing.h5"]), st.one_of(st.none(), paths)),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=commands)
@example(argv=["run", "w.toml", "-o", "w.toml"])
@example(argv=["run", "w.toml", "-o", "good.xdmf"])
@example(argv=["run", "w.toml", "-o", "nodir/"])
@example(argv=["run", "w.toml", "-o", "out.h5", "--restart", "other.h5"])
@example(argv=["export", "good.h5", "-o", "good.xdmf"])
@example(argv=["export", "good.h5", "-o", "good.h5"])
def test_cli_surface_exits_0_or_2_and_loses_nothing(inputs, tmp_path_factory, argv):
    d = tmp_path_factory.mktemp("fuzz")
    shutil.copytree(inputs, d, dirs_exist_ok=True)
    before = snapshot(d)
    r = run_cli(*argv, cwd=str(d), timeout=120)
    assert r.returncode in (0, 2), (argv, r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "PETSC ERROR" not in r.stderr, (argv, r.stderr[-2000:])
    if r.returncode == 2:
        assert len([ln for ln in r.stderr.splitlines() if ln.startswith("petsheet: error")]) == 1, r.stderr
    after = snapshot(d)
    allowed = named_outputs(argv) if r.returncode == 0 else set()
    changed = {p for p, h in before.items() if after.get(p) != h}
    assert changed <= allowed, (argv, changed, r.stderr[-2000:])
    assert not [p for p in after if ".tmp" in p], (argv, sorted(after))
