"""Logging on rank 0 only.

Every rank computes, only rank 0 speaks: other ranks get a logger that drops
everything below ERROR, so a failure on any rank is still reported.
"""
import logging
import sys

_CONFIGURED = False


def get_logger(name="petsheet"):
    """Return the petsheet logger (configured on first use)."""
    global _CONFIGURED
    logger = logging.getLogger(name if name.startswith("petsheet") else "petsheet." + name)
    if not _CONFIGURED:
        setup_logging()
    return logger


def setup_logging(level=logging.INFO, rank=None):
    """Send petsheet's log to stderr on rank 0; quieten other ranks."""
    global _CONFIGURED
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
    _CONFIGURED = True
