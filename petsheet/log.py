"""Logging: rank 0 speaks.

Importing petsheet configures no logging: modules take their logger with
:func:`get_logger`, and the library's root logger ``petsheet`` only has a
``NullHandler`` (the library convention), so a program that embeds petsheet decides
where its messages go.  This module does not touch MPI either (the model, the
output and the post-processing modules do not start PETSc when imported; the
discretisation and the solver do, as petsc4py does on import, which is why the
command line initialises petsc4py with its options before importing them).  The command line calls :func:`setup_logging`, which sends
them to stderr on rank 0 and drops everything below ERROR on the other ranks, so a
failure on any rank is still reported.
"""
import logging
import sys

logging.getLogger("petsheet").addHandler(logging.NullHandler())


def get_logger(name="petsheet"):
    """The logger ``petsheet.<name>`` (no configuration, no MPI)."""
    return logging.getLogger(name if name.startswith("petsheet") else "petsheet." + name)


def setup_logging(level=logging.INFO, rank=None):
    """Send petsheet's log to stderr on rank 0; quieten the other ranks.

    ``rank`` defaults to the rank in ``MPI.COMM_WORLD`` (MPI is initialised here, at
    the program's request, not at import).
    """
    if rank is None:
        from mpi4py import MPI

        rank = MPI.COMM_WORLD.rank
    root = logging.getLogger("petsheet")
    root.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("petsheet: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level if rank == 0 else logging.ERROR)
    root.propagate = False
