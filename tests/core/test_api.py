"""The public API: flat re-exports, ``__all__`` and the typing marker."""

from __future__ import annotations

from pathlib import Path

import algoprior as ap

SPEC_NAMES = [
    "soft_index",
    "GridTransition",
    "TabularTransition",
    "grid_predict",
    "grid_predict_all",
    "grid_expectation",
    "tabular_predict",
    "tabular_expectation",
    "histogram_update",
    "histogram_step",
    "histogram_filter",
    "log_histogram_update",
    "log_histogram_step",
    "log_histogram_filter",
    "HistogramFilter",
    "value_iteration",
    "ValueIteration",
    "BackwardMode",
    "belief_readout",
    "QMDPLayer",
]


def test_all_is_explicit_and_complete():
    assert isinstance(ap.__all__, (list, tuple))
    assert len(set(ap.__all__)) == len(ap.__all__), "duplicates in __all__"
    for name in ap.__all__:
        assert hasattr(ap, name), name
    missing = [name for name in SPEC_NAMES if name not in ap.__all__]
    assert not missing, missing


def test_py_typed_is_shipped():
    assert (Path(ap.__file__).parent / "py.typed").is_file()


def test_backward_mode_values():
    assert {m.value for m in ap.BackwardMode} == {"unrolled", "checkpoint", "implicit"}
    assert isinstance(ap.BackwardMode.IMPLICIT if hasattr(ap.BackwardMode, "IMPLICIT") else ap.BackwardMode("implicit"), str)
