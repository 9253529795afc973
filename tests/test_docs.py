"""The user guide (docs/, built by ``make docs``) cannot rot.

* every command of the getting-started page and the tutorials runs, as written or at
  the reduced size a page declares (``<!-- test: reduced size: replace "A" with "B" -->``,
  applied to its commands and to the files it writes), and each ends with status 0;
* every scene key of the schema and every subcommand and flag of the parser is in the
  generated reference;
* the guide and the README carry no dates, numbered work logs or commit hashes (those
  belong to docs/notes/ and CHANGELOG.md).

Markers on the pages (HTML comments, invisible in the guide): ``<!-- file: NAME -->``
before a fenced block writes the block to NAME in the page's working directory instead
of running it; ``<!-- test: output contains "TEXT" -->`` before a ``sh`` block requires
TEXT in that block's output.
"""
import argparse
import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs")
sys.path.insert(0, os.path.join(DOCS, "_ext"))

import petsheet_reference as ref  # noqa: E402

RUNNABLE = ["getting-started.md"] + sorted(
    os.path.join("tutorials", f) for f in os.listdir(os.path.join(DOCS, "tutorials")) if f != "index.md")

_FENCE = re.compile(r"^```(\w*)\s*$")
_MARK = re.compile(r"<!--\s*(file|test):\s*(.*?)\s*-->")
_REPLACE = re.compile(r"""reduced size: replace (["'])(.*?)\1 with (["'])(.*?)\3""")
_EXPECT = re.compile(r'output contains "(.*?)"')


def blocks(text):
    """``[(lang, body, markers)]`` of a page's fenced blocks, each with the markers just above it,
    and the page's substitutions ``[(old, new)]``."""
    out, subs, pending = [], [], []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        for kind, arg in _MARK.findall(line):
            m = _REPLACE.fullmatch(arg)
            if kind == "test" and m:
                subs.append((m.group(2), m.group(4)))
            else:
                pending.append((kind, arg))
        fence = _FENCE.match(line)
        if fence and fence.group(1):
            j = i + 1
            while not lines[j].startswith("```"):
                j += 1
            out.append((fence.group(1), "\n".join(lines[i + 1:j]) + "\n", pending))
            pending, i = [], j
        elif line.strip() and not _MARK.search(line):
            pending = []
        i += 1
    return out, subs


def test_the_block_parser_reads_markers_and_substitutions():
    page = ('<!-- test: reduced size: replace "W=100" with "W=20" -->\n'
            "<!-- test: reduced size: replace '\"W\": 1' with '\"W\": 2' -->\n\n"
            '<!-- file: a.toml -->\n```toml\nx = 1\n```\n'
            'text\n<!-- test: output contains "ok" -->\n```sh\necho ok\n```\n\n```text\nshown only\n```\n')
    got, subs = blocks(page)
    assert subs == [("W=100", "W=20"), ('"W": 1', '"W": 2')]
    assert got == [("toml", "x = 1\n", [("file", "a.toml")]), ("sh", "echo ok\n", [("test", 'output contains "ok"')]),
                   ("text", "shown only\n", [])]


@pytest.mark.parametrize("page", RUNNABLE)
def test_every_command_of_the_page_runs(page, tmp_path):
    text = open(os.path.join(DOCS, page)).read()
    found, subs = blocks(text)
    assert any(lang == "sh" for lang, _, _ in found), f"{page}: no commands"
    os.symlink(os.path.join(ROOT, "runs"), tmp_path / "runs")
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"],
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMP_NUM_THREADS="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", MPLBACKEND="Agg")
    for lang, body, marks in found:
        for old, new in subs:
            body = body.replace(old, new)
        files = [arg for kind, arg in marks if kind == "file"]
        if files:
            (tmp_path / files[0]).write_text(body)
            continue
        if lang in ("python", "toml"):
            pytest.fail(f"{page}: a {lang} block that is neither run nor a file:\n{body}")
        if lang != "sh":
            continue  # output shown, not a command
        said = ""
        for cmd in [c for c in body.splitlines() if c.strip() and not c.lstrip().startswith("#")]:
            p = subprocess.run(["bash", "-c", cmd], cwd=tmp_path, env=env, capture_output=True, text=True,
                               timeout=600)
            assert p.returncode == 0, f"{page}: `{cmd}` exited {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
            said += p.stdout + p.stderr
        for kind, arg in marks:
            m = _EXPECT.fullmatch(arg)
            if kind == "test" and m:
                assert m.group(1) in said, f"{page}: the commands\n{body}did not print {m.group(1)!r}:\n{said[-3000:]}"


def test_reduced_sizes_apply():
    # A substitution that matches nothing would run the tutorial at full size.
    for page in RUNNABLE:
        text = open(os.path.join(DOCS, page)).read()
        found, subs = blocks(text)
        commands = "".join(body for lang, body, marks in found if lang == "sh" or marks)
        for old, _ in subs:
            assert old in commands, f"{page}: the substitution of {old!r} matches no command"


# --------------------------------------------------------------------------------------
def schema_keys():
    """Every scene key, read from the schema itself (its key table when it has one)."""
    from petsheet.model import scene as sc

    if hasattr(sc, "key_table"):
        return [r["key"] for r in sc.key_table()]
    return [f"{sec}.{key}" if sec else key for sec, table in sc.SCHEMA.items() for key, (typ, _) in table.items()
            if not (sec == "" and typ is dict)]


def test_every_scene_key_is_in_the_reference():
    md = ref.scene_keys_markdown()
    keys = schema_keys()
    assert len(keys) > 30
    missing = [k for k in keys if f"| `{k}` |" not in md]
    assert not missing, f"scene keys not in the reference: {missing}"
    assert "_generated/scene_keys.md" in open(os.path.join(DOCS, "reference", "scene.md")).read()


def test_every_key_petsheet_keys_lists_is_in_the_reference():
    from petsheet import cli

    if "keys" not in cli.COMMANDS:
        pytest.skip("this petsheet has no `petsheet keys`")
    p = subprocess.run([os.path.join(os.path.dirname(sys.executable), "petsheet"), "keys"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()[1:]  # a header, then one key per line, the key first
    listed = [ln.split()[0] for ln in lines if ln.strip()]
    assert len(listed) > 30
    md = ref.scene_keys_markdown()
    missing = [k for k in listed if f"| `{k}` |" not in md]
    assert not missing, f"keys `petsheet keys` lists that are not in the reference: {missing}"


def _walk(parser, path=()):
    """Every (command path, option string) of an argparse parser, subcommands included."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield path + (name,), None
                yield from _walk(sub, path + (name,))
        elif not isinstance(a, argparse._HelpAction):
            for o in a.option_strings:
                yield path, o


def test_every_subcommand_and_flag_is_in_the_reference():
    from petsheet import cli

    md = ref.cli_markdown()
    sections = dict(re.findall(r"^## `petsheet ?([\w ]*)`\n(.*?)(?=^## |\Z)", md, re.S | re.M))
    found = list(_walk(ref.parser()))
    assert set(cli.COMMANDS) <= {p[0] for p, o in found if p}
    for path, opt in found:
        name = " ".join(path)
        assert name in sections, f"subcommand {name!r} has no section in the reference"
        if opt is not None:
            assert f"`{opt}`" in sections[name], f"`petsheet {name}` {opt} is not in the reference"
    assert "_generated/cli.md" in open(os.path.join(DOCS, "reference", "cli.md")).read()


def test_every_argument_says_what_it_means():
    # The reference's "meaning" column is the parser's help: an argument without one is
    # a row that tells the reader nothing.
    def actions(parser, path=()):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                helps = {c.dest: c.help for c in a._choices_actions}
                for name, sub in a.choices.items():
                    yield path + (name,), f"subcommand {name}", helps.get(name)
                    yield from actions(sub, path + (name,))
            elif not isinstance(a, argparse._HelpAction):
                yield path, "/".join(a.option_strings) or a.dest, a.help

    silent = [f"petsheet {' '.join(p)} {name}".replace("  ", " ") for p, name, h in actions(ref.parser())
              if not (h or "").strip()]
    assert not silent, f"arguments without help (add help= in petsheet/cli.py): {silent}"


# --------------------------------------------------------------------------------------
_DATE = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")
_HASH = re.compile(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")
_LOG = re.compile(r"\b[Ss]ession \d+|\b(State|Status) \(|\bwork log\b|\b\d\d:\d\d UTC\b")


def guide_pages():
    pages = [os.path.join(ROOT, "README.md")]
    for d, subdirs, files in os.walk(DOCS):
        subdirs[:] = [s for s in subdirs if s not in ("notes", "_build")]
        pages += [os.path.join(d, f) for f in files if f.endswith(".md")]
    return pages


def history_in(text):
    return [m.group(0) for rx in (_DATE, _HASH, _LOG) for m in rx.finditer(text)]


def test_the_history_finder_finds_history():
    assert history_in("measured 2026-12-14 at commit cafdf0b, Session 4 (21:24 UTC)") == [
        "2026-12-14", "cafdf0b", "Session 4", "21:24 UTC"]
    assert history_in("gatol 1e-6, 36,295 vertices, deadline, 1234567 iterations, decade") == []


def test_the_guide_has_no_dates_work_logs_or_commit_hashes():
    pages = guide_pages()
    assert len(pages) > 15
    bad = {os.path.relpath(p, ROOT): hits for p in pages if (hits := history_in(open(p).read()))}
    assert not bad, f"history in the guide (move it to docs/notes/): {bad}"


# --------------------------------------------------------------------------------------
def test_the_version_is_written_once_and_the_cli_prints_it():
    import importlib.metadata

    import petsheet

    assert re.fullmatch(r"\d+\.\d+\.\d+", petsheet.__version__)
    # pyproject.toml takes it from petsheet/__init__.py (no second copy to drift).
    pyproject = open(os.path.join(ROOT, "pyproject.toml")).read()
    assert 'dynamic = ["version"]' in pyproject and 'attr = "petsheet.__version__"' in pyproject
    assert not re.search(r'^version\s*=\s*"', pyproject, re.M)
    assert importlib.metadata.version("petsheet") == petsheet.__version__
    # The newest release in the changelog is this version.
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d\d-\d\d$", open(os.path.join(ROOT, "CHANGELOG.md")).read(), re.M)
    assert releases and releases[0] == petsheet.__version__
    p = subprocess.run([os.path.join(os.path.dirname(sys.executable), "petsheet"), "--version"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip().split()[-1] == petsheet.__version__
