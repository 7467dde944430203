# SPDX-License-Identifier: Apache-2.0
"""The pair passes' slot loads (kernels/slot_loads.py): the same elements as ``a[k]``, on every
device, and the bundles refuse the arrays they could not read (strided, misaligned); the cell
keys' mask wrap, and the cell table's power-of-two sides it needs."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.kernels import bundles
from skelsph_warp.kernels.cells import wrap as cells_wrap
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
    x4, psi4 = wp.zeros(4, dtype=wp.vec3, device="cpu"), wp.zeros(4, dtype=float, device="cpu")
    for field, kw in (("Walls.normal", {"normal": wp.zeros((4, 2), dtype=wp.vec4, device="cpu")[:, 0]}),
                      ("Walls.v", {"v": wp.zeros((4, 2), dtype=wp.vec3, device="cpu")[:, 1]}),
                      ("Walls.coupling", {"coupling": wp.zeros((4, 2), dtype=float, device="cpu")[:, 0]})):
        with pytest.raises(ValueError, match=field):  # the colliders' pair loops read these by slot
            bundles.make_walls(x4, psi4, **kw)
    sorted_ok = bundles.make_sorted_particles(wp.clone(strided), mass)  # a contiguous copy passes
    assert sorted_ok.xh.is_contiguous


def test_sorted_bundle_refuses_a_misaligned_vec4_array():
    raw = wp.zeros(40, dtype=float, device="cpu")
    # a vec4 view 4 bytes into a float buffer: contiguous, but not 16-byte aligned
    view = wp.array(ptr=raw.ptr + 4, dtype=wp.vec4, shape=(8,), device="cpu")
    with pytest.raises(ValueError, match="SortedParticles.xh.*16 bytes"):
        bundles.make_sorted_particles(view, wp.zeros(8, dtype=float, device="cpu"))


def test_cell_grid_refuses_a_side_that_is_not_a_power_of_two():
    """The cell keys wrap by a mask (``kernels.cells.wrap``): a table side that is not a power of
    two would alias cells wrongly, so the bundle refuses it, naming ``dims``."""
    table = [wp.zeros(8, dtype=wp.int32, device="cpu") for _ in range(3)]
    h_max = wp.zeros(8, dtype=float, device="cpu")
    bundles.make_cell_grid(table[0], table[1], table[2], h_max, table[2], 0.1, wp.vec3i(2, 4, 1))
    with pytest.raises(ValueError, match="dims.*power of two"):
        bundles.make_cell_grid(table[0], table[1], table[2], h_max, table[2], 0.1, wp.vec3i(2, 3, 1))


@wp.kernel(enable_backward=False)
def _wrap_kernel(a: wp.array(dtype=wp.int32), n: int, out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    out[i] = cells_wrap(a[i], n)


def test_cell_wrap_is_the_positive_remainder(device):
    values = np.arange(-300, 300, 7, dtype=np.int32)
    for n in (1, 2, 128, 1024):
        out = wp.zeros(len(values), dtype=wp.int32, device=device)
        wp.launch(_wrap_kernel, dim=len(values), inputs=[wp.array(values, dtype=wp.int32, device=device), n],
                  outputs=[out], device=device)
        np.testing.assert_array_equal(out.numpy(), np.mod(values, n))
