# SPDX-License-Identifier: Apache-2.0
"""Box scenes are bit-identical on the CPU to the solver before the boundary room
(``skelsph_warp/boundary/``): positions, velocities, density and pressure after a few frames
of the dam break (2D, 3D) and the hydrostatic tank, under each wall path (scatter and gather
sums, no-slip walls, continuity density, the HashGrid passes).

The reference arrays in ``tests/data/box_reference.npz`` were written by the solver before the
boundary room, at b4d5878 (fde5971 plus the held wall mass of issue 29), with
``python tests/test_box_reference.py --write`` under Warp 1.20.1 on x86-64; another Warp version may
round differently, so the test skips there (rewrite the references at b4d5878). Every case runs with
``FluidParams.row_subcells = 1``, the whole-cell rows of that solver (the 3D default, half-cell
rows, sums in another order: tests/test_row_subcells.py bounds the difference)."""

import os
import sys

import numpy as np
import pytest
import warp as wp

from skelsph_warp.scene import dam_break, hydrostatic_tank
from skelsph_warp.solver import FluidParams, Simulation

DATA = os.path.join(os.path.dirname(__file__), "data", "box_reference.npz")

CASES = {
    "dam_break_2d": (lambda: dam_break(dx=0.146 / 8, dim=2), {}),
    "dam_break_2d_gather_no_slip": (lambda: dam_break(dx=0.146 / 8, dim=2),
                                    {"wall_sums": "gather", "wall_velocity": "no_slip", "viscosity": "laminar"}),
    "dam_break_2d_hashgrid": (lambda: dam_break(dx=0.146 / 8, dim=2), {"neighbor_search": "hashgrid"}),
    "hydrostatic_tank_2d_continuity": (lambda: hydrostatic_tank(dx=0.4 / 10, dim=2), {"density": "continuity"}),
    "hydrostatic_tank_2d_ramp": (lambda: hydrostatic_tank(dx=0.4 / 10, dim=2),
                                 {"gravity_ramp": 0.05, "initial_pressure": "zero"}),
    "dam_break_3d": (lambda: dam_break(dx=0.146 / 5, dim=3), {}),
}
FRAMES, FRAME_DT = 3, 0.02


def run_case(name):
    make_scene, params = CASES[name]
    # the path of the solver the references were written by: rows trimmed by whole cells
    sim = Simulation(make_scene(), FluidParams(**{"row_subcells": 1, **params}), device="cpu")
    for _ in range(FRAMES):
        sim.advance(FRAME_DT)
    return {"x": sim.positions(), "v": sim.velocities(), "rho": sim.density(), "p": sim.pressure()}


@pytest.mark.parametrize("name", list(CASES))
def test_box_scene_bit_identical(name):
    ref = np.load(DATA)
    if "warp_version" in ref.files and str(ref["warp_version"]) != wp.config.version:
        pytest.skip(f"references written with Warp {ref['warp_version']}, this is {wp.config.version}")
    out = run_case(name)
    for key, arr in out.items():
        np.testing.assert_array_equal(arr, ref[f"{name}.{key}"], err_msg=f"{name}.{key}")


if __name__ == "__main__" and "--write" in sys.argv:
    arrays = {}
    for case in CASES:
        for key, arr in run_case(case).items():
            arrays[f"{case}.{key}"] = arr
    np.savez_compressed(DATA, warp_version=np.array(wp.config.version), **arrays)
    print("wrote", DATA, sum(a.nbytes for a in arrays.values()), "bytes")
