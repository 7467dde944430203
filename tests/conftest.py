# SPDX-License-Identifier: Apache-2.0
"""Shared fixtures: every device test runs on Warp's "cpu" and on each "cuda:N" present."""

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
wp.init()

DEVICES = ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]
if len(DEVICES) == 1:
    DEVICES.append(pytest.param("cuda:0", marks=pytest.mark.skip(reason="no CUDA device")))


@pytest.fixture(params=DEVICES)
def device(request):
    """A Warp device name; CUDA variants are skipped where no GPU is present."""
    with wp.ScopedDevice(request.param):
        yield request.param
