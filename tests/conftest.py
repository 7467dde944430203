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


@pytest.fixture
def live_warp_bytes(monkeypatch):
    """benchmarks/surface_timing.py's tracker of the Warp arrays alive at once (grids, marching
    cubes' scratch, the mesh; the particle-to-block lists of bin_particles and the frame's mesh
    counted apart), installed for this test."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "surface_timing.py"
    spec = importlib.util.spec_from_file_location("surface_timing", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.LiveWarpBytes(wp, patch=monkeypatch.setattr)
