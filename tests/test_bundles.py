# SPDX-License-Identifier: Apache-2.0
"""The pair passes' argument bundles (kernels/bundles.py) follow the arrays they name."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.neighbors import CellList
from skelsph_warp.scene import Scene, fill_box
from skelsph_warp.solver import FluidParams, Simulation


def test_cell_list_bundle_follows_reallocated_buffers(device):
    cells = CellList(0.05, dim=2, capacity=1, device=device)
    first = cells.bundle
    assert cells.bundle is first  # cached while nothing changes
    x2 = fill_box([0.0, 0.0], [0.5, 0.5], 0.05)
    x = wp.array(np.column_stack([x2, np.zeros(len(x2))]).astype(np.float32), dtype=wp.vec3, device=device)
    cells.build(x, x.shape[0])  # more points than the capacity: the order buffer is reallocated
    grown = cells.bundle
    assert grown is not first and grown.order.ptr == cells.order.ptr and grown.reach == 1
    cells.set_reach(3)
    assert cells.bundle.reach == 3
    cells.enable_far_marks()
    assert cells.bundle.far.ptr == cells.cell_far.ptr and cells.bundle.far.shape == cells.cell_start.shape
    with pytest.raises(ValueError, match="reach"):
        cells.set_reach(0)


def test_grown_simulation_steps_as_one_built_whole(device):
    """Particles added past the capacity reallocate the state, the sorted copies and the cell
    order: the next step must read the new arrays and match a simulation built with them all."""
    dx = 0.02
    x = fill_box([0.0, 0.0], [0.2, 0.16], dx, jitter=0.2, seed=4)
    half = len(x) // 2
    params = FluidParams(initial_pressure="zero")
    kw = dict(dim=2, dx=dx, walls="none", expected_max_speed=2.0)
    grown = Simulation(Scene(positions=x[:half], **kw), params, device=device)
    grown.add_particles(x[half:])
    assert grown.state.x.shape[0] > half  # the capacity grew
    whole = Simulation(Scene(positions=x, **kw), params, device=device)
    for sim in (grown, whole):
        sim.step()
    np.testing.assert_array_equal(grown.density(), whole.density())
    np.testing.assert_array_equal(grown.positions(), whole.positions())


@pytest.mark.parametrize("search,density", [("cells", "summation"), ("cells", "continuity"),
                                            ("hashgrid", "summation")])
def test_pair_passes_read_the_ramped_gravity(device, search, density):
    """FluidConstants names the device array the gravity ramp rewrites (``sim.gravity_array``),
    so every pair pass of a sub-step sees that sub-step's g, not the value at construction:
    an isolated particle's acceleration is exactly the ramped g."""
    x = np.array([[0.0, 0.0], [1.0, 0.0]])  # far apart: no neighbours but themselves
    sim = Simulation(Scene(positions=x, dim=2, dx=0.02, walls="none", expected_max_speed=1.0),
                     FluidParams(gravity_ramp=1.0, neighbor_search=search, density=density,
                                 initial_pressure="zero"), device=device)
    for _ in range(4):
        sim.step()
        g = np.array(tuple(sim.gravity), np.float32)  # this sub-step's g (the ramp ran at its start)
        np.testing.assert_array_equal(sim.state.a.numpy()[:2], np.stack([g, g]))
    assert -9.81 < g[1] < 0.0  # ramping: neither 0 nor the full g


def test_fluid_constants_need_the_gravity_array():
    """A host vector would freeze g at construction: the bundle refuses it by name."""
    from skelsph_warp.kernels import bundles
    eos = bundles.make_eos(1000.0, 1.0e5, 7.0)
    with pytest.raises(TypeError, match="gravity_now: expected a wp.array of one wp.vec3"):
        bundles.make_fluid_constants(eos, (0.0, -9.81, 0.0), 2.0, 10.0)
    g = wp.array([wp.vec3(0.0, -9.81, 0.0)], dtype=wp.vec3, device="cpu")
    assert bundles.make_fluid_constants(eos, g, 2.0, 10.0).gravity_now.ptr == g.ptr
