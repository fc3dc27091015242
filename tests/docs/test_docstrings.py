"""Every public name of algoprior has a one-line summary, a shape and a runnable example."""

import sys
from pathlib import Path

import pytest

import algoprior

pytest.importorskip("sphinx")  # the extension is a Sphinx extension (the "docs" extra)
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "docs" / "_ext"))
import api_coverage  # noqa: E402

# Known gaps, reported upstream; remove a name once its docstring is complete.
KNOWN_GAPS: dict[str, str] = {}


def _params():
    for name in algoprior.__all__:
        marks = [pytest.mark.xfail(reason=KNOWN_GAPS[name], strict=False)] if name in KNOWN_GAPS else []
        yield pytest.param(name, marks=marks, id=name)


@pytest.mark.parametrize("name", list(_params()))
def test_public_docstring_complete(name):
    report = api_coverage.audit_module("algoprior")
    gaps = {k: v for k, v in report.items() if k == f"algoprior.{name}" or k.startswith(f"algoprior.{name}.")}
    assert not gaps, gaps


def test_audit_detects_gaps():
    def bare(x):
        """Adds one
        to x."""

    issues = api_coverage.audit_docstring(bare)
    assert "summary is not a single line" in issues
    assert "no runnable Example section" in issues
    assert "no shape such as (B, L, M, N)" in issues

    def good(x):
        """Add one.

        Args:
            x: ``(B, S)`` tensor.

        Example:
            >>> good(1)
        """

    assert api_coverage.audit_docstring(good) == []
