r"""What a scene asks for: the scene itself and the reference sheet it names.

:mod:`~petsheet.model.scene` turns a TOML scene into a typed, validated
:class:`~petsheet.model.scene.Scene` (both parameter forms: the lattice's
:math:`k, \kappa, K` and the paper's :math:`\epsilon, \chi`);
:mod:`~petsheet.model.sheet` builds the reference sheet: the disk of the triangular
lattice (vertices, bonds, triangles, hinges) or any planar mesh meshio reads.
"""
