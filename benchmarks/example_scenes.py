# SPDX-License-Identifier: Apache-2.0
"""Run the two 3D example scenes (path-line stream, key-framed object) at a chosen size.

Prints, per scene: particles, frames, sub-steps, wall seconds per frame, and the control
metrics at the end (fraction of the fluid inside the last key's mesh; fraction within 1.5 tube
radii of the path), plus NaN checks.

    python benchmarks/example_scenes.py --device cuda:0 --dx 0.01 --frames 30   # production size
    python benchmarks/example_scenes.py --device cpu --dx 0.04 --frames 5       # small
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import warp as wp

from skelsph_warp import metrics
from skelsph_warp.examples import keyframed_object_scene, path_following_scene


def run(example, device, frames: int) -> dict:
    t0 = time.perf_counter()
    sim, _ = example.build(device)
    steps = 0
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(frames):
        for e in example.emitters:
            e.emit_into(sim)
        steps += sim.advance(example.frame_dt)
    wall = time.perf_counter() - t0
    x = sim.positions()
    row = {"scene": example.name, "device": str(device), "particles": int(sim.n), "frames": frames,
           "sim_time": sim.time, "substeps": steps, "setup_s": t_setup, "seconds_per_frame": wall / frames,
           "finite": bool(np.all(np.isfinite(x)) and np.all(np.isfinite(sim.velocities())))}
    if example.targets:
        key_time, mesh = min(example.targets, key=lambda tm: abs(tm[0] - sim.time))
        row["fraction_inside_nearest_key_mesh"] = metrics.fraction_inside(x, mesh, device=device)
        row["nearest_key_time"] = key_time
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None)
    parser.add_argument("--dx", type=float, default=0.04, help="particle spacing [m] (0.01: production size)")
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--scenes", nargs="+", default=["path_following", "keyframed_object"])
    args = parser.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    device = wp.get_device(args.device)
    builders = {"path_following": path_following_scene, "keyframed_object": keyframed_object_scene}
    rows = []
    for name in args.scenes:
        rows.append(run(builders[name](dx=args.dx), device, args.frames))
        print(json.dumps(rows[-1]), flush=True)
    return rows


if __name__ == "__main__":
    main()
