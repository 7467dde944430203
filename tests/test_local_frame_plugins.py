# SPDX-License-Identifier: Apache-2.0
"""Plug-ins in a solver frame far from (0, 0, 0) (issue 16): SkeletalControl and
AdaptiveSmoothing declare ``local_frame`` and shift their key-frames and contours by
``sim.origin``, so a controlled, adapted scene at 1e4 m runs as the same scene at the origin."""

import numpy as np
import pytest

from skelsph_warp.adaptive import AdaptiveSmoothing
from skelsph_warp.contracts import ForceTermBase, SmoothingUpdateBase
from skelsph_warp.control import SkeletalControl
from skelsph_warp.scene import Scene
from skelsph_warp.skeleton import KeyframedSkeleton, path_line_skeleton
from skelsph_warp.solver import FluidParams, Simulation

DX, BLOB_R = 0.02, 0.12


def disc(radius, dx):
    g = np.stack(np.meshgrid(np.arange(-20, 21), np.arange(-20, 21)), axis=-1).reshape(-1, 2) * dx
    return g[np.linalg.norm(g, axis=1) <= radius + 1e-9]


def controlled_run(offset: float, device):
    """Key-framed object guiding of a 2D blob (ids stable) with skeletal adaptation, 0.4 s."""
    o = np.array([offset, offset])
    bar = np.array([[0.0, -0.08], [0.0, 0.08]])
    keys = KeyframedSkeleton([(0.0, bar + o), (0.2, bar + o), (0.6, bar + o + [0.15, 0.05])], nodes=3, radius=BLOB_R)
    sim = Simulation(Scene(dim=2, dx=DX, positions=disc(BLOB_R, DX) + o, walls="none"),
                     FluidParams(gravity=(0.0, 0.0)), device=device)
    control = SkeletalControl(keys, mode="object")
    sim.add_force(control)
    sim.set_smoothing_update(AdaptiveSmoothing.for_control(control, h_max_ratio=4.0))
    for _ in range(8):
        sim.advance(0.05)
        sim.smoothing_update.sync_contours(sim.time)
    return sim, control, o


def test_control_and_adaptation_far_from_the_origin(device):
    near, c_near, _ = controlled_run(0.0, device)
    far, c_far, o = controlled_run(1.0e4, device)
    assert np.all(far.origin[:2] > 0.99e4)  # the far run works in a shifted frame
    assert np.array_equal(c_far.skeletal_particles(), c_near.skeletal_particles())  # same particles chosen
    x_near, x_far = near.positions(), far.positions() - o
    moved = np.linalg.norm(x_near.mean(axis=0) - disc(BLOB_R, DX).mean(axis=0))
    assert moved > 0.05  # the control moved the blob
    err = np.abs(x_far - x_near).max()
    print(f"far - near: max position difference {err:.2e} m (dx {DX}), blob moved {moved:.3f} m")
    assert err < 0.05 * DX
    h_near = near.smoothing_length()
    assert h_near.max() > 1.2 * near.h0 and h_near.max() < 3.9 * near.h0  # adapted, inside its bounds
    assert np.allclose(far.smoothing_length(), h_near, rtol=0.02)
    assert np.allclose(c_far.tracking_error(), c_near.tracking_error(), atol=0.05 * DX)


def test_world_frame_plugins_are_refused_far_from_the_origin():
    o = np.array([1.0e4, 1.0e4])
    sim = Simulation(Scene(dim=2, dx=DX, positions=disc(BLOB_R, DX) + o, walls="none"),
                     FluidParams(gravity=(0.0, 0.0)), device="cpu")

    class WorldTerm(ForceTermBase):
        def bind(self, sim):
            pass

        def apply(self, sim):
            pass

    class WorldUpdate(SmoothingUpdateBase):
        def h_bounds(self, sim):
            return sim.h0, sim.h0

        def update(self, sim):
            pass

    with pytest.raises(ValueError, match=r"term: this simulation works in a local frame .* WorldTerm does not "
                                         r"declare local_frame = True"):
        sim.add_force(WorldTerm())
    with pytest.raises(ValueError, match=r"updater: this simulation works in a local frame .* WorldUpdate"):
        sim.set_smoothing_update(WorldUpdate())
    assert SkeletalControl.local_frame and AdaptiveSmoothing.local_frame
    path = path_line_skeleton(np.array([[0.0, 0.0], [0.1, 0.0]]) + o, nodes=3, radius=0.05)
    sim.add_force(SkeletalControl(path))  # declares it: accepted
