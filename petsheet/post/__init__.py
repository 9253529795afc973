r"""After the solve: the theory measurements are held against
(:mod:`~petsheet.post.theory`: the bare state, ITFT, the stamping scalings), the
analysis of a result file (:mod:`~petsheet.post.analysis`: wrinkle counts, core
radius, stresses, energies, stamp zones) and its figures (:mod:`~petsheet.post.plots`).
"""
