# SPDX-License-Identifier: Apache-2.0
"""The adapted-h row traversal (kernels.cells.adapted_row_visit_func) against the HashGrid gather.

With lengths between 0.5 and 2.5 h0 the cell passes read (2 reach + 1)^(d-1) rows of 2 reach + 1
cells, each trimmed to the cells in reach of kappa max(h_i, largest h in the cell) (and, before any
read, to kappa max(h_i, largest h present)); the HashGrid
passes query kappa h_max around every particle. Same pairs, so one sub-step's density and
accelerations agree to float32 summation order; a row trimmed too far (a neighbour lost) or a
wrapped row read wrong (the dam break's walls lie at negative coordinates, where the hashed
table wraps) shows as an error of one neighbour's share, ~1e-2 of rho.
"""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation

from given_lengths import GivenLengths


@pytest.mark.parametrize("dim,few,top", [(2, False, 2.5), (3, False, 2.5), (3, True, 2.5), (3, False, 1.3)])
def test_adapted_rows_match_hashgrid(device, dim, few, top):
    """``top``: the largest length present, in h0 (below the bound 2.5 h0 the rows are trimmed by it)."""
    scene = dam_break(a=0.1, dx=0.1 / 8, dim=dim, jitter=0.3)
    n = len(scene.positions)
    rng = np.random.default_rng(7)
    out = {}
    for search in ("cells", "hashgrid"):
        sim = Simulation(scene, FluidParams(neighbor_search=search), device=device)
        h0 = sim.h0
        if few:  # a few long lengths among h0: far marks, most particles on the 3^d rows
            h = np.full(n, h0)
            h[rng.choice(n, 6, replace=False)] = 2.4 * h0
            rng = np.random.default_rng(7)
        else:
            h = h0 * np.random.default_rng(7).uniform(0.5, top, n)
        sim.set_smoothing_update(GivenLengths(h, few))
        assert search == "hashgrid" or (sim.cells.reach == 3 and sim.far_marks == few)
        sim.step()
        if search == "cells":
            assert sim.cells.h_top.numpy()[0] == np.float32(h.max())  # what the rows trim by
        out[search] = (sim.density(), sim.state.a.numpy()[: sim.n].copy())
    (rho, a), (rho_ref, a_ref) = out["cells"], out["hashgrid"]
    np.testing.assert_allclose(rho, rho_ref, rtol=2e-5)
    np.testing.assert_allclose(a, a_ref, atol=2e-4 * np.abs(a_ref).max())


@pytest.mark.parametrize("dim,adapted", [(2, True), (3, False), (3, True)])
def test_no_slip_wall_velocity_rows_match_brute_force(dim, adapted):
    """The no-slip walls' mirrored velocity u_b = -sum_f u_f W(r_bf, h_f) / sum_f W(r_bf, h_f)
    (kernels.boundary.wall_velocity_kernel, rows trimmed by each cell's largest h) against every
    (wall, fluid) pair in float64."""
    from skelsph_warp.kernels import smoothing as sm

    scene = dam_break(a=0.1, dx=0.1 / 8, dim=dim, jitter=0.3)
    n = len(scene.positions)
    sim = Simulation(scene, FluidParams(wall_velocity="no_slip", viscosity="laminar", kinematic_viscosity=1e-3),
                     device="cpu")
    if adapted:
        sim.set_smoothing_update(GivenLengths(sim.h0 * np.random.default_rng(3).uniform(0.5, 2.5, n), False))
    sim.state.v.assign(np.random.default_rng(5).normal(size=(sim.state.v.shape[0], 3)).astype(np.float32)
                       * ([1, 1, 1] if dim == 3 else [1, 1, 0]))
    sim.step()  # x, h and v of the pass: read them before the integration moved x and v
    # re-run the pair passes (the gather, then the walls' velocities) on the state the step ended with
    sim.pair_passes()
    got = sim.wall_v.numpy()[: sim.wall_x.shape[0]].astype(np.float64)
    xf = sim.state.x.numpy()[:n].astype(np.float64)
    hf = sim.state.h.numpy()[:n].astype(np.float64)
    vf = sim.state.v.numpy()[:n].astype(np.float64)
    xb = sim.wall_x.numpy().astype(np.float64)
    r = xb[:, None] - xf[None]
    nb = len(xb)
    probe = sm.kernel_probe(sim.kernel, dim)
    rv = wp.array(r.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device="cpu")
    hh = wp.array(np.broadcast_to(hf[None], (nb, n)).reshape(-1).astype(np.float32), dtype=float, device="cpu")
    w_out = wp.zeros(nb * n, dtype=float, device="cpu")
    g_out = wp.zeros(nb * n, dtype=wp.vec3, device="cpu")
    wp.launch(probe, nb * n, (rv, hh, w_out, g_out), device="cpu")
    w = w_out.numpy().reshape(nb, n).astype(np.float64)
    den = w.sum(1)
    ref = np.where(den[:, None] > 0, -(w @ vf) / np.where(den > 0, den, 1.0)[:, None], 0.0)
    assert (den > 0).sum() > 50  # walls the fluid reaches
    np.testing.assert_allclose(got, ref, atol=1e-5 * np.abs(ref).max())


@pytest.mark.parametrize("dim,mode", [(2, "sparse"), (3, "all"), (3, "sparse"), (2, "skeletal"), (3, "skeletal")])
def test_pilot_on_the_solver_cells_matches_its_own_grid(dim, mode):
    """The smoothing update through the solver's cell sort (``sorted_view``): AKDE's pilot on the
    fixed-h rows at h0 (log rho~ and the neighbour counts in the same pass), the skeletal mode's
    marked pilot and eq. (4.5) neighbourhoods on own-radius rows, against the HashGrid path of a
    solver without cells: the same lengths to float32 summation order, the same selections."""
    from skelsph_warp.adaptive import AdaptiveSmoothing

    scene = dam_break(a=0.1, dx=0.1 / 8, dim=dim, jitter=0.3)
    out = {}
    for search in ("cells", "hashgrid"):
        sim = Simulation(scene, FluidParams(neighbor_search=search), device="cpu")
        if mode == "skeletal":  # four nodes with round contours of 2.2 h0: their lengths grow past a cell
            x = sim.positions()
            picks = [0, len(x) // 3, len(x) // 2, len(x) - 1]
            t = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
            ring = 2.2 * sim.h0 * np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1)[:, :dim]
            up = AdaptiveSmoothing("skeletal", skeletal_particles=picks, contours=[ring + x[i] for i in picks],
                                   h_max_ratio=2.5)
        else:
            opts = dict(sparse_neighbors=20 if dim == 3 else 9, sparse_density_fraction=0.8) if mode == "sparse" else {}
            up = AdaptiveSmoothing(mode, k=1.2, **opts)
        sim.set_smoothing_update(up)
        sorted_before, update = [], up.update  # the solver sorts before the update on cells, and hands it the sort
        up.update = lambda view: (sorted_before.append(view.sorted_view is not None), update(view))[1]
        for _ in range(3 if mode == "skeletal" else 1):
            sim.step()
        assert sorted_before and set(sorted_before) == {search == "cells"}
        rep = up.report()
        out[search] = (sim.smoothing_length(), rep.adapted, rep.clamped_at_max, sim.density())
    (h, adapted, clamped, rho), (h_ref, adapted_ref, clamped_ref, rho_ref) = out["cells"], out["hashgrid"]
    assert adapted == adapted_ref and clamped == clamped_ref
    assert 0 < adapted < len(h) or mode == "all"
    assert h.max() > 1.1 * h.min()  # lengths did adapt (skeletal: past one cell, kappa h > kappa h0)
    np.testing.assert_allclose(h, h_ref, rtol=1e-5)
    np.testing.assert_allclose(rho, rho_ref, rtol=3e-5)


@pytest.mark.parametrize("n", [1, 255, 257, 70_001])
def test_length_pass_gives_the_extremes(n):
    """The solver's length pass (chunk extremes, then one thread) against numpy: the smallest h
    into limits[H_MIN], the largest into h_top, exactly, whatever the chunking's remainder."""
    from skelsph_warp.kernels import integrate as ik

    h_np = np.random.default_rng(n).uniform(0.01, 0.05, n + 3).astype(np.float32)
    h_np[n:] = [1e-6, 1.0, 0.0]  # spare capacity beyond n must not count
    h = wp.array(h_np, dtype=float, device="cpu")
    chunk = ik.length_chunk(n)
    chunks = (n + chunk - 1) // chunk
    partial = wp.zeros(chunks, dtype=wp.vec2, device="cpu")
    limits = wp.zeros(3, dtype=float, device="cpu")
    top = wp.zeros(1, dtype=float, device="cpu")
    wp.launch(ik.length_extremes_chunks, chunks, (h, n, chunk, partial), device="cpu")
    wp.launch(ik.length_extremes_reduce, 1, (partial, chunks, limits, top), device="cpu")
    assert limits.numpy()[ik.H_MIN] == h_np[:n].min() and top.numpy()[0] == h_np[:n].max()


@pytest.mark.parametrize("mode", ["all", "sparse"])
def test_wall_rows_apart_match_the_one_traversal(device, mode, monkeypatch):
    """``Simulation.adapted_walls_apart``: the adapted density and force kernels sum the fluid rows in
    one launch and add the wall rows for the particles near a wall in a second; the same terms, so
    the same density and accelerations to float32 summation order (a near-wall particle whose wall
    share were dropped, or counted twice, is off by ~1e-2 of rho)."""
    from skelsph_warp.adaptive import AdaptiveSmoothing

    scene = dam_break(a=0.1, dx=0.1 / 10, dim=3, jitter=0.3)
    out = {}
    for apart in (False, True):
        monkeypatch.setattr(Simulation, "adapted_walls_apart", apart)
        sim = Simulation(scene, FluidParams(), device=device)
        opts = dict(sparse_neighbors=20, sparse_density_fraction=0.8) if mode == "sparse" else {}
        sim.set_smoothing_update(AdaptiveSmoothing(mode, k=1.2, h_max_ratio=2.0, **opts))
        kernels = sim.pass_kernels["density_pressure"]
        assert len(kernels if isinstance(kernels, tuple) else (kernels,)) == (1 if mode == "all" else 2) + apart
        for _ in range(2):
            sim.step()
        out[apart] = (sim.density(), sim.state.a.numpy()[: sim.n].copy())
    (rho, a), (rho_ref, a_ref) = out[True], out[False]
    np.testing.assert_allclose(rho, rho_ref, rtol=1e-5)
    np.testing.assert_allclose(a, a_ref, atol=1e-4 * np.abs(a_ref).max())
