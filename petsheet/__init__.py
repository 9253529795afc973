"""petsheet: PETSc/TAO solver for Seung--Nelson sheets on curved topography.

The data flows one way: scene (:mod:`petsheet.scene`) -> sheet
(:mod:`petsheet.sheet`) -> distributed mesh (:mod:`petsheet.dmesh`) -> energy
terms (:mod:`petsheet.energy`, :mod:`petsheet.kernel`) -> problem
(:mod:`petsheet.problem`) -> minimizer (:mod:`petsheet.minimizer`) -> output
(:mod:`petsheet.output`).
"""
__version__ = "0.1.0"
