# SPDX-License-Identifier: Apache-2.0
"""The compacted pair loops (``Simulation.compact_pairs``, ``kernels.traversal.fluid_pairs_func``
``compact``): each fluid range tested into hit masks first, then the pair terms on the kept
slots in slot order, so the solver's sums are those of the direct loop bit for bit."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.adaptive import AdaptiveSmoothing
from skelsph_warp.kernels import traversal
from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation


@wp.kernel
def lowest_bits(masks: wp.array(dtype=wp.uint32), out: wp.array2d(dtype=int)):
    i = wp.tid()
    m = masks[i]
    c = int(0)
    while m != wp.uint32(0):
        out[i, c] = traversal.lowest_bit_index(m)
        m = m & (m - wp.uint32(1))
        c += 1


def test_lowest_bit_index_walks_every_set_bit_in_order(device):
    rng = np.random.default_rng(3)
    masks = np.r_[np.uint32(1), np.uint32(1 << 31), np.uint32(0xFFFFFFFF),
                  rng.integers(1, 2**32, 61, dtype=np.uint64).astype(np.uint32)]
    out = wp.full((masks.size, 32), -1, dtype=int, device=device)
    wp.launch(lowest_bits, masks.size, inputs=[wp.array(masks, dtype=wp.uint32, device=device)], outputs=[out],
              device=device)
    got = out.numpy()
    for m, row in zip(masks, got):
        want = [b for b in range(32) if (int(m) >> b) & 1]
        assert row[: len(want)].tolist() == want and np.all(row[len(want):] == -1)


def run_both(scene, params: FluidParams, steps: int, updater=None, device="cpu") -> dict:
    out = {}
    for compact in (False, True):
        saved = Simulation.compact_pairs
        Simulation.compact_pairs = compact
        try:
            sim = Simulation(scene, params, device=device)
            if updater is not None:
                sim.set_smoothing_update(updater())
        finally:
            Simulation.compact_pairs = saved
        sim.run_substeps(steps, capture=False)
        s = sim.state
        out[compact] = {name: getattr(s, name).numpy()[: sim.n].copy() for name in ("x", "v", "rho", "p", "a", "h")}
    return out


CASES = {
    # 3D walled dam break: half-cell rows, the walls' rows in the density and force passes
    "dam_break_3d": (3, {}, None),
    # 2D: whole-cell rows, one range per row
    "dam_break_2d": (2, {}, None),
    # every length adapted: the adapted-h rows (own support max(h_i, h_j)), self pair in the density
    "akde_3d": (3, {}, lambda: AdaptiveSmoothing(mode="all", h_min_ratio=0.5, h_max_ratio=2.0)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compacted_loops_sum_as_the_direct_loops(case):
    dim, params, updater = CASES[case]
    scene = dam_break(a=0.1, dx=0.1 / (8 if dim == 3 else 16), dim=dim, jitter=0.3)
    out = run_both(scene, FluidParams(**params), 4, updater)
    for name in out[False]:
        np.testing.assert_array_equal(out[True][name], out[False][name], err_msg=name)
    assert np.abs(out[True]["a"]).max() > 0.0  # the passes ran


@pytest.mark.parametrize("lanes", [1, 32])
def test_compacted_loops_sum_as_the_direct_loops_on_cuda(lanes):
    """On CUDA (fast math), one lane per particle and the lanes kernels (one block of 32 lanes per
    particle), each with both loops: the compiler keeps the same arithmetic, bit for bit."""
    if wp.get_cuda_device_count() == 0:
        pytest.skip("no CUDA device")
    scene = dam_break(a=0.1, dx=0.1 / 8, dim=3, jitter=0.3)
    out = run_both(scene, FluidParams(pair_lanes=lanes), 4, device="cuda:0")
    for name in out[False]:
        np.testing.assert_array_equal(out[True][name], out[False][name], err_msg=name)


def test_compacted_wall_gather_sums_as_the_direct_gather():
    """The walls' gather of their Adami sums (``wall_sums="gather"``, CUDA's choice, here on the CPU)
    with both loops: the same sums bit for bit."""
    scene = dam_break(a=0.1, dx=0.1 / 8, dim=3, jitter=0.3)
    out = run_both(scene, FluidParams(wall_sums="gather"), 4)
    for name in out[False]:
        np.testing.assert_array_equal(out[True][name], out[False][name], err_msg=name)


def test_plain_wall_particles_gather_as_on_the_adapted_rows(monkeypatch):
    """Mode ``sparse`` (far marks) with the walls' gather: a wall particle in a plain cell reads the
    fixed-h rows (``wall_pressure_sums_kernel`` ``far_marks``), the sums of the adapted rows bit for
    bit, while the lengths near the surface adapt past one cell."""
    from skelsph_warp.kernels import boundary as bk

    scene = dam_break(a=0.1, dx=0.1 / 8, dim=3, jitter=0.3)
    out = {}
    factory = bk.wall_pressure_sums_kernel
    for marks in (True, False):
        if not marks:
            monkeypatch.setattr(bk, "wall_pressure_sums_kernel", lambda *a, **k: factory(*a, **{**k, "far_marks": False}))
        sim = Simulation(scene, FluidParams(wall_sums="gather"), device="cpu")
        sim.set_smoothing_update(AdaptiveSmoothing(mode="sparse", sparse_neighbors=20, sparse_density_fraction=0.5,
                                                   h_min_ratio=0.5, h_max_ratio=2.0))
        assert sim.far_marks
        sim.run_substeps(4, capture=False)
        out[marks] = {name: getattr(sim.state, name).numpy()[: sim.n].copy() for name in ("x", "v", "rho", "h")}
    assert out[True]["h"].max() > 1.05 * out[True]["h"].min()  # lengths adapted
    for name in out[False]:
        np.testing.assert_array_equal(out[True][name], out[False][name], err_msg=name)
