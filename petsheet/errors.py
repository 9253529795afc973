"""User-facing errors.

A :class:`PetsheetError` is a problem with the input (a scene, a file, an option):
the command line reports it as one line and exits with status 2.
"""


class PetsheetError(Exception):
    """Bad input: reported as a single line, exit status 2."""
