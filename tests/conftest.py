"""Shared pytest configuration: device and dtype parameters, tolerances, hypothesis profiles, opt-in markers.

CI runs ``pytest -n 2 -q`` on two cores, so every worker uses one torch thread and hypothesis
draws a modest number of examples. Select another profile with ``HYPOTHESIS_PROFILE=dev``
(more examples) or ``HYPOTHESIS_PROFILE=quick``.
"""

from __future__ import annotations

import os

import pytest
import torch
from hypothesis import HealthCheck, settings

# Two workers on two cores: intra-op threads would only oversubscribe the machine.
torch.set_num_threads(1)
# Float32 comparisons on CUDA need full-precision convolutions and matmuls (no TF32).
torch.backends.cudnn.allow_tf32 = False
torch.backends.cuda.matmul.allow_tf32 = False

settings.register_profile(
    "ci",
    max_examples=30,
    deadline=None,  # shared machines make per-example timing meaningless
    suppress_health_check=[HealthCheck.too_slow],
    print_blob=True,
)
settings.register_profile("quick", parent=settings.get_profile("ci"), max_examples=10)
settings.register_profile("dev", parent=settings.get_profile("ci"), max_examples=300)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# Per-dtype (rtol, atol) for comparisons against float64 references, kornia style.
TOLERANCES: dict[torch.dtype, tuple[float, float]] = {
    torch.float32: (1e-5, 1e-5),
    torch.float64: (1e-10, 1e-10),
}


def tolerance(dtype: torch.dtype) -> tuple[float, float]:
    """(rtol, atol) used for ``dtype``."""
    return TOLERANCES[dtype]


def _assert_close(actual, expected, *, rtol=None, atol=None, msg=None) -> None:
    """``torch.testing.assert_close`` with tolerances chosen by the dtype of ``actual``.

    ``expected`` may be a numpy array or a tensor of another dtype; it is cast to ``actual``.
    """
    actual = torch.as_tensor(actual)
    expected = torch.as_tensor(expected).to(dtype=actual.dtype, device=actual.device)
    default_rtol, default_atol = TOLERANCES.get(actual.dtype, (1e-5, 1e-5))
    torch.testing.assert_close(
        actual,
        expected,
        rtol=default_rtol if rtol is None else rtol,
        atol=default_atol if atol is None else atol,
        msg=msg,
    )


@pytest.fixture(scope="session")
def assert_close():
    """Per-dtype ``assert_close`` (session scoped, so hypothesis tests may use it)."""
    return _assert_close


@pytest.fixture(params=[torch.float32, torch.float64], ids=["float32", "float64"])
def dtype(request) -> torch.dtype:
    return request.param


def pytest_addoption(parser):
    parser.addoption(
        "--device",
        default=os.environ.get("ALGOPRIOR_TEST_DEVICE", "all"),
        choices=("all", "cpu", "cuda"),
        help="device(s) for tests that take the `device` argument: cpu, cuda, or all (the default: "
        "cpu and cuda, the cuda cases skipped where no CUDA device exists)",
    )


def _device_params(option: str) -> list:
    no_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
    cpu = pytest.param(torch.device("cpu"), id="cpu")
    cuda = pytest.param(torch.device("cuda"), id="cuda", marks=no_cuda)
    return {"cpu": [cpu], "cuda": [cuda], "all": [cpu, cuda]}[option]


def pytest_generate_tests(metafunc):
    """``device``: each test that names it runs once per selected device (kornia's ``--device``)."""
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", _device_params(metafunc.config.getoption("--device")))


def pytest_collection_modifyitems(config, items):
    if os.environ.get("ALGOPRIOR_TEST_COMPILE") == "1":
        return
    skip = pytest.mark.skip(reason="torch.compile tests are opt-in: set ALGOPRIOR_TEST_COMPILE=1")
    for item in items:
        if "compile" in item.keywords:
            item.add_marker(skip)
