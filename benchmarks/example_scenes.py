# SPDX-License-Identifier: Apache-2.0
"""Run the two 3D example scenes (path-line stream, key-framed object) at a chosen size.

Each scene runs for its whole duration (or ``--frames`` frames) with the control on and,
with ``--baseline``, once more with the control off. Per run it reports particles, sub-steps,
wall time per frame and per sub-step, NaN checks and the control metrics:

- path following: share of the fluid within 1.5 tube radii of the path-line, share that is
  there or in the pool gathered at the path's end (within 1.25 pool radii plus 1.5 tube radii
  of it; the pool radius is that of a ball of the emitted volume), and the mean node
  tracking error, sampled during the run and at its end;
- key-framed object: share of the fluid inside the object's mesh at each key-frame time,
  and the mean node tracking error there;
- both: the detail kept (issue 5's metric 8), measured on the reference length h0 so that runs
  with fixed and adapted h compare on one scale: the share of kinetic energy in v - v~
  (v~ the low-pass velocity over 4 h0), the number of particle groups, and how many
  particles sit in small detached groups (at most 8 particles).

``--adaptive none skeletal`` runs each controlled case with fixed h and with the skeletal
particles' lengths adapted (thesis eq. 4.6, contours of the skeleton); ``all`` and ``sparse``
are AKDE on every / on sparse particles.

    python benchmarks/example_scenes.py --device cuda:0 --dx 0.01 0.005 --turns 0 45 --baseline --adaptive none skeletal --out results/h100
    python benchmarks/example_scenes.py --device cpu --dx 0.04 --frames 5       # small smoke run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np
import warp as wp

from skelsph_warp import metrics
from skelsph_warp.examples import keyframed_object_scene, path_following_scene


def _mean_tracking_error(control) -> float | None:
    if control is None:
        return None
    err = control.tracking_error()
    return float(np.nanmean(err)) if np.isfinite(err).any() else None


def _sample(example, sim, control, device) -> dict:
    x = sim.positions()
    out = {"time": round(sim.time, 6), "particles": int(sim.n), "tracking_error_mean": _mean_tracking_error(control)}
    if example.path is not None:
        tube = float(np.max(example.skeleton.radius))
        pool = (3.0 * example.control["sink_volume"] / (4.0 * math.pi)) ** (1.0 / 3.0)  # ball of the emitted fluid
        near = metrics.distance_to_path(x, example.path) < 1.5 * tube
        pooled = np.linalg.norm(x - example.path[-1], axis=1) < 1.25 * pool + 1.5 * tube
        out["fraction_within_1.5_tube_radii"] = float(near.mean()) if len(x) else 0.0
        out["fraction_on_path_or_pooled"] = float((near | pooled).mean()) if len(x) else 0.0
    if example.targets:
        key_time, mesh = min(example.targets, key=lambda tm: abs(tm[0] - sim.time))
        out["key_time"] = key_time
        out["fraction_inside_key_mesh"] = metrics.fraction_inside(x, mesh, device=device)
    if len(x):
        detail = metrics.detail_metrics(sim, h=sim.h0)
        out["small_scale_energy_fraction"] = detail["fraction"]
        out.update({k: detail[k] for k in ("groups", "largest", "small_groups", "small_group_particles",
                                            "detached_mass_fraction")})
        h = sim.smoothing_length()
        out["h_over_h0_max"] = float(h.max() / sim.h0)
    return out


def run(example, device, frames: int | None, controlled: bool = True, samples: int = 4,
        adaptive: str = "none") -> dict:
    """Run ``example`` on ``device``; metrics at each key time (object) or ``samples`` times (path)."""
    if frames is None:
        frames = int(math.ceil(example.duration / example.frame_dt - 1e-9))
    t0 = time.perf_counter()
    sim, control = example.build(device, controlled=controlled, adaptive=ADAPTIVE[adaptive])
    t_setup = time.perf_counter() - t0
    if example.targets:
        sample_frames = {max(0, round(t / example.frame_dt) - 1) for t, _ in example.targets}
    else:
        sample_frames = {max(0, round((s + 1) * frames / samples) - 1) for s in range(samples)}
    sample_frames.add(frames - 1)
    steps, wall, rows = 0, 0.0, []
    warm_steps, warm_wall = 0, 0.0  # frames after the first (which compiles and captures)
    for f in range(frames):
        t0 = time.perf_counter()
        k = example.advance_frame(sim)
        wp.synchronize_device(device)
        dt_wall = time.perf_counter() - t0
        steps += k
        wall += dt_wall
        if f > 0:
            warm_steps += k
            warm_wall += dt_wall
        if f in sample_frames:
            rows.append(_sample(example, sim, control, device))
    x, v = sim.positions(), sim.velocities()
    return {"scene": example.name, "controlled": controlled, "adaptive": adaptive, "device": str(device),
            "dx": example.scene.dx, "particles": int(sim.n), "frames": frames, "sim_time": sim.time,
            "substeps": steps, "setup_s": t_setup, "seconds_per_frame": wall / frames,
            "ms_per_substep": 1e3 * wall / max(steps, 1),
            "ms_per_substep_warm": 1e3 * warm_wall / max(warm_steps, 1),
            "cuda_graphs": bool(getattr(sim, "_graphs", None)), "max_speed": float(np.linalg.norm(v, axis=1).max(initial=0.0)),
            "finite": bool(np.all(np.isfinite(x)) and np.all(np.isfinite(v))), "samples": rows}


def _mean(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(vals)) if vals else None


def headline(rows) -> list:
    """Each adapted controlled run against the fixed-h run of the same scene and options.

    Per pair: the detail ratio (mean detached mass fraction over the samples, adapted / fixed;
    also the small-scale energy share), the tracking-error ratio (mean node tracking error) and
    the tracking shares (within the tube / inside the key mesh), and the cost ratio (wall
    seconds per frame). Goal of issue 12: detail >= 1.5x at tracking error <= 1.1x and cost <= 1.3x.
    """
    out = []
    fixed = {(r["scene"], r["dx"], json.dumps(r["options"], sort_keys=True)): r
             for r in rows if r["controlled"] and r["adaptive"] == "none"}
    share_keys = ("fraction_within_1.5_tube_radii", "fraction_inside_key_mesh")
    for r in rows:
        base = fixed.get((r["scene"], r["dx"], json.dumps(r["options"], sort_keys=True)))
        if not r["controlled"] or r["adaptive"] == "none" or base is None:
            continue
        item = {"scene": r["scene"], "dx": r["dx"], "options": r["options"], "adaptive": r["adaptive"],
                "particles": r["particles"]}
        for key, name in (("detached_mass_fraction", "detached_mass_fraction"),
                          ("small_scale_energy_fraction", "small_scale_energy_fraction"),
                          ("tracking_error_mean", "tracking_error")):
            a, b = _mean(r["samples"], key), _mean(base["samples"], key)
            item[name] = {"fixed": b, "adapted": a, "ratio": (a / b) if a is not None and b else None}
        for key in share_keys:
            a, b = _mean(r["samples"], key), _mean(base["samples"], key)
            if a is not None:
                item[key] = {"fixed": b, "adapted": a, "difference": a - b}
        item["cost"] = {"fixed_s_per_frame": base["seconds_per_frame"], "adapted_s_per_frame": r["seconds_per_frame"],
                        "ratio": r["seconds_per_frame"] / base["seconds_per_frame"]}
        d, t, c = item["detached_mass_fraction"]["ratio"], item["tracking_error"]["ratio"], item["cost"]["ratio"]
        item["goal_met"] = bool(d is not None and t is not None and d >= 1.5 and t <= 1.1 and c <= 1.3)
        out.append(item)
    return out


# AdaptiveSmoothing options per --adaptive choice (the solver's defaults otherwise)
ADAPTIVE = {"none": None, "skeletal": {"mode": "skeletal"}, "all": {"mode": "all"},
            "sparse": {"mode": "sparse"}}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None)
    parser.add_argument("--dx", type=float, nargs="+", default=[0.04],
                        help="particle spacings [m] (0.01 and 0.005: production sizes, 1e4-3e5 particles)")
    parser.add_argument("--frames", type=int, default=None, help="frames per run (default: the scene's duration)")
    parser.add_argument("--scenes", nargs="+", default=["path_following", "keyframed_object"],
                        choices=["path_following", "keyframed_object"])
    parser.add_argument("--baseline", action="store_true", help="also run each scene with the control off")
    parser.add_argument("--turns", type=float, nargs="+", default=[0.0],
                        help="key-framed object: turns about the vertical over its motion [deg]; a turning "
                             "object also runs with follow_rotation off")
    parser.add_argument("--no-unfollowed", action="store_true",
                        help="a turning object runs with follow_rotation on only")
    parser.add_argument("--adaptive", nargs="+", default=["none"], choices=list(ADAPTIVE),
                        help="smoothing-length modes of the controlled runs (none: fixed h)")
    parser.add_argument("--out", default=None, help="folder for example_scenes<tag>_<device>.json")
    parser.add_argument("--tag", default="", help="file-name tag, e.g. _headline")
    parser.add_argument("--duration", type=float, default=None,
                        help="key-framed object: seconds of key-framed motion (a short one with --turns "
                             "makes the fast-turning detail scene)")
    args = parser.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    device = wp.get_device(args.device)
    builders = {"path_following": path_following_scene, "keyframed_object": keyframed_object_scene}
    cases = []  # (scene, builder kwargs, controlled, adaptive mode)
    for dx in args.dx:
        for name in args.scenes:
            variants = [{}]
            if name == "keyframed_object":
                variants = []
                extra = {} if args.duration is None else {"duration": args.duration}
                for turn in args.turns:
                    variants.append({"turn": math.radians(turn), **extra})
                    if turn != 0.0 and not args.no_unfollowed:
                        variants.append({"turn": math.radians(turn), "follow_rotation": False, **extra})
            for mode in args.adaptive:
                for kw in variants:
                    cases.append((name, dict(kw, dx=dx), True, mode))
            if args.baseline:
                cases.append((name, {"dx": dx}, False, "none"))
    meta = {"device": device.name if device.is_cuda else "cpu", "commit": os.environ.get("SKELSPH_COMMIT"),
            "date": time.strftime("%Y-%m-%d"), "warp": wp.config.version}
    rows = []
    for name, kw, controlled, mode in cases:
        row = run(builders[name](**kw), device, args.frames, controlled, adaptive=mode)
        row["options"] = {k: v for k, v in kw.items() if k != "dx"}
        rows.append(row)
        print(json.dumps(row), flush=True)
        if args.out:  # after every run: a long series cut short keeps what it measured
            os.makedirs(args.out, exist_ok=True)
            name = f"example_scenes{args.tag}_{device.alias.replace(':', '')}.json"
            with open(os.path.join(args.out, name), "w") as fh:
                json.dump({"meta": meta, "headline": headline(rows), "runs": rows}, fh, indent=1)
    for item in headline(rows):
        print("headline", json.dumps(item), flush=True)
    return rows


if __name__ == "__main__":
    main()
