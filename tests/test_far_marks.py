# SPDX-License-Identifier: Apache-2.0
"""Far marks (kernels.cells.mark_far_cells) against a brute-force pair search (issue 15, lever 4).

Where few lengths grow, a particle i whose support fits one cell visits only the 3^d cells
around its own unless its cell is flagged. That is exact if every pair (i, j) within
kappa max(h_i, h_j) has j's cell inside the cells i visits: checked pair by pair here.
"""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.adaptive import AdaptiveSmoothing
from skelsph_warp.kernels.cells import CELL_FAR, CELL_PLAIN
from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation

from given_lengths import GivenLengths


@pytest.mark.parametrize("dim", [2, 3])
def test_every_pair_lies_within_the_cells_its_particle_visits(device, dim):
    a = 0.1
    sim = Simulation(dam_break(a=a, dx=a / 8, dim=dim, jitter=0.3), FluidParams(), device=device)
    x = sim.positions()
    picks = [0, len(x) // 3, len(x) // 2, len(x) - 1]
    t = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    ring = 4.4 * sim.h0 * np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1)[:, :dim]
    sim.set_smoothing_update(AdaptiveSmoothing(mode="skeletal", alpha=0.0, skeletal_particles=picks,
                                               contours=[ring + x[i] for i in picks], h_max_ratio=2.5,
                                               relaxation=1.0))
    for _ in range(3):
        sim.step()
    assert sim.far_marks and sim.cells.reach == 3
    # the marks and lengths of the last pair pass: re-run it on the current positions
    sim.pair_passes()
    c = sim.cells
    h = sim.smoothing_length().astype(np.float64)
    xs = sim.state.x.numpy()[: sim.n].astype(np.float64)
    assert h.max() > 1.5 * sim.h0  # some lengths grew past one cell
    cell = np.floor(xs / c.cell).astype(np.int64)
    dims = np.array([int(c.dims[k]) for k in range(3)])
    keys = ((cell[:, 0] % dims[0]) * dims[1] + cell[:, 1] % dims[1]) * dims[2] + cell[:, 2] % dims[2]
    far = c.cell_far.numpy()[keys] == CELL_FAR
    short = sim.support * h <= c.cell
    reach = np.where(short & ~far, 1, sim.cells.reach)
    d = np.linalg.norm(xs[:, None] - xs[None], axis=-1)
    pair = (d < sim.support * np.maximum(h[:, None], h[None])) & ~np.eye(sim.n, dtype=bool)
    gap = np.abs(cell[:, None] - cell[None]).max(axis=-1)
    i, j = np.nonzero(pair)
    assert np.all(gap[i, j] <= reach[i]), "a neighbour lies beyond the cells its particle visits"
    # and the marks stay near the long lengths: most particles take the narrow traversal
    assert far.mean() < 0.7 and (reach == 1).sum() > 0.3 * sim.n


def _mixed_lengths(n, h0, seed=3):
    """h0 on most particles; a few long (past one cell), a few between, a few short."""
    rng = np.random.default_rng(seed)
    h = np.full(n, h0)
    picks = rng.choice(n, 6, replace=False)
    h[picks[:2]] = 2.4 * h0
    h[picks[2:4]] = 1.3 * h0
    h[picks[4:]] = 0.6 * h0
    return h


@pytest.mark.parametrize("dim,split,wall_sums", [(2, False, "auto"), (3, False, "auto"), (2, True, "auto"),
                                                 (3, True, "auto"), (2, False, "gather"), (3, True, "gather")])
def test_plain_cells_read_the_fixed_rows_with_the_wide_sums(device, dim, split, wall_sums, monkeypatch):
    """With far marks, a particle whose 3^d block holds only lengths h0 (``CELL_PLAIN``) reads the
    fixed-h rows; every other one the per-cell or wide rows. The sums must be those of the wide
    traversal for every particle (no far marks), bit for bit on the CPU (same candidates that pass
    the pair rule, in the same row order): a long length missing from its 3^d block's marks loses
    the pairs beyond kappa h0 (about a tenth of a neighbour's share of rho). ``split``
    (``Simulation.split_plain_cells``, the default): the plain particles in a launch of the
    fixed-h kernels, the rest in one of the adapted kernels; on the CPU the walls' scattered sums
    then add in another order (the plain particles' shares first), so float32 rounding apart.
    ``wall_sums`` "gather" (CUDA's "auto"): the walls gather their Adami sums, a wall particle in a
    plain cell on the fixed-h rows; its cell may hold no fluid, so every cell must carry its mark."""
    monkeypatch.setattr(Simulation, "split_plain_cells", split)
    scene = dam_break(a=0.1, dx=0.1 / (24 if dim == 2 else 14), dim=dim, jitter=0.3)
    n = len(scene.positions)
    out = {}
    for few in (True, False):
        sim = Simulation(scene, FluidParams(wall_sums=wall_sums), device=device)
        h = _mixed_lengths(n, sim.h0)
        sim.set_smoothing_update(GivenLengths(h, few))
        assert sim.far_marks == few and sim.cells.reach == 3
        for _ in range(2):
            sim.step()
        out[few] = (sim.density(), sim.state.a.numpy()[: sim.n].copy(), sim.positions())
        if few:
            c = sim.cells
            xs = sim.state.x.numpy()[: sim.n].astype(np.float64)
            cell = np.floor(xs / c.cell).astype(np.int64)
            dims = np.array([int(c.dims[k]) for k in range(3)])
            keys = ((cell[:, 0] % dims[0]) * dims[1] + cell[:, 1] % dims[1]) * dims[2] + cell[:, 2] % dims[2]
            marks = c.cell_far.numpy()[keys]
            plain = marks == CELL_PLAIN
            assert 0.2 * n < plain.sum() < n  # both traversals run
            hs = sim.smoothing_length()
            other = hs != np.float32(sim.h0)
            gap = np.abs(cell[plain][:, None] - cell[other][None]).max(axis=-1)
            # a plain particle's 3^d block holds no length other than h0
            assert other.sum() == 6 and gap.min() > 1
    (rho, a, x), (rho_ref, a_ref, x_ref) = out[True], out[False]
    if device == "cpu" and not split:
        np.testing.assert_array_equal(rho, rho_ref)
        np.testing.assert_array_equal(a, a_ref)
        np.testing.assert_array_equal(x, x_ref)
    else:  # (fast math: each traversal's code is compiled on its own; the split's wall sums)
        np.testing.assert_allclose(rho, rho_ref, rtol=1e-5)
        np.testing.assert_allclose(a, a_ref, atol=1e-4 * np.abs(a_ref).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_marked_launches_run_over_the_marked_cells_slots(device, dim):
    """With the split (``Simulation.split_plain_cells``) the "marked" launches run over
    ``CellList.marked``: after each cell build it holds every sorted slot whose cell the far marks leave
    marked (not ``CELL_PLAIN``), each once, and no other (on the CPU in slot order)."""
    scene = dam_break(a=0.1, dx=0.1 / (24 if dim == 2 else 14), dim=dim, jitter=0.3)
    sim = Simulation(scene, FluidParams(), device=device)
    sim.set_smoothing_update(GivenLengths(_mixed_lengths(len(scene.positions), sim.h0), True))
    assert sim.far_marks and Simulation.split_plain_cells
    sim.step()
    sim.pair_passes()  # the build, the marks and the list of the current positions
    c = sim.cells
    n = sim.n
    keys = c.keys.numpy()[:n] >> c.key_shift
    want = np.flatnonzero(c.cell_far.numpy()[keys] != CELL_PLAIN)
    count = int(c.marked_count.numpy()[0])
    got = c.marked.numpy()[:count]
    assert 0 < count < n
    if wp.get_device(device).is_cpu:
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_array_equal(np.sort(got), want)


def test_plain_particles_take_the_updates_density_at_h0(device, monkeypatch):
    """AKDE mode ``sparse`` leaves the density at h0 (its pilot, walls included: ``gives_h0_density``);
    with split launches the plain particles take it instead of summing it again. Every length they
    meet is h0, so it is the density the fixed-h kernel sums: the same to float32 summation order
    (the pilot adds a wrapped row's two ranges first). A stale or wrong density (last step's, or the
    pilot without walls) is off by far more than this; pair passes run out of turn
    (``pair_passes()``) have no fresh one and sum it."""
    scene = dam_break(a=0.1, dx=0.1 / 14, dim=3, jitter=0.3)
    out = {}
    for split in (True, False):
        monkeypatch.setattr(Simulation, "split_plain_cells", split)
        sim = Simulation(scene, FluidParams(), device=device)
        up = AdaptiveSmoothing("sparse", k=1.2, sparse_neighbors=20, sparse_density_fraction=0.8, h_max_ratio=2.0)
        sim.set_smoothing_update(up)
        assert sim.far_marks and up.gives_h0_density
        for _ in range(3):
            sim.step()
        assert 0 < up.report().adapted < 0.5 * sim.n
        assert sim.h0_density_now == split
        stepped = (sim.density(), sim.state.a.numpy()[: sim.n].copy(), sim.smoothing_length())
        # pass run out of turn (the positions moved since the update): the plain particles sum again
        sim.wall_sum.zero_()
        sim.pair_passes()
        assert not sim.h0_density_now
        out[split] = stepped + (sim.density(),)
    (rho, a, h, rho_out), (rho_ref, a_ref, h_ref, rho_out_ref) = out[True], out[False]
    np.testing.assert_allclose(rho, rho_ref, rtol=2e-6)
    np.testing.assert_allclose(a, a_ref, atol=2e-5 * np.abs(a_ref).max())
    np.testing.assert_allclose(h, h_ref, rtol=2e-6)
    np.testing.assert_allclose(rho_out, rho_out_ref, rtol=2e-6)


def test_split_plain_launch_trims_by_half_cells_with_the_whole_cell_sums(device, monkeypatch):
    """3D with row sub-cells (the default there, ``Simulation.row_subcells`` 2): the split launch's
    fixed-h kernels for the plain particles trim their rows by half-cells of the half-sorted tables.
    On the same sorted particles they must give, bit for bit, what the fixed-h rows of whole cells
    give (the trimming drops only candidates outside the radius; the slot order stays), density,
    pressure terms, the scattered wall sums and the accelerations alike, and leave every other
    particle to the adapted launch."""
    from skelsph_warp.kernels import density as dk, forces as fk

    monkeypatch.setattr(Simulation, "split_plain_cells", True)
    scene = dam_break(a=0.1, dx=0.1 / 14, dim=3, jitter=0.3)
    params = FluidParams(wall_sums="scatter")
    sim = Simulation(scene, params, device=device)
    assert sim.row_subcells == 2
    sim.set_smoothing_update(GivenLengths(_mixed_lengths(len(scene.positions), sim.h0), True))
    for _ in range(2):
        sim.step()
    plain_kernel, marked_kernel = sim.pass_kernels["density_pressure"]
    plain_accel, _ = sim.pass_kernels["acceleration"]
    n, nb = sim.n, sim.wall_x.shape[0]
    cells, walls, fluid, sorted_ = sim.cells.bundle, sim.boundaries.bundle, sim.fluid_constants, sim.sorted_particles
    fast = bool(params.fast_math) and sim.device.is_cuda  # (the solver's choice)
    common = (sim.kernel, 3, True, params.eos, params.clamp_negative_pressure, False, True)

    def density(kernel):
        out = [wp.clone(sim.sorted_velocity_density), wp.zeros(n, dtype=wp.vec2), wp.zeros(n, dtype=float),
               wp.zeros(n, dtype=float), wp.zeros(nb, dtype=wp.vec2)]
        wp.launch(kernel, n, inputs=[sorted_, cells, walls, fluid], outputs=out)
        return [a.numpy() for a in out]

    def acceleration(kernel):
        out = [wp.zeros(n, dtype=wp.vec3), wp.zeros(3, dtype=float)]
        wp.launch(kernel, n, inputs=[sorted_, sim.sorted_velocity_density, sim.sorted_pressure_mass, cells, walls,
                                     sim.wall_pr, fluid], outputs=out)
        return [a.numpy() for a in out]

    runs = {}
    for subcells in (1, 2):
        runs[subcells] = (
            density(dk.density_pressure_cells_kernel(*common, True, fast, cell_subset="plain",
                                                     row_subcells=subcells)),
            acceleration(fk.fluid_acceleration_cells_kernel(sim.kernel, 3, params.viscosity, True, params.eos,
                                                            params.clamp_negative_pressure, False, True, False,
                                                            sim.pressure_scale, fast, cell_subset="plain",
                                                            row_subcells=subcells)))
    solver = (density(plain_kernel), acceleration(plain_accel))
    (d1, a1), (d2, a2) = runs[1], runs[2]
    for got in (d2, solver[0]):
        for x, y in zip(got[:4], d1[:4]):
            np.testing.assert_array_equal(x, y)
        if sim.device.is_cuda:  # (the scatter's atomics add in the order the threads come)
            np.testing.assert_allclose(got[4], d1[4], rtol=1e-6, atol=1e-6 * np.abs(d1[4]).max())
        else:
            np.testing.assert_array_equal(got[4], d1[4])
    for got in (a2, solver[1]):
        for x, y in zip(got, a1):
            np.testing.assert_array_equal(x, y)
    # the plain launch wrote the plain particles only, with full sums and pair forces
    order = sim.cells.order.numpy()[:n]
    written = d1[2][order] > 0.0
    assert 0.2 * n < written.sum() < n
    assert 0.9 < d1[2][order][written].max() / params.rest_density < 1.5
    assert (d1[4][:, 1] > 0).sum() > 20  # the plain particles' share of the wall sums
    g = np.asarray(params.gravity, np.float64)
    assert np.abs(a1[0][order][written] - g).max() > np.linalg.norm(g)
    assert not np.any(a1[0][order][~written])


@pytest.mark.parametrize("option, key", [({"cell_subset": "plain"}, "cell_subset"),
                                         ({"cell_subset": "marked", "far_marks": True, "max_registers": -1},
                                          "max_registers"),
                                         ({"wall_part": "both"}, "wall_part")])
def test_split_launch_options_are_checked(option, key):
    """The density and force factories name a bad split-launch option (before building a kernel)."""
    from skelsph_warp.kernels.density import density_pressure_cells_kernel
    from skelsph_warp.kernels.forces import fluid_acceleration_cells_kernel

    with pytest.raises(ValueError, match=key):
        density_pressure_cells_kernel("cubic", 2, True, "tait", True, adaptive=True, **option)
    with pytest.raises(ValueError, match=key):
        fluid_acceleration_cells_kernel("cubic", 2, "artificial", True, adaptive=True, **option)


def test_plain_particles_by_a_thin_wall_sum_their_own_density(device, monkeypatch):
    """A thin-walled collider (``thin_walls``: a particle sees only the wall particles on its side)
    through the column: the update's density at h0 counts every wall particle in reach, both sides
    of the plate, so the plain particles sum their own; rho with split launches follows one launch
    of the adapted kernels to float32 summation order."""
    import trimesh

    from skelsph_warp.boundary import Collider

    plate = trimesh.creation.box(extents=(0.004, 0.12, 0.04))
    plate.apply_translation((0.05, 0.08, 0.025))
    out = {}
    for split in (True, False):
        monkeypatch.setattr(Simulation, "split_plain_cells", split)
        scene = dam_break(a=0.1, dx=0.1 / 14, dim=3, jitter=0.3)
        scene.colliders = [Collider.from_mesh("plate", plate)]
        sim = Simulation(scene, FluidParams(), device=device)
        up = AdaptiveSmoothing("sparse", k=1.2, sparse_neighbors=20, sparse_density_fraction=0.8, h_max_ratio=2.0)
        sim.set_smoothing_update(up)
        assert sim.far_marks and up.gives_h0_density and sim.params.thin_walls
        sim.run_substeps(2, capture=False)
        assert 0 < up.report().adapted < 0.5 * sim.n
        out[split] = sim.density()
    np.testing.assert_allclose(out[True], out[False], rtol=2e-6)


def test_akde_with_far_marks_moves_as_without(device):
    """AdaptiveSmoothing(mode="all", far_marks=True): every length adapts, most stay within a cell,
    and the marks keep each particle on the rows its own length reaches; the run is the wide
    traversal's (bit for bit on the CPU, to float rounding on CUDA), and far_marks is validated."""
    runs = {}
    for marks in (None, True):
        sim = Simulation(dam_break(a=1.0, dx=1.0 / 16, dim=3), FluidParams(), device=device)
        sim.set_smoothing_update(AdaptiveSmoothing(mode="all", h_min_ratio=0.5, h_max_ratio=2.0, far_marks=marks))
        sim.run_substeps(20)
        runs[marks] = (sim.far_marks, sim.positions(), sim.smoothing_length())
    assert runs[None][0] is False and runs[True][0] is True
    h = runs[True][2]
    assert h.min() < sim.h0 < h.max() and np.any(2.0 * h > sim.cells.cell)  # some lengths pass one cell
    tol = 0.0 if device == "cpu" else 1e-5
    np.testing.assert_allclose(runs[True][1], runs[None][1], atol=tol, rtol=0)
    with pytest.raises(ValueError, match="far_marks"):
        AdaptiveSmoothing(mode="all", far_marks="yes")
