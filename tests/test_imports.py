"""The import graph of petsheet/: no circles, no up-running imports (the data flow's direction).

Every module of the package is parsed with :mod:`ast` (nothing is imported), and every
``import`` statement counts, module-level or inside a function: a function-level import
that runs up the layers is a circle all the same, only later.  The checker is tested on
synthetic graphs too, so a green run means the rules were applied, not skipped.
"""
from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "petsheet")

#: The layers below the studies: none of them may import a study, the app or the command line.
LOW = ("model", "discretize", "energy", "solve", "io", "post")
#: Above every layer: the application, the sweep, the study driver, the command line, the API.
TOP = ("app", "sweep", "study", "cli", "api")


def module_name(path: str, root: str = ROOT) -> str:
    rel = os.path.relpath(path, os.path.dirname(root))[:-3].replace(os.sep, ".")
    return rel[:-len(".__init__")] if rel.endswith(".__init__") else rel


def imports_of(source: str, name: str, is_package: bool) -> set:
    """The petsheet modules the module ``name`` imports (absolute names), wherever the import stands."""
    package = name if is_package else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "petsheet"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "petsheet":
                continue
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}  # ``from . import theory``: maybe a module
    return out


def graph(root: str = ROOT) -> dict:
    """``{module: set of petsheet modules it imports}`` over every .py file under ``root``."""
    files = {}
    for d, _, names in os.walk(root):
        for f in names:
            if f.endswith(".py"):
                p = os.path.join(d, f)
                files[module_name(p, root)] = p
    g = {}
    for name, p in files.items():
        with open(p) as fh:
            raw = imports_of(fh.read(), name, p.endswith("__init__.py"))
        # Keep the names that are modules (``from .x import f`` names x, not x.f); a package's
        # __init__ is not an edge: importing petsheet.solve.eigen runs petsheet/solve/__init__,
        # which imports nothing here, and counting it would make every package a hub.
        g[name] = {m for m in raw if m in files and m != name and not (files[m].endswith("__init__.py")
                                                                       and m != "petsheet")}
        g[name].discard("petsheet")
    return g


def cycles(g: dict) -> list:
    """The strongly connected components of more than one module, and the self-loops (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in g.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def layer(mod: str) -> str:
    """``petsheet.solve.eigen`` -> ``solve``; ``petsheet.app`` -> ``app``."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def violations(g: dict) -> list:
    """Every edge that breaks a layering rule, as ``(importer, imported, rule)``."""
    bad = []
    for a, targets in g.items():
        for b in targets:
            la, lb = layer(a), layer(b)
            if la in LOW and lb in TOP:
                bad.append((a, b, f"{la} imports {lb}"))
            if la == "io" and lb == "solve":
                bad.append((a, b, "io imports solve"))
            if la == "theory":
                bad.append((a, b, "theory imports petsheet"))
    return bad


# --------------------------------------------------------------------------- the checker itself
def test_the_checker_finds_a_synthetic_cycle_and_each_rule():
    g = {"petsheet.a": {"petsheet.b"}, "petsheet.b": {"petsheet.c"}, "petsheet.c": {"petsheet.a"},
         "petsheet.d": {"petsheet.a"}}
    assert cycles(g) == [["petsheet.a", "petsheet.b", "petsheet.c"]]
    assert cycles({"petsheet.a": {"petsheet.a"}}) == [["petsheet.a"]]
    assert cycles({"petsheet.a": {"petsheet.b"}, "petsheet.b": set()}) == []
    rules = {r for _, _, r in violations({"petsheet.post.x": {"petsheet.study"},
                                          "petsheet.io.y": {"petsheet.solve.z", "petsheet.app"},
                                          "petsheet.theory": {"petsheet.errors"}})}
    assert rules == {"post imports study", "io imports solve", "io imports app", "theory imports petsheet"}
    assert violations({"petsheet.study": {"petsheet.app", "petsheet.solve.eigen"}}) == []


def test_the_parser_counts_function_level_and_relative_imports(tmp_path):
    pkg = tmp_path / "petsheet"
    (pkg / "io").mkdir(parents=True)
    (pkg / "solve").mkdir()
    for p in ("__init__.py", "io/__init__.py", "solve/__init__.py", "solve/eigen.py", "app.py"):
        (pkg / p).write_text("")
    (pkg / "io" / "out.py").write_text("def f():\n    from ..solve import eigen\n    from ..app import x\n")
    g = graph(str(pkg))
    assert g["petsheet.io.out"] == {"petsheet.solve.eigen", "petsheet.app"}
    assert {r for _, _, r in violations(g)} == {"io imports solve", "io imports app"}


# --------------------------------------------------------------------------- the package
def test_the_package_graph_is_read():
    g = graph()
    # A few edges that exist: the reading must see them, or the rules below would hold vacuously.
    assert "petsheet.solve.problem" in g["petsheet.solve.minimizer"]
    assert "petsheet.io.schema" in g["petsheet.io.reader"]
    assert len(g) > 30


def test_no_import_circles():
    assert cycles(graph()) == []


@pytest.mark.parametrize("rule", ["imports app/sweep/study/cli/api", "io imports solve", "theory imports petsheet"])
def test_no_up_running_imports(rule):
    bad = violations(graph())
    if rule.startswith("imports"):
        bad = [b for b in bad if b[2].split(" imports ")[1] in TOP]
    else:
        bad = [b for b in bad if b[2] == rule]
    assert bad == []
