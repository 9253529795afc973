"""Command line: ``petsheet [run SCENE] | info SCENE | export OUT.h5``.

``petsheet`` alone runs the embedded default scene.  Arguments that petsheet
does not know and that look like PETSc options (``-tao_type blmvm``) go to the
PETSc options database, where they win over the scene.  Bad input is one line
on stderr and exit status 2; an unexpected failure on any rank aborts all ranks.
"""
from __future__ import annotations

import argparse
import os
import sys

from .errors import PetsheetError, root_call
from .results import Confinement, Status

USAGE = """petsheet [run] [SCENE.toml] [-o OUT.h5] [--set key=value ...] [--restart OUT.h5 [--escape]] [--check-stability] [--force] [PETSc options]
       petsheet info SCENE.toml [--set key=value ...]
       petsheet analyze OUT.h5 [--plots DIR] [--json]
       petsheet sweep SCENE.toml --param kappa --values V1 V2 ... [--continuation] [-o DIR]
       petsheet export OUT.h5 [-o mesh.vtu]
       petsheet keys
       petsheet stability OUT.h5 [-k K] [--plots DIR]
       petsheet threshold SCENE.toml --param epsilon|delta [--values V1 V2 ...] [--rtol R] [-k K] [-o DIR] [--set key=value ...]"""
COMMANDS = ("run", "info", "analyze", "sweep", "export", "stability", "threshold", "keys")

_OWN_WITH_VALUE = {"-o", "--output", "--set", "--restart", "--kernel", "--backend", "--plots", "--param", "-k",
                   "--threshold", "--rtol"}
_OWN_FLAGS = {"-h", "--help", "-q", "--quiet", "--version", "--json", "--continuation", "--force",
              "--escape", "--check-stability"}
# PETSc options that name a file PETSc reads at start-up (it reports a missing one at length).
_PETSC_FILE_OPTIONS = ("-options_file", "-options_file_yaml")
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
            # PETSc values are optional (-tao_view, -tao_monitor): the next token is this
            # option's value unless it is petsheet's own target (a scene or result path).
            nxt = argv[i + 1] if i + 1 < len(argv) else None
            if nxt is not None and not _looks_like_option(nxt) and nxt not in COMMANDS and (
                    a in _PETSC_FILE_OPTIONS or not _looks_like_target(nxt)):
                petsc.append(nxt)
                i += 1
        i += 1
    return own, petsc


def _looks_like_target(tok: str) -> bool:
    """A scene or result path: an existing file, or a name ending in .toml or .h5 that is
    not a PETSc viewer specification (``:file.h5``, ``hdf5:out.h5``)."""
    return os.path.isfile(tok) or (tok.endswith((".toml", ".h5")) and ":" not in tok)


def _looks_like_option(tok: str) -> bool:
    if not tok.startswith("-"):
        return False
    try:
        float(tok)
        return False
    except ValueError:
        return True


def _parser():
    """The command line: one subcommand per task, each with only its own options."""
    common = _Parser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    scene = _Parser(add_help=False)
    scene.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scene key")
    solving = _Parser(add_help=False)
    solving.add_argument("--kernel", "--backend", dest="backend", choices=["c", "numpy"], default=None,
                         help="the energy kernel (default: the scene's, c)")
    solving.add_argument("--force", action="store_true", help="run even above the estimated available memory")

    p = _Parser(prog="petsheet", usage=USAGE, parents=[common])
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    r = sub.add_parser("run", parents=[common, scene, solving], help="solve a scene (the default)")
    r.add_argument("target", nargs="?", metavar="SCENE", help="the scene file (default: the embedded default scene)")
    r.add_argument("-o", "--output", metavar="OUT.h5", help="the result file (default: the scene's output.path)")
    r.add_argument("--restart", metavar="OUT.h5", help="start from the state of an earlier result file")
    r.add_argument("--escape", action="store_true",
                   help="push the restart state along its lowest negative Hessian mode, then solve")
    r.add_argument("--check-stability", action="store_true",
                   help="after the solve, the lowest Hessian modes -> /stability (minimum or saddle)")
    i = sub.add_parser("info", parents=[common, scene], help="counts, moduli, groups, ITFT, memory")
    i.add_argument("target", nargs="?", metavar="SCENE", help="the scene file (default: the embedded default scene)")
    a = sub.add_parser("analyze", parents=[common], help="observables against theory -> /analysis")
    a.add_argument("target", nargs="?", metavar="OUT.h5", help="the result file to analyse")
    a.add_argument("--plots", metavar="DIR", help="draw the sheet from above and the stress profiles into DIR")
    a.add_argument("--json", action="store_true", help="print the measurements as JSON")
    w = sub.add_parser("sweep", parents=[common, scene, solving], help="a parameter sweep, resumable")
    w.add_argument("target", nargs="?", metavar="SCENE", help="the scene file")
    w.add_argument("--param", help="the scene key swept (a physics key such as epsilon, delta, kappa; or section.key)")
    w.add_argument("--values", nargs="+", type=float, default=[], help="its values, in the order solved")
    w.add_argument("--continuation", action="store_true", help="start each point from the previous point's state")
    w.add_argument("-o", "--output", metavar="DIR", help="the point files, summary.csv/h5 and plots (default: sweep)")
    s = sub.add_parser("stability", parents=[common, scene], help="the lowest Hessian modes: minimum or saddle")
    s.add_argument("target", nargs="?", metavar="OUT.h5", help="the result file whose state is checked")
    s.add_argument("-k", type=int, default=6, help="non-rigid eigenpairs (default 6)")
    s.add_argument("--plots", metavar="DIR", help="draw the lowest modes into DIR")
    # The old spelling of `petsheet threshold SCENE` (deprecated: it changed what the target means).
    s.add_argument("--threshold", metavar="SCENE",
                   help="deprecated: the old spelling of `petsheet threshold SCENE` (warns, then runs it)")
    t = sub.add_parser("threshold", parents=[common, scene],
                       help="where the bare state's lowest m != 0 eigenvalue crosses 0 (resumable)")
    t.add_argument("target", nargs="?", metavar="SCENE", help="the scene file (its perturbation is set to 0)")
    t.add_argument("-k", type=int, default=4, help="non-rigid eigenpairs per point (default 4)")
    for parser in (s, t):
        parser.add_argument("--param", help="the parameter the threshold is followed along (epsilon, delta)")
        parser.add_argument("--values", nargs="+", type=float, default=[], help="the scan, stable side first")
        parser.add_argument("-o", "--output", metavar="DIR", help="the threshold's point files (default: threshold)")
        parser.add_argument("--rtol", type=float, default=1e-3,
                            help="the threshold bracket's relative width (1e-3)")
        parser.add_argument("--force", action="store_true", help="run even above the estimated available memory")
    sub.add_parser("keys", parents=[common], help="every scene key: type, default, allowed values, meaning")
    e = sub.add_parser("export", parents=[common], help="a result as any mesh format meshio writes")
    e.add_argument("target", nargs="?", metavar="OUT.h5", help="the result file to export")
    e.add_argument("-o", "--output", metavar="MESH", help="the mesh file; its suffix picks the format (default: OUT.vtu)")
    return p


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _ArgError(message)


# Every attribute a command may read, with its value when the command has no such option.
_DEFAULTS = {"target": None, "output": None, "set": [], "restart": None, "backend": None, "force": False, "k": 6,
             "plots": None, "json": False, "param": None, "values": [], "continuation": False,
             "escape": False, "check_stability": False, "threshold": None, "rtol": 1e-3}


def parse_args(argv):
    own, petsc = split_petsc_args(argv)
    for opt, value in zip(petsc, petsc[1:] + [None]):
        if opt in _PETSC_FILE_OPTIONS and (value is None or not os.path.isfile(value)):
            raise _ArgError(f"{opt} {value!r}: no such file")
    # `petsheet` alone and `petsheet SCENE ...` run: the subcommand is implied.
    first = next((k for k, t in enumerate(own) if not t.startswith("-")), None)
    if first is None or own[first] not in COMMANDS:
        if first is not None and not _looks_like_target(own[first]) and "." not in own[first]:
            raise _ArgError(f"unknown command {own[first]!r} ({', '.join(COMMANDS)})")
        if "--version" not in own and not {"-h", "--help"} & set(own):
            own = ["run"] + own
    args = _parser().parse_args(own)
    for k, v in _DEFAULTS.items():
        if not hasattr(args, k):
            setattr(args, k, v)
    return args, petsc


def _load(args):
    """The scene the command names (the embedded default without one), with its ``--set``."""
    from .api import load_scene

    return load_scene(args.target, args.set)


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
    if args.command == "keys":  # the schema alone: no PETSc
        print(keys_text())
        return 0
    import petsc4py

    petsc4py.init([sys.argv[0]] + petsc_args)
    try:
        from petsc4py import PETSc  # noqa: F401  (PETSc starts here, reading its options)
    except Exception as exc:
        print(f"petsheet: error: PETSc could not start with these options ({exc})", file=sys.stderr)
        return 2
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
    except KeyboardInterrupt as exc:  # a study's solve was interrupted (errors.Interrupted), or ^C here
        if comm.rank == 0:
            print("petsheet: interrupted", file=sys.stderr)
        return 128 + getattr(exc, "signum", 2)
    except Exception:
        import traceback

        traceback.print_exc()
        sys.stderr.flush()
        if comm.size > 1:  # never leave the other ranks waiting in a collective
            comm.Abort(1)
        return 1


def keys_text() -> str:
    """``petsheet keys``: one line per scene key (:func:`petsheet.model.scene.key_table`)."""
    from .model.scene import key_table

    rows = key_table()
    w = max(len(r["key"]) for r in rows)
    lines = [f"{'key':<{w}}  {'type':<5}  {'default':<14}  allowed; meaning"]
    lines += [f"{r['key']:<{w}}  {r['type']:<5}  {r['default_toml']:<14}  {r['allowed']}; {r['meaning']}" for r in rows]
    return "\n".join(lines)


def _dispatch(args, comm) -> int:
    if args.command == "export":
        from .io.export import export

        if not args.target:
            raise PetsheetError("export needs a result file: petsheet export OUT.h5 [-o mesh.vtu]")
        out = root_call(comm, export, args.target, args.output)
        if comm.rank == 0:
            print(f"petsheet: wrote {out}")
        return 0
    if args.command == "analyze":
        return _analyze(args, comm)
    if args.command == "stability":
        return _stability(args)
    if args.command == "threshold":
        return _threshold(args, args.target)
    if args.command == "sweep":
        from .sweep import run_sweep

        if not args.param:
            raise PetsheetError("sweep needs --param NAME --values V1 V2 ...")
        outdir = args.output or "sweep"
        run_sweep(args.target, args.param, args.values, outdir, args.continuation, args.set, force=args.force)
        return 0
    scene = _load(args)
    if args.command == "info":
        from .app import describe, memory_line, resolution_warning, vertex_count
        from .solve.minimizer import resolve_tao_type

        ttype, _ = resolve_tao_type(scene.solver, scene.confinement == Confinement.STAMP)
        if comm.rank == 0:
            print(f"vertices: {vertex_count(scene)}")
            for line in describe(scene):
                print(line)
            print(memory_line(scene, ttype, comm.size))
            warn = resolution_warning(scene)
            if warn:
                print(warn)
        return 0
    from .api import solve

    if args.check_stability or args.escape:  # an eigen-solve follows: its options and its factor, first
        _before_eigen(scene, comm, args.force)
    result = solve(scene, comm, output=scene.output if args.output is None else args.output, restart=args.restart, backend=args.backend,
                   force=args.force, escape=args.escape)
    if args.check_stability or args.escape:
        _check_stability(result, args.k)
    return exit_status(result)


def _stability(args) -> int:
    """``petsheet stability OUT.h5`` and ``petsheet stability --threshold SCENE``."""
    from petsc4py import PETSc

    if args.k < 1:
        raise PetsheetError(f"-k {args.k}: must be >= 1")
    if args.threshold:
        from .log import get_logger

        get_logger(__name__).warning("`petsheet stability --threshold SCENE` is deprecated: use "
                                     "`petsheet threshold SCENE --param ...` (same options)")
        return _threshold(args, args.threshold)
    if not args.target:
        raise PetsheetError("stability needs a result file: petsheet stability OUT.h5 [-k K]")
    from .api import stability as api_stability
    from .post.commands import stored_scene

    scene, _ = stored_scene(args.target, PETSc.COMM_WORLD)
    _before_eigen(scene, PETSc.COMM_WORLD.tompi4py(), args.force)
    api_stability(args.target, args.k, PETSc.COMM_WORLD, args.plots)
    return 0


def _before_eigen(scene, comm, force):
    """The checks an eigen-solve of ``scene`` needs before any work: the ``-stability_*``
    options, and the memory with its MUMPS factor (refused above what is available unless ``force``)."""
    from petsc4py import PETSc

    from .app import check_memory
    from .solve.eigen import check_options
    from .solve.minimizer import resolve_tao_type

    check_options(PETSc.COMM_WORLD)
    ttype, _ = resolve_tao_type(scene.solver, scene.confinement == Confinement.STAMP)
    root_call(comm, check_memory, scene, ttype, comm.size, force, eigen=True)


def _threshold(args, scene_path) -> int:
    """``petsheet threshold SCENE --param epsilon``: the threshold search (study driver, resumable)."""
    from petsc4py import PETSc

    from .study import threshold

    if not scene_path:
        raise PetsheetError("threshold needs a scene: petsheet threshold SCENE.toml --param epsilon")
    if not args.param:
        raise PetsheetError("threshold needs --param (epsilon, or delta for a stamp)")
    if args.k < 1:
        raise PetsheetError(f"-k {args.k}: must be >= 1")
    threshold(scene_path, args.param, args.values, args.output or "threshold", args.set, PETSc.COMM_WORLD,
              k=args.k, rtol=args.rtol, force=args.force)
    return 0


def _check_stability(result, k):
    """``run --check-stability`` (and ``--escape``): /stability of the solved state, in its file."""
    from .api import stability
    from .log import get_logger

    if not result.status.done:
        get_logger(__name__).warning("stability not checked: the solve ended %s", result.status)
        return
    stability(result, k)  # a state that is not stationary is said so (state_status)


# converged and stopped (a limit, a line-search halt) succeed; the rest do not.
EXIT_STATUS = {Status.CONVERGED: 0, Status.STOPPED: 0, Status.DIVERGED: 3}


def exit_status(result) -> int:
    """The exit status of a run: 128 + the signal's number for an interrupted one (the shell's rule)."""
    if result.reason == "PETSC_ERROR":
        return 2  # bad input that PETSc read only inside the solve: the result is written
    if result.status == Status.INTERRUPTED:
        import signal

        return 128 + int(signal.Signals[result.reason.removeprefix("INTERRUPTED_")])
    return EXIT_STATUS.get(result.status, 0)


def _analyze(args, comm) -> int:
    """``petsheet analyze``: every rank reads and analyses its own slab; rank 0 writes /analysis."""
    from .post.commands import analyze

    if not args.target:
        raise PetsheetError("analyze needs a result file: petsheet analyze OUT.h5")
    analyze(args.target, comm, args.plots, args.json)
    if not args.json and comm.rank == 0:
        from .io.stability import summary_line

        line = summary_line(args.target)  # the saddle/minimum verdict of /stability, if stored
        if line:
            print(line)
    return 0
