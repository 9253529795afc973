"""Command line: ``petsheet [run SCENE] | info SCENE | export OUT.h5``.

``petsheet`` alone runs the embedded default scene.  Arguments that petsheet
does not know and that look like PETSc options (``-tao_type blmvm``) go to the
PETSc options database, where they win over the scene.  Bad input is one line
on stderr and exit status 2; an unexpected failure on any rank aborts all ranks.
"""
from __future__ import annotations

import argparse
import sys

from .errors import PetsheetError

USAGE = """petsheet [run] [SCENE.toml] [-o OUT.h5] [--set key=value ...] [--restart OUT.h5] [PETSc options]
       petsheet info SCENE.toml [--set key=value ...]
       petsheet analyze OUT.h5 [--plots DIR] [--json]
       petsheet sweep SCENE.toml --param kappa --values V1 V2 ... [--continuation] [-o DIR]
       petsheet export OUT.h5 [-o mesh.vtu]"""
COMMANDS = ("run", "info", "analyze", "sweep", "export")

_OWN_WITH_VALUE = {"-o", "--output", "--set", "--restart", "--backend", "--plots", "--param"}
_OWN_FLAGS = {"-h", "--help", "-q", "--quiet", "--version", "--json", "--continuation"}
_OWN_LISTS = {"--values"}


def split_petsc_args(argv):
    """Separate petsheet's own arguments from PETSc options (``-name [value]``)."""
    own, petsc = [], []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in _OWN_LISTS:
            own.append(a)
            while i + 1 < len(argv) and not _looks_like_option(argv[i + 1]):
                own.append(argv[i + 1])
                i += 1
        elif a in _OWN_WITH_VALUE or any(a.startswith(o + "=") for o in _OWN_WITH_VALUE if o.startswith("--")):
            own.append(a)
            if "=" not in a and i + 1 < len(argv):
                own.append(argv[i + 1])
                i += 1
        elif a in _OWN_FLAGS or not a.startswith("-") or a.startswith("--"):
            own.append(a)
        else:
            petsc.append(a)
            if i + 1 < len(argv) and not _looks_like_option(argv[i + 1]):
                petsc.append(argv[i + 1])
                i += 1
        i += 1
    return own, petsc


def _looks_like_option(tok: str) -> bool:
    if not tok.startswith("-"):
        return False
    try:
        float(tok)
        return False
    except ValueError:
        return True


def _parser():
    p = argparse.ArgumentParser(prog="petsheet", usage=USAGE, add_help=True)
    p.add_argument("command", nargs="?", default="run")
    p.add_argument("target", nargs="?")
    p.add_argument("-o", "--output")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--restart")
    p.add_argument("--backend", choices=["auto", "c", "numpy"], default="auto")
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--plots", metavar="DIR")
    p.add_argument("--json", action="store_true")
    p.add_argument("--param")
    p.add_argument("--values", nargs="+", type=float, default=[])
    p.add_argument("--continuation", action="store_true")
    p.add_argument("--version", action="store_true")
    return p


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _ArgError(message)


def parse_args(argv):
    own, petsc = split_petsc_args(argv)
    p = _parser()
    p.__class__ = _Parser
    args = p.parse_args(own)
    if args.command not in COMMANDS:
        if args.target is None and (args.command.endswith(".toml") or "." in args.command):
            args.command, args.target = "run", args.command
        else:
            raise _ArgError(f"unknown command {args.command!r} ({', '.join(COMMANDS)})")
    return args, petsc


def _load(args):
    from .scene import default_scene_text, load_scene, parse_scene

    if args.target:
        return load_scene(args.target, args.set)
    return parse_scene(default_scene_text(), args.set, origin="default scene")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args, petsc_args = parse_args(argv)
    except _ArgError as exc:
        print(f"petsheet: error: {exc}", file=sys.stderr)
        return 2
    if args.version:
        from . import __version__

        print(__version__)
        return 0
    import petsc4py

    petsc4py.init([sys.argv[0]] + petsc_args)
    from mpi4py import MPI

    from .log import setup_logging

    comm = MPI.COMM_WORLD
    setup_logging(30 if args.quiet else 20, rank=comm.rank)
    try:
        return _dispatch(args, comm)
    except PetsheetError as exc:
        if comm.rank == 0:
            print(f"petsheet: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if comm.rank == 0:
            print("petsheet: interrupted", file=sys.stderr)
        return 130
    except Exception:
        import traceback

        traceback.print_exc()
        sys.stderr.flush()
        if comm.size > 1:  # never leave the other ranks waiting in a collective
            comm.Abort(1)
        return 1


def _dispatch(args, comm) -> int:
    if args.command == "export":
        from .export import export

        if not args.target:
            raise PetsheetError("export needs a result file: petsheet export OUT.h5 [-o mesh.vtu]")
        if comm.rank == 0:
            out = export(args.target, args.output)
            print(f"petsheet: wrote {out}")
        return 0
    if args.command == "analyze":
        return _analyze(args, comm)
    if args.command == "sweep":
        from .sweep import run_sweep

        if not args.param:
            raise PetsheetError("sweep needs --param NAME --values V1 V2 ...")
        outdir = args.output or "sweep"
        run_sweep(args.target, args.param, args.values, outdir, args.continuation, args.set)
        return 0
    scene = _load(args)
    if args.command == "info":
        from .app import describe, resolution_warning
        from .sheet import lattice_vertices

        if comm.rank == 0:
            if scene.mesh:
                from .app import build_sheet

                n = build_sheet(scene).n_vertices
            else:
                n = len(lattice_vertices(scene.W, scene.a)[1])
            print(f"vertices: {n}")
            for line in describe(scene):
                print(line)
            warn = resolution_warning(scene)
            if warn:
                print(warn)
        return 0
    from .app import solve_scene

    result, *_ = solve_scene(scene, output=args.output, restart=args.restart, backend=args.backend)
    return EXIT_STATUS.get(result.status, 0) if not result.reason.endswith("SIGINT") else 130


# converged and stopped (a limit, a line-search halt) succeed; the rest do not.
EXIT_STATUS = {"converged": 0, "stopped": 0, "diverged": 3, "interrupted": 143}


def _analyze(args, comm) -> int:
    """``petsheet analyze``: rank 0 reads the file, analyses it and writes /analysis."""
    from .analysis import analyze, load, table, to_json, write_analysis

    if not args.target:
        raise PetsheetError("analyze needs a result file: petsheet analyze OUT.h5")
    if comm.rank != 0:
        return 0
    res = load(args.target)
    out = analyze(res)
    write_analysis(args.target, out)
    if args.plots:
        from .plots import analysis_plots

        out["plots"] = analysis_plots(res, out, args.plots)
    if args.json:
        print(to_json(out))
    else:
        print(table(out))
    return 0
