# SPDX-License-Identifier: Apache-2.0
"""The walls' gathers serve only the wall particles with fluid within reach (issue 30, lever 2;
``kernels/wall_activity.py``): the list holds exactly the wall particles whose cell block holds
fluid, and the gathers over it equal the gathers over every wall particle where they are read."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation
from skelsph_warp.solver.model import AUTO_PAIR_LANES
from skelsph_warp.solver.passes import launch_pair_pass

NO_SLIP = {"wall_velocity": "no_slip", "viscosity": "laminar", "kinematic_viscosity": 1e-3}


def _sim(dim: int, device: str, adapted: bool = False, listed: bool = True) -> Simulation:
    scene = dam_break(a=0.1, dx=0.1 / 8, dim=dim, jitter=0.3)
    sim = Simulation(scene, FluidParams(wall_sums="gather", active_wall_list=listed, **NO_SLIP), device=device)
    if adapted:
        from skelsph_warp import adaptive as ad

        sim.set_smoothing_update(ad.AdaptiveSmoothing("all", k=1.5, alpha=0.5))  # reach 2: wider blocks
    sim.run_substeps(3)
    sim.pair_passes()  # the sort, the active list and the gathers on the state the sub-steps left
    return sim


@pytest.mark.parametrize("dim,adapted", [(3, False), (2, True)])
def test_active_walls_are_those_with_fluid_cells_in_reach(device, dim, adapted):
    """Brute force on the host: wall particle b is listed iff a fluid particle's cell lies within
    ``reach`` cells of b's cell (each axis; the pair passes' block), each once."""
    sim = _sim(dim, device, adapted)
    bw = sim.boundaries
    count = bw.active_count_now()
    active = bw.active.numpy()[:count]
    assert len(np.unique(active)) == count
    width, reach = sim.cells.cell, sim.cells.reach
    cf = np.floor(sim.sorted_particles.xh.numpy()[: sim.n, :3] / width).astype(np.int64)
    cb = np.floor(sim.wall_x.numpy() / width).astype(np.int64)
    gap = np.abs(cb[:, None, :] - cf[None, :, :]).max(axis=2)  # in cells, the largest axis
    expected = np.flatnonzero((gap <= reach).any(axis=1))
    assert np.array_equal(np.sort(active), expected)
    assert 0 < count < 0.5 * bw.count  # most of a tank's wall particles are idle


@pytest.mark.parametrize("dim,adapted", [(3, False), (2, True)])
def test_gathers_over_active_walls_equal_gathers_over_all(device, dim, adapted):
    """The Adami sums, p_b/rho_b^2 and no-slip velocities of the listed wall particles are those of
    a gather over every wall particle, bit for bit; every unlisted one gathers nothing there (zero
    sums, zero weight, zero velocity), so no fluid particle's sum can read it."""
    sim = _sim(dim, device, adapted)
    bw, k = sim.boundaries, sim.pass_kernels
    nb = bw.count
    cells = sim.cells.bundle
    every = bw.bundle_over_all()
    sums, terms = wp.zeros(nb, dtype=wp.vec2, device=device), wp.zeros(nb, dtype=float, device=device)
    vel = wp.zeros(nb, dtype=wp.vec3, device=device)
    launch_pair_pass(k["wall_pressure_sums"], nb, sim.pair_lanes,  # (CUDA: several lanes per wall particle)
                     inputs=[every, sim.sorted_particles, cells, sim.sorted_velocity_density, sim.sorted_pressure_mass,
                             sim.fluid_constants], outputs=[sums, terms])
    wp.launch(k["wall_velocity"], nb, inputs=[every, sim.sorted_particles, cells, sim.state.v], outputs=[vel],
              device=device)
    active = bw.active.numpy()[: bw.active_count_now()]
    idle = np.setdiff1d(np.arange(nb), active)
    s_all, s = sums.numpy(), sim.wall_sum.numpy()
    assert np.array_equal(s[active], s_all[active]) and (s_all[active, 1] > 0).sum() > 20
    assert np.array_equal(sim.wall_pr.numpy()[active], terms.numpy()[active])
    assert np.array_equal(sim.wall_v.numpy()[:nb][active], vel.numpy()[active])
    assert len(idle) and not s_all[idle].any() and not vel.numpy()[idle].any()


@pytest.mark.parametrize("dim,adapted", [(3, False), (2, True)])
def test_without_the_list_every_wall_is_served_and_the_run_is_the_same(device, dim, adapted):
    """``active_wall_list`` off (the default where the pair passes run one lane): every wall particle
    is listed once, for good, and three sub-steps give the listed run's positions, velocities,
    densities and pressures bit for bit on the CPU (unlisted wall particles are read by no fluid
    particle). Both runs take the same lanes (``AUTO_PAIR_LANES`` for CUDA's small fixed-h scene, else one)."""
    listed, every = _sim(dim, device, adapted), _sim(dim, device, adapted, listed=False)
    lanes = AUTO_PAIR_LANES if wp.get_device(device).is_cuda and not adapted else 1
    assert FluidParams().active_wall_list == "auto" and listed.pair_lanes == every.pair_lanes == lanes
    auto = Simulation(dam_break(a=0.1, dx=0.1 / 8, dim=dim), FluidParams(wall_sums="gather", **NO_SLIP), device=device)
    assert (auto.boundaries.active_count_now() < auto.boundaries.count) == (auto.pair_lanes > 1)
    bw = every.boundaries
    assert bw.active_count_now() == bw.count
    assert np.array_equal(bw.active.numpy()[: bw.count], np.arange(bw.count))
    assert listed.boundaries.active_count_now() < bw.count
    for a, b in ((listed.state.x, every.state.x), (listed.state.v, every.state.v),
                 (listed.state.rho, every.state.rho), (listed.state.p, every.state.p)):
        if wp.get_device(device).is_cpu:
            assert np.array_equal(a.numpy(), b.numpy())
        else:  # (CUDA: the gathers' order is fixed, the fluid passes' too; allow rounding anyway)
            np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-5, atol=1e-6)
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match="active_wall_list"):
            FluidParams(active_wall_list=bad)
