# SPDX-License-Identifier: Apache-2.0
"""Bit-identity check of every built-in scene: run each for a few frames at a coarse ``scene.dx``
on the CPU and save (``--write DIR``) or compare against (``--ref DIR``) the particle arrays.

A refactor that claims "behaviour unchanged" runs this once on the old commit (``--write``) and
once on the new one (``--ref``): positions, velocities, density, pressure, smoothing length,
ids and the skeletal flags after ``--frames`` frames must match bit for bit (NaNs compare by
their bits too).

    git worktree add /tmp/base <old commit>
    python3 -m venv /tmp/basevenv && /tmp/basevenv/bin/pip install -q /tmp/base
    /tmp/basevenv/bin/python benchmarks/bitcheck_scenes.py --write /tmp/bitref
    python benchmarks/bitcheck_scenes.py --ref /tmp/bitref
    python benchmarks/bitcheck_scenes.py --ref /tmp/bitref --fluid row_subcells=1   # a path pinned

Against a commit before ``FluidParams.row_subcells`` (whose 3D default, half-cell rows, sums in
another order) pin the old path with ``--fluid row_subcells=1``.

(A plain install of the old commit, not ``PYTHONPATH=/tmp/base``: with an editable install of
the new tree in the environment, ``skelsph_warp.kernels`` would still resolve to the new
``kernels/`` folder.)

Exits 1 when any scene differs (or is missing from the reference), 0 when all match.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

#: the coarse spacing [m] of each built-in scene for a CPU run of seconds (None: the scene's own)
COARSE_DX = {
    "akde_dam_break": 0.0146,
    "dam_break_2d": 0.0146,
    "dam_break_3d": 0.0292,
    "default": None,
    "deforming_column": None,
    "hydrostatic_tank": 0.02,
    "keyframed_c": None,
    "keyframed_torus": None,
    "paddle": 0.02,
    "pour_into_glass": None,
    "spheric_test2": 0.08,
    "lobovsky_dam_break": 0.03,
}

#: more runs of a built-in scene with other solver paths: name -> (scene, tables over it)
VARIANTS = {
    "dam_break_2d+continuity": ("dam_break_2d", {"fluid": {"density": "continuity"}}),
    "dam_break_2d+hashgrid": ("dam_break_2d", {"fluid": {"neighbor_search": "hashgrid"}}),
    "hydrostatic_tank+no_slip": ("hydrostatic_tank", {"fluid": {"wall_velocity": "no_slip", "viscosity": "laminar"}}),
}

ARRAYS = ("positions", "velocities", "density", "pressure", "smoothing_length", "ids", "skeletal_flags")


def run_scene(name: str, frames: int, dx: float | None, fluid: dict | None = None) -> dict[str, np.ndarray]:
    """The arrays after ``frames`` frames; ``fluid``: keys over the run's ``[fluid]`` table."""
    import skelsph_warp

    scene, tables = VARIANTS.get(name, (name, {}))
    dx = COARSE_DX.get(scene) if dx is None else dx
    tables = {**tables, "scene": {"dx": dx}} if dx is not None else dict(tables)
    if fluid:
        tables["fluid"] = {**tables.get("fluid", {}), **fluid}
    run = skelsph_warp.build(scene, device="cpu", **tables)
    for _ in range(frames):
        run.advance_frame()
    sim = run.sim
    return {key: np.ascontiguousarray(getattr(sim, key)()) for key in ARRAYS}


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def main(argv=None) -> int:
    from skelsph_warp.config import builtin_scenes

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", type=Path, help="save the arrays to DIR (one .npz a scene)")
    mode.add_argument("--ref", type=Path, help="compare against the arrays saved in DIR")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--scenes", nargs="*", default=None,
                   help="built-in scene names or VARIANTS keys (default: all of both)")
    p.add_argument("--fluid", nargs="*", default=[], metavar="KEY=VALUE",
                   help="[fluid] keys over every scene's, e.g. row_subcells=1 (a value is read as JSON, else "
                        "as a string)")
    args = p.parse_args(argv)
    fluid = {}
    for item in args.fluid:
        key, sep, value = item.partition("=")
        if not sep or not key:
            p.error(f"--fluid: expected KEY=VALUE, got {item!r}")
        try:
            fluid[key] = json.loads(value)
        except json.JSONDecodeError:
            fluid[key] = value

    names = args.scenes or sorted(builtin_scenes()) + list(VARIANTS)
    failed = []
    for name in names:
        start = time.perf_counter()
        arrays = run_scene(name, args.frames, None, fluid)
        took = time.perf_counter() - start
        n = len(arrays["ids"])
        if args.write is not None:
            args.write.mkdir(parents=True, exist_ok=True)
            np.savez(args.write / f"{name}.npz", **arrays)
            print(f"{name}: {n} particles, {args.frames} frames, {took:.1f} s: written")
            continue
        ref_file = args.ref / f"{name}.npz"
        if not ref_file.is_file():
            print(f"{name}: no reference {ref_file}")
            failed.append(name)
            continue
        ref = np.load(ref_file)
        differ = [key for key in ARRAYS if not same_bits(arrays[key], ref[key])]
        print(f"{name}: {n} particles, {args.frames} frames, {took:.1f} s: "
              + ("bit-identical" if not differ else "DIFFERS in " + ", ".join(differ)))
        if differ:
            failed.append(name)
    if failed:
        print(f"{len(failed)} of {len(names)} scenes differ: {', '.join(failed)}")
        return 1
    if args.ref is not None:
        print(f"all {len(names)} scenes bit-identical")
    return 0


if __name__ == "__main__":
    sys.exit(main())
