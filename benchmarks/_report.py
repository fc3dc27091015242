"""What every benchmark script ends with: its JSON on stdout and, with ``--out``, in a file."""

from __future__ import annotations

import json
from pathlib import Path


def emit(result: dict, out: str | Path | None, indent: int = 1) -> None:
    """Print ``result`` as JSON and, if ``out`` is given, write the same text there."""
    text = json.dumps(result, indent=indent)
    print(text)
    if out is not None:
        Path(out).write_text(text + "\n")
