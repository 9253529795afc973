r"""After the solve: the analysis of a result file (:mod:`~petsheet.post.analysis`:
wrinkle counts, core radius, stresses, energies, stamp zones; the theory it is held against
is :mod:`petsheet.theory`), the sheet's own frame (:mod:`~petsheet.post.geometry`), its
figures (:mod:`~petsheet.post.plots`), the campaign's profiles (:mod:`~petsheet.post.profile`)
and the ``analyze``/``stability`` commands (:mod:`~petsheet.post.commands`).
"""
