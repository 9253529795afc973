"""Sphinx configuration of the petsheet guide (``make docs``; MyST Markdown pages)."""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "_ext"))
sys.path.insert(0, os.path.dirname(HERE))

import petsheet  # noqa: E402

project = "petsheet"
author = "the petsheet authors"
copyright = "the petsheet authors"
release = version = petsheet.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "petsheet_reference",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "reference/_generated", "_ext"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# Pages written for GitHub-style rendering use $$ blocks and inline $...$.
myst_dmath_double_inline = True

html_theme = "furo"
html_title = f"petsheet {release}"

autodoc_typehints = "none"            # types are in the numpydoc Parameters sections
autodoc_member_order = "bysource"
autodoc_mock_imports = []
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()
nitpicky = True
# Types named in docstrings' prose that are not documented objects of this guide.
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|petsc4py|PETSc|mpi4py|MPI|h5py|scipy|meshio|matplotlib)(\..*)?"),
    (r"py:.*", r"(optional|array_like|array|ndarray|callable|iterable|sequence|mapping|path-like|file-like)"),
    (r"py:.*", r"(Any|Dict|List|Optional|Tuple|Sequence|Callable|Iterable|Mapping|Union)(\[.*\])?"),
]
