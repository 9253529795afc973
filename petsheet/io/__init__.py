"""Result files: the HDF5 writer (collective, atomic), the restart reader and the
schema check (:mod:`~petsheet.io.output`), and mesh export (:mod:`~petsheet.io.export`)."""
