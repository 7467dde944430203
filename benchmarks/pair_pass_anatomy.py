# SPDX-License-Identifier: Apache-2.0
"""Where the fixed-h density pass' time goes: the production pass against stripped-down copies.

On the 3D dam break of ``throughput.py`` (one sub-step run first, so the cell sort is the
solver's own), each row times one kernel over the same sorted particles; each row adds one thing
the production pass does (``kernels/reference.py``):

  bare_hashgrid      wp.HashGrid query, 27 cells, uniform mass (throughput.py's reference row)
  cells27            the solver's cell sort, 27 cells one by one, uniform mass
  rows               the 9 merged rows of the production traversal
  rows_masses        + per-particle mass and h from xh
  production_nowall  density_pressure_cells without walls (pressure, sorted and scattered writes)
  production         the solver's pass with walls (near flags, the wall particles' density terms),
                     the walls' Adami sums left to the gather below (FluidParams.wall_sums "gather")
  production_b128    the same at 128 threads per block (Warp's default is 256)
  production_ieee    the same built with IEEE division, square root and pow (FluidParams.fast_math
                     False; on the CPU the same kernel as production: the option is CUDA's)
  wall_sums          the walls' gather of their Adami sums that follows it (no atomics), over the
                     wall particles with fluid within reach (``kernels/wall_activity.py``)
  wall_sums_all      the same gather over every wall particle (before the active list)
  wall_activity      finding that list (three launches: stamp, fluid marks, compaction)
  production_scatter the pass that scatters those sums by atomics instead ("scatter", the CPU's choice)
  forces             the solver's force pass, for scale
  forces_ieee        the same built with IEEE arithmetic (as production_ieee)
  forces_nowall      the same pass built without walls (its fluid-fluid part)
  production_lanesL  the production pass with L lanes per particle (FluidParams.pair_lanes; one
                     block of L threads per particle, wp.launch_tiled), for each L of --lanes
  wall_sums_lanesL   the walls' gather with L lanes per wall particle
  forces_lanesL      the force pass with L lanes per particle

The solver here runs one lane (``pair_lanes=1``), so the rows above the lanes rows are the one-lane
passes at every N; the lanes rows time the same sorted particles in the same process.

With ``--row-subcells 2`` (``FluidParams.row_subcells``: the solver's tables sorted by half-cells,
its passes trimming rows by them) two rows more time the passes trimming by whole cells on the same
sorted data, and ``candidates_per_neighbor`` gives both traversals' count:

  production_nowall_whole  production_nowall with rows trimmed by whole cells (row_subcells 1)
  forces_nowall_whole      forces_nowall likewise

Reads the solver's sorted arrays (private fields: a diagnostic, like adaptive_passes.py).

    python benchmarks/pair_pass_anatomy.py --device cuda:0 --n 1e6 --out DIR
    python benchmarks/pair_pass_anatomy.py --device cuda:0 --n 1e4 --lanes 8 32 --out DIR
    python benchmarks/pair_pass_anatomy.py --device cuda:0 --n 1e6 --row-subcells 2 --out DIR2
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import warp as wp

from skelsph_warp.kernels import boundary as bk
from skelsph_warp.kernels import cells as ck
from skelsph_warp.kernels import density as dk
from skelsph_warp.kernels import forces as fk
from skelsph_warp.kernels import reference
from skelsph_warp.kernels import wall_activity
from skelsph_warp.neighbors import NeighborGrid
from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation
from skelsph_warp.solver.passes import launch_pair_pass


def time_launch(fn, device, repeat: int) -> float:
    fn()
    wp.synchronize_device(device)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best * 1e3


def candidates_per_neighbor(sim) -> dict:
    """Candidates visited per neighbour found (within kappa h0) by the fixed-h rows trimmed by
    whole cells ("rows") and, on a half-cell sorted table, by half-cells ("half_rows")."""
    out = {}
    n = sim.n
    for name, subcells in (("rows", 1), ("half_rows", 2)):
        if subcells > sim.cells.row_subcells:
            continue
        counts = wp.zeros(n, dtype=wp.vec2i)
        wp.launch(ck.candidate_count_kernel(3, True, subcells), n,
                  inputs=[sim.sorted_particles.xh, sim.cells.bundle, sim.support * sim.h0], outputs=[counts])
        v = counts.numpy().astype(np.float64)
        out[name] = float(v[:, 0].sum() / max(v[:, 1].sum(), 1.0))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--lanes", type=int, nargs="*", default=[32],
                    help="lanes per particle of the lanes rows (none: no lanes rows)")
    ap.add_argument("--row-subcells", type=int, default=None, choices=[1, 2],
                    help="FluidParams.row_subcells of the solver (default: its default)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    wp.init()
    device = wp.get_device(args.device)
    with wp.ScopedDevice(device):
        side = max(4, round(args.n ** (1.0 / 3.0)))
        options = {} if args.row_subcells is None else {"row_subcells": args.row_subcells}
        # the list of active walls on: the wall_sums row gathers over it ("auto" leaves it off at one lane)
        sim = Simulation(dam_break(a=1.0, dx=1.0 / side, dim=3), FluidParams(wall_sums="gather", pair_lanes=1,
                                                                             active_wall_list=True, **options),
                         device=device)
        sim.run_substeps(2)
        wp.synchronize_device(device)
        n, h, m = sim.n, sim.h0, sim.particle_mass
        cells = sim.cells.bundle
        xh = sim.sorted_particles.xh
        kernels = sim.pass_kernels
        rho = wp.zeros(n, dtype=float)
        scratch = [wp.zeros(n, dtype=wp.vec4), wp.zeros(n, dtype=wp.vec2), wp.zeros(n, dtype=float),
                   wp.zeros(n, dtype=float)]  # the density pass' outputs: vr, pm, rho, p
        wall_sum = wp.zeros(max(1, sim.wall_x.shape[0]), dtype=wp.vec2)
        p = sim.params
        fast = p.fast_math and device.is_cuda  # the solver's choice (FluidParams.fast_math)
        subcells = sim.row_subcells
        loops = {"compact": bool(sim.compact_pairs)}  # the solver's pair loops (Simulation.compact_pairs)
        nowall = dk.density_pressure_cells_kernel(sim.kernel, 3, False, p.eos, p.clamp_negative_pressure,
                                                  fast_math=fast, row_subcells=subcells, **loops)
        prod = kernels["density_pressure"]
        prod_ieee = dk.density_pressure_cells_kernel(sim.kernel, 3, True, p.eos, p.clamp_negative_pressure,
                                                     row_subcells=subcells, **loops)
        scatter = dk.density_pressure_cells_kernel(sim.kernel, 3, True, p.eos, p.clamp_negative_pressure,
                                                   wall_scatter=True, fast_math=fast, row_subcells=subcells, **loops)
        forces_nowall = fk.fluid_acceleration_cells_kernel(sim.kernel, 3, p.viscosity, False, p.eos,
                                                           p.clamp_negative_pressure, False, False, False,
                                                           sim.pressure_scale, fast, row_subcells=subcells, **loops)
        forces_ieee = fk.fluid_acceleration_cells_kernel(sim.kernel, 3, p.viscosity, True, p.eos,
                                                         p.clamp_negative_pressure, False, False, False,
                                                         sim.pressure_scale, False, row_subcells=subcells, **loops)
        accel = wp.zeros(n, dtype=wp.vec3)
        wall_pr = wp.zeros_like(sim.wall_pr)
        sorted_, vr, pm = sim.sorted_particles, sim.sorted_velocity_density, sim.sorted_pressure_mass
        walls, fluid = sim.boundaries.bundle, sim.fluid_constants
        force_in = [sorted_, vr, pm, cells, walls, sim.wall_pr, fluid]
        grid = NeighborGrid(h, dim=3)
        x = sim.state.x[:n]
        grid.build(x)
        prod_in = [sorted_, cells, walls, fluid]
        prod_out = scratch + [wall_sum]
        rows = {
            "bare_hashgrid": lambda: wp.launch(reference.bare_hashgrid_density, n,
                                               (grid.id, x, h, m, grid.query_radius, rho)),
            "cells27": lambda: wp.launch(reference.cells27_density, n, (xh, cells, h, m, rho)),
            "rows": lambda: wp.launch(reference.rows_density, n, (xh, cells, h, m, rho)),
            "rows_masses": lambda: wp.launch(reference.rows_density_masses, n, (xh, sorted_.mass, cells, rho)),
            "production_nowall": lambda: wp.launch(nowall, n, inputs=prod_in, outputs=prod_out),
            "production": lambda: wp.launch(prod, n, inputs=prod_in, outputs=prod_out),
            "production_b128": lambda: wp.launch(prod, n, inputs=prod_in, outputs=prod_out, block_dim=128),
            "production_ieee": lambda: wp.launch(prod_ieee, n, inputs=prod_in, outputs=prod_out),
            "production_scatter": lambda: wp.launch(scatter, n, inputs=prod_in, outputs=prod_out),
            "wall_sums": lambda: wp.launch(kernels["wall_pressure_sums"], sim.wall_x.shape[0],
                                           inputs=[walls, sorted_, cells, vr, pm, fluid], outputs=[wall_sum, wall_pr]),
            "wall_sums_all": lambda: wp.launch(kernels["wall_pressure_sums"], sim.wall_x.shape[0],
                                               inputs=[sim.boundaries.bundle_over_all(), sorted_, cells, vr, pm, fluid],
                                               outputs=[wall_sum, wall_pr]),
            "wall_activity": lambda: sim.boundaries.find_active(xh, cells, n),
            "forces": lambda: wp.launch(kernels["acceleration"], n, inputs=force_in, outputs=[accel, sim.limits]),
            "forces_ieee": lambda: wp.launch(forces_ieee, n, inputs=force_in, outputs=[accel, sim.limits]),
            "forces_nowall": lambda: wp.launch(forces_nowall, n, inputs=force_in, outputs=[accel, sim.limits]),
        }
        for lanes in args.lanes:  # the same passes with several lanes per particle (kernels/traversal.py)
            many = {"lanes": True, "row_subcells": subcells}
            prod_l = dk.density_pressure_cells_kernel(sim.kernel, 3, True, p.eos, p.clamp_negative_pressure,
                                                      fast_math=fast, **many, **loops)
            sums_l = bk.wall_pressure_sums_kernel(sim.kernel, 3, False, p.eos, p.clamp_negative_pressure, fast, **many, **loops)
            forces_l = fk.fluid_acceleration_cells_kernel(sim.kernel, 3, p.viscosity, True, p.eos,
                                                          p.clamp_negative_pressure, False, False, False,
                                                          sim.pressure_scale, fast, **many, **loops)
            rows[f"production_lanes{lanes}"] = (lambda k=prod_l, l=lanes: launch_pair_pass(
                k, n, l, inputs=prod_in, outputs=prod_out))
            rows[f"wall_sums_lanes{lanes}"] = (lambda k=sums_l, l=lanes: launch_pair_pass(
                k, sim.wall_x.shape[0], l, inputs=[walls, sorted_, cells, vr, pm, fluid], outputs=[wall_sum, wall_pr]))
            rows[f"forces_lanes{lanes}"] = (lambda k=forces_l, l=lanes: launch_pair_pass(
                k, n, l, inputs=force_in, outputs=[accel, sim.limits]))
        if subcells == 2:  # the whole-cell rows on the same half-cell sorted data
            nowall_whole = dk.density_pressure_cells_kernel(sim.kernel, 3, False, p.eos, p.clamp_negative_pressure,
                                                            fast_math=fast, **loops)
            forces_whole = fk.fluid_acceleration_cells_kernel(sim.kernel, 3, p.viscosity, False, p.eos,
                                                              p.clamp_negative_pressure, False, False, False,
                                                              sim.pressure_scale, fast, **loops)
            rows["production_nowall_whole"] = lambda: wp.launch(nowall_whole, n, inputs=prod_in, outputs=prod_out)
            rows["forces_nowall_whole"] = lambda: wp.launch(forces_whole, n, inputs=force_in,
                                                            outputs=[accel, sim.limits])
        result = {"device": device.name, "n": n, "walls": int(sim.wall_x.shape[0]),
                  "active_walls": sim.boundaries.active_count_now(), "fast_math": fast, "row_subcells": subcells,
                  "candidates_per_neighbor": candidates_per_neighbor(sim), "ms": {}}
        print("candidates per neighbour: " + ", ".join(f"{k} {v:.3f}" for k, v in
                                                       result["candidates_per_neighbor"].items()), flush=True)
        print(f"wall particles {result['walls']}, with fluid within reach {result['active_walls']} "
              f"({result['active_walls'] / max(result['walls'], 1):.1%})", flush=True)
        for name, fn in rows.items():
            ms = time_launch(fn, device, args.repeat)
            result["ms"][name] = ms
            print(f"{name:20s} {ms:8.3f} ms", flush=True)
        if device.is_cuda:
            result["props"] = {}
            for name, k in (("cells27", reference.cells27_density), ("rows", reference.rows_density),
                            ("production", prod), ("production_ieee", prod_ieee),
                            ("wall_sums", kernels["wall_pressure_sums"]),
                            ("wall_activity", wall_activity.compact_active_walls), ("forces", kernels["acceleration"]),
                            ("forces_ieee", forces_ieee)):
                result["props"][name] = wp.get_cuda_kernel_properties(k)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "pair_pass_anatomy.json"), "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
