r"""The energy terms, :math:`E = \tfrac k2\sum_\mathrm{bonds}(|x_a - x_b| - \ell)^2
+ \tfrac\kappa2\sum_\mathrm{hinges}|n_\alpha - n_\beta|^2 + \tfrac K2\sum_\alpha h_\alpha^2`
(+ penalty walls), with their gradients.

:mod:`~petsheet.energy.terms` is the numpy reference; :mod:`~petsheet.energy.kernel`
the compiled kernel (``_ckernel.c``, loaded with ctypes), held equal to it by the tests.
"""
