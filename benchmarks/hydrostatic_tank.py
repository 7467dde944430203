# SPDX-License-Identifier: Apache-2.0
"""Hydrostatic tank without damping: bottom-pressure and profile errors against time.

2D tank 0.4 m x 0.4 m of water, ``--deep`` particles deep (default 45), no settling and no
damping, two starts: ``hydrostatic`` (columns compressed to their EOS density, full g from
t = 0) and ``ramp`` (rest density, gravity ramped over ``--ramp`` seconds, Adami et al. 2012 /
PySPH's hydrostatic_tank). Errors every 0.05 s up to ``--t-end``:

- bottom: |mean p / rho0 g (H - y) - 1| over the bottom layer (y < dx);
- profile: RMS of p - rho0 g (H - y) over particles deeper than 2h, / (rho0 g H); ``profile_all``
  over every particle (the top 2h read p = 0 under summation density: a free-surface deficit);
- the mean of both over the last 0.1 s (the acoustic noise of WCSPH has a period 4H/c0 ~ 0.06 s).

    python benchmarks/hydrostatic_tank.py --out benchmarks/results/cpu/hydrostatic_tank.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import time

import numpy as np
import warp as wp

from skelsph_warp.scene import hydrostatic_tank
from skelsph_warp.solver import FluidParams, Simulation

G = 9.81


def errors(sim) -> dict:
    H = sim.scene.extras["fluid_height"]
    x, p = sim.positions(), sim.pressure()
    rho0 = sim.params.rest_density
    exact = rho0 * G * (H - x[:, 1])
    bottom = x[:, 1] < sim.dx
    deep = x[:, 1] < H - 2.0 * sim.h0
    scale = rho0 * G * H
    return {"bottom": float(abs(p[bottom].mean() / exact[bottom].mean() - 1.0)),
            "profile": float(np.sqrt(np.mean((p[deep] - exact[deep]) ** 2)) / scale),
            "profile_all": float(np.sqrt(np.mean((p - exact) ** 2)) / scale),
            "v_max": float(np.linalg.norm(sim.velocities(), axis=1).max())}


def run(kernel: str, start: str, deep: int, ramp: float, t_end: float, device, calibrate: bool = False) -> dict:
    H = 0.4
    params = FluidParams(kernel=kernel, initial_pressure="hydrostatic" if start == "hydrostatic" else "zero",
                         gravity_ramp=ramp if start == "ramp" else 0.0, calibrate_pressure_gradient=calibrate)
    sim = Simulation(hydrostatic_tank(width=0.4, height=H, dx=H / deep, dim=2), params, device=device)
    hist = []
    t0 = time.perf_counter()
    while sim.time < t_end - 1e-9:
        sim.advance(0.05 if t_end - sim.time > 0.1 + 1e-9 else 0.01)
        hist.append({"t": sim.time, **errors(sim)})
    wall = time.perf_counter() - t0
    last = [h for h in hist if h["t"] > t_end - 0.1 + 1e-9]
    return {"kernel": kernel, "start": start, "calibrate_pressure_gradient": calibrate, "deep": deep, "ramp": ramp if start == "ramp" else 0.0, "n": sim.n,
            "at_t_end": hist[-1], "mean_last_0.1s": {k: float(np.mean([h[k] for h in last]))
                                                     for k in ("bottom", "profile", "profile_all")},
            "wall_clamps": sim.stats()["wall_clamps"], "steps": sim.stats()["steps"], "seconds": wall,
            "history": hist}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None)
    parser.add_argument("--deep", type=int, default=45)
    parser.add_argument("--ramp", type=float, default=1.0, help="gravity ramp duration [s]")
    parser.add_argument("--t-end", type=float, default=2.0)
    parser.add_argument("--kernels", nargs="+", default=["cubic", "wendland"])
    parser.add_argument("--starts", nargs="+", default=["ramp", "hydrostatic"])
    parser.add_argument("--calibrate", nargs="+", default=["off", "on"], choices=["off", "on"],
                        help="FluidParams.calibrate_pressure_gradient: runs without and/or with it")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    wp.config.quiet = True
    device = wp.get_device(args.device)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    meta = {"device": device.name if device.is_cuda else "cpu", "date": datetime.date.today().isoformat(),
            "warp": wp.__version__, "commit": commit, "width": 0.4, "height": 0.4}
    rows = []
    for kernel, start, cal in [(k, s, c) for c in args.calibrate for k in args.kernels for s in args.starts]:
        r = run(kernel, start, args.deep, args.ramp, args.t_end, device, cal == "on")
        rows.append(r)
        e, m = r["at_t_end"], r["mean_last_0.1s"]
        print(f"{kernel} {start} calibrate {cal}: t = {e['t']:.2f} s bottom {100 * e['bottom']:.2f}% profile "
              f"{100 * e['profile']:.2f}% (all {100 * e['profile_all']:.2f}%); last 0.1 s mean bottom "
              f"{100 * m['bottom']:.2f}% profile {100 * m['profile']:.2f}%; v_max {e['v_max']:.4f} m/s; "
              f"{r['seconds']:.0f} s", flush=True)
        if args.out:  # after every row: a long run stopped part way keeps what it measured
            os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
            with open(args.out, "w") as f:
                json.dump({"meta": meta, "rows": rows}, f, indent=1)
    return rows


if __name__ == "__main__":
    main()
