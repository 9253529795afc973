"""PETSc options that live through a whole solve (Firedrake's rule).

A solver's options are a table ``{key: value}`` built from petsheet's defaults and
the scene's ``solver.options``.  :meth:`OptionsManager.inserted` puts them into
PETSc's global options database for a block of code -- the creation of the TAO
*and* its solve, since TAO, KSP and PC read some options only inside the solve
(viewers, monitors, the sub-solvers of block Jacobi) -- and restores the database
afterwards, so that the next solve in the same process (a sweep point, a test)
starts from the command line again.  The command line wins: a key it set is never
touched, except the keys listed as ``forced`` (petsheet's resolved ``tao_type``,
which may be a stamp's bounded twin of the type asked for).

:meth:`OptionsManager.unused` lists the keys that were inserted and that PETSc never
read; :class:`~petsheet.solve.minimizer.Minimizer` logs them as a warning once the
solve ends: an option set under a prefix that no object reads (the history size of
an LMVM under the wrong solver family, a typo) is otherwise silently ignored.
"""
from __future__ import annotations

import contextlib
import ctypes

from petsc4py import PETSc

from ..log import get_logger

log = get_logger(__name__)

_USED = None  # the C function PetscOptionsUsed, once looked up


def _petsc_used():
    """``PetscOptionsUsed`` from the loaded PETSc library, or None where it cannot be found.

    petsc4py 3.18 does not wrap it (newer ones have ``Options.used``); the library
    is the one petsc4py loaded, found among the process's mapped files.
    """
    global _USED
    if _USED is None:
        _USED = False
        try:
            with open("/proc/self/maps") as fh:
                paths = sorted({ln.split()[-1] for ln in fh if "libpetsc" in ln and ".so" in ln})
            for path in paths:
                lib = ctypes.CDLL(path)
                if hasattr(lib, "PetscOptionsUsed"):
                    fn = lib.PetscOptionsUsed
                    fn.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)]
                    fn.restype = ctypes.c_int
                    _USED = fn
                    break
        except OSError:  # no /proc (not Linux) or an unloadable path: no unused-option report
            pass
    return _USED or None


def option_used(key: str) -> bool | None:
    """Whether PETSc has read the option ``key`` (no leading dash); None when unknown."""
    opts = PETSc.Options()
    if hasattr(opts, "used"):  # petsc4py >= 3.19
        return bool(opts.used(key))
    fn = _petsc_used()
    if fn is None:
        return None
    flag = ctypes.c_int(0)
    if fn(None, key.encode(), ctypes.byref(flag)) != 0:
        return None
    return bool(flag.value)


def _text(value) -> str:
    """An option's value as PETSc reads it (booleans lower case, None as a bare flag)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


class OptionsManager:
    """A table of PETSc options, in force only inside :meth:`inserted`.

    Parameters
    ----------
    options : dict
        ``{key: value}``; keys with or without the leading dash.  Later keys of the
        caller's merge win over earlier ones (defaults first, the scene's last).
    forced : iterable of str
        Keys set even when the command line has them (petsheet's resolved ``tao_type``).
    """

    def __init__(self, options: dict, forced=()):
        self.options = {key.lstrip("-"): _text(value) for key, value in options.items()}
        self.forced = {key.lstrip("-") for key in forced}
        self._used = set()
        self._seen = set()  # keys this manager inserted at least once
        self._depth = 0

    @contextlib.contextmanager
    def inserted(self):
        """Insert the options for the block, then restore the database as it was.

        Re-entrant: a nested ``inserted()`` (the solve inside the set-up's block) is a no-op.
        """
        if self._depth:
            self._depth += 1
            try:
                yield self
            finally:
                self._depth -= 1
            return
        opts = PETSc.Options()
        current = opts.getAll()  # unlike hasName, getAll marks no option as read
        changed = {}  # key -> previous value (None: absent)
        for key, value in self.options.items():
            present = key in current
            if present and key not in self.forced:
                continue  # the command line wins
            previous = current[key] if present else None
            if previous == value:
                continue
            changed[key] = previous
            opts.setValue(key, value)
        self._depth = 1
        try:
            yield self
        finally:
            self._depth = 0
            for key, previous in changed.items():
                if option_used(key):
                    self._used.add(key)
                self._seen.add(key)
                if previous is None:
                    opts.delValue(key)
                else:
                    opts.setValue(key, previous)

    def unused(self) -> list[str] | None:
        """Keys this manager inserted that no PETSc object read (None when PETSc cannot tell)."""
        if _petsc_used() is None and not hasattr(PETSc.Options(), "used"):
            return None
        return sorted(self._seen - self._used)
