"""Sphinx configuration of pdsc's documentation site.

The site is built by ``scripts/docs OUT`` (``docs/build.py``), which stages this
folder with the notebooks, the generated API pages and the generated performance
page, then runs Sphinx on the staged copy with warnings as errors.

Why Sphinx, autodoc, numpydoc and MyST-NB: pdsc's docstrings are numpydoc, and
numpydoc is the Sphinx extension that renders that format as the NumPy and SciPy
references do; autodoc imports the modules and reads each module's ``__all__``, so
the API reference is every public name and nothing else; MyST-NB reads the pages,
which are Markdown (MyST) like the rest of the repository, and renders the
notebooks with their outputs, executing them at build time or taking outputs that
the test suite already computed. With ``nitpicky`` on, a cross-reference to a pdsc
name that does not exist is a warning, so the build with ``-W`` fails on it.
"""

import os
import sys
from pathlib import Path

ROOT = Path(os.environ.get("PDSC_DOCS_ROOT", Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

project = "pdsc"
author = "the pdsc authors"
copyright = "2026, the pdsc authors"
try:
    import pdsc

    release = version = pdsc.__version__
except ImportError:  # a tiny build without pdsc (the test of a broken cross-reference)
    release = version = ""

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "pdsc_docstrings",  # docs/_ext: the |x| of the docstrings' prose
]

# MyST: heading anchors make the ``docs/readings.md#master-rate-floor`` style links work.
myst_heading_anchors = 4
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
suppress_warnings = ["myst.header"]  # pages copied from reports start at level 2 after level 1

# Notebooks: executed at build time in quick mode unless docs/build.py passes ones
# already executed (nb_execution_mode "off"); a cell that raises fails the build.
nb_execution_mode = os.environ.get("PDSC_DOCS_NB_EXECUTION", "force")
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_merge_streams = True

# autodoc: the members of each module are its __all__; signatures without their
# annotations (the docstrings' Parameters say the types, in words).
autodoc_default_options = {"members": True, "undoc-members": True, "show-inheritance": False}
autodoc_typehints = "none"
autodoc_member_order = "bysource"
autoclass_content = "class"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Every cross-reference to a pdsc name must resolve; names of other libraries are not
# linked (the build has no network for intersphinx), so they are not checked.
nitpicky = True
# Private names (``pdsc._native``, ``pdsc.cli._args``) are not part of the reference either.
nitpick_ignore_regex = [(r"py:.*", r"(?!pdsc\b).*"), (r"py:.*", r"pdsc(\.\w+)*\._\w+.*")]

html_theme = "furo"
html_title = f"pdsc {release}"
# docs/pareto/ holds the files of the Pareto command, which docs/pareto.md shows pasted.
exclude_patterns = ["_build", "_ext", "build.py", "**/.ipynb_checkpoints", "reproduction/figures/README.md",
                    "pareto/*.md", "pareto/**/*.md"]
