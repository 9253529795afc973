"""Work done during a solve on a cadence, outside the minimizer's loop (Dedalus' handlers).

A :class:`Handler` is an action ``action(q, iteration)`` with a cadence: every
``iterations`` accepted iterations and/or every ``seconds`` of wall time (either
may be 0: off).  The minimizer asks each handler whether it is due at every
accepted iterate and runs the due ones, with one reduction over the ranks so
that every rank decides alike; what a handler does (write a checkpoint, ...) is
the caller's business.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable


@dataclass
class Handler:
    """``action(q, iteration)`` every ``iterations`` iterations and every ``seconds`` seconds.

    Parameters
    ----------
    action : callable
        Called with the current solver-coordinate vector and the iteration number.
    iterations : int
        Iteration cadence (0: off).
    seconds : float
        Wall-time cadence from the start of the solve (0: off).
    name : str
        For the log.
    """

    action: Callable
    iterations: int = 0
    seconds: float = 0.0
    name: str = "handler"
    _next_time: float = field(default=math.inf, init=False, repr=False)

    def start(self):
        """Reset the wall-time cadence at the start of a solve."""
        self._next_time = self.seconds if self.seconds > 0 else math.inf

    def due(self, iteration: int, elapsed: float) -> bool:
        """Whether the action is due at this accepted iterate (never at iteration 0)."""
        if iteration <= 0:
            return False
        return bool((self.iterations and iteration % self.iterations == 0) or elapsed >= self._next_time)

    def run(self, q, iteration: int, elapsed: float):
        self._next_time = elapsed + self.seconds if self.seconds > 0 else math.inf
        self.action(q, iteration)
