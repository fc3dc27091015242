"""The docs' api_coverage extension flags undocumented public names."""

import sys
import types
from pathlib import Path

import pytest
import torch

pytest.importorskip("sphinx")  # the extension is a Sphinx extension (the "docs" extra)
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "docs" / "_ext"))
import api_coverage  # noqa: E402


@pytest.fixture
def fake_module(monkeypatch):
    module = types.ModuleType("fake_api")

    def documented():
        """Has a docstring."""

    def undocumented():
        pass

    class Layer(torch.nn.Module):  # inherits nn.Module's docstring, which must not count
        pass

    class GoodLayer(torch.nn.Module):
        """Has its own docstring."""

    for obj in (documented, undocumented, Layer, GoodLayer):
        obj.__module__ = "fake_api"
        setattr(module, obj.__name__, obj)
    module.__all__ = ["documented", "undocumented", "Layer", "GoodLayer", "missing"]
    monkeypatch.setitem(sys.modules, "fake_api", module)
    return module


def test_find_gaps(fake_module):
    documented = {"fake_api.documented", "fake_api.undocumented", "fake_api.Layer"}
    gaps = api_coverage.find_gaps("fake_api", documented)
    assert "fake_api.undocumented has no docstring" in gaps
    assert "fake_api.Layer has no docstring" in gaps
    assert any(g.startswith("fake_api.GoodLayer is not on the API pages") for g in gaps)
    assert "fake_api.missing is in __all__ but not defined" in gaps
    assert not any(g.startswith("fake_api.documented") for g in gaps)
    assert len(gaps) == 4


def test_reachable_docs_skips_orphans():
    includes = {"index": ["api"], "api": ["generated/a"], "generated/stale": []}
    assert api_coverage.reachable_docs("index", includes) == {"index", "api", "generated/a"}


def test_no_all_is_an_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "fake_no_all", types.ModuleType("fake_no_all"))
    with pytest.raises(Exception, match="has no __all__"):
        api_coverage.public_names("fake_no_all")
