# SPDX-License-Identifier: Apache-2.0
"""The key-framed concave C (issue 12, the thesis' open problem Fig. 6-1, section 6.2 (a)):
``keyframed_object_scene(shape="c")`` builds it, its height Reeb graph sits in the C's hollow,
its minor control points in the material of both arms, and it runs."""

import math

import numpy as np
import pytest

from skelsph_warp.examples import keyframed_object_scene
from skelsph_warp.metrics import fraction_inside
from skelsph_warp.skeleton import c_shape_mesh


def test_c_shape_mesh_is_a_closed_c_of_the_stated_size():
    mesh = c_shape_mesh(outer_radius=0.25, inner_radius=0.13, height=0.36, opening=0.5 * math.pi, sections=96)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # three quarters of an annulus times the height (the arcs are polygons: volume a little less)
    exact = 0.75 * math.pi * (0.25**2 - 0.13**2) * 0.36
    assert 0.995 * exact < mesh.volume <= exact
    np.testing.assert_allclose(mesh.bounds[:, 1], [-0.18, 0.18], atol=1e-12)  # extruded along y (up)
    assert mesh.bounds[1, 0] == pytest.approx(0.25 * math.cos(0.25 * math.pi))  # open towards +x
    assert fraction_inside(np.array([[0.2, 0.0, 0.0], [0.0, 0.0, 0.0]]), mesh, device="cpu") == 0.0  # opening, hollow
    assert fraction_inside(np.array([[-0.19, 0.0, 0.0], [0.0, 0.1, 0.19]]), mesh, device="cpu") == 1.0  # back, arm
    for kwargs, name in (({"inner_radius": 0.3}, "inner_radius"), ({"opening": 0.0}, "opening"),
                         ({"opening": 7.0}, "opening"), ({"height": -1.0}, "height"), ({"sections": 2}, "sections")):
        with pytest.raises(ValueError, match=name):
            c_shape_mesh(**kwargs)


def _arc_frame(ex):
    # the C's axis after the builder centred its bounds at (0.5, 0.5, 0.5)
    return 0.5 - c_shape_mesh().bounds.mean(axis=0)


def test_c_scene_nodes_sit_in_the_hollow_and_minor_points_in_both_arms():
    plain = keyframed_object_scene(dx=0.06, shape="c")
    ex = keyframed_object_scene(dx=0.06, shape="c", minor_points=True)
    assert ex.name == "keyframed_c" and ex.scene.name == "keyframed_c"
    k = plain.skeleton.n_nodes
    axis = _arc_frame(ex)
    p = ex.skeleton.positions(0.0) - axis
    r = np.hypot(p[:, 0], p[:, 2])
    assert k == 8 and np.all(r[:k] < 0.13)  # the level centroids: in the hollow, off the material
    minor = p[k:]
    assert len(minor) >= 8
    r_minor, angle = r[k:], np.degrees(np.arctan2(minor[:, 2], minor[:, 0]))
    assert np.all((r_minor > 0.13) & (r_minor < 0.25))  # every minor node in the C's wall
    assert np.all(np.abs(angle) >= 45.0)  # not in the opening
    arm = np.abs(angle) < 135.0  # the arms, away from the back of the C
    assert np.any(arm & (angle > 0)) and np.any(arm & (angle < 0))  # both arms get control nodes
    # the fluid fills the C: every particle in its wall
    x = ex.scene.positions - axis
    rx = np.hypot(x[:, 0], x[:, 2])
    assert len(x) > 100 and np.all((rx > 0.13 - 1e-6) & (rx < 0.25 + 1e-6))


def test_c_scene_runs_with_minor_points_and_the_contour_reach():
    ex = keyframed_object_scene(dx=0.06, shape="c", minor_points=True, duration=0.6)
    sim, control = ex.build("cpu", control={"reach": "contour"})
    for _ in range(3):
        ex.advance_frame(sim)
    assert np.all(np.isfinite(sim.positions())) and np.all(np.isfinite(sim.velocities()))
    picks = control.skeletal_particles()
    assert np.all(picks >= 0) and len(np.unique(picks[8:])) > 4  # the minor nodes hold particles of their own
    assert np.all(control.region_radius.numpy() > 0.0)


def test_c_shape_and_mesh_are_exclusive_and_checked():
    with pytest.raises(ValueError, match="shape"):
        keyframed_object_scene(dx=0.06, shape="u")
    with pytest.raises(ValueError, match="shape"):
        keyframed_object_scene(dx=0.06, shape="c", mesh=c_shape_mesh())
