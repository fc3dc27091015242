"""Record the printed output of the docs' scripts next to them (``<script>.out``).

The tutorial pages include these files, and ``tests/docs/test_tutorials.py`` fails when
one no longer matches what its script prints. After changing a script, run::

    python docs/_ext/record_outputs.py                 # every script that has a .out
    python docs/_ext/record_outputs.py docs/tutorials/grid_maze.py

Only Python-level output is recorded (as pytest's ``capsys`` sees it), not what C
extensions print straight to the file descriptor.
"""

from __future__ import annotations

import contextlib
import io
import os
import runpy
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]


def record(script: Path) -> str:
    """Run ``script`` as ``__main__`` and return what it printed."""
    buffer = io.StringIO()
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(buffer):
        os.environ["ALGOPRIOR_DOCS_OUT"] = tmp  # figures go to a scratch folder, as in the tests
        runpy.run_path(str(script), run_name="__main__")
    return buffer.getvalue()


def main(argv: list[str]) -> None:
    sys.path.insert(0, str(DOCS.parent))
    scripts = [Path(a).resolve() for a in argv] or sorted(
        p.with_suffix(".py") for p in DOCS.glob("*/*.out") if p.with_suffix(".py").exists()
    )
    for script in scripts:
        out = script.with_suffix(".out")
        out.write_text(record(script))
        print(f"wrote {out.relative_to(DOCS.parent)}")


if __name__ == "__main__":
    main(sys.argv[1:])
