"""Sphinx configuration: MyST Markdown pages, numpydoc docstrings, autodoc/autosummary API.

The build is offline (no intersphinx, no downloads). Some pages are generated
here, at configuration time, from the installed package so that they cannot
drift from the code:

* ``_generated/backends.md``: the capability table, from ``nonsmooth.backends.describe()``;
* ``_generated/problems.md``: every registered problem (equations, parameters,
  reference, figure ``figures/problem_<name>.png``);
* ``_generated/cli.md``: ``--help`` of every command;
* ``_generated/performance.md``: the measured tables the engineers left in ``.notes/*.md``.
"""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

import nonsmooth  # noqa: E402

from _gen import generate_all  # noqa: E402

project = "nonsmooth"
author = "nonsmooth developers"
copyright = "2026, nonsmooth developers"
release = version = nonsmooth.__version__

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "README.md", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# the engineers' notes (included in performance.md) may skip heading levels; that is cosmetic
suppress_warnings = ["myst.header"]

autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"  # the types are in the numpydoc parameter lists
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

html_theme = "alabaster"
html_static_path: list[str] = []
html_title = f"nonsmooth {release}"

generate_all(HERE, ROOT)
