# SPDX-License-Identifier: Apache-2.0
"""The pair passes' slot loads (kernels/slot_loads.py): the same elements as ``a[k]``, on every
device, and the bundles refuse the arrays they could not read (strided, misaligned)."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.kernels import bundles
from skelsph_warp.kernels.slot_loads import slot_float, slot_vec2, slot_vec3, slot_vec4


@wp.kernel(enable_backward=False)
def _slot_loads_kernel(a4: wp.array(dtype=wp.vec4), a3: wp.array(dtype=wp.vec3), a2: wp.array(dtype=wp.vec2),
                       a1: wp.array(dtype=float), order: wp.array(dtype=wp.int32),
                       out4: wp.array(dtype=wp.vec4), out3: wp.array(dtype=wp.vec3), out2: wp.array(dtype=wp.vec2),
                       out1: wp.array(dtype=float)):
    i = wp.tid()
    k = order[i]  # a gather, as a pair pass' neighbour slots
    out4[i] = slot_vec4(a4, k)
    out3[i] = slot_vec3(a3, k)
    out2[i] = slot_vec2(a2, k)
    out1[i] = slot_float(a1, k)


def test_slot_loads_read_the_indexed_elements(device):
    rng = np.random.default_rng(3)
    n = 257
    data = {d: rng.standard_normal((n, d)).astype(np.float32) for d in (4, 3, 2)}
    data[1] = rng.standard_normal(n).astype(np.float32)
    order = rng.permutation(n).astype(np.int32)
    types = {4: wp.vec4, 3: wp.vec3, 2: wp.vec2, 1: float}
    src = {d: wp.array(data[d], dtype=types[d], device=device) for d in data}
    out = {d: wp.zeros(n, dtype=types[d], device=device) for d in data}
    wp.launch(_slot_loads_kernel, dim=n, inputs=[src[4], src[3], src[2], src[1],
                                                 wp.array(order, dtype=wp.int32, device=device)],
              outputs=[out[4], out[3], out[2], out[1]], device=device)
    for d in data:
        np.testing.assert_array_equal(out[d].numpy(), data[d][order], err_msg=f"{types[d]}")


def test_sorted_bundle_refuses_a_strided_array():
    xh = wp.zeros((8, 2), dtype=wp.vec4, device="cpu")
    mass = wp.zeros(8, dtype=float, device="cpu")
    strided = xh[:, 0]  # every other element: not contiguous
    assert not strided.is_contiguous
    with pytest.raises(ValueError, match="SortedParticles.xh"):
        bundles.make_sorted_particles(strided, mass)
    with pytest.raises(ValueError, match="Walls.psi"):
        bundles.make_walls(wp.zeros(4, dtype=wp.vec3, device="cpu"), wp.zeros((4, 2), dtype=float, device="cpu")[:, 1])
    sorted_ok = bundles.make_sorted_particles(wp.clone(strided), mass)  # a contiguous copy passes
    assert sorted_ok.xh.is_contiguous


def test_sorted_bundle_refuses_a_misaligned_vec4_array():
    raw = wp.zeros(40, dtype=float, device="cpu")
    # a vec4 view 4 bytes into a float buffer: contiguous, but not 16-byte aligned
    view = wp.array(ptr=raw.ptr + 4, dtype=wp.vec4, shape=(8,), device="cpu")
    with pytest.raises(ValueError, match="SortedParticles.xh.*16 bytes"):
        bundles.make_sorted_particles(view, wp.zeros(8, dtype=float, device="cpu"))
