# SPDX-License-Identifier: Apache-2.0
"""Wall time of a wedge (``skelsph_warp.sweep``) on a local Ray cluster.

A grid of control stiffness x adaptive mode on the default scene (path-line stream), run as
a sweep once per configuration: GPU wedges with each ``--gpus-per-wedge`` (1: one wedge per
GPU; 0.25: four small wedges share a GPU), and CPU wedges (``--device cpu``, or
``--cpu-baseline`` beside the GPU runs). Reported per configuration: the sweep's wall time,
the sum of the wedges' own run times (what one process running them one after another would
take, less its start-up), their ratio (the parallel speed-up), and the start of the local
cluster (``ray.init``). ``--serial-baseline`` also runs the same wedges one after another in
this process on the main device, without Ray (the loop a user would write by hand, doing what a
wedge task does: cache, metrics, preview). Before timing, one short run of each adaptive mode on each device
fills Warp's kernel cache, so compile time is reported apart and not inside the sweeps.

    python benchmarks/sweep_wall_time.py --device cpu --out benchmarks/results/cpu/sweep_wall_time.json
    python benchmarks/sweep_wall_time.py --device cuda:0 --gpus-per-wedge 1 0.25 --cpu-baseline \\
        --dx 0.02 --frames 20 --out benchmarks/results/h100/sweep_wall_time.json
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path


def _warm(scene: str, dx: float, modes, device: str) -> float:
    """One short run per adaptive mode on ``device``: compiles (or loads) every kernel the
    sweep's wedges use, so the timed sweeps find them in the cache."""
    from skelsph_warp import api

    t = time.perf_counter()
    for mode in modes:
        run = api.build(scene, device=device, scene={"dx": dx}, adaptive={"mode": mode}, output={"frames": 2})
        for _ in run.frames(2):
            pass
    return time.perf_counter() - t


def _serial(args, vary, device, folder) -> dict:
    """The same wedges one after another in this process, without Ray: each is
    ``sweep.run_wedge`` (cache, metrics, preview), the body of a sweep's Ray task."""
    from skelsph_warp import sweep

    the_plan = sweep.plan(args.scene, vary, overrides={"scene": {"dx": args.dx}}, frames=args.frames,
                          device="cpu" if device == "cpu" else "cuda")
    t = time.perf_counter()
    for w in the_plan.wedges:
        sweep.run_wedge({"index": w.index, "name": w.name, "folder": str(folder / w.name), "overrides": w.overrides,
                         "config": w.config.to_dict(), "source": None, "where": w.where, "gpu": device != "cpu"})
    return {"device": device, "wedges": len(the_plan.wedges), "wall_seconds": time.perf_counter() - t}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:N] (GPU wedges; Ray assigns the GPU)")
    parser.add_argument("--scene", default="default")
    parser.add_argument("--dx", type=float, default=0.04, help="particle spacing [m] (scene.dx)")
    parser.add_argument("--frames", type=int, default=10, help="frames per wedge, initial state included")
    parser.add_argument("--stiffness", type=float, nargs="+", default=[200.0, 400.0, 800.0, 1600.0])
    parser.add_argument("--adaptive", nargs="+", default=["none", "skeletal"])
    parser.add_argument("--gpus-per-wedge", type=float, nargs="+", default=[1.0])
    parser.add_argument("--cpu-baseline", action="store_true", help="also run the wedges as CPU wedges")
    parser.add_argument("--serial-baseline", action="store_true",
                        help="also run the wedges one after another in this process (no Ray)")
    parser.add_argument("--cpus", type=int, default=None, help="CPUs of the local cluster (default: all)")
    parser.add_argument("--out", required=True, help="JSON file to write (rewritten after each configuration)")
    args = parser.parse_args(argv)

    import ray
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    from skelsph_warp import sweep

    gpu = args.device.startswith("cuda")
    configs = [("cuda", g) for g in args.gpus_per_wedge] if gpu else []
    if not gpu or args.cpu_baseline:
        configs.append(("cpu", 1.0))
    vary = {"control.stiffness": args.stiffness, "adaptive.mode": args.adaptive}
    report = {"scene": args.scene, "dx": args.dx, "frames": args.frames,
              "wedges": len(args.stiffness) * len(args.adaptive), "vary": vary, "host": socket.gethostname(),
              "cpu_count": os.cpu_count(), "warp": wp.config.version, "ray": ray.__version__,
              "commit": os.environ.get("SKELSPH_COMMIT"), "date": time.strftime("%Y-%m-%d %H:%M"),
              "load_average": os.getloadavg(), "runs": []}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():
        out.write_text(json.dumps(report, indent=1) + "\n")

    devices = sorted({("cuda:0" if d == "cuda" else "cpu") for d, _ in configs})
    report["warm_seconds"] = {d: _warm(args.scene, args.dx, args.adaptive, d) for d in devices}
    if gpu:
        report["gpu_name"] = wp.get_device("cuda:0").name
    t = time.perf_counter()
    # the GPUs Warp sees, given to Ray explicitly (its own detection needs NVML)
    ray.init(address="local", num_cpus=args.cpus, num_gpus=wp.get_cuda_device_count() if gpu else 0,
             include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING, object_store_memory=sweep.LOCAL_OBJECT_STORE)
    report["ray_init_seconds"] = time.perf_counter() - t
    report["cluster"] = {k: v for k, v in ray.cluster_resources().items() if k in ("CPU", "GPU")}
    save()
    root = Path(tempfile.mkdtemp(prefix="skelsph_sweep_bench_"))
    try:
        for device, per_gpu in configs:
            folder = root / f"{device}_{per_gpu:g}"
            t = time.perf_counter()
            result = sweep.sweep(args.scene, folder, vary=vary, overrides={"scene": {"dx": args.dx}},
                                 frames=args.frames, device=device, gpus_per_wedge=per_gpu, sheet=False)
            wall = time.perf_counter() - t
            rows = result.rows
            serial = sum(r.get("run_seconds") or 0.0 for r in rows)
            wedge_wall = sum(r.get("wall_seconds") or 0.0 for r in rows)
            entry = {"device": device, "gpus_per_wedge": per_gpu if device == "cuda" else 0, "wall_seconds": wall,
                     "wedges_ok": len(result.ran), "wedges_failed": len(result.failed),
                     "sum_run_seconds": serial, "sum_wedge_wall_seconds": wedge_wall,
                     "speedup_over_serial_runs": serial / wall if wall > 0 else None,
                     "errors": [r["error"] for r in rows if r.get("error")],
                     "wedges": [{k: r.get(k) for k in ("wedge", "status", "particles", "substeps", "run_seconds",
                                                        "wall_seconds", "tracking_share", "device_name")}
                                for r in rows]}
            report["runs"].append(entry)
            save()
            what = f"{device}, {per_gpu:g} GPU per wedge" if device == "cuda" else "cpu"
            print(f"{what}: {len(rows)} wedges in {wall:.1f} s; their runs sum to "
                  f"{serial:.1f} s ({entry['speedup_over_serial_runs']:.2f}x)", flush=True)
        ray.shutdown()
        if args.serial_baseline:  # on the main device only (a serial CPU loop beside GPU runs is long)
            device = "cuda:0" if gpu else "cpu"
            report["serial"] = _serial(args, vary, device, root / "serial")
            save()
            print(f"serial on {device}, no Ray: {report['serial']['wedges']} wedges in "
                  f"{report['serial']['wall_seconds']:.1f} s", flush=True)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        shutil.rmtree(root, ignore_errors=True)
    save()
    print(f"ray.init {report['ray_init_seconds']:.1f} s; kernel warm-up {report['warm_seconds']}; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
