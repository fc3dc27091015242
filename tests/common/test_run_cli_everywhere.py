"""Every command of ``examples/`` runs under :func:`examples.common.cli.run_cli`: an expected failure is one line.

A module is a command where it has an ``if __name__ == "__main__":`` block; that block must
call ``run_cli`` (a bare ``main()`` prints the traceback of a missing file or a bad card).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _is_main_guard(node: ast.AST) -> bool:
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__")


def main_blocks_without_run_cli(source: str) -> list[int]:
    """Line numbers of the ``__main__`` blocks of ``source`` that do not call ``run_cli``.

    Example:
        >>> main_blocks_without_run_cli('if __name__ == "__main__":\\n    main()\\n')
        [1]
        >>> main_blocks_without_run_cli('if __name__ == "__main__":\\n    sys.exit(run_cli(main, PROG))\\n')
        []
    """
    return [node.lineno for node in ast.parse(source).body if _is_main_guard(node)
            and not any(isinstance(n, ast.Name) and n.id == "run_cli" for n in ast.walk(node))]


def test_every_command_runs_under_run_cli():
    files = sorted((ROOT / "examples").rglob("*.py"))
    bare = [f"{path.relative_to(ROOT)}:{line}" for path in files
            for line in main_blocks_without_run_cli(path.read_text())]
    assert not bare, "call sys.exit(run_cli(main, PROG)) under __main__: " + ", ".join(bare)
