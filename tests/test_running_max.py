# SPDX-License-Identifier: Apache-2.0
"""``kernels.integrate.raise_running_max``: one running maximum raised by every thread of a pass
(on CUDA one atomic per warp, its largest value from a warp reduction) is the exact maximum, also
where only some lanes of a warp take part (a branch, a launch that is not a multiple of 32)."""

import numpy as np
import pytest
import warp as wp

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
