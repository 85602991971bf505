"""Sphinx configuration of the API reference, built from the docstrings.

    sphinx-build -W --keep-going -b html docs/api build/api
"""
import os
import sys

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))

import torchsgfp  # noqa: E402

project = "torchsgfp"
author = "the torchsgfp authors"
release = version = torchsgfp.__version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]
napoleon_google_docstring = True
napoleon_numpy_docstring = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_preserve_defaults = True
default_role = "code"
html_theme = "alabaster"
exclude_patterns = ["_build"]
