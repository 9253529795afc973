r"""Minimising the energy and measuring the result.

:mod:`~petsheet.solve.problem` sums the terms a scene names in the solver's
coordinates, with the stamp's bounds :math:`-\delta \le h \le \delta`;
:mod:`~petsheet.solve.minimizer` runs TAO on it; :mod:`~petsheet.solve.observables`
is the post-solve step that measures a state (energies, shares, contact) for the writer;
:mod:`~petsheet.solve.eigen` the Hessian's lowest eigenpairs (SLEPc) and
:mod:`~petsheet.solve.escape` the push off a saddle that a restart may compose.
"""
