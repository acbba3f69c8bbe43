"""The ``gpu`` marker: ``pytest -m gpu`` selects exactly the GPU cases of device-parametrised
tests (tests/conftest.py marks them at collection), the default run none of them."""

from types import SimpleNamespace

import pytest

from tests.conftest import is_gpu_device, mark_gpu_items


class _Item:
    def __init__(self, params: dict | None):
        if params is not None:
            self.callspec = SimpleNamespace(params=params)
        self.markers: list = []

    def add_marker(self, mark) -> None:
        self.markers.append(mark.name)


def test_marks_only_items_parametrised_over_a_gpu_device():
    gpu, cpu = SimpleNamespace(platform="gpu", id=0), SimpleNamespace(platform="cpu", id=0)
    cases = {
        "gpu device": ({"device": gpu}, True),
        "cuda name": ({"device": "cuda:1"}, True),
        "rocm device": ({"device": SimpleNamespace(platform="rocm")}, True),
        "cpu device": ({"device": cpu}, False),
        "cpu name": ({"device": "cpu"}, False),
        "other parameter named gpu": ({"backend": "gpu", "n": 3}, False),
        "a number": ({"device": 0}, False),
        "not parametrised": (None, False),
    }
    items = {k: _Item(params) for k, (params, _) in cases.items()}
    assert mark_gpu_items(items.values()) == sum(want for _, want in cases.values())
    for k, (_, want) in cases.items():
        assert items[k].markers == (["gpu"] if want else []), k


def test_this_session_marks_its_device_cases_by_platform(request):
    """Every collected ``device`` case of this run is marked ``gpu`` exactly when its JAX
    device is a GPU (on a CPU-only host: none is)."""
    for item in request.session.items:
        callspec = getattr(item, "callspec", None)
        if callspec is None or "device" not in callspec.params:
            continue
        marked = item.get_closest_marker("gpu") is not None
        assert marked == is_gpu_device(callspec.params["device"]), item.nodeid


@pytest.mark.parametrize("platform", ["gpu", "cuda", "CUDA", "rocm"])
def test_gpu_platform_names(platform):
    assert is_gpu_device(SimpleNamespace(platform=platform)) and is_gpu_device(platform)
    assert not is_gpu_device(SimpleNamespace(platform="cpu")) and not is_gpu_device("tpu")
