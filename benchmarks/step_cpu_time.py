# SPDX-License-Identifier: Apache-2.0
"""Step time of throughput.py's 3D dam break in wall and process CPU time, for CPU comparisons
on a shared machine (throughput.py times one batch of sub-steps in wall time only).

Runs ``--repeats`` batches of 10 full sub-steps after two warm-up batches and prints, per density
mode, one JSON line: the median and the least ms per sub-step, wall (``time.perf_counter``) and
CPU (``time.process_time``), and where ``skelsph_warp`` was imported from. To compare two commits,
install each one's wheel (``step_time_beside.sh prepare``) and alternate:

    PYTHONPATH=/tmp/old python benchmarks/step_cpu_time.py --size 1e4
    PYTHONPATH=/tmp/new python benchmarks/step_cpu_time.py --size 1e4

Uses only the API that 1726573 already had (``Simulation``, ``FluidParams``, ``run_substeps``).
"""

from __future__ import annotations

import argparse
import json
import time

import warp as wp


def step_times(density: str, size: float, repeats: int, device: str, batch: int = 10) -> dict:
    from skelsph_warp.scene import dam_break
    from skelsph_warp.solver import FluidParams, Simulation

    side = max(4, round(size ** (1.0 / 3.0)))
    sim = Simulation(dam_break(a=1.0, dx=1.0 / side, dim=3),
                     FluidParams(neighbor_search="cells", density=density, fast_math=True), device=device)
    for _ in range(2):
        sim.run_substeps(batch)
    wall, cpu = [], []
    for _ in range(repeats):
        wp.synchronize_device(device)
        t0, c0 = time.perf_counter(), time.process_time()
        sim.run_substeps(batch)
        wp.synchronize_device(device)
        wall.append((time.perf_counter() - t0) / batch * 1e3)
        cpu.append((time.process_time() - c0) / batch * 1e3)
    wall.sort()
    cpu.sort()
    return {"density": density, "n": sim.n, "ms_wall_median": wall[len(wall) // 2], "ms_wall_min": wall[0],
            "ms_cpu_median": cpu[len(cpu) // 2], "ms_cpu_min": cpu[0], "repeats": repeats, "batch": batch}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--size", type=float, default=1e4, help="target fluid particle count")
    parser.add_argument("--repeats", type=int, default=10, help="timed batches of 10 sub-steps")
    parser.add_argument("--densities", nargs="+", default=["continuity", "summation"],
                        choices=["summation", "continuity"])
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats: expected at least 1, got {args.repeats}")
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no banner or module-load lines between the JSON lines
    import skelsph_warp

    for density in args.densities:
        row = step_times(density, args.size, args.repeats, args.device)
        row["package"] = skelsph_warp.__file__
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
