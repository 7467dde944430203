# SPDX-License-Identifier: Apache-2.0
"""Cost of mesh colliders per sub-step against the same fluid in a plain tank.

Three runs at the same particle count and the same positions (3D open tank 1 x 0.6 x 0.5 m,
water 0.4 m deep; the collider runs remove the fluid inside the colliders first and the tank run
starts from what is left):

- ``box``: the tank only;
- ``static``: the tank and a static cube (0.12 m) standing in the water;
- ``static+moving``: both and a paddle (0.03 x 0.24 x 0.3 m) turning at 1 turn/s about a
  horizontal axis (xform samples at 24 fps; its wall particles move and are re-sorted every
  sub-step).

Each run: warm-up sub-steps (compiles, and on CUDA captures the graphs), then ``--steps``
sub-steps timed with ``Simulation.run_substeps`` between two device syncs, in ``--rounds``
interleaved rounds (the fastest counts). Prints and writes
(``--out DIR``) JSON: particles, wall particles, ms per sub-step, the overhead against ``box``;
``--kernels K`` adds each run's device ms per sub-step by kernel over K eager sub-steps (CUDA,
``throughput.substep_breakdown``): where a collider's cost goes.

    python benchmarks/collider_cost.py --device cpu --particles 20000
    python benchmarks/collider_cost.py --device cuda:0 --particles 1000000 --out results/colliders
"""

from __future__ import annotations

import argparse
import json
import os
import time

import sys

import numpy as np
import trimesh
import warp as wp

from skelsph_warp import motion as mo
from skelsph_warp.boundary import Collider, RigidMotion
from skelsph_warp.scene import Scene, fill_box
from skelsph_warp.solver import FluidParams, Simulation

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import substep_breakdown  # noqa: E402  (benchmarks/throughput.py)

TANK = np.array([1.0, 0.6, 0.5])
DEPTH = 0.4


def colliders(moving: bool) -> list:
    cube = Collider.from_mesh("cube", trimesh.creation.box(extents=(0.12, 0.12, 0.12)), translation=(0.3, 0.06, 0.25))
    out = [cube]
    if moving:
        times = np.arange(25) / 24.0
        mats = np.repeat(np.eye(4)[None], len(times), 0)
        for k, t in enumerate(times):
            mats[k, :3, :3] = mo.rotation_matrix(np.array([0.0, 0.0, -2.0 * np.pi * t]))
            mats[k, :3, 3] = (0.7, 0.22, 0.25)
        blade = trimesh.creation.box(extents=(0.03, 0.24, 0.3))
        out.append(Collider.from_mesh("paddle", blade, motion=RigidMotion.from_matrices(times, mats)))
    return out


def make_sim(dx: float, device, cols, positions=None) -> Simulation:
    x = fill_box([0, 0, 0], [TANK[0], DEPTH, TANK[2]], dx) if positions is None else positions
    scene = Scene(dim=3, dx=dx, positions=x, domain_lo=[0, 0, 0], domain_hi=TANK, walls="open_box",
                  expected_max_speed=2.0, colliders=cols)
    return Simulation(scene, FluidParams(), device=device)


def time_substeps(sim: Simulation, steps: int, warmup: int) -> float:
    sim.run_substeps(warmup)
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.run_substeps(steps)
    wp.synchronize_device(sim.device)
    return 1e3 * (time.perf_counter() - t0) / steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--particles", type=float, default=2.0e4, help="fluid particles (sets dx)")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the fastest round counts")
    ap.add_argument("--kernels", type=int, default=0, metavar="K",
                    help="CUDA: each run's device ms per sub-step by kernel over K eager sub-steps (0: none)")
    ap.add_argument("--out", default=None, help="folder for collider_cost.json")
    args = ap.parse_args(argv)
    wp.init()
    dx = float((TANK[0] * DEPTH * TANK[2] / args.particles) ** (1.0 / 3.0))
    moving = make_sim(dx, args.device, colliders(True))
    kept = moving.positions()
    static = make_sim(dx, args.device, colliders(False), kept)
    box = make_sim(dx, args.device, [], kept)
    result = {"device": str(wp.get_device(args.device)), "dx": dx, "particles": int(box.n),
              "removed_inside_colliders": int(moving.removed_inside_colliders), "steps": args.steps, "runs": {}}
    runs = (("box", box), ("static", static), ("static+moving", moving))
    best = {name: float("inf") for name, _ in runs}
    for r in range(args.rounds):  # interleaved, so a busy machine slows every variant alike
        for name, sim in runs:
            assert sim.n == box.n
            best[name] = min(best[name], time_substeps(sim, args.steps, args.warmup if r == 0 else 0))
    for name, sim in runs:
        result["runs"][name] = {"ms_per_substep": best[name], "wall_particles": int(sim.boundaries.count),
                                "collider_corrections": int(sim.stats()["collider_corrections"])}
        if args.kernels > 0 and wp.get_device(args.device).is_cuda:
            kernels = substep_breakdown(sim, args.device, args.kernels)
            result["runs"][name]["kernels_ms"] = kernels
            result["runs"][name]["kernels_total_ms"] = sum(kernels.values())
    base = result["runs"]["box"]["ms_per_substep"]
    for run in result["runs"].values():
        run["overhead"] = run["ms_per_substep"] / base - 1.0
    print(json.dumps(result, indent=1))
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "collider_cost.json"), "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
