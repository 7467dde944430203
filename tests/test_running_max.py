# SPDX-License-Identifier: Apache-2.0
"""The device reductions of ``kernels.integrate``: ``raise_running_max`` (one running maximum raised by
every thread of a pass; on CUDA one atomic per warp, its largest value from a warp reduction) is the
exact maximum, also where only some lanes of a warp take part (a branch, a launch that is not a
multiple of 32); the length extremes (tiled blocks striding through chunks) are the exact min and max."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.kernels import integrate as ik
from skelsph_warp.kernels.integrate import raise_running_max


@wp.kernel(enable_backward=False)
def _raise_kernel(values: wp.array(dtype=float), every: int, out: wp.array(dtype=float)):
    i = wp.tid()
    if i % every == 0:  # only some lanes of a warp
        raise_running_max(out, 1, values[i])


@pytest.mark.parametrize("n,every", [(1000, 1), (4099, 3), (37, 7)])
def test_running_max_is_the_exact_maximum(device, n, every):
    rng = np.random.default_rng(n)
    values = (rng.random(n) ** 4 * 1e3).astype(np.float32)
    values[rng.integers(0, n, 5)] = 0.0
    out = wp.array([7.0, 0.0, 7.0], dtype=float, device=device)
    wp.launch(_raise_kernel, dim=n, inputs=[wp.array(values, dtype=float, device=device), every], outputs=[out],
              device=device)
    got = out.numpy()
    assert got[1] == values[::every].max() and got[0] == got[2] == 7.0
    # a larger value already stored stays
    out = wp.array([0.0, 1e9, 0.0], dtype=float, device=device)
    wp.launch(_raise_kernel, dim=n, inputs=[wp.array(values, dtype=float, device=device), every], outputs=[out],
              device=device)
    assert out.numpy()[1] == np.float32(1e9)
    # +inf (the Euler pass' stand-in for a NaN speed) wins
    values[n // 2 - (n // 2) % every] = np.inf
    out.zero_()
    wp.launch(_raise_kernel, dim=n, inputs=[wp.array(values, dtype=float, device=device), every], outputs=[out],
              device=device)
    assert np.isposinf(out.numpy()[1])


@pytest.mark.parametrize("n", [1, 300, 70_001])
@pytest.mark.parametrize("cpu_blocks", [False, True])
def test_length_extremes_are_the_exact_min_and_max(device, n, cpu_blocks, monkeypatch):
    """The two tiled launches as the solver makes them; on the CPU with one lane a block and, with
    ``wp.config.enable_cpu_blocks``, with the block's lanes as on CUDA."""
    if cpu_blocks and not wp.get_device(device).is_cpu:
        pytest.skip("CPU blocks are a CPU setting")
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", cpu_blocks)
    rng = np.random.default_rng(n)
    h = (0.01 * (0.5 + 2.0 * rng.random(n + 5))).astype(np.float32)  # 5 past n: not read
    h[n:] = [1e-9, 9.0, 1e-9, 9.0, 1e-9]
    chunk = ik.length_chunk(n)
    h[n - 1] = 1e-4  # the smallest at the very end, the largest at the end of the first chunk
    h[min(chunk, n) - 1 if n > 1 else 0] = 0.5 if n > 1 else h[0]
    chunks = (n + chunk - 1) // chunk
    partial = wp.zeros(chunks, dtype=wp.vec2, device=device)
    limits = wp.zeros(3, dtype=float, device=device)
    h_top = wp.zeros(1, dtype=float, device=device)
    wp.launch_tiled(ik.length_extremes_chunks, dim=[chunks], inputs=[wp.array(h, dtype=float, device=device), n, chunk],
                    outputs=[partial], block_dim=ik.LENGTH_LANES, device=device)
    wp.launch_tiled(ik.length_extremes_reduce, dim=[1], inputs=[partial, chunks], outputs=[limits, h_top],
                    block_dim=ik.LENGTH_LANES, device=device)
    assert limits.numpy()[ik.H_MIN] == h[:n].min() and h_top.numpy()[0] == h[:n].max()
