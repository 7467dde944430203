# SPDX-License-Identifier: Apache-2.0
"""Several lanes per particle in the fixed-h summation pair passes (``FluidParams.pair_lanes``,
``kernels.traversal``): the lanes' sums equal one lane's to float rounding (the order differs),
pass by pass on the same sorted particles and over a few sub-steps of the solver.

On the CPU a tiled launch runs one lane per particle unless ``wp.config.enable_cpu_blocks`` is
set; the tests set it around the lanes' launches so the split and the tile combine really run
(cooperative fibers), on CUDA they run as they would in a step."""

import numpy as np
import pytest
import trimesh
import warp as wp

from skelsph_warp import motion as mo
from skelsph_warp.boundary import Collider, RigidMotion
from skelsph_warp.scene import Scene, dam_break, fill_box
from skelsph_warp.solver import FluidParams, Simulation
from skelsph_warp.solver.model import AUTO_PAIR_LANES, PAIR_LANES_BELOW, pair_lanes_for
from skelsph_warp.solver.passes import launch_pair_pass

RTOL = 1.0e-5  # relative to each field's largest magnitude: float32 sums of ~60 terms in two orders


def cloud_scene():
    """A jittered cube with random velocities and no walls (uneven neighbour counts, every term)."""
    dx = 0.02
    x = fill_box([0.0, 0.0, 0.0], [0.22, 0.22, 0.22], dx, jitter=0.8, seed=3)
    v = np.random.default_rng(4).normal(0.0, 0.3, x.shape)
    return Scene(dim=3, dx=dx, positions=x, velocities=v, walls="none", expected_max_speed=2.0)


def walled_box_scene():
    """The 3D dam break: fluid in a box of wall particles (the wall terms, the walls' gather)."""
    return dam_break(dx=0.146 / 6, dim=3)


SCENES = {"cloud": cloud_scene, "walled_box": walled_box_scene}


def lanes_for(device):
    return 32 if wp.get_device(device).is_cuda else 8


@pytest.fixture
def cpu_blocks(monkeypatch):
    """Let a CPU tiled launch run its block's lanes (Warp's cooperative fibers)."""
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)


def assert_close(got, want, name):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    scale = max(np.abs(want).max(), 1e-30)
    np.testing.assert_allclose(got, want, rtol=0.0, atol=RTOL * scale, err_msg=name)


def copy(a):
    return wp.clone(a)


@pytest.mark.parametrize("scene", list(SCENES))
def test_each_pass_with_lanes_sums_as_one_lane(device, scene, cpu_blocks):
    """Density (with its EOS), the walls' gather of their Adami sums, the density pass' wall
    scatter and the force pass: L lanes against one on the same sorted particles, cells and walls."""
    lanes = lanes_for(device)
    one = Simulation(SCENES[scene](), FluidParams(pair_lanes=1, wall_sums="gather"), device=device)
    many = Simulation(SCENES[scene](), FluidParams(pair_lanes=lanes, wall_sums="gather"), device=device)
    scatter_one = Simulation(SCENES[scene](), FluidParams(pair_lanes=1, wall_sums="scatter"), device=device)
    scatter_many = Simulation(SCENES[scene](), FluidParams(pair_lanes=lanes, wall_sums="scatter"), device=device)
    assert one.pair_lanes == 1 and many.pair_lanes == lanes
    one.run_substeps(2, capture=False)  # the sorted arrays and cells of a sub-step in flight
    n, nb = one.n, one.wall_x.shape[0]
    cells, walls, fluid, sorted_ = one.cells.bundle, one.boundaries.bundle, one.fluid_constants, one.sorted_particles
    walled = nb > 0
    assert walled == (scene == "walled_box")

    def density(sim, l, wall_sum):
        vr = copy(one.sorted_velocity_density)
        out = [vr, wp.zeros(n, dtype=wp.vec2), wp.zeros(n, dtype=float), wp.zeros(n, dtype=float), wall_sum]
        launch_pair_pass(sim.pass_kernels["density_pressure"], n, l, inputs=[sorted_, cells, walls, fluid], outputs=out)
        return [a.numpy() for a in out[:4]]

    zeros_b = lambda: wp.zeros(max(nb, 1), dtype=wp.vec2)  # noqa: E731
    (vr1, pm1, rho, p1), (vr2, pm2, rho2, p2) = density(one, 1, zeros_b()), density(many, lanes, zeros_b())
    assert_close(vr2, vr1, "density pass (v, rho)")
    assert_close(rho2, rho, "density pass rho")
    # the EOS turns a density's rounding into c0^2 times it: the pressures' bound is the densities'
    dp = RTOL * np.abs(rho).max() * one.c0**2
    np.testing.assert_allclose(p2, p1, rtol=0.0, atol=dp, err_msg="density pass p")
    np.testing.assert_allclose(pm2[:, 0], pm1[:, 0], rtol=0.0, atol=dp / rho.min() ** 2, err_msg="p/rho^2")
    np.testing.assert_array_equal(pm2[:, 1], pm1[:, 1])
    assert 0.9 < rho.max() / one.params.rest_density < 1.5  # a full neighbourhood's density, not an empty sum

    if walled:
        sums = []
        for sim, l in ((scatter_one, 1), (scatter_many, lanes)):
            ws = zeros_b()
            density(sim, l, ws)
            sums.append(ws.numpy())
        assert (sums[0][:, 1] > 0).sum() > 20
        assert_close(sums[1][:, 1], sums[0][:, 1], "scattered wall weights")
        # sum_f p_f W_bf with each p_f within dp of one lane's (above)
        bound = dp * sums[0][:, 1] + RTOL * np.abs(sums[0][:, 0]).max()
        assert np.all(np.abs(sums[1][:, 0].astype(np.float64) - sums[0][:, 0]) <= bound), "scattered wall sums"

        gathered = []
        for sim, l in ((one, 1), (many, lanes)):
            ws, pr = zeros_b(), wp.zeros(nb, dtype=float)
            launch_pair_pass(sim.pass_kernels["wall_pressure_sums"], nb, l,
                             inputs=[walls, sorted_, cells, one.sorted_velocity_density, one.sorted_pressure_mass,
                                     fluid], outputs=[ws, pr])
            gathered.append((ws.numpy(), pr.numpy()))
        assert (gathered[0][0][:, 1] > 0).sum() > 20
        assert_close(gathered[1][0], gathered[0][0], "gathered wall sums")
        assert_close(gathered[1][1], gathered[0][1], "wall p/rho^2")
        assert_close(gathered[0][0], sums[0], "gather against scatter")

    accelerations = []
    for sim, l in ((one, 1), (many, lanes)):
        a, a_max = wp.zeros(n, dtype=wp.vec3), wp.zeros(3, dtype=float)
        launch_pair_pass(sim.pass_kernels["acceleration"], n, l,
                         inputs=[sorted_, one.sorted_velocity_density, one.sorted_pressure_mass, cells, walls,
                                 one.wall_pr, fluid], outputs=[a, a_max])
        accelerations.append((a.numpy(), a_max.numpy()[0]))
    g = np.asarray(one.params.gravity, np.float64)
    assert np.abs(accelerations[0][0] - g).max() > np.linalg.norm(g)  # pair terms, not gravity alone
    assert_close(accelerations[1][0], accelerations[0][0], "accelerations")
    assert accelerations[1][1] == pytest.approx(accelerations[0][1], rel=1e-4)


def test_simulation_with_lanes_follows_one_lane(device, cpu_blocks):
    """A few sub-steps of the walled box with L lanes stay with the one-lane run to float rounding."""
    runs = []
    for lanes in (1, lanes_for(device)):
        sim = Simulation(walled_box_scene(), FluidParams(pair_lanes=lanes), device=device)
        sim.run_substeps(5, capture=False)
        runs.append((sim.positions(), sim.velocities(), sim.density()))
    (x1, v1, r1), (x2, v2, r2) = runs
    assert not np.array_equal(r1, r2)  # the lanes' order did run
    assert np.abs(x2 - x1).max() < 1e-5 * 0.146
    assert_close(r2, r1, "density")
    assert np.abs(v2 - v1).max() < 1e-3 * max(np.abs(v1).max(), 1e-3)


def turning_paddle_scene():
    """2D water stirred by a turning blade (a moving collider: g - a_w, the side rule, the walls'
    own velocity in the viscous terms), as in tests/test_colliders.py."""
    dx = 0.01
    times = np.arange(25) / 24.0
    mats = np.repeat(np.eye(4)[None], len(times), 0)
    for k, t in enumerate(times):
        mats[k, :3, :3] = mo.rotation_matrix(np.array([0.0, 0.0, -2.0 * np.pi * t]))
        mats[k, :3, 3] = [0.15, 0.1, 0.0]
    blade = Collider.from_mesh("paddle", trimesh.creation.box(extents=(0.02, 0.1, 1.0)),
                               motion=RigidMotion.from_matrices(times, mats))
    return Scene(dim=2, dx=dx, positions=fill_box([0, 0], [0.3, 0.17], dx), domain_lo=[0, 0], domain_hi=[0.3, 0.3],
                 expected_max_speed=1.5, colliders=[blade])


@pytest.mark.parametrize("wall_sums", ["gather", "scatter"])
def test_moving_collider_with_lanes_follows_one_lane(wall_sums, cpu_blocks):
    """The collider variants of the three passes (moving walls, thin-wall side rule, coupling)
    with 8 lanes against one, over 20 sub-steps of a turning paddle (CPU, fibers)."""
    runs = []
    for lanes in (1, 8):
        sim = Simulation(turning_paddle_scene(), FluidParams(pair_lanes=lanes, wall_sums=wall_sums,
                                                             viscosity="laminar", wall_velocity="no_slip"),
                         device="cpu")
        sim.run_substeps(20, capture=False)
        runs.append((sim.positions(), sim.density()))
    (x1, r1), (x2, r2) = runs
    assert not np.array_equal(r1, r2)
    assert np.abs(x2 - x1).max() < 1e-5 * 0.3
    assert_close(r2, r1, "density")


def test_cpu_tiled_launch_without_cpu_blocks_runs_one_lane():
    """Without ``wp.config.enable_cpu_blocks`` a CPU tiled launch has one lane per particle: the
    lanes' kernels then walk every candidate themselves and still give the one-lane sums."""
    assert not wp.config.enable_cpu_blocks
    runs = []
    for lanes in (1, 8):
        sim = Simulation(walled_box_scene(), FluidParams(pair_lanes=lanes), device="cpu")
        sim.run_substeps(2, capture=False)
        runs.append(sim.density())
    assert_close(runs[1], runs[0], "density")


def test_pair_lanes_choice():
    """auto: 32 lanes on CUDA for small fixed-h summation scenes, one lane otherwise and on the CPU."""
    auto = FluidParams()
    assert pair_lanes_for(auto, True, False, 10_000) == AUTO_PAIR_LANES
    assert pair_lanes_for(auto, True, False, PAIR_LANES_BELOW) == 1
    assert pair_lanes_for(auto, True, True, 10_000) == 1
    assert pair_lanes_for(auto, False, False, 10_000) == 1
    assert pair_lanes_for(FluidParams(pair_lanes=8), False, False, 10_000) == 8
    with pytest.raises(ValueError, match="pair_lanes"):
        pair_lanes_for(FluidParams(pair_lanes=8), True, True, 10_000)


@pytest.mark.parametrize("bad", [3, 0, 128, "many", True, 2.0])
def test_pair_lanes_is_validated(bad):
    with pytest.raises(ValueError, match="pair_lanes"):
        FluidParams(pair_lanes=bad)


def test_pair_lanes_needs_the_summation_cells():
    for other in ({"density": "continuity"}, {"neighbor_search": "hashgrid"}):
        with pytest.raises(ValueError, match="pair_lanes"):
            FluidParams(pair_lanes=4, **other)
    FluidParams(pair_lanes=1, density="continuity")  # one lane is every pass' own


@pytest.mark.parametrize("option", [{"cell_subset": "plain", "far_marks": True, "adaptive": True},
                                    {"density_given": True}, {"max_registers": 85}, {"wall_part": "fluid"}])
def test_lanes_refuse_the_split_launches(option):
    """The lanes build of the density and force passes takes none of the split-launch options."""
    from skelsph_warp.kernels.density import density_pressure_cells_kernel
    from skelsph_warp.kernels.forces import fluid_acceleration_cells_kernel

    with pytest.raises(ValueError, match="lanes: only with"):
        density_pressure_cells_kernel("cubic", 2, True, "tait", True, lanes=True, **option)
    if "density_given" not in option:
        with pytest.raises(ValueError, match="lanes: only with"):
            fluid_acceleration_cells_kernel("cubic", 2, "artificial", True, lanes=True, **option)


def test_auto_lanes_read_the_capacity_at_construction(monkeypatch):
    """``pair_lanes="auto"`` decides by the capacity at construction (FluidParams.pair_lanes): a
    re-specialisation after emitters grew the arrays (set_smoothing_update) keeps that capacity."""
    import skelsph_warp.solver.simulation as simulation

    seen = []

    def recorded(params, cuda, adaptive, capacity):
        seen.append(capacity)
        return pair_lanes_for(params, cuda, adaptive, capacity)

    monkeypatch.setattr(simulation, "pair_lanes_for", recorded)
    sim = Simulation(dam_break(a=0.1, dx=0.1 / 4, dim=2), FluidParams(), device="cpu")
    built = sim.state.x.shape[0]
    sim.add_particles(np.full((2 * built, 2), 0.05) + np.arange(2 * built)[:, None] * [1e-3, 0.0])
    assert sim.state.x.shape[0] > built
    sim.set_smoothing_update(None)
    assert seen and set(seen) == {built}


def test_adapted_lengths_refused_with_lanes_leave_the_run_as_it_was():
    """An explicit L > 1 refuses a smoothing update whose lengths pass one cell; the refusal
    names pair_lanes and leaves the simulation with fixed h, stepping as before."""
    from skelsph_warp.adaptive import AdaptiveSmoothing

    runs = []
    for refuse in (False, True):
        sim = Simulation(dam_break(a=0.1, dx=0.1 / 4, dim=2), FluidParams(pair_lanes=8), device="cpu")
        if refuse:
            with pytest.raises(ValueError, match="pair_lanes"):
                sim.set_smoothing_update(AdaptiveSmoothing("all", h_max_ratio=2.0))
            assert sim.smoothing_update is None and sim.h_max == sim.h0
        sim.run_substeps(3, capture=False)
        runs.append((sim.positions(), sim.density()))
    np.testing.assert_array_equal(runs[1][0], runs[0][0])
    np.testing.assert_array_equal(runs[1][1], runs[0][1])
