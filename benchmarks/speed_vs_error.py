# SPDX-License-Identifier: Apache-2.0
"""Speed against error: resolution x kernel x smoothing-length mode on the validation cases.

Cases:
- ``dam_break``: 2D column a x 2a (Martin & Moyce; Koshizuka & Oka); error = mean relative
  surge-front error against both experiments for T <= 2.5 (max also reported).
- ``tank``: 2D hydrostatic tank settled (0.25 s free, 1 s damped settling, 0.5 s free);
  error = |mean bottom pressure / (rho0 g (H - y)) - 1| over the last free frames.
- ``tank_ramp``: the 0.4 m x 0.4 m tank with no damping and no settling, gravity ramped over
  1 s (``benchmarks/hydrostatic_tank.py``); error = bottom-pressure error at t = 2 s
  (``error_profile``: the RMS profile error below the top 2h).
- ``density``: (with ``--density``) the density-estimation benchmark's rows
  (``benchmarks/density_estimation.py``), which report their own time per evaluation.

Speed = wall-clock seconds per simulated second on the chosen device (after compilation).
Writes JSON, a markdown table and a Pareto plot (error against cost) with ``--out``.

    python benchmarks/speed_vs_error.py --device cuda:0 --out benchmarks/results
    python benchmarks/speed_vs_error.py --quick        # CPU smoke run (CI)
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

import numpy as np
import warp as wp

from skelsph_warp.adaptive import AdaptiveSmoothing
from skelsph_warp.scene import dam_break, hydrostatic_tank
from skelsph_warp.solver import FluidParams, Simulation
from skelsph_warp.validation import dimensionless_time, surge_front, surge_front_error

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import write_results  # noqa: E402  (benchmarks/throughput.py)

G = 9.81


#: FluidParams keys every run of this script's own takes (``--row-subcells``; the ramped tank's runs
#: are built by benchmarks/hydrostatic_tank.py and take its defaults)
FLUID_OPTIONS: dict = {}


def _make(scene, kernel, h_mode, device, density="summation", fast_math=True):
    sim = Simulation(scene, FluidParams(kernel=kernel, density=density, fast_math=fast_math, **FLUID_OPTIONS),
                     device=device)
    if h_mode == "akde":
        sim.set_smoothing_update(AdaptiveSmoothing(mode="all", k=1.0, alpha=0.5))
    return sim


def _fast(sim) -> bool:
    """Whether the run's pair passes used CUDA's approximate arithmetic (FluidParams.fast_math)."""
    return bool(sim.params.fast_math and sim.device.is_cuda)


def _warm(kernel, h_mode, device, dim=2, density="summation", fast_math=True):
    """Compile every kernel of a configuration on a tiny scene so timings exclude compilation."""
    sim = _make(dam_break(a=0.1, dx=0.025, dim=dim), kernel, h_mode, device, density, fast_math)
    sim.advance(0.002)


def run_dam_break(resolution: int, kernel: str, h_mode: str, device, density: str = "summation",
                  fast_math: bool = True) -> dict:
    a = 0.146
    sim = _make(dam_break(a=a, dx=a / resolution, dim=2), kernel, h_mode, device, density, fast_math)
    T, Z = [0.0], [1.0]
    t_end = 2.55 / dimensionless_time(1.0, a)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    while sim.time < t_end - 1e-12:
        sim.advance(0.005)
        T.append(dimensionless_time(sim.time, a))
        Z.append(surge_front(sim.positions(), sim.dx) / a)
    wall = time.perf_counter() - t0
    err = surge_front_error(T, Z, T_max=2.5)
    return {"case": "dam_break", "resolution": resolution, "kernel": kernel, "h_mode": h_mode, "density": density,
            "fast_math": _fast(sim), "row_subcells": sim.row_subcells, "n": sim.n,
            "error": err["mean"], "error_max": err["max"], "seconds_per_sim_second": wall / sim.time,
            "steps": sim.stats()["steps"]}


def run_tank(height_particles: int, kernel: str, h_mode: str, device, density: str = "summation",
             fast_math: bool = True) -> dict:
    H = 0.4
    dx = H / height_particles
    sim = _make(hydrostatic_tank(width=0.1, height=H, dx=dx, dim=2), kernel, h_mode, device, density, fast_math)
    sim.params.initial_pressure = "zero"
    for _ in range(10):
        sim.advance(0.025)
    for _ in range(40):
        sim.settle(0.025, damping=0.005)
    ratios = []
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(20):
        sim.advance(0.025)
        x, p = sim.positions(), sim.pressure()
        bottom = x[:, 1] < sim.dx
        ratios.append(p[bottom].mean() / (sim.params.rest_density * G * (H - x[bottom, 1])).mean())
    wall = time.perf_counter() - t0
    return {"case": "tank", "resolution": height_particles, "kernel": kernel, "h_mode": h_mode, "density": density,
            "fast_math": _fast(sim), "row_subcells": sim.row_subcells, "n": sim.n,
            "error": abs(float(np.mean(ratios[8:])) - 1.0), "seconds_per_sim_second": wall / 0.5,
            "steps": sim.stats()["steps"]}


def run_tank_ramp(height_particles: int, kernel: str, device) -> dict:
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hydrostatic_tank.py")
    spec = importlib.util.spec_from_file_location("hydrostatic_tank", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    r = mod.run(kernel, "ramp", height_particles, 1.0, 2.0, device)
    return {"case": "tank_ramp", "resolution": height_particles, "kernel": kernel, "h_mode": "fixed", "n": r["n"],
            "error": r["at_t_end"]["bottom"], "error_profile": r["at_t_end"]["profile"],
            "seconds_per_sim_second": r["seconds"] / 2.0, "steps": r["steps"]}


def run_density(device, quick: bool) -> list:
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "density_estimation.py")
    spec = importlib.util.spec_from_file_location("density_estimation", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rows = mod.main(["--device", str(device)] + (["--quick"] if quick else []))
    return [dict(r, case="density") for r in (rows or [])]


def table(rows) -> str:
    lines = ["| case | resolution | kernel | h | density | arithmetic | N | error | s per simulated s |",
             "|---|---:|---|---|---|---|---:|---:|---:|"]
    for r in rows:
        if r["case"] == "density":
            continue
        lines.append(f"| {r['case']} | {r['resolution']} | {r['kernel']} | {r['h_mode']} | "
                     f"{r.get('density', 'summation')} | {_arithmetic(r)} | {r['n']:,} | "
                     f"{100 * r['error']:.2f}% | {r['seconds_per_sim_second']:.2f} |")
    return "\n".join(lines)


def _arithmetic(row) -> str:
    return "fast" if row.get("fast_math") else "IEEE"


def pareto_plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [c for c in ("dam_break", "tank", "tank_ramp") if any(r["case"] == c for r in rows)]
    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 4), squeeze=False)
    for ax, case in zip(axes[0], cases):
        for (kernel, h_mode, dens, arith) in sorted({(r["kernel"], r["h_mode"], r.get("density", "summation"),
                                                       _arithmetic(r)) for r in rows if r["case"] == case}):
            rs = sorted((r for r in rows if r["case"] == case and r["kernel"] == kernel and r["h_mode"] == h_mode
                         and r.get("density", "summation") == dens and _arithmetic(r) == arith),
                        key=lambda r: r["resolution"])
            ax.loglog([r["seconds_per_sim_second"] for r in rs], [max(r["error"], 1e-5) for r in rs], "o-",
                      label=f"{kernel}, h {h_mode}, {dens}, {arith}")
            for r in rs:
                ax.annotate(str(r["resolution"]), (r["seconds_per_sim_second"], max(r["error"], 1e-5)), fontsize=7)
        ax.set_xlabel("wall seconds per simulated second")
        ax.set_ylabel("relative error")
        ax.set_title(case)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None)
    parser.add_argument("--quick", action="store_true", help="one small configuration per case (CI smoke test)")
    parser.add_argument("--resolutions", type=int, nargs="+", default=None, help="dam break a/dx values")
    parser.add_argument("--kernels", nargs="+", default=["cubic", "wendland"])
    parser.add_argument("--h-modes", nargs="+", default=["fixed", "akde"])
    parser.add_argument("--densities", nargs="+", default=["summation", "continuity"],
                        choices=["summation", "continuity"],
                        help="fluid density modes (continuity rows run with fixed h only)")
    parser.add_argument("--fast-math", nargs="+", default=["on"], choices=["on", "off"],
                        help="FluidParams.fast_math (CUDA only: a CPU run is IEEE either way); 'off' rows "
                             "run with fixed h only")
    parser.add_argument("--density", action="store_true", help="also run the density-estimation rows")
    parser.add_argument("--row-subcells", type=int, default=None, choices=[1, 2],
                        help="FluidParams.row_subcells of the dam-break and tank runs (default: its default)")
    parser.add_argument("--no-ramp", action="store_true", help="skip the ramped tank rows")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    FLUID_OPTIONS.clear()
    if args.row_subcells is not None:
        FLUID_OPTIONS["row_subcells"] = args.row_subcells
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    device = wp.get_device(args.device)
    densities = args.densities
    if args.quick:
        resolutions, tank_res, kernels, h_modes = [10], [], ["cubic"], ["fixed"]
        densities = densities[:1]
    else:
        resolutions = args.resolutions or ([20, 40, 80] if device.is_cuda else [10, 20, 30])
        tank_res = [20, 40, 80] if device.is_cuda else [20, 40]
        kernels, h_modes = args.kernels, args.h_modes
    rows = []
    for kernel in kernels:
        for h_mode in h_modes:
            for dens in densities:
                for fast in [m == "on" for m in args.fast_math]:
                    if (dens == "continuity" or not fast) and h_mode != "fixed":
                        continue
                    _warm(kernel, h_mode, device, density=dens, fast_math=fast)
                    for res in resolutions:
                        rows.append(run_dam_break(res, kernel, h_mode, device, dens, fast))
                        print(rows[-1], flush=True)
                    if h_mode == "fixed":
                        for res in tank_res:
                            rows.append(run_tank(res, kernel, h_mode, device, dens, fast))
                            print(rows[-1], flush=True)
                        # the ramped tank's script builds its own runs (summation, default arithmetic)
                        if dens == "summation" and fast and not args.no_ramp:
                            for res in tank_res:
                                row = run_tank_ramp(int(round(res * 45 / 40)), kernel, device)
                                rows.append(dict(row, fast_math=bool(device.is_cuda)))
                                print(rows[-1], flush=True)
    if args.density:
        rows += run_density(device, args.quick)
    meta = {"device": device.name if device.is_cuda else "cpu", "date": datetime.date.today().isoformat(),
            "warp": wp.__version__, "commit": os.environ.get("SKELSPH_COMMIT", "")}
    md = (f"Device: {meta['device']}, commit {meta['commit'] or 'unknown'}, {meta['date']}, Warp {meta['warp']}\n\n"
          + table(rows) + "\n")
    print(md)
    if args.out:
        write_results(args.out, "speed_vs_error_quick" if args.quick else "speed_vs_error", meta, rows, md,
                      pareto_plot, default=float)
    return rows


if __name__ == "__main__":
    main()
