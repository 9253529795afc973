r"""The sheet across the ranks and the solver's coordinates.

:mod:`~petsheet.discretize.dmesh` gives each rank a band of vertices, the elements it
evaluates and the ghost layer they touch (PETSc ghosted vectors);
:mod:`~petsheet.discretize.chart` maps the solver coordinates :math:`q = (u, v, h)`
to positions, :math:`x = (R + h)\,\hat n(u, v) - R\hat z`, so a stamp is a box bound.
"""
