"""The public Python API (petsheet.load_scene / solve / ...): the README's example, run as
it is printed, equals the command line's result bit for bit on the same rank count."""
import json
import os
import re
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, clean_env, run_cli, run_cmd


def readme_example() -> str:
    """The first ``python`` block of the README's "Python API" section."""
    with open(os.path.join(ROOT, "README.md")) as fh:
        text = fh.read()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "README.md: the Python API section has no python block"
    return m.group(1)


# Runs the example as a script, then records what the test compares: the scene it
# solved (to run the same one through the command line) and the energy it reported.
_DRIVER = """
import json, runpy
from mpi4py import MPI
ns = runpy.run_path("example.py")
if MPI.COMM_WORLD.rank == 0:
    with open("solved.toml", "w") as fh:
        fh.write(ns["scene"].to_toml())
    r = ns["result"]
    with open("api.json", "w") as fh:
        json.dump({"total": r.energies.total.hex(), "iterations": r.iterations,
                   "status": str(r.status)}, fh)
"""


@pytest.mark.parametrize("nprocs", [1, 2])
def test_readme_example_equals_the_cli(nprocs, tmp_path):
    example = readme_example()
    os.makedirs(tmp_path / "runs")
    for name in re.findall(r'"(runs/[^"]+\.toml)"', example):  # the scene files it names
        shutil.copy(os.path.join(ROOT, name), tmp_path / name)
    (tmp_path / "example.py").write_text(example)
    (tmp_path / "driver.py").write_text(_DRIVER)
    np_ = nprocs if nprocs > 1 else None
    r = run_cmd([sys.executable, "driver.py"], np_=np_, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr[-3000:]
    api = json.loads((tmp_path / "api.json").read_text())
    saved = re.search(r'\.save\("([^"]+)"\)', example).group(1)

    r = run_cli("run", "solved.toml", "-o", "cli.h5", np_=np_, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(tmp_path / saved, "r") as a, h5py.File(tmp_path / "cli.h5", "r") as c:
        assert a.attrs["nprocs"] == c.attrs["nprocs"] == nprocs
        assert a.attrs["scene"] == c.attrs["scene"]  # the same scene, resolved alike
        assert a.attrs["iterations"] == c.attrs["iterations"] == api["iterations"]
        assert a.attrs["status"] == c.attrs["status"] == api["status"]
        # bit for bit: the same floating-point number, not a tolerance
        assert float(a["energy"].attrs["total"]).hex() == float(c["energy"].attrs["total"]).hex() == api["total"]
        for k in ("strain", "bend", "substrate", "wall"):
            assert a["energy"].attrs[k] == c["energy"].attrs[k]
        assert np.array_equal(a["state/q"][...], c["state/q"][...])


def test_import_does_not_start_petsc():
    # `import petsheet` and its typed records cost no PETSc start-up; the API loads on use.
    code = ("import sys, petsheet\n"
            "from petsheet import Status, Confinement, Energies\n"
            "assert 'petsc4py.PETSc' not in sys.modules, 'PETSc imported'\n"
            "assert callable(petsheet.solve) and callable(petsheet.load_scene)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=clean_env(), cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_enums_are_their_strings():
    from petsheet.results import Confinement, Status

    assert Status.CONVERGED == "converged" and str(Status.STOPPED) == "stopped"
    assert f"{Status.INTERRUPTED}" == "interrupted" and "%s" % Status.DIVERGED == "diverged"
    assert Status("running") is Status.RUNNING
    assert Status.CONVERGED.done and Status.STOPPED.done and not Status.DIVERGED.done
    assert Status.INTERRUPTED.resumable and not Status.CONVERGED.resumable
    assert Confinement.STAMP.confined and Confinement.PENALTY.confined and not Confinement.NONE.confined
    with pytest.raises(ValueError):
        Status("finished")


def test_load_scene_overrides_and_text():
    import petsheet
    from petsheet.errors import PetsheetError
    from petsheet.model.scene import load_scene as load_file

    path = os.path.join(ROOT, "runs", "stamp.toml")
    a = petsheet.load_scene(path, overrides={"sheet.W": 16, "physics.delta": 0.1, "solver.type": "blmvm"})
    b = load_file(path, ["sheet.W=16", "physics.delta=0.1", "solver.type=blmvm"])
    assert a.to_toml() == b.to_toml()
    assert (a.W, a.delta, a.solver.type) == (16.0, 0.1, "blmvm")
    with open(path) as fh:
        c = petsheet.load_scene(fh.read(), overrides=["sheet.W=16", "physics.delta=0.1", "solver.type=blmvm"])
    assert c.to_toml() == a.to_toml()
    # one form of a pair replaces the other, as --set does
    d = petsheet.load_scene(None, overrides={"physics.kappa": 0.5})
    assert d.kappa == 0.5
    with pytest.raises(PetsheetError, match="sheet.W"):
        petsheet.load_scene(path, overrides={"sheet.W": -1.0})
    with pytest.raises(PetsheetError, match="cannot read scene"):
        petsheet.load_scene("no/such/scene.toml")


def test_solve_returns_a_typed_result(tmp_path):
    # The API's result against the file it saves: the energies are the /energy attributes,
    # the positions the file's state/positions, the counts the root attributes.
    from petsc4py import PETSc

    import petsheet
    from petsheet.results import Energies, Result, Status

    scene = petsheet.load_scene(None, overrides={"sheet.W": 8.0})
    res = petsheet.solve(scene, comm=PETSc.COMM_SELF)
    assert isinstance(res, Result) and isinstance(res.energies, Energies)
    assert res.status is Status.CONVERGED and res.reason == "CONVERGED_GATOL" and res.path is None
    e = res.energies
    assert e.total == e.strain + e.bend + e.substrate + e.wall
    assert e.strain > 0 and e.bend > 0 and e.substrate > 0 and e.wall == 0
    out = str(tmp_path / "api.h5")
    assert res.save(out) == out and res.path == out
    pos = res.positions()
    with h5py.File(out, "r") as f:
        assert f.attrs["iterations"] == res.iterations and f.attrs["function_evaluations"] == res.evaluations
        assert f.attrs["paper_gradient_sum"] == res.paper_gradient_sum
        assert Energies.from_totals(dict(f["energy"].attrs)) == e
        assert np.array_equal(f["state/positions"][...], pos)
    res.release()
    with pytest.raises(ValueError, match="no state"):
        res.positions()


@pytest.mark.parallel(nprocs=2)
def test_positions_gathered_on_rank_0(tmp_path):
    # On 2 ranks: rank 0 gets every vertex in the file's order, the other rank None; the
    # slabs (root=None) stacked in rank order are the same array.
    from mpi4py import MPI
    from petsc4py import PETSc

    import petsheet

    comm = MPI.COMM_WORLD
    out = os.path.join(comm.bcast(str(tmp_path), root=0), "p.h5")
    res = petsheet.solve(petsheet.load_scene(None, overrides={"sheet.W": 8.0}), comm=PETSc.COMM_WORLD, output=out)
    whole, mine = res.positions(), res.positions(root=None)
    slabs = comm.gather(mine, root=0)
    if comm.rank == 0:
        with h5py.File(out, "r") as f:
            ref = f["state/positions"][...]
        assert np.array_equal(whole, ref) and np.array_equal(np.concatenate(slabs), ref)
    else:
        assert whole is None


def test_analyze_equals_the_cli_json(tmp_path):
    # petsheet.analyze of a saved result is what `petsheet analyze --json` prints and
    # stores as /analysis: the same mapping, key by key.
    from petsc4py import PETSc

    import petsheet
    from petsheet.results import Analysis, Zones

    scene = petsheet.load_scene(os.path.join(ROOT, "runs", "stamp.toml"),
                                overrides={"sheet.W": 16, "physics.delta": 0.1})
    res = petsheet.solve(scene, comm=PETSc.COMM_SELF, output=str(tmp_path / "s.h5"))
    a = petsheet.analyze(res, comm=PETSc.COMM_SELF)
    assert isinstance(a, Analysis) and isinstance(a.stamp, Zones)
    assert a.status is petsheet.Status.CONVERGED and a.energies.total == res.energies.total
    assert a.stamp.contact_fraction_top > 0 and a.stamp.contact_fraction_bottom > 0
    assert set(map(str, a.stamp.zones)) <= {"gap", "curvature", "core"}
    r = run_cli("analyze", str(tmp_path / "s.h5"), "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    from petsheet.post.analysis import to_json

    assert json.loads(r.stdout) == json.loads(to_json(a))
    # the typed record reads back from its mapping
    assert to_json(Analysis.from_dict(json.loads(to_json(a)))) == to_json(a)
    with pytest.raises(petsheet.PetsheetError, match="save it first"):
        petsheet.analyze(petsheet.solve(scene, comm=PETSc.COMM_SELF))


def test_stability_in_memory_and_from_the_file(tmp_path):
    # petsheet.stability of a solved Result (in memory) and of its file (read back
    # distributed): the same spectrum, stored as /stability, with an Enum verdict.
    from petsc4py import PETSc

    import petsheet
    from petsheet.results import Stability, Verdict

    out = str(tmp_path / "s.h5")
    res = petsheet.solve(petsheet.load_scene(None, overrides={"sheet.W": 8.0}), comm=PETSc.COMM_SELF, output=out)
    a = petsheet.stability(res, k=2)
    assert isinstance(a, Stability) and isinstance(a.verdict, Verdict) and a.path == out
    assert a.rigid.sum() >= 1 and (~a.rigid).sum() >= 2
    # a converged state of the default scene: every non-rigid eigenvalue above -tau
    assert a.verdict is Verdict.MINIMUM and a.lowest > -a.tolerance and not a.saddle
    with h5py.File(out, "r") as f:
        assert f["stability"].attrs["verdict"] == "minimum"
        assert np.array_equal(f["stability/eigenvalues"][...], a.eigenvalues)
    b = petsheet.stability(out, k=2, comm=PETSc.COMM_SELF)
    assert b.verdict is a.verdict and np.array_equal(b.rigid, a.rigid)
    assert np.allclose(b.eigenvalues[~b.rigid], a.eigenvalues[~a.rigid], rtol=1e-6, atol=1e-9 * a.tolerance)
    with pytest.raises(petsheet.PetsheetError, match="must be >= 1"):
        petsheet.stability(out, k=0)
