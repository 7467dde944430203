# SPDX-License-Identifier: Apache-2.0
"""Full-step throughput of the WCSPH solver against two references on the same device.

Rows, all from one process on one device:
- ``skelsph``: one full step of a 3D dam break (grid build, density with walls, EOS, wall
  pressure, pressure + viscosity forces, time-step choice, integration), N fluid particles,
  h = 1.2 dx, support 2h (about 58 neighbours inside the column).
- ``hashgrid_density``: the bare ``wp.HashGrid`` density gather on the same particles
  (grid build excluded), the floor any gather-based pass sits on.
- ``warp_example_sph``: Warp's ``examples/core/example_sph.py`` kernels as shipped (its
  grid build, density, acceleration, bounds, kick, drift) at a similar particle count, with
  its own neighbour count measured.

Reports ms per step, particle-steps/s, pair interactions/s (mean neighbours x N / time), GPU
memory per particle (mempool high-water mark) and a per-kernel breakdown. Writes JSON + a PNG
plot + a markdown table with ``--out``.

    python benchmarks/throughput.py --device cuda:0 --sizes 1e4 1e5 1e6 4e6 --out benchmarks/results
    python benchmarks/throughput.py --quick            # CPU smoke run (CI)
    python benchmarks/throughput.py --device cuda:0 --sizes 1e4 3e4 1e5 --lanes 1 8 32 \
        --densities summation --no-hashgrid --no-reference --out DIR   # lanes per particle, 1 against L

    python benchmarks/throughput.py --device cuda:0 --sizes 1e6 --pair-loops compact direct --max-registers 40 48 \
        --densities summation --no-hashgrid --no-reference --out DIR   # the pair loops' builds, register caps
    python benchmarks/throughput.py --device cuda:0 --sizes 1e4 --lanes 32 --wall-list on off \
        --densities summation --no-hashgrid --no-reference --out DIR   # the active wall list at 32 lanes

``--lanes``: the summation cells row once per lanes count (``FluidParams.pair_lanes``; on the CPU a
tiled launch runs one lane, so the rows there time the lanes' kernels at one lane).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import time

import numpy as np
import warp as wp

from skelsph_warp.kernels import reference
from skelsph_warp.kernels.smoothing import SUPPORT
from skelsph_warp.neighbors import NeighborGrid
from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation


def _sync(device):
    wp.synchronize_device(device)


def time_calls(fn, device, repeats: int) -> float:
    """Mean seconds per call of ``fn`` after one warm-up call."""
    fn()
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    _sync(device)
    return (time.perf_counter() - t0) / repeats


def time_calls_with_cpu(fn, device, repeats: int) -> tuple[float, float]:
    """As :func:`time_calls`, with this process' CPU seconds per call beside the wall seconds
    (on a shared CPU the two differ by the time the others took)."""
    fn()
    _sync(device)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        fn()
    _sync(device)
    return (time.perf_counter() - t0) / repeats, (time.process_time() - c0) / repeats


def kernel_breakdown(fn, device, repeats: int) -> dict:
    """Mean ms per call of each kernel name launched by ``fn`` (CUDA event timing)."""
    if not wp.get_device(device).is_cuda:
        return {}
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    for _ in range(repeats):
        fn()
    results = wp.timing_end()
    out = {}
    for r in results:
        name = r.name.split("__locals__")[-1][:48]
        out[name] = out.get(name, 0.0) + r.elapsed / repeats
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def substep_breakdown(sim, device, count: int) -> dict:
    """Mean ms per sub-step of each kernel over ``count`` eager sub-steps (no graph, so each
    kernel is timed on its own; the one frame-end fill before them is 1/count of a memset)."""
    total = kernel_breakdown(lambda: sim.run_substeps(count, capture=False), device, 1)
    return {k: v / count for k, v in total.items()}


def mean_neighbors(x: wp.array, h: wp.array, h0: float, device) -> float:
    counts = NeighborGrid(h0, dim=3, device=device).neighbor_counts(x, h)
    return float(counts.numpy().mean()) if x.shape[0] else 0.0


def candidates_per_neighbor(sim) -> dict:
    """Candidates the fixed-h traversal visits per neighbour found: 3^d cells against merged,
    pruned rows (``kernels.cells.row_visit_func``), on the simulation's current cell list."""
    from skelsph_warp.kernels import cells as ck

    c, n = sim.cells, sim.n
    out = {}
    # half-cell rows need a table sorted by half-cells (FluidParams.row_subcells 2)
    for name, rows, subcells in (("cells", False, 1), ("rows", True, 1), ("half_rows", True, 2)):
        if subcells > c.row_subcells:
            continue
        counts = wp.zeros(n, dtype=wp.vec2i, device=sim.device)
        wp.launch(ck.candidate_count_kernel(sim.dim, rows, subcells), n,
                  inputs=[sim.sorted_particles.xh, c.bundle, sim.support * sim.h0], outputs=[counts], device=sim.device)
        v = counts.numpy().astype(np.float64)
        out[name] = float(v[:, 0].sum() / max(v[:, 1].sum(), 1.0))
    return out


def bench_solver(n_target: float, device, repeats: int, search: str = "cells",
                 density: str = "summation", fast_math: bool = True, row_subcells: int | None = None,
                 suffix: str = "", pair_lanes="auto", solver_switches: dict | None = None,
                 wall_list="auto") -> tuple[dict, dict]:
    """One solver row (``row_subcells`` None: ``FluidParams``' default; ``pair_lanes``: ``FluidParams.pair_lanes``; ``suffix`` ends the row's
    name) and the bare HashGrid density row on the same particles. ``solver_switches``: the
    ``Simulation`` experiment switches (class attributes such as ``compact_pairs``,
    ``fixed_max_registers``) this row's simulation is built with; ``wall_list``:
    ``FluidParams.active_wall_list``."""
    side = max(4, round(n_target ** (1.0 / 3.0)))
    a = 1.0
    scene = dam_break(a=a, dx=a / side, dim=3)
    if wp.get_device(device).is_cuda:
        wp.synchronize_device(device)
        mem0 = wp.get_mempool_used_mem_current(device)
    options = {} if row_subcells is None else {"row_subcells": row_subcells}
    switches = dict(solver_switches or {})
    saved = {name: getattr(Simulation, name) for name in switches}
    try:  # read when the kernels are specialised, in the constructor
        for name, value in switches.items():
            setattr(Simulation, name, value)
        sim = Simulation(scene, FluidParams(neighbor_search=search, density=density, fast_math=fast_math,
                                            pair_lanes=pair_lanes, active_wall_list=wall_list, **options),
                         device=device)
    finally:
        for name, value in saved.items():
            setattr(Simulation, name, value)
    batch = 10
    step = lambda: sim.run_substeps(batch)  # noqa: E731 - full sub-steps, dt from the limits
    for _ in range(2):
        step()
    cuda = wp.get_device(device).is_cuda
    if cuda:
        wp.synchronize_device(device)
        mem_warm = wp.get_mempool_used_mem_current(device)
    seconds, cpu_seconds = time_calls_with_cpu(step, device, max(1, repeats // batch))
    seconds, cpu_seconds = seconds / batch, cpu_seconds / batch
    if cuda:  # the solver's high-water mark, before this benchmark's own probes below allocate theirs
        solver_high = wp.get_mempool_used_mem_high(device)
    nb = mean_neighbors(sim.state.x[: sim.n], sim.state.h[: sim.n], sim.h0, device)
    ieee = "_ieee" if (cuda and not fast_math) else ""
    row = {
        "name": f"skelsph_{search}" + ("_continuity" if density == "continuity" else "") + ieee + suffix
                + ("" if pair_lanes == "auto" else f"_lanes{pair_lanes}"),
        "n": sim.n,
        "pair_lanes": sim.pair_lanes,  # lanes per particle of the summation passes (FluidParams.pair_lanes)
        "solver_switches": switches,  # Simulation experiment switches set for this row (none: the defaults)
        "active_wall_list": wall_list,  # FluidParams.active_wall_list
        "row_subcells": sim.row_subcells,
        "wall_particles": int(sim.wall_x.shape[0]),
        # served by the walls' gather in the last sub-step (kernels/wall_activity.py; None: the sums scattered)
        "active_wall_particles": (sim.boundaries.active_count_now() if search == "cells" and density == "summation"
                                  and sim.pass_kernels["wall_pressure_sums"] is not None else None),
        "ms_per_step": seconds * 1e3,
        "cpu_ms_per_step": cpu_seconds * 1e3,  # this process' CPU time (all threads) per step
        "particle_steps_per_s": sim.n / seconds,
        "mean_neighbors": nb,
        "pair_interactions_per_s": sim.n * nb / seconds,
        "kernels_ms": substep_breakdown(sim, device, min(repeats, 20)),
        "cuda_graphs": sim.captured_graphs > 0,
        "finite": bool(np.isfinite(sim.positions()).all() and np.isfinite(sim.velocities()).all()),
    }
    if cuda:  # the timed sub-steps allocate nothing (graphs replay into the same arrays)
        wp.synchronize_device(device)
        row["memory_growth_bytes"] = int(wp.get_mempool_used_mem_current(device) - mem_warm)
    if search == "cells":
        row["candidates_per_neighbor"] = candidates_per_neighbor(sim)
    if wp.get_device(device).is_cuda:
        # construction and the timed sub-steps only; the neighbour-count HashGrid and the candidate
        # counts of the rows above (about 24 B a particle more) are this benchmark's, not the solver's
        row["bytes_per_particle"] = (solver_high - mem0) / sim.n
        row["bytes_per_particle_with_probes"] = (wp.get_mempool_used_mem_high(device) - mem0) / sim.n

    grid = NeighborGrid(sim.h0, dim=3, device=device)
    x = sim.state.x[: sim.n]
    grid.build(x)
    rho = wp.zeros(sim.n, dtype=float, device=device)
    args = (grid.id, x, sim.h0, sim.particle_mass, grid.query_radius, rho)
    dens = lambda: wp.launch(reference.bare_hashgrid_density, sim.n, args, device=device)  # noqa: E731
    s_ref = time_calls(dens, device, repeats)
    ref = {
        "name": "hashgrid_density",
        "n": sim.n,
        "ms_per_step": s_ref * 1e3,
        "particle_steps_per_s": sim.n / s_ref,
        "mean_neighbors": nb,
        "pair_interactions_per_s": sim.n * nb / s_ref,
    }
    return row, ref


def bench_warp_example(n_target: float, device, repeats: int) -> dict:
    """Warp's example_sph kernels as shipped, at a smoothing length giving ~n_target particles."""
    from warp.examples.core import example_sph as ex

    width = height = length = 80.0
    s = 0.8 * (62500.0 / n_target) ** (1.0 / 3.0)
    n = int(height * (width / 4.0) * (height / 4.0) / s**3)
    mass = 0.01 * s**3
    dt = 0.01 * s
    dens_norm = (315.0 * mass) / (64.0 * np.pi * s**9)
    pres_norm = -(45.0 * mass) / (np.pi * s**6)
    visc_norm = (45.0 * 0.025 * mass) / (np.pi * s**6)
    with wp.ScopedDevice(device):
        x = wp.empty(n, dtype=wp.vec3)
        v = wp.zeros(n, dtype=wp.vec3)
        rho = wp.zeros(n, dtype=float)
        acc = wp.zeros(n, dtype=wp.vec3)
        wp.launch(ex.initialize_particles, n, (x, s, width, height, length))
        g = int(height / (4.0 * s))
        grid = wp.HashGrid(g, g, g)

        def substep():
            grid.build(x, s)
            wp.launch(ex.compute_density, n, (grid.id, x, rho, dens_norm, s))
            wp.launch(ex.get_acceleration, n, (grid.id, x, v, rho, acc, 20, 1.0, -0.1, pres_norm, visc_norm, s))
            wp.launch(ex.apply_bounds, n, (x, v, -0.95, width, height, length))
            wp.launch(ex.kick, n, (v, acc, dt))
            wp.launch(ex.drift, n, (x, v, dt))

        seconds = time_calls(substep, device, repeats)
        # its kernels interact within r < s (support = smoothing length)
        hh = wp.full(n, s / SUPPORT, dtype=float)
        nb = float(NeighborGrid(s / SUPPORT, dim=3).neighbor_counts(x, hh).numpy().mean())
    return {
        "name": "warp_example_sph",
        "n": n,
        "ms_per_step": seconds * 1e3,
        "particle_steps_per_s": n / seconds,
        "mean_neighbors": nb,
        "pair_interactions_per_s": n * nb / seconds,
    }


def git_commit() -> str:
    if os.environ.get("SKELSPH_COMMIT"):  # an installed copy run from another checkout names its commit
        return os.environ["SKELSPH_COMMIT"]
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True,
                                       stderr=subprocess.DEVNULL).strip()
    except (OSError, subprocess.CalledProcessError):
        return os.environ.get("SKELSPH_COMMIT", "unknown")


def device_name(device) -> str:
    d = wp.get_device(device)
    return d.name if d.is_cuda else f"CPU ({platform.processor() or platform.machine()})"


def write_results(out, tag: str, meta: dict, rows: list, md: str, plot=None, **json_options) -> None:
    """``out/<tag>.json`` ({meta, rows}), ``out/<tag>.md`` and, where ``plot(rows, path)`` is given
    and matplotlib is installed, ``out/<tag>.png`` (the benchmarks that import this share it)."""
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, f"{tag}.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2, **json_options)
    with open(os.path.join(out, f"{tag}.md"), "w") as f:
        f.write(md)
    if plot is not None:
        try:
            plot(rows, os.path.join(out, f"{tag}.png"))
        except ImportError:
            print("matplotlib not installed: no plot")


def table(rows) -> str:
    lines = ["| row | N | mean neighbours | ms / step | particle-steps/s | pair interactions/s |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['n']:,} | {r['mean_neighbors']:.1f} | {r['ms_per_step']:.3f} | "
                     f"{r['particle_steps_per_s']:.3g} | {r['pair_interactions_per_s']:.3g} |")
    return "\n".join(lines)


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name in sorted({r["name"] for r in rows}):
        rs = sorted((r for r in rows if r["name"] == name), key=lambda r: r["n"])
        ax[0].loglog([r["n"] for r in rs], [r["ms_per_step"] for r in rs], "o-", label=name)
        ax[1].semilogx([r["n"] for r in rs], [r["pair_interactions_per_s"] for r in rs], "o-", label=name)
    ax[0].set_xlabel("particles")
    ax[0].set_ylabel("ms per step")
    ax[1].set_xlabel("particles")
    ax[1].set_ylabel("pair interactions / s")
    ax[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None, help="Warp device (default: Warp's default)")
    parser.add_argument("--sizes", type=float, nargs="+", default=None, help="target fluid particle counts")
    parser.add_argument("--repeats", type=int, default=None, help="timed steps per size")
    parser.add_argument("--quick", action="store_true", help="tiny CPU-sized run (CI smoke test)")
    parser.add_argument("--no-reference", action="store_true", help="skip Warp's example_sph row")
    parser.add_argument("--densities", nargs="+", default=["summation", "continuity"],
                        choices=["summation", "continuity"], help="density modes of the cells rows")
    parser.add_argument("--no-hashgrid", action="store_true", help="skip the HashGrid solver rows")
    parser.add_argument("--ieee", action="store_true",
                        help="CUDA: also a fixed-h row with FluidParams(fast_math=False), IEEE arithmetic")
    parser.add_argument("--lanes", type=int, nargs="+", default=None,
                        help="lanes per particle of the summation cells rows (FluidParams.pair_lanes), one row "
                             "each, in this order, in place of the default row (pair_lanes auto)")
    parser.add_argument("--row-subcells", type=int, nargs="+", default=None, choices=[1, 2],
                        help="FluidParams.row_subcells of the cells rows (default: its default); more than one: "
                             "each further value adds rows named _sub<value>, run right after the first's at each size")
    parser.add_argument("--pair-loops", nargs="+", default=None, choices=["compact", "direct"],
                        help="Simulation.compact_pairs of the summation cells rows: each value after the first "
                             "adds rows named _<value> right after the first's (default: the solver's)")
    parser.add_argument("--max-registers", type=int, nargs="+", default=None, metavar="R",
                        help="CUDA: rows _rR with the fixed-h one-lane pair kernels capped at R registers "
                             "(Simulation.fixed_max_registers), after the first row of each size")
    parser.add_argument("--wall-list", nargs="+", default=None, choices=["auto", "on", "off"],
                        help="FluidParams.active_wall_list of the summation cells rows: each value after the first "
                             "adds rows named _list<value> (for every --lanes value)")
    parser.add_argument("--out", default=None, help="directory for throughput.json / .png / .md")
    args = parser.parse_args(argv)
    wall_lists = [{"auto": "auto", "on": True, "off": False}[v] for v in (args.wall_list or ["auto"])]
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    device = wp.get_device(args.device)
    sizes = args.sizes or ([2e3] if args.quick else ([1e4, 1e5, 1e6] if device.is_cuda else [1e4, 5e4]))
    repeats = args.repeats or (3 if args.quick else (50 if device.is_cuda else 5))
    rows = []
    subcells = args.row_subcells or [None]
    for n in sizes:
        lanes = args.lanes if args.lanes else ["auto"]
        first_loop = {"compact_pairs": args.pair_loops[0] == "compact"} if args.pair_loops else None
        solver_row, ref_row = bench_solver(n, device, repeats, "cells", args.densities[0], row_subcells=subcells[0],
                                           pair_lanes=lanes[0], solver_switches=first_loop,
                                           wall_list=wall_lists[0])
        rows += [solver_row, ref_row]
        for more in lanes[1:]:  # the same scene, process and device: lanes 1 against L
            rows.append(bench_solver(n, device, repeats, "cells", args.densities[0], row_subcells=subcells[0],
                                     pair_lanes=more)[0])
            print(f"N={rows[-1]['n']:,} lanes {more}: {rows[-1]['ms_per_step']:.3f} ms/step", flush=True)
        for listed, name in zip(wall_lists[1:], (args.wall_list or [])[1:]):  # the wall list on / off per lanes count
            for value in lanes:
                rows.append(bench_solver(n, device, repeats, "cells", args.densities[0], row_subcells=subcells[0],
                                         pair_lanes=value, wall_list=listed, suffix=f"_list{name}")[0])
                print(f"N={rows[-1]['n']:,} lanes {value} wall list {name}: {rows[-1]['ms_per_step']:.3f} ms/step",
                      flush=True)
        for loop in (args.pair_loops or [])[1:]:  # the pair loops' other build, same scene and process
            rows.append(bench_solver(n, device, repeats, "cells", args.densities[0], row_subcells=subcells[0],
                                     pair_lanes=lanes[0], suffix=f"_{loop}",
                                     solver_switches={"compact_pairs": loop == "compact"})[0])
            print(f"N={rows[-1]['n']:,} pair loops {loop}: {rows[-1]['ms_per_step']:.3f} ms/step", flush=True)
        for registers in (args.max_registers or []) if device.is_cuda else []:
            rows.append(bench_solver(n, device, repeats, "cells", args.densities[0], row_subcells=subcells[0],
                                     pair_lanes=1, suffix=f"_r{registers}",
                                     solver_switches={"fixed_max_registers": registers})[0])
            print(f"N={rows[-1]['n']:,} {registers} registers: {rows[-1]['ms_per_step']:.3f} ms/step", flush=True)
        for value in subcells[1:]:  # the other values right after the first, on the same warm device
            rows.append(bench_solver(n, device, repeats, "cells", args.densities[0], row_subcells=value,
                                     suffix=f"_sub{value}", pair_lanes=lanes[0])[0])
        for density in args.densities[1:]:
            for i, value in enumerate(subcells):
                rows.append(bench_solver(n, device, repeats, "cells", density, row_subcells=value,
                                         suffix=f"_sub{value}" if i else "")[0])
        if args.ieee and device.is_cuda:
            rows.append(bench_solver(n, device, repeats, "cells", args.densities[0], fast_math=False)[0])
        if not args.quick and not args.no_hashgrid:
            rows.append(bench_solver(n, device, repeats, "hashgrid")[0])
        if not args.no_reference:
            rows.append(bench_warp_example(n, device, repeats))
        print(f"N={solver_row['n']:,}: {solver_row['ms_per_step']:.3f} ms/step, "
              f"{solver_row['mean_neighbors']:.1f} neighbours", flush=True)
        if args.out:  # partial results survive a time limit
            os.makedirs(args.out, exist_ok=True)
            with open(os.path.join(args.out, "throughput_partial.json"), "w") as f:
                json.dump(rows, f, indent=2)
    if len([r for r in rows if r["name"] == "skelsph_cells"]) >= 2:
        rs = [r for r in rows if r["name"] == "skelsph_cells"]
        slope = np.polyfit(np.log([r["n"] for r in rs]), np.log([r["ms_per_step"] for r in rs]), 1)[0]
    else:
        slope = float("nan")
    meta = {"device": device_name(device), "commit": git_commit(), "date": datetime.date.today().isoformat(),
            "warp": wp.__version__, "scaling_exponent": slope}
    md = f"Device: {meta['device']}, commit {meta['commit']}, {meta['date']}, Warp {meta['warp']}\n\n" + table(rows)
    md += f"\n\nFitted exponent of ms/step vs N (skelsph_cells rows): {slope:.3f}\n"
    for r in rows:
        if r.get("kernels_ms"):
            md += f"\nKernel breakdown, {r['name']} at N={r['n']:,} (ms per step): " + ", ".join(
                f"{k} {v:.3f}" for k, v in list(r["kernels_ms"].items())[:10])
            if "candidates_per_neighbor" in r:
                cpn = r["candidates_per_neighbor"]
                md += f"; candidates per neighbour {cpn['cells']:.2f} (27 cells) -> {cpn['rows']:.2f} (9 rows)"
                if "half_rows" in cpn:
                    md += f" -> {cpn['half_rows']:.2f} (9 rows by half-cells)"
            if "bytes_per_particle" in r:
                md += (f"; GPU memory {r['bytes_per_particle']:.0f} B/particle (solver; "
                       f"{r['bytes_per_particle_with_probes']:.0f} with this benchmark's neighbour probes)")
            if r.get("active_wall_particles") is not None:
                md += (f"; wall particles with fluid within reach {r['active_wall_particles']:,} "
                       f"of {r['wall_particles']:,}")
            md += "\n"
    print(md)
    if args.out:
        write_results(args.out, "throughput_quick" if args.quick else "throughput", meta, rows, md, plot)
    return rows


if __name__ == "__main__":
    main()
