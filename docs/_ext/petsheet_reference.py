"""The guide's generated reference pages: scene keys from the scene schema, the command
line from petsheet's argparse parser.

Each page is Markdown written into ``docs/reference/_generated/`` when the build starts
(``builder-inited``) and pulled into a hand-written page by MyST's ``{include}``, so
the reference is never written twice: a key added to the schema or a flag added to the
parser appears in the guide on the next ``make docs``.  ``tests/test_docs.py`` imports
this module to check that nothing the schema or the parser knows is missing.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))
GENERATED = os.path.join(os.path.dirname(HERE), "reference", "_generated")


def _cell(text) -> str:
    """A Markdown table cell: pipes escaped, one line."""
    return str(text).replace("|", "\\|").replace("\n", " ").strip()


def _sentence(text) -> str:
    """``text`` as a sentence: first letter capital, one full stop."""
    text = (text or "").strip().rstrip(".")
    return text[:1].upper() + text[1:] + "." if text else ""


# --------------------------------------------------------------------------------------
# Scene keys
def scene_keys():
    """Every scene key as ``(section, key, type, default, allowed, meaning)`` rows.

    From :func:`petsheet.model.scene.key_table` when the schema provides one, else from
    ``SCHEMA`` (type, allowed values) and the :class:`~petsheet.model.scene.Scene` and
    :class:`~petsheet.model.scene.SolverSettings` dataclasses (defaults).  ``default`` is
    the TOML text of the default, or None for a key without one.
    """
    from petsheet.model import scene as sc

    if hasattr(sc, "key_table"):
        rows = []
        for r in sc.key_table():
            key = r["key"]
            section, _, name = key.rpartition(".")
            toml = r.get("default_toml")
            default = (toml if toml not in (None, "", "(none)") else None) if "default_toml" in r else _default_text(r.get("default"))
            rows.append((section, name, r.get("type", ""), default, r.get("allowed", ""), r.get("meaning", "")))
        return rows
    scene_fields = {f.name: f for f in dataclasses.fields(sc.Scene)}
    solver_fields = {f.name: f for f in dataclasses.fields(sc.SolverSettings)}
    aliases = {("output", "path"): "output"}
    rows = []
    for section, keys in sc.SCHEMA.items():
        for key, (typ, allowed) in keys.items():
            if section == "" and typ is dict:
                continue  # the tables themselves
            fields = solver_fields if section == "solver" else scene_fields
            f = fields.get(aliases.get((section, key), key))
            default = None
            if f is not None:
                default = f.default if f.default is not dataclasses.MISSING else (
                    f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
            rows.append((section, key, typ.__name__, _default_text(default), allowed, ""))
    return rows


def _default_text(value):
    """A default as TOML text (None: the key has no default)."""
    if value is None:
        return None
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(f'"{v}"' if isinstance(v, str) else str(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{}" if not value else str(value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def scene_keys_markdown() -> str:
    """The scene-key tables, one per section (a column no key fills is left out)."""
    out = []
    rows = scene_keys()
    cols = [("allowed", 4), ("meaning", 5)]
    cols = [(name, i) for name, i in cols if any(str(r[i]).strip() for r in rows)]
    head = "| key | type | default | " + " | ".join(n for n, _ in cols) + " |"
    rule = "|---|---|---|" + "---|" * len(cols)
    for section in dict.fromkeys(r[0] for r in rows):
        title = f"`[{section}]`" if section else "Top level"
        out += [f"## {title}", "", head, rule]
        for r in rows:
            if r[0] == section:
                full = f"{r[0]}.{r[1]}" if r[0] else r[1]
                shown = f"`{r[3]}`" if r[3] is not None else "—"
                cells = [f"`{full}`", _cell(r[2]), _cell(shown)] + [_cell(r[i]) for _, i in cols]
                out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


# --------------------------------------------------------------------------------------
# Command line
def parser() -> argparse.ArgumentParser:
    """petsheet's argparse parser (whatever the CLI module calls its builder)."""
    from petsheet import cli

    for name in ("build_parser", "make_parser", "parser", "_parser"):
        fn = getattr(cli, name, None)
        if callable(fn):
            return fn()
    raise RuntimeError("petsheet.cli has no parser builder")


def subcommands(p: argparse.ArgumentParser):
    """``[(name, help, subparser)]`` of the parser's subcommands."""
    out = []
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                out.append((name, helps.get(name, ""), sub))
    return out


def options(p: argparse.ArgumentParser):
    """The parser's own arguments (help and the subcommand selector left out)."""
    return [a for a in p._actions
            if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]


def _value(a: argparse.Action) -> str:
    if a.nargs == 0:
        return "—"
    if a.choices:
        return " \\| ".join(f"`{c}`" for c in a.choices)
    meta = a.metavar or (a.dest.upper() if a.option_strings else a.dest)
    if a.nargs in ("+", "*"):
        return f"`{meta} …`"
    if a.nargs == "?" and not a.option_strings:
        return f"`[{meta}]`"
    return f"`{meta}`"


def _arg_default(a: argparse.Action) -> str:
    if a.nargs == 0 or a.default in (None, [], argparse.SUPPRESS):
        return "—"
    return f"`{a.default}`"


def cli_markdown() -> str:
    """One section per subcommand: its arguments as a table."""
    p = parser()
    out = []
    top = [a for a in options(p)]
    if top:
        out += ["## `petsheet`", "", "| argument | value | default | meaning |", "|---|---|---|---|"]
        for a in top:
            names = ", ".join(f"`{o}`" for o in a.option_strings) or f"`{a.dest}`"
            out.append(f"| {names} | {_value(a)} | {_arg_default(a)} | {_cell(a.help or '')} |")
        out.append("")
    for name, help_, sub in subcommands(p):
        out += [f"## `petsheet {name}`", "", _sentence(help_), "",
                "| argument | value | default | meaning |", "|---|---|---|---|"]
        for a in options(sub):
            names = ", ".join(f"`{o}`" for o in a.option_strings) or f"`{a.metavar or a.dest}` (positional)"
            out.append(f"| {names} | {_value(a)} | {_arg_default(a)} | {_cell(a.help or '')} |")
        out.append("")
    return "\n".join(out)


# --------------------------------------------------------------------------------------
#: The top-level pages the index names itself; any other top-level page is a study page.
INDEXED = ("index", "getting-started", "validation", "robustness", "tradeoffs", "hdf5", "changelog")


def study_pages_markdown() -> str:
    """A toctree of the top-level pages the index does not name (pages added beside the
    guide's own, such as a study's), so that a new page is in the guide at once; empty
    when there is none."""
    docs = os.path.dirname(HERE)
    extra = sorted(f[:-3] for f in os.listdir(docs) if f.endswith(".md") and f[:-3] not in INDEXED)
    if not extra:
        return ""
    return "\n".join(["```{toctree}", ":maxdepth: 1", ":caption: Studies", ""] + extra + ["```", ""])


def write_generated(app=None):
    """Write the generated pages (only when their text changed, so Sphinx rebuilds little)."""
    os.makedirs(GENERATED, exist_ok=True)
    for name, text in (("scene_keys.md", scene_keys_markdown()), ("cli.md", cli_markdown()),
                       ("study_pages.md", study_pages_markdown())):
        path = os.path.join(GENERATED, name)
        old = open(path).read() if os.path.exists(path) else None
        if old != text:
            with open(path, "w") as fh:
                fh.write(text)


def setup(app):
    app.connect("builder-inited", write_generated)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
