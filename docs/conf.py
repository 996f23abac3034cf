"""Sphinx configuration of the pnsmpc documentation (``python -m sphinx -W -b html docs DIR``)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an installed copy

import pnsmpc  # noqa: E402

project = "pnsmpc"
author = "the pnsmpc developers"
copyright = "2026, the pnsmpc developers"
release = version = pnsmpc.__version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.mathjax", "numpydoc"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "README.md", "performance/*.md"]  # performance/harness.md: generated, included by performance.md
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

autodoc_typehints = "none"          # the numpydoc sections carry the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False

html_theme = "alabaster"
html_title = f"pnsmpc {release}"
html_static_path: list[str] = []
