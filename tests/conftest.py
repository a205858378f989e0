"""Shared fixtures: ``device`` runs a test on the CPU and, where one is present, on CUDA."""

import pytest
import warp as wp

import warpdem  # noqa: F401  (silences Warp's banner before the first init)

wp.init()
DEVICES = ["cpu"] + (["cuda:0"] if wp.get_cuda_device_count() > 0 else [])


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def pytest_collection_modifyitems(config, items):
    if wp.get_cuda_device_count() == 0:
        skip = pytest.mark.skip(reason="no CUDA device on this machine")
        for item in items:
            if "cuda" in item.keywords:
                item.add_marker(skip)
