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
