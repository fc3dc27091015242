"""The picture CLI writes PNG sheets."""

import subprocess
import sys

import pytest
from PIL import Image

from examples.navnet import pictures


def test_help():
    out = subprocess.run([sys.executable, "-m", "examples.navnet.pictures", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--seeds" in out.stdout and "--out" in out.stdout


def test_writes_sheets(tmp_path, capsys):
    assert pictures.main(["--out", str(tmp_path), "--seeds", "3", "--views", "2", "--tasks", "B",
                          "--no-furniture", "--layout-seeds", "4", "5"]) == 0
    for name in ("views_taskB.png", "layouts.png", "env_render_taskB.png"):
        with Image.open(tmp_path / name) as im:
            assert im.format == "PNG" and im.size[0] > 200
    assert "views_taskB.png" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["--views", "0"], ["--seeds", "-1"], ["--tasks", "D"]])
def test_bad_arguments(tmp_path, argv):
    with pytest.raises(SystemExit) as exc:
        pictures.main(["--out", str(tmp_path)] + argv)
    assert exc.value.code == 2
