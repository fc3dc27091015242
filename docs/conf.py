"""Sphinx configuration for the algoprior documentation.

Build with ``python -m sphinx -W --keep-going -b html docs docs/_build/html``.
The build works without a network: intersphinx inventories are fetched up front
with a short timeout and cached; a project whose inventory cannot be had is left
out of ``intersphinx_mapping`` (its cross-references render as plain text) instead
of turning the ``-W`` build red. Set ``ALGOPRIOR_DOCS_OFFLINE=1`` to skip the
fetch entirely.
"""

from __future__ import annotations

import os
import sys
import time
import urllib.request
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))

import algoprior  # noqa: E402  (needs the path set above)

# -- Project -------------------------------------------------------------------
project = "algoprior"
author = "The algoprior developers"
copyright = "2026, The algoprior developers"
release = getattr(algoprior, "__version__", "0.1.0")
version = ".".join(release.split(".")[:2])

# -- Extensions ----------------------------------------------------------------
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "api_coverage",
    "myst_parser",  # the NavNet pages are Markdown
]
myst_heading_anchors = 3

templates_path = ["_templates"]
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**/__pycache__"]
root_doc = "index"

# -- autodoc / autosummary / napoleon -------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_class_signature = "separated"
# nn.Module's own members (train, eval, to, ...) belong to PyTorch's docs, not ours.
autodoc_inherit_docstrings = False

napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True
napoleon_preprocess_types = True

# autosummary's one-line summaries stop at the first ". "; "(paper eq. 1)" is no sentence end.
import sphinx.ext.autosummary as _autosummary  # noqa: E402

_autosummary.WELL_KNOWN_ABBREVIATIONS = tuple(_autosummary.WELL_KNOWN_ABBREVIATIONS) + (
    " eq.",
    "(eq.",
    " eqs.",
    "(eqs.",
)

# -- api_coverage (docs/_ext/api_coverage.py) -----------------------------------
api_coverage_modules = ["algoprior"]
api_coverage_fail = True

# -- intersphinx ------------------------------------------------------------------
_INVENTORIES = {
    "python": "https://docs.python.org/3",
    "numpy": "https://numpy.org/doc/stable",
    "torch": "https://docs.pytorch.org/docs/stable",
}
_INV_CACHE = DOCS / "_build" / "intersphinx"
_INV_MAX_AGE_S = 7 * 86400
_INV_TIMEOUT_S = 5.0


def _local_inventory(name: str, url: str) -> str | None:
    """Return a local copy of ``url``'s objects.inv, fetching it if stale; None if unavailable."""
    path = _INV_CACHE / f"{name}-objects.inv"
    fresh = path.is_file() and time.time() - path.stat().st_mtime < _INV_MAX_AGE_S
    if fresh or os.environ.get("ALGOPRIOR_DOCS_OFFLINE") == "1":
        return str(path) if path.is_file() else None
    try:
        with urllib.request.urlopen(f"{url}/objects.inv", timeout=_INV_TIMEOUT_S) as response:
            data = response.read()
        # A captive portal or proxy page is not an inventory.
        if not data.startswith(b"# Sphinx inventory version"):
            raise ValueError("not a Sphinx inventory")
        _INV_CACHE.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    except Exception as exc:  # offline, DNS failure, timeout, HTTP error
        print(f"intersphinx: {name} inventory unavailable ({exc}); links to it render as text")
    return str(path) if path.is_file() else None


intersphinx_mapping = {}
for _name, _url in _INVENTORIES.items():
    _inv = _local_inventory(_name, _url)
    if _inv is not None:
        intersphinx_mapping[_name] = (_url, _inv)
intersphinx_timeout = _INV_TIMEOUT_S

# -- Broken cross-references -------------------------------------------------------
# ALGOPRIOR_DOCS_NITPICKY=1 reports every reference that does not resolve (a renamed
# function, a typo in :func:`...`). Targets in Python, NumPy and PyTorch are ignored, since
# offline their inventories are missing.
nitpicky = os.environ.get("ALGOPRIOR_DOCS_NITPICKY") == "1"
nitpick_ignore_regex = [
    (r"py:.*", r"(torch|numpy|np|enum|typing|collections|abc)(\..*)?"),
    (r"py:.*", r"(int|float|str|bool|tuple|list|dict|None|Tensor|Any|Sequence|Optional|Callable)"),
]

# -- HTML --------------------------------------------------------------------------
html_theme = "furo"
html_title = f"algoprior {release}"
html_static_path = ["_static"]
pygments_style = "sphinx"
pygments_dark_style = "monokai"


def _public_bases(app, name, obj, options, bases):
    """Show ``torch.nn.Module`` rather than a private helper base class."""
    import torch

    replaced = []
    for base in bases:
        if base.__name__.startswith("_"):
            base = torch.nn.Module if issubclass(base, torch.nn.Module) else object
        if base not in replaced:
            replaced.append(base)
    bases[:] = [b for b in replaced if b is not object] or [object]


def setup(app):
    app.connect("autodoc-process-bases", _public_bases)
