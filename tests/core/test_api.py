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


def _shape_error_cases():
    import torch

    f64 = torch.float64
    k = torch.full((2, 1, 1, 3, 3), 1 / 9, dtype=f64)
    b = torch.full((2, 1, 3, 3), 1 / 9, dtype=f64)
    grid = ap.GridTransition.from_kernel(k)
    return [
        ("belief", r"belief.*\(B, L, M, N\)", lambda: ap.grid_predict(b[0], k, torch.tensor([0, 1]))),
        ("kernel", r"kernel.*\(A, L, L, k, k\)", lambda: ap.grid_predict(b, k[0], torch.tensor([0, 1]))),
        ("action", r"action.*\(B, A\).*\(2, 2\)", lambda: ap.grid_predict(b, k, torch.ones(2, 3, dtype=f64))),
        ("likelihood", r"likelihood.*\(2, 1, 3, 3\)", lambda: ap.histogram_update(b, b[0])),
        (
            "reward",
            r"reward.*\(B, A, L, M, N\)",
            lambda: ap.value_iteration(torch.zeros(2, 3, 1, 3, 3, dtype=f64), grid, gamma=0.5, num_iterations=2),
        ),
        (
            "initial_values",
            r"initial_values.*\(2, 1, 3, 3\)",
            lambda: ap.value_iteration(
                torch.zeros(2, 2, 1, 3, 3, dtype=f64), grid, gamma=0.5, num_iterations=2,
                initial_values=torch.zeros(2, 1, 3, 4, dtype=f64),
            ),
        ),
        ("weights", r"weights.*\(2, 3\)", lambda: ap.soft_index(torch.zeros(2, 3), torch.zeros(1, 3), 1)),
        ("q_values", r"q_values.*\(2, .*1, 3, 3\)", lambda: ap.belief_readout(b, torch.zeros(2, 2, 1, 3, 4, dtype=f64))),
        (
            "tabular belief",
            r"belief.*\(B, S\)",
            lambda: ap.tabular_predict(
                torch.ones(2, 3, dtype=f64) / 3, torch.ones(2, 4, 4, dtype=f64) / 4, torch.tensor([0, 1])
            ),
        ),
    ]


def test_shape_errors_name_the_argument_and_the_expected_shape():
    import pytest

    for name, pattern, call in _shape_error_cases():
        with pytest.raises(ValueError, match=pattern):
            call()


def test_qmdp_layer_composes_value_iteration_instead_of_overriding_it():
    import torch

    stay = ap.TabularTransition.from_matrix(torch.eye(2).expand(2, 2, 2).clone())
    qmdp = ap.QMDPLayer(stay, gamma=0.5, num_iterations=3)
    vi = ap.ValueIteration(stay, gamma=0.5, num_iterations=3)
    assert not isinstance(qmdp, ap.ValueIteration)
    reward = torch.tensor([[[1.0, 0.0], [0.0, 2.0]]])
    q, v = qmdp.value_iteration(reward)
    q_ref, v_ref = vi(reward)
    torch.testing.assert_close(q, q_ref)
    torch.testing.assert_close(v, v_ref)
    torch.testing.assert_close(qmdp.plan(reward), q_ref)
    belief = torch.tensor([[0.25, 0.75]])
    torch.testing.assert_close(qmdp(reward, belief), ap.belief_readout(belief, q_ref))
    assert list(dict(qmdp.named_parameters())) == list(dict(vi.named_parameters()))  # same state-dict keys


def test_deprecated_names_warn_and_forward():
    import importlib

    import pytest

    cases = [
        ("algoprior.transitions", "grid_predict", ap.grid_predict),
        ("algoprior.transitions", "tabular_expectation", ap.tabular_expectation),
        ("algoprior.grid", "predict_impl", None),
        ("algoprior.grid", "spatial_expectation", None),
        ("algoprior.grid", "check_grid_kernel", None),
        ("algoprior.tabular", "check_matrix", None),
        ("algoprior.planning", "max_over_actions", None),
    ]
    for module, name, expected in cases:
        mod = importlib.import_module(module)
        with pytest.warns(DeprecationWarning, match=f"{module}.{name} is deprecated"):
            obj = getattr(mod, name)
        assert callable(obj)
        if expected is not None:
            assert obj is expected
        assert name not in getattr(mod, "__all__", [])
    with pytest.raises(AttributeError):
        importlib.import_module("algoprior.grid").no_such_name
