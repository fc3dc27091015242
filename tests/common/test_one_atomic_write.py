"""Files are written atomically in one place: :func:`examples.common.integrity.atomic_write`.

Hand-written ``tmp; os.replace`` pairs had fixed temporary names (two processes writing the
same file then shared one) and no fsync; this test keeps them from coming back.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
THE_ONE = ROOT / "examples" / "common" / "integrity.py"
#: Calls that rename a finished temporary file over its target, or make one.
RENAMES = {("os", "replace"), ("os", "rename"), ("tempfile", "mkstemp"), ("tempfile", "NamedTemporaryFile"),
           ("shutil", "move")}


def _is_rename(node: ast.AST) -> bool:
    """``os.replace(a, b)`` and the like, or ``path.replace(target)`` / ``path.rename(target)``.

    A path's method takes one argument, which tells it from ``str.replace(old, new)``.
    """
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
        return False
    receiver = node.func.value.id if isinstance(node.func.value, ast.Name) else None
    if (receiver, node.func.attr) in RENAMES:
        return True
    return (node.func.attr in ("replace", "rename") and len(node.args) == 1 and not node.keywords
            and receiver != "dataclasses")


def renames_in(source: str) -> list[int]:
    """Line numbers of the calls in ``source`` that rename a file into place.

    Example:
        >>> renames_in("import os\\nos.replace(a, b)\\n'x'.replace('a', 'b')\\ntmp.replace(last)\\n")
        [2, 4]
    """
    return sorted(node.lineno for node in ast.walk(ast.parse(source)) if _is_rename(node))


def plain_text_writes_in(source: str) -> list[int]:
    """Line numbers of ``path.write_text(...)`` calls: a file a crash can leave half-written.

    Example:
        >>> plain_text_writes_in("p.write_text(s)\\nwrite_text_atomically(p, s)\\n")
        [1]
    """
    return sorted(node.lineno for node in ast.walk(ast.parse(source)) if isinstance(node, ast.Call)
                  and isinstance(node.func, ast.Attribute) and node.func.attr == "write_text")


def test_text_files_are_written_atomically():
    found = [f"{path.relative_to(ROOT)}:{line}" for path in sorted((ROOT / "examples").rglob("*.py"))
             for line in plain_text_writes_in(path.read_text())]
    assert not found, "write through examples.common.integrity.write_text_atomically instead: " + ", ".join(found)


def test_only_atomic_write_renames_files_into_place():
    found = [f"{path.relative_to(ROOT)}:{line}" for path in sorted((ROOT / "examples").rglob("*.py"))
             if path != THE_ONE for line in renames_in(path.read_text())]
    assert not found, "write through examples.common.integrity.atomic_write instead: " + ", ".join(found)
    assert renames_in(THE_ONE.read_text()), "atomic_write no longer renames: update this test"
