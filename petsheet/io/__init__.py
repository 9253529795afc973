"""Result files: the schema (:mod:`~petsheet.io.schema`), the HDF5 writer (collective,
atomic: :mod:`~petsheet.io.output`), the one reader and the restart read
(:mod:`~petsheet.io.reader`), the groups added to a finished file (:mod:`~petsheet.io.groups`,
``/stability``: :mod:`~petsheet.io.stability`) and mesh export (:mod:`~petsheet.io.export`).
Nothing here imports :mod:`petsheet.solve`."""
