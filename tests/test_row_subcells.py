# SPDX-License-Identifier: Apache-2.0
"""FluidParams.row_subcells: the fixed-h rows trimmed by half-cells along the rows' axis
(``kernels.cells.row_visit_func(dim, 2)``) find every neighbour the 3^d cells find from fewer
candidates, and a run with them agrees with one trimmed by whole cells to float rounding (the
order of the sums within a cell changes, nothing else)."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.kernels import cells as ck
from skelsph_warp.scene import Scene, dam_break
from skelsph_warp.solver import FluidParams, Simulation


def test_row_subcells_is_validated():
    for bad in (0, 3, 1.5, True, "2"):
        with pytest.raises(ValueError, match="row_subcells"):
            FluidParams(row_subcells=bad)
    assert FluidParams(row_subcells=2.0).row_subcells == 2
    assert FluidParams().row_subcells is None


def test_row_subcells_default_by_dimension():
    """None (the default): half-cell rows in 3D, whole cells in 2D (DEFAULT_ROW_SUBCELLS), the
    fluid's and the walls' tables alike."""
    from skelsph_warp.solver import DEFAULT_ROW_SUBCELLS

    assert DEFAULT_ROW_SUBCELLS == {2: 1, 3: 2}
    for dim in (2, 3):
        sim = Simulation(dam_break(a=0.1, dx=0.1 / 4, dim=dim), FluidParams(), device="cpu")
        assert sim.row_subcells == DEFAULT_ROW_SUBCELLS[dim]
        assert sim.cells.row_subcells == sim.boundaries.cells.row_subcells == sim.row_subcells
        assert sim.cells.cell_split.shape[0] == (sim.cells.cell_start.shape[0] if dim == 3 else 1)
    pinned = Simulation(dam_break(a=0.1, dx=0.1 / 4, dim=3), FluidParams(row_subcells=1), device="cpu")
    assert pinned.row_subcells == 1 and pinned.boundaries.cells.row_subcells == 1
    # the HashGrid path reads no rows: whole cells (no split table, the walls stored as before)
    grid = Simulation(dam_break(a=0.1, dx=0.1 / 4, dim=3), FluidParams(neighbor_search="hashgrid"), device="cpu")
    assert grid.row_subcells == 1 and grid.boundaries.cells.row_subcells == grid.cells.row_subcells == 1


def candidate_counts(sim, rows: bool, subcells: int) -> np.ndarray:
    out = wp.zeros(sim.n, dtype=wp.vec2i, device=sim.device)
    wp.launch(ck.candidate_count_kernel(sim.dim, rows, subcells), sim.n,
              inputs=[sim.sorted_particles.xh, sim.cells.bundle, sim.support * sim.h0], outputs=[out],
              device=sim.device)
    return out.numpy()


def assert_split_marks_the_halves(sim):
    """cells.split: [start, split) holds the cell's lower half along the rows' axis, [split, end) its upper."""
    c = sim.cells
    n, axis = sim.n, c.fast_axis
    x = sim.sorted_particles.xh.numpy()[:n, :3]
    t = x[:, axis].astype(np.float32) * np.float32(c.inv_cell)
    upper = (np.floor(2.0 * t) - 2.0 * np.floor(t)).astype(int)
    keys = c.keys.numpy()[:n] >> 1
    start, end, split = c.cell_start.numpy(), c.cell_end.numpy(), c.cell_split.numpy()
    slots = np.arange(n)
    assert np.all(start[keys] <= slots) and np.all(slots < end[keys])
    assert np.array_equal(slots >= split[keys], upper == 1)


@pytest.mark.parametrize("dim", [2, 3])
def test_half_cell_rows_find_every_neighbour(device, dim):
    sim = Simulation(dam_break(a=0.1, dx=0.1 / 8, dim=dim, jitter=0.3), FluidParams(row_subcells=2), device=device)
    sim.run_substeps(3)
    cells27 = candidate_counts(sim, False, 1)
    whole = candidate_counts(sim, True, 1)
    halves = candidate_counts(sim, True, 2)
    assert np.array_equal(halves[:, 1], cells27[:, 1]) and np.array_equal(whole[:, 1], cells27[:, 1])
    assert halves[:, 1].min() >= 1 and halves[:, 1].max() > 1
    assert halves[:, 0].sum() < 0.95 * whole[:, 0].sum()  # 7% at this size, 17% in a 2e4 dam break (3D)
    assert_split_marks_the_halves(sim)
    # a sparse cloud: half-cells and whole cells empty next to occupied ones out of reach
    rng = np.random.default_rng(5)
    dx = 0.01
    x = rng.uniform(0.0, 20 * dx, size=(300 if dim == 2 else 600, dim))
    cloud = Simulation(Scene(dim=dim, dx=dx, positions=x, velocities=np.zeros_like(x), walls="none",
                             expected_max_speed=1.0), FluidParams(row_subcells=2), device=device)
    cloud.run_substeps(1)
    assert np.array_equal(candidate_counts(cloud, True, 2)[:, 1], candidate_counts(cloud, False, 1)[:, 1])
    assert_split_marks_the_halves(cloud)


@pytest.mark.parametrize("dim", [2, 3])
def test_rebuilt_table_reads_emptied_cells_as_empty(device, dim):
    """CellList(row_subcells=2) rebuilt over a moved cloud: a cell the previous build filled and
    this one leaves empty keeps a stale split (not cleared), which the half-cell rows must read
    as an empty range; every neighbour is found once, as the 3^d cells find it."""
    from skelsph_warp.neighbors import CellList

    rng = np.random.default_rng(dim)
    h, kappa, n = 0.01, 2.0, 400
    cells = CellList(h, dim=dim, capacity=n, support=kappa, row_subcells=2, device=device)
    for shift in (0.0, 0.037, 0.081):  # each build moves the cloud, emptying cells the last one filled
        x = np.zeros((n, 3), np.float32)
        x[:, :dim] = rng.uniform(0.0, 12 * kappa * h, size=(n, dim)) + shift
        cells.build(wp.array(x, dtype=wp.vec3, device=device), n)
    start, end, split = cells.cell_start.numpy(), cells.cell_end.numpy(), cells.cell_split.numpy()
    assert np.any((start == end) & (split > 0))  # stale splits present
    order = cells.order.numpy()[:n]
    xh = wp.array(np.c_[x[order], np.full(n, h, np.float32)], dtype=wp.vec4, device=device)
    counts = {}
    for rows, subcells in ((False, 1), (True, 2)):
        out = wp.zeros(n, dtype=wp.vec2i, device=device)
        wp.launch(ck.candidate_count_kernel(dim, rows, subcells), n, inputs=[xh, cells.bundle, kappa * h],
                  outputs=[out], device=device)
        counts[subcells] = out.numpy()
    assert np.array_equal(counts[2][:, 1], counts[1][:, 1]) and counts[1][:, 1].max() > 1
    assert counts[2][:, 0].sum() < counts[1][:, 0].sum()


CASES = {
    # density, the walls' gather of their Adami sums, the SPS strain-rate and eddy passes, forces
    "dam_break_3d_sps_gather": (3, {"viscosity": "laminar_sps", "wall_sums": "gather"}),
    # continuity with a Shepard re-initialisation each sub-step, the walls' sums scattered
    "dam_break_2d_continuity": (2, {"density": "continuity", "density_reinit_every": 1}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_half_cell_rows_agree_with_whole_cells(case):
    """One sub-step from the same positions with row_subcells 1 and 2: density, pressure and
    accelerations agree to float rounding (the sums within a row in another order): rho to
    2e-7 of its largest value measured, 2e-6 allowed."""
    dim, params = CASES[case]
    out = {}
    for subcells in (1, 2):
        sim = Simulation(dam_break(a=0.1, dx=0.1 / 10, dim=dim, jitter=0.3), FluidParams(row_subcells=subcells, **params),
                         device="cpu")
        sim.run_substeps(1, capture=False)
        s = sim.state
        out[subcells] = {name: getattr(s, name).numpy()[: sim.n].astype(np.float64) for name in ("rho", "p", "a", "x")}
    rho_max = np.abs(out[1]["rho"]).max()
    bounds = {"rho": 2e-6 * rho_max,
              "p": sim.c0 ** 2 * 2e-6 * rho_max,  # the EOS' slope dp/drho = c0^2 at rho0 times rho's bound
              # the pressure force differences rho's rounding times c0^2 over ~dx: measured 1e-6 (3D
              # summation) and 3e-5 (2D continuity) of the largest acceleration
              "a": 1e-4 * np.abs(out[1]["a"]).max()}
    for name, bound in bounds.items():
        assert bound > 0.0
        assert np.abs(out[2][name] - out[1][name]).max() <= bound, name
    assert np.abs(out[2]["x"] - out[1]["x"]).max() <= 1e-6 * 0.1


def test_row_subcells_two_refuses_the_hashgrid():
    with pytest.raises(ValueError, match=r"row_subcells: 2 .*neighbor_search 'hashgrid'"):
        FluidParams(row_subcells=2, neighbor_search="hashgrid")
    assert FluidParams(row_subcells=1, neighbor_search="hashgrid").row_subcells == 1
