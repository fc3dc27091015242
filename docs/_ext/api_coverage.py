"""Fail the docs build when a public name is undocumented.

Every name in ``<module>.__all__`` (for each module in the ``api_coverage_modules``
config value) must

* have its own docstring (a class inheriting ``nn.Module``'s docstring does not count), and
* be documented by autodoc on a page reachable from the root document's toctree (in
  practice: listed in an ``autosummary`` table in ``api.rst``, which generates its page;
  a stale generated page that no table lists any more does not count).

Each gap is logged as a warning (so ``sphinx-build -W`` fails); with
``api_coverage_fail = True`` (the default) the build also ends with an error once all gaps are listed,
so it fails (exit status 1) even without ``-W``. Modelled on rlax's ``docs/ext/coverage_check.py``.
"""

from __future__ import annotations

import enum
import importlib
import inspect
import re
import sys
from typing import Any

from sphinx.application import Sphinx
from sphinx.errors import ExtensionError
from sphinx.util import logging

logger = logging.getLogger(__name__)


def own_docstring(obj: Any) -> str | None:
    """Return the docstring ``obj`` defines itself (not one inherited from a base class)."""
    if inspect.isclass(obj):
        doc = obj.__dict__.get("__doc__")
    else:
        doc = getattr(obj, "__doc__", None)
    if not isinstance(doc, str) or not doc.strip():
        return None
    return doc


def public_names(module_name: str) -> list[str]:
    """Names in ``module.__all__``; raises if the module has no ``__all__``."""
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None)
    if names is None:
        raise ExtensionError(f"api_coverage: {module_name} has no __all__")
    return list(names)


def reachable_docs(root: str, toctree_includes: dict[str, list[str]]) -> set[str]:
    """Documents reachable from ``root`` through toctrees (stale autosummary stubs are not)."""
    seen, stack = set(), [root]
    while stack:
        doc = stack.pop()
        if doc not in seen:
            seen.add(doc)
            stack.extend(toctree_includes.get(doc, []))
    return seen


def find_gaps(module_name: str, documented: set[str]) -> list[str]:
    """Describe every public name of ``module_name`` lacking a docstring or an API entry."""
    module = importlib.import_module(module_name)
    gaps = []
    for name in public_names(module_name):
        if not hasattr(module, name):
            gaps.append(f"{module_name}.{name} is in __all__ but not defined")
            continue
        obj = getattr(module, name)
        if inspect.ismodule(obj):
            continue
        if own_docstring(obj) is None:
            gaps.append(f"{module_name}.{name} has no docstring")
        # autodoc registers the object under the path it was documented at: the flat
        # public path, or its defining module when listed from there.
        candidates = {f"{module_name}.{name}"}
        defining = getattr(obj, "__module__", None)
        qualname = getattr(obj, "__qualname__", None)
        if defining and qualname:
            candidates.add(f"{defining}.{qualname}")
        if not candidates & documented:
            gaps.append(
                f"{module_name}.{name} is not on the API pages "
                "(add it to an autosummary table in docs/api.rst)"
            )
    return gaps


_SHAPE = re.compile(r"\((?:[A-Z][A-Za-z0-9_']*|\.\.\.|\*[a-z_]+|[0-9]+)(?:, ?[^()]*)?,?\)")


def audit_docstring(obj: Any) -> list[str]:
    """What a public docstring lacks: a one-line summary, a shape, a runnable example.

    Returns a list of short descriptions (empty when the docstring is complete). Shapes are
    looked for as tuples of dimension names such as ``(B, L, M, N)`` or ``(B, *state)``;
    enums and other classes without tensor inputs are not asked for one.
    """
    doc = own_docstring(obj)
    if doc is None:
        return ["no docstring"]
    lines = inspect.cleandoc(doc).splitlines()
    issues = []
    if len(lines) > 1 and lines[1].strip():
        issues.append("summary is not a single line")
    if not re.search(r"^Examples?:\s*$", "\n".join(lines), flags=re.M) or ">>>" not in doc:
        issues.append("no runnable Example section")
    if not (inspect.isclass(obj) and issubclass(obj, enum.Enum)) and not _SHAPE.search(doc):
        issues.append("no shape such as (B, L, M, N)")
    return issues


def _nn_module() -> type:
    try:
        import torch

        return torch.nn.Module
    except ImportError:  # pragma: no cover - algoprior needs torch anyway
        return object


def audit_module(module_name: str) -> dict[str, list[str]]:
    """``audit_docstring`` for every public name of ``module_name`` (and its methods)."""
    module = importlib.import_module(module_name)
    report = {}
    for name in public_names(module_name):
        obj = getattr(module, name, None)
        if obj is None or inspect.ismodule(obj):
            continue
        issues = audit_docstring(obj)
        if issues:
            report[f"{module_name}.{name}"] = issues
        if inspect.isclass(obj) and not issubclass(obj, enum.Enum):
            for attr, member in vars(obj).items():
                if attr.startswith("_") or not (inspect.isfunction(member) or isinstance(member, (classmethod, property))):
                    continue
                if attr != "forward" and hasattr(_nn_module(), attr):
                    continue  # nn.Module hooks such as extra_repr are PyTorch's to document
                target = member.__func__ if isinstance(member, classmethod) else member
                if own_docstring(target) is None:
                    report[f"{module_name}.{name}.{attr}"] = ["no docstring"]
    return report


def _check(app: Sphinx, exception: Exception | None) -> None:
    # build-finished runs on every build, incremental ones included, after all pages
    # (autosummary's generated ones too) have registered their objects.
    if exception is not None:
        return
    reachable = reachable_docs(app.config.root_doc, app.env.toctree_includes)
    documented = {
        name
        for name, entry in app.env.get_domain("py").objects.items()
        if entry.docname in reachable
    }
    gaps = []
    for module_name in app.config.api_coverage_modules:
        gaps.extend(find_gaps(module_name, documented))
    for gap in gaps:
        logger.warning("api_coverage: %s", gap, type="api_coverage", subtype="missing")
    if gaps and app.config.api_coverage_fail:
        # A non-zero status fails the build even without -W, without a traceback.
        logger.error("api_coverage: %d public name(s) undocumented", len(gaps))
        app.statuscode = 1


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_config_value("api_coverage_modules", [], "env", types=[list])
    app.add_config_value("api_coverage_fail", True, "env", types=[bool])
    app.connect("build-finished", _check)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    # python docs/_ext/api_coverage.py [module ...]: list docstring gaps (exit 1 if any).
    report = {}
    for module_name in sys.argv[1:] or ["algoprior"]:
        report.update(audit_module(module_name))
    for name, issues in report.items():
        print(f"{name}: {'; '.join(issues)}")
    print(f"{len(report)} name(s) with docstring gaps")
    sys.exit(1 if report else 0)
