# SPDX-License-Identifier: Apache-2.0
"""Preview against final: cost and how closely the coarse preview follows the shot.

Runs a scene twice on one device, as the final run and as a preview (the shot at factor times
the particle spacing, ``skelsph_warp.build(..., preview=factor)``), after a short warm-up
so neither pays for Warp's compiling. Per frame it records the fluid's centre of mass, the
share within 1.5 tube radii of the path (path guiding) and, at the key times of a key-framed
scene, the share inside the object. Writes JSON::

    python benchmarks/preview.py --device cpu --out benchmarks/results/cpu/preview_cpu.json
    python benchmarks/preview.py --device cuda:0 --set scene.dx=0.01 --out preview_cuda0.json

Summary keys: ``seconds`` (wall), ``cpu_seconds`` and ``substeps`` of each run, ``cost_ratio``
and ``cpu_cost_ratio`` (final / preview), the final mass of each, the centroid gap (mean and max [m], and max in tube radii), the share on the path of
each run per frame and their largest difference.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import skelsph_warp  # noqa: E402
from skelsph_warp.cli import parse_overrides  # noqa: E402
from skelsph_warp.metrics import fraction_inside, fraction_near_path  # noqa: E402


def _measure(run, frames: int) -> dict:
    path = run.shot.path
    radius = float(np.mean(run.skeleton.radius)) if path is not None else None
    targets = run.shot.targets
    key_frames = {int(round(t * run.fps)): (t, mesh) for t, mesh in targets}
    out = {"frame": [], "time": [], "particles": [], "mass": [], "centroid": [], "on_path": [], "inside": {}}
    start, cpu = time.perf_counter(), time.process_time()
    for f in run.frames(frames):
        x, m = f["positions"].astype(np.float64), f["mass"].astype(np.float64)
        out["frame"].append(int(f["frame"]))
        out["time"].append(float(f["time"]))
        out["particles"].append(int(len(x)))
        out["mass"].append(float(m.sum()))
        out["centroid"].append((m @ x / m.sum()).tolist() if len(x) else [float("nan")] * x.shape[1])
        if path is not None:
            out["on_path"].append(fraction_near_path(x, path, 1.5 * radius) if len(x) else 0.0)
        if f["frame"] in key_frames:
            t, mesh = key_frames[f["frame"]]
            out["inside"][f"{t:g}"] = fraction_inside(x, mesh, device=run.device)
    out["seconds"] = time.perf_counter() - start
    out["cpu_seconds"] = time.process_time() - cpu  # this process's CPU time: steadier on a shared machine
    out["substeps"] = int(run.total_substeps)
    out["tube_radius"] = radius
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="default")
    p.add_argument("--device", default="cpu")
    p.add_argument("--factor", type=int, default=2, help="coarsening factor (dx' / dx)")
    p.add_argument("--frames", type=int, default=None, help="default: the scene's")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE")
    p.add_argument("--out", required=True, help="JSON file to write")
    args = p.parse_args(argv)
    tables = parse_overrides(args.set)

    warm = skelsph_warp.build(args.scene, device=args.device, preview=args.factor, **tables)
    list(warm.frames(3))  # compile every kernel both runs use
    results = {}
    for label, preview in (("preview", args.factor), ("final", None)):
        run = skelsph_warp.build(args.scene, device=args.device, preview=preview, **tables)
        frames = args.frames or run.frames_default
        results[label] = _measure(run, frames)
        print(f"{label}: {results[label]['particles'][-1]} particles, {results[label]['substeps']} sub-steps, "
              f"{results[label]['seconds']:.1f} s wall, {results[label]['cpu_seconds']:.1f} s CPU", flush=True)
    a, b = np.array(results["final"]["centroid"]), np.array(results["preview"]["centroid"])
    gap = np.linalg.norm(a - b, axis=1)
    summary = {
        "cost_ratio": results["final"]["seconds"] / results["preview"]["seconds"],
        "cpu_cost_ratio": results["final"]["cpu_seconds"] / results["preview"]["cpu_seconds"],
        "mass_kg": {"final": results["final"]["mass"][-1], "preview": results["preview"]["mass"][-1]},
        "centroid_gap_mean_m": float(np.nanmean(gap)),
        "centroid_gap_max_m": float(np.nanmax(gap)),
    }
    r = results["final"]["tube_radius"]
    if r:
        summary["centroid_gap_max_tube_radii"] = summary["centroid_gap_max_m"] / r
        share = np.array(results["final"]["on_path"]) - np.array(results["preview"]["on_path"])
        summary["on_path_max_difference"] = float(np.max(np.abs(share)))
    if results["final"]["inside"]:
        summary["inside_at_keys"] = {k: {"final": results["final"]["inside"][k], "preview": results["preview"]["inside"][k]}
                                     for k in results["final"]["inside"]}
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
    except OSError:
        commit = None
    import warp as wp

    doc = {"scene": args.scene, "overrides": tables, "factor": args.factor, "device": args.device,
           "device_name": wp.get_device(args.device).name, "cpu": platform.processor() or platform.machine(),
           "commit": commit, "summary": summary, "runs": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
