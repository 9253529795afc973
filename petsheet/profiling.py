"""PETSc log stages and events, so that ``-log_view`` shows where a solve's time goes.

Stages: ``petsheet: set-up`` (sheet, distribution, terms), ``petsheet: solve`` (TAO,
checkpoints included) and ``petsheet: output``.  Events: ``psEnergyGrad`` (one energy
and gradient evaluation, ghost exchange included), ``psGhostFwd`` / ``psGhostRev`` (the
ghost exchange alone), ``psSheet`` (building the global sheet), ``psDistribute`` (the
distributed sheet) and ``psWrite`` (one HDF5 file written).
"""
from __future__ import annotations

from contextlib import contextmanager

from petsc4py import PETSc

_stages: dict = {}


def event(name: str):
    """Decorator: the call is timed as the PETSc log event ``name``."""
    return PETSc.Log.EventDecorator(name)


@contextmanager
def stage(name: str):
    """The block runs inside the PETSc log stage ``name`` (created once)."""
    st = _stages.get(name)
    if st is None:
        st = _stages[name] = PETSc.Log.Stage(name)
    st.push()
    try:
        yield
    finally:
        st.pop()
