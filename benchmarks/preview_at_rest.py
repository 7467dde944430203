# SPDX-License-Identifier: Apache-2.0
"""Preview of a fluid at rest that fills a walled box wall to wall: how fast does it move?

A box builder scene, the fluid filling the open box from wall to wall (default 0.6 x 0.15 x 0.3 m
at dx 0.02: 15 layers across z, which 2 and 4 do not divide), run as the final run and as the
preview at each factor. Records per run the particle count, the fluid's mass, c0, the largest
|v| over the first ``--substeps`` sub-steps and the largest per frame over ``--seconds`` of
frames. A fluid at rest should stay near rest in the preview as in the final run::

    python benchmarks/preview_at_rest.py --device cpu --out benchmarks/results/cpu/preview_at_rest_cpu.json
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
from pathlib import Path

import numpy as np


def _box_run(hi, dx: float, factor, device: str):
    import skelsph_warp

    scene = {"builder": "box", "lo": [0.0] * len(hi), "hi": list(hi), "dx": dx}
    return skelsph_warp.build({"name": "box_at_rest", "scene": scene}, device=device, preview=factor)


def measure(hi, dx: float, factor, device: str, substeps: int, seconds: float) -> dict:
    run = _box_run(hi, dx, factor, device)
    sim = run.sim
    first = 0.0
    for _ in range(substeps):
        sim.run_substeps(1)
        first = max(first, float(np.linalg.norm(sim.state.v.numpy()[: sim.n], axis=1).max()))
    run = _box_run(hi, dx, factor, device)
    mass = float(run.snapshot()["mass"].sum())
    per_frame = max(float(np.linalg.norm(f["velocities"], axis=1).max())
                    for f in run.frames(int(round(seconds * run.fps)) + 1))
    return {"factor": factor, "dx": float(run.scene.dx), "particles": int(run.sim.n), "mass_kg": mass,
            "c0": float(run.sim.c0), "max_speed_first_substeps": first, "max_speed_per_frame": per_frame}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--hi", type=float, nargs="+", default=[0.6, 0.15, 0.3], help="box corner [m] (lo is 0)")
    p.add_argument("--dx", type=float, default=0.02, help="final run's spacing [m]")
    p.add_argument("--factors", type=int, nargs="+", default=[2, 3, 4])
    p.add_argument("--substeps", type=int, default=200)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--out", required=True, help="JSON file to write")
    args = p.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    rows = []
    for factor in [None, *args.factors]:
        rows.append(measure(args.hi, args.dx, factor, args.device, args.substeps, args.seconds))
        r = rows[-1]
        print(f"{'final' if factor is None else f'preview {factor}'}: {r['particles']} particles, "
              f"{r['mass_kg']:.2f} kg, max |v| {r['max_speed_first_substeps']:.3g} m/s in {args.substeps} sub-steps, "
              f"{r['max_speed_per_frame']:.3g} m/s per frame over {args.seconds:g} s (c0 {r['c0']:.3g} m/s)",
              flush=True)
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parents[1],
                                capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = None
    import skelsph_warp

    doc = {"package": skelsph_warp.__file__, "hi": args.hi, "dx": args.dx, "substeps": args.substeps, "seconds": args.seconds, "device": args.device,
           "cpu": platform.processor() or platform.machine(), "commit": commit, "runs": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
