"""Run every tutorial and snippet script of the docs; each script asserts its own checks."""

import runpy
from pathlib import Path

import pytest
import torch

DOCS = Path(__file__).resolve().parents[2] / "docs"
SCRIPTS = sorted((DOCS / "tutorials").glob("*.py")) + sorted((DOCS / "snippets").glob("*.py"))


def test_scripts_found():
    names = {p.name for p in SCRIPTS}
    assert {"corridor_filter.py", "tiger_qmdp.py", "grid_maze.py", "quickstart.py"} <= names


# Extras some scripts need (the "navnet" and "docs" extras); without them a script is skipped.
OPTIONAL = {"matplotlib", "pybullet", "gymnasium", "scipy", "PIL", "imageio", "tqdm"}


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_script_runs(script, monkeypatch, tmp_path, capsys):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    # Scripts that write figures honour ALGOPRIOR_DOCS_OUT; keep test runs out of docs/.
    monkeypatch.setenv("ALGOPRIOR_DOCS_OUT", str(tmp_path))
    try:
        runpy.run_path(str(script), run_name="__main__")
    except ModuleNotFoundError as err:
        if (err.name or "").split(".")[0] not in OPTIONAL:
            raise
        pytest.skip(f"{script.name} needs {err.name} (pip install -e '.[navnet,docs]')")
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr().out
    assert out.strip(), f"{script.name} printed nothing"
    # The pages show a script's recorded output; it must be what the script prints now.
    recorded = script.with_suffix(".out")
    if recorded.exists():
        assert out == recorded.read_text(), (
            f"{recorded.name} is stale: record it again with "
            f"python docs/_ext/record_outputs.py {script.relative_to(DOCS.parent)}"
        )
