"""petsheet: PETSc/TAO solver for Seung--Nelson sheets on curved topography.

The data flows one way, and the tree follows it:

* :mod:`petsheet.model`: scene -> reference sheet (lattice or mesh);
* :mod:`petsheet.discretize`: the distributed sheet and the solver's chart;
* :mod:`petsheet.energy`: the terms (numpy reference and compiled kernel);
* :mod:`petsheet.solve`: problem, minimizer (TAO) and the post-solve measurements;
* :mod:`petsheet.io`: the HDF5 result file, restarts, export;
* :mod:`petsheet.post`: theory, analysis and figures.

:mod:`petsheet.app` runs the chain for one scene, :mod:`petsheet.sweep` for a
parameter sweep, and :mod:`petsheet.cli` is the command line.
"""
__version__ = "0.1.0"
