# SPDX-License-Identifier: Apache-2.0
"""The two lever-4 changes of issue 15, each against what it replaced, in one process.

- ``marks``: mode ``skeletal`` and ``sparse`` pair passes (3D dam break, N particles, the rows of
  benchmarks/adaptive_overhead.py) with the far marks of ``kernels.cells.mark_far_cells`` (the 3^d
  cells around a long particle's own are not flagged: their own traversal finds it) against the
  previous rule (every non-empty cell within kappa h_j of a long particle j), which this script
  keeps as ``mark_far_cells_ball``. Reports the share of particles that take the wide traversal
  under each rule and the time of the pair passes (mark + density + forces).
- ``pilot``: mode ``sparse``'s pilot: one gather of density and neighbour count
  (``kernels.adaptive.pilot_density_count_kernel``) against the density gather plus
  ``kernels.neighbors.count_neighbors``; and that HashGrid pilot with its grid's build (what
  the updater paid per step before e7744d2) against the pilot on the solver's cell sort
  (``kernels.adaptive.pilot_density_cells_kernel``, log rho~ included), what it pays now.

Times are the fastest of ``--repeat`` interleaved rounds (on a shared CPU the minimum is the least
disturbed sample).

    python benchmarks/adaptive_passes.py --device cpu --n 1.6e4 --out benchmarks/results/cpu
    python benchmarks/adaptive_passes.py --device cuda:0 --n 1e6 --out benchmarks/results/h100
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import time

import numpy as np
import warp as wp

from skelsph_warp.kernels import cells as cells_mod  # the module the solver calls mark_far_cells from
from skelsph_warp.kernels import adaptive as ak
from skelsph_warp.kernels import density as dk
from skelsph_warp.kernels import neighbors as nk
from skelsph_warp.kernels.bundles import CellGrid, make_grid_particles, make_walls
from skelsph_warp.kernels.cells import cell_distance_sq, cell_key, cell_of
from skelsph_warp.neighbors import NeighborGrid

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import adaptive_overhead  # noqa: E402  (its scene and updaters)


@wp.kernel
def mark_far_cells_ball(xh: wp.array(dtype=wp.vec4), cells: CellGrid, support: float, reach_z: int, h0: float,
                        every_cell: int, cell_far: wp.array(dtype=wp.int32)):
    """The rule before issue 15's lever 4 (commit 2b668be): every non-empty cell within kappa h_j
    of a long particle j far, the 3^d cells around j's own included (same arguments as
    ``kernels.cells.mark_far_cells``, whose near-length marks it keeps)."""
    q = xh[wp.tid()]
    h_j = q[3]
    if h_j == h0:
        return
    radius = support * h_j
    cell = cells.width
    x = wp.vec3(q[0], q[1], q[2])
    c = cell_of(x, 1.0 / cell)
    reach = cells.reach
    if radius <= cell:
        reach = 1
    near_z = wp.min(reach_z, 1)
    for dz in range(-reach_z, reach_z + 1):
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                cc = c + wp.vec3i(dx, dy, dz)
                key = cell_key(cc, cells.dims)
                if every_cell != 0 or cells.end[key] > cells.start[key]:
                    if wp.max(wp.abs(dx), wp.abs(dy)) <= 1 and wp.abs(dz) <= near_z:
                        wp.atomic_max(cell_far, key, cells_mod.CELL_NEAR_LENGTH)
                    if radius > cell and cell_distance_sq(x, cc, cell) < radius * radius:
                        wp.atomic_max(cell_far, key, cells_mod.CELL_FAR)


def _timed(fn, device) -> float:
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    return time.perf_counter() - t0


def _wide_share(sim) -> float:
    """Share of particles whose traversal is the wide one under the current marks."""
    c = sim.cells
    xs = sim.state.x.numpy()[: sim.n].astype(np.float64)
    h = sim.state.h.numpy()[: sim.n]
    cell = np.floor(xs / c.cell).astype(np.int64)
    dims = np.array([int(c.dims[k]) for k in range(3)])
    keys = ((cell[:, 0] % dims[0]) * dims[1] + cell[:, 1] % dims[1]) * dims[2] + cell[:, 2] % dims[2]
    far = c.cell_far.numpy()[keys] == cells_mod.CELL_FAR
    return float(np.mean(far | (sim.support * h > c.cell)))


def _pair_passes(sim):
    with wp.ScopedDevice(sim.device):
        if sim.has_walls:
            sim.wall_sum.zero_()
        sim.pair_passes()


def marks_part(mode: str, args, device) -> dict:
    sim, _ = adaptive_overhead.build(mode, args.n, device)
    fixed, _ = adaptive_overhead.build("fixed", args.n, device)  # the reference: fixed-h pair passes
    new_rule = cells_mod.mark_far_cells
    rules = {"ball (before)": mark_far_cells_ball, "shell (now)": new_rule}
    times = {k: math.inf for k in (*rules, "fixed h")}
    share = {}
    try:
        for _ in range(args.repeat):
            for name, kernel in rules.items():
                cells_mod.mark_far_cells = kernel
                times[name] = min(times[name], _timed(lambda: _pair_passes(sim), device))
                share[name] = _wide_share(sim)
            times["fixed h"] = min(times["fixed h"], _timed(lambda: _pair_passes(fixed), device))
    finally:
        cells_mod.mark_far_cells = new_rule
    return {"part": "marks", "mode": mode, "n": sim.n, "far_marks": bool(sim.far_marks),
            "wide_traversal_share": share, "ms_pair_passes": {k: 1e3 * v for k, v in times.items()},
            "speedup": times["ball (before)"] / times["shell (now)"],
            "ratio_to_fixed": {k: times[k] / times["fixed h"] for k in rules}}


def pilot_part(args, device) -> dict:
    sim, upd = adaptive_overhead.build("sparse", args.n, device)
    n = sim.n
    with wp.ScopedDevice(device):
        # the HashGrid pilot's own grid (the updater gathers on the solver's cells since e7744d2)
        grid = NeighborGrid(sim.h0, dim=3, support=sim.support, device=device)
        grid.build(sim.state.x[:n])
        h = wp.full(n, sim.h0, dtype=float)
        w = sim.walls
        particles = make_grid_particles(grid.id, sim.state.x, h, sim.state.mass, grid.query_radius)
        walls = make_walls(w.x, w.psi, w.grid_id)
        rho_a, rho_b = wp.zeros(n, dtype=float), wp.zeros(n, dtype=float)
        cnt_a, cnt_b = wp.zeros(n, dtype=wp.int32), wp.zeros(n, dtype=wp.int32)
        two = dk.summation_density_kernel(sim.kernel, 3, True)
        fused = ak.pilot_density_count_kernel(sim.kernel, 3, True)

        def separate():
            wp.launch(two, n, inputs=[particles, walls], outputs=[rho_a])
            wp.launch(nk.count_neighbors, n, (grid.id, sim.state.x, h, sim.support, grid.query_radius, cnt_a))

        def one():
            wp.launch(fused, n, inputs=[particles, walls, sim.support], outputs=[rho_b, cnt_b])

        def built_one():  # what the updater paid per step before e7744d2: its grid's build + the fused gather
            grid.build(sim.state.x[:n])
            one()

        # the pilot on the solver's cell sort (what the updater does now), log rho~ included; the
        # sort itself is the solver's, paid by the pair passes anyway
        view = sim.sort_cells()
        rho_c, cnt_c = wp.zeros(n, dtype=float), wp.zeros(n, dtype=wp.int32)
        log_c = wp.zeros(n, dtype=wp.float64)
        cells_kernel = ak.pilot_density_cells_kernel(sim.kernel, 3, True, True, True, False, view.fast_math)

        def on_cells():
            wp.launch(cells_kernel, n, inputs=[view.particles, view.cells, view.walls, sim.h0, sim.support, cnt_c, cnt_c],
                      outputs=[rho_c, cnt_c, log_c])  # (the needed list: mode skeletal's only)

        t_sep = t_one = t_built = t_cells = math.inf
        for _ in range(args.repeat):
            t_sep = min(t_sep, _timed(separate, device))
            t_one = min(t_one, _timed(one, device))
            t_built = min(t_built, _timed(built_one, device))
            t_cells = min(t_cells, _timed(on_cells, device))
    same = bool(np.array_equal(rho_a.numpy(), rho_b.numpy()) and np.array_equal(cnt_a.numpy(), cnt_b.numpy()))
    rb, rc = rho_b.numpy().astype(np.float64), rho_c.numpy().astype(np.float64)
    return {"part": "pilot", "mode": "sparse", "n": n, "identical": same, "ms_two_gathers": 1e3 * t_sep,
            "ms_one_gather": 1e3 * t_one, "speedup": t_sep / t_one,
            "ms_grid_build_and_gather": 1e3 * t_built, "ms_on_solver_cells": 1e3 * t_cells,
            "speedup_cells": t_built / t_cells,
            "cells_counts_identical": bool(np.array_equal(cnt_b.numpy(), cnt_c.numpy())),
            "cells_rho_max_rel_diff": float(np.max(np.abs(rc - rb) / rb))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None)
    parser.add_argument("--n", type=float, default=1.6e4)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--out", default=None, help="folder for adaptive_passes_<device>.json")
    args = parser.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    device = wp.get_device(args.device)
    rows = [marks_part("skeletal", args, device), marks_part("sparse", args, device), pilot_part(args, device)]
    meta = {"device": device.name if device.is_cuda else "cpu", "date": datetime.date.today().isoformat(),
            "warp": wp.__version__, "commit": os.environ.get("SKELSPH_COMMIT", ""), "args": vars(args)}
    print(json.dumps(rows, indent=1))
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, f"adaptive_passes_{str(device).replace(':', '')}.json"), "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)
    return rows


if __name__ == "__main__":
    main()
