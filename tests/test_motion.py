# SPDX-License-Identifier: Apache-2.0
"""The host motion library (skelsph_warp/motion.py) and its device twin (kernels/keyframes.py)."""

import math

import numpy as np
import pytest
import trimesh.transformations as tf
import warp as wp

from skelsph_warp import motion
from skelsph_warp.kernels import keyframes as kf


@wp.kernel
def _evaluate_keyframes(p0: wp.array(dtype=wp.vec3), m0: wp.array(dtype=wp.vec3), p1: wp.array(dtype=wp.vec3),
                        m1: wp.array(dtype=wp.vec3), u: wp.array(dtype=float), span: wp.array(dtype=float),
                        turn: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                        angle: wp.array2d(dtype=float)):
    i = wp.tid()
    x[i] = kf.hermite_position(p0[i], m0[i], p1[i], m1[i], u[i], span[i])
    v[i] = kf.hermite_velocity(p0[i], m0[i], p1[i], m1[i], u[i], span[i])
    lin = kf.segment_turn_angle(turn[i], u[i], span[i], 0)
    cub = kf.segment_turn_angle(turn[i], u[i], span[i], 1)
    angle[i, 0] = lin[0]
    angle[i, 1] = lin[1]
    angle[i, 2] = cub[0]
    angle[i, 3] = cub[1]


def test_device_hermite_equals_host(device):
    """Positions, velocities and turn angles of kernels/keyframes.py (float32) equal the
    float64 host library to rtol 1e-5 with an absolute floor of 1e-5 of each quantity's scale."""
    n = 64
    rng = np.random.default_rng(3)
    p0, m0, p1, m1, turn = (rng.uniform(-2.0, 2.0, (n, 3)) for _ in range(5))
    u = np.concatenate([[0.0, 1.0, 0.5], rng.uniform(0.0, 1.0, n - 3)])
    span = rng.uniform(0.2, 3.0, n)
    arr = lambda a, t=wp.vec3: wp.array(a, dtype=t, device=device)  # noqa: E731
    x, v = wp.zeros(n, dtype=wp.vec3, device=device), wp.zeros(n, dtype=wp.vec3, device=device)
    angle = wp.zeros((n, 4), dtype=float, device=device)
    wp.launch(_evaluate_keyframes, n, (arr(p0), arr(m0), arr(p1), arr(m1), arr(u, float), arr(span, float),
                                       arr(turn), x, v, angle), device=device)
    hx, hv = motion.hermite(p0, m0, p1, m1, u[:, None], span[:, None])
    h = np.array([motion.hermite_basis(uk) for uk in u])
    d = np.array([motion.hermite_rate_basis(uk) for uk in u])
    r0, r1, total = turn[:, 0], turn[:, 1], turn[:, 2]
    cubic_angle = h[:, 1] * span * r0 + h[:, 2] * total + h[:, 3] * span * r1
    cubic_rate = (d[:, 1] * span * r0 + d[:, 2] * total + d[:, 3] * span * r1) / span
    host_angle = np.stack([u * total, total / span, cubic_angle, cubic_rate], axis=1)
    for got, want in ((x.numpy(), hx), (v.numpy(), hv), (angle.numpy(), host_angle)):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5 * np.abs(want).max())


def test_hermite_hits_keys_rates_and_differentiates():
    p0, m0, p1, m1 = np.array([0.0, 1.0, 2.0]), np.array([1.0, -1.0, 0.5]), np.array([3.0, 0.0, -1.0]), np.zeros(3)
    span = 0.8
    x0, v0 = motion.hermite(p0, m0, p1, m1, 0.0, span)
    x1, v1 = motion.hermite(p0, m0, p1, m1, 1.0, span)
    np.testing.assert_allclose([x0, v0, x1, v1], [p0, m0, p1, m1], atol=1e-15)
    eps = 1e-6
    for u in (0.2, 0.5, 0.9):
        xa, _ = motion.hermite(p0, m0, p1, m1, u - eps, span)
        xb, _ = motion.hermite(p0, m0, p1, m1, u + eps, span)
        np.testing.assert_allclose(motion.hermite(p0, m0, p1, m1, u, span)[1], (xb - xa) / (2 * eps * span), rtol=1e-7)
    x, v = motion.lerp(p0, p1, 0.25, span)
    np.testing.assert_allclose(x, 0.75 * p0 + 0.25 * p1)
    np.testing.assert_allclose(v, (p1 - p0) / span)


def test_catmull_rom_tangents_and_key_segments():
    t = np.array([0.0, 0.5, 2.0, 2.25])
    a, b = np.array([1.0, 2.0, 3.0]), np.array([-0.5, 0.25, 4.0])
    p = a + t[:, None] * b  # a straight line at constant speed: every rate is b
    np.testing.assert_allclose(motion.catmull_rom_tangents(t, p), np.broadcast_to(b, p.shape), atol=1e-14)
    q = np.stack([t**2, t, 0 * t], axis=1)  # non-uniform central difference of t^2 at t1
    assert motion.catmull_rom_tangents(t, q)[1, 0] == pytest.approx((2.0**2 - 0.0) / 2.0)
    assert np.all(motion.catmull_rom_tangents(t[:1], p[:1]) == 0.0)
    assert motion.key_segment(t, -1.0) == (0, 0.0, True)
    assert motion.key_segment(t, 5.0) == (2, 1.0, True)
    assert motion.key_segment(t, 1.25) == (1, 0.5, False)
    assert motion.key_segment(t, 0.5) == (1, 0.0, False)
    assert motion.key_segment(t[:1], 3.0) == (0, 0.0, True)


def test_slerp_is_trimesh_slerp_at_a_constant_rate_the_short_way():
    rng = np.random.default_rng(5)
    for _ in range(5):
        q0, q1 = tf.random_quaternion(rng.random(3)), tf.random_quaternion(rng.random(3))
        total = 2.0 * math.acos(min(abs(float(np.dot(q0, q1))), 1.0))
        for u in (0.0, 0.3, 0.5, 1.0):
            q = motion.slerp(q0, q1, u)
            ref = tf.quaternion_slerp(q0, q1, u)
            np.testing.assert_allclose(q * np.sign(q[0] * ref[0] or 1.0), ref, atol=1e-12)
            # the rotation from q0 to q turns u of the way (angle between unit quaternions)
            turned = 2.0 * math.acos(min(abs(float(np.dot(q, q0 / np.linalg.norm(q0)))), 1.0))
            assert turned == pytest.approx(u * total, abs=1e-9)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(motion.slerp(q, -q, 0.5), q)  # the same rotation: no turn


def _random_rotation(rng):
    return tf.quaternion_matrix(tf.random_quaternion(rng.random(3)))[:3, :3]


def test_rigid_fit_recovers_a_rigid_motion_and_refuses_to_guess_about_a_line():
    rng = np.random.default_rng(11)
    pts = rng.normal(size=(30, 3))
    r, t = _random_rotation(rng), np.array([0.3, -1.0, 2.0])
    m = motion.rigid_fit(pts, pts @ r.T + t)
    np.testing.assert_allclose(m[:3, :3], r, atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], t, atol=1e-12)
    np.testing.assert_allclose(m[3], [0, 0, 0, 1])
    # a mirror image is fitted by a proper rotation, not a reflection
    mirror = pts * [1.0, 1.0, -1.0]
    assert np.linalg.det(motion.rigid_fit(pts, mirror)[:3, :3]) == pytest.approx(1.0)
    line = np.outer(np.linspace(0.0, 1.0, 5), [1.0, 0.0, 0.0])
    m = motion.rigid_fit(line, line @ r.T + t)
    np.testing.assert_allclose(m[:3, :3], np.eye(3))
    np.testing.assert_allclose(m[:3, 3], (line @ r.T + t).mean(0) - line.mean(0), atol=1e-12)
    # kabsch_rotation of centred sets, as node_rotations uses it
    a = pts - pts.mean(0)
    np.testing.assert_allclose(motion.kabsch_rotation(a, a @ r.T), r, atol=1e-12)


def test_rotation_part_and_align_vectors():
    """rotation_part strips scale and shear from an affine matrix (the transform keys' frames);
    align_vectors turns one direction onto another the short way, half a turn when opposite."""
    rng = np.random.default_rng(5)
    r = _random_rotation(rng)
    m = np.eye(4)
    m[:3, :3] = r @ np.array([[2.0, 0.3, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.5]])  # scale and shear
    m[:3, 3] = [1.0, 2.0, 3.0]
    q = motion.rotation_part(m)
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(q) == pytest.approx(1.0)
    np.testing.assert_allclose(motion.rotation_part(3.0 * r), r, atol=1e-12)
    assert np.linalg.det(motion.rotation_part(r @ np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)  # a mirror: proper
    for a, b in ((rng.normal(size=3), rng.normal(size=3)), ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]),
                 ([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]), ([0.0, 1.0, 0.0], [0.0, 1.0, 0.0])):
        a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
        turn = motion.align_vectors(a, b)
        np.testing.assert_allclose(turn @ a, b, atol=1e-12)
        np.testing.assert_allclose(turn @ turn.T, np.eye(3), atol=1e-12)
        angle = np.linalg.norm(motion.rotation_vector(turn[None])[0])
        assert angle == pytest.approx(math.acos(np.clip(a @ b, -1.0, 1.0)), abs=1e-7)  # the short way


def test_rotation_vector_and_matrix_are_inverse():
    rng = np.random.default_rng(2)
    vecs = rng.normal(size=(20, 3))
    vecs *= (rng.uniform(0.0, math.pi - 1e-3, 20) / np.linalg.norm(vecs, axis=1))[:, None]
    np.testing.assert_allclose(motion.rotation_vector(motion.rotation_matrix(vecs)), vecs, atol=1e-9)
    half = np.array([[0.0, math.pi, 0.0]])
    np.testing.assert_allclose(np.abs(motion.rotation_vector(motion.rotation_matrix(half))), half, atol=1e-7)


@pytest.mark.parametrize("interpolation", ["linear", "catmull-rom"])
def test_pose_track_hits_keys_slerps_between_and_stands_still_outside(interpolation):
    """What api.Run's guide mesh does: poses fitted (Kabsch) to each key's mesh vertices,
    hit exactly at the keys, rotation by slerp (half the turn half way), the centre on the
    chosen interpolation."""
    rng = np.random.default_rng(4)
    rest = rng.normal(size=(12, 3))
    centre = rest.mean(0)
    times = [0.0, 1.0, 3.0]
    turns = [0.0, 0.8, 2.0]  # about z
    shifts = [np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([1.0, 2.0, 0.0])]
    rot = [tf.rotation_matrix(a, [0, 0, 1])[:3, :3] for a in turns]
    keys = [(rest - centre) @ r.T + centre + s for r, s in zip(rot, shifts)]
    poses = [motion.rigid_fit(rest, k) for k in keys]
    track = motion.RigidPoseTrack(times, poses, centre, interpolation)
    for t, k in zip(times, keys):
        m = track.at(t)
        np.testing.assert_allclose(rest @ m[:3, :3].T + m[:3, 3], k, atol=1e-10)
    np.testing.assert_allclose(track.at(-5.0), track.at(0.0), atol=1e-12)
    np.testing.assert_allclose(track.at(9.0), track.at(3.0), atol=1e-12)
    m = track.at(0.5)
    angle = math.atan2(m[1, 0], m[0, 0])
    assert angle == pytest.approx(0.4, abs=1e-12)
    c = m[:3, :3] @ centre + m[:3, 3]
    pts = np.array([centre + s for s in shifts])
    if interpolation == "linear":
        np.testing.assert_allclose(c, 0.5 * (pts[0] + pts[1]), atol=1e-12)
    else:
        tangents = motion.catmull_rom_tangents(np.array(times), pts)
        np.testing.assert_allclose(c, motion.hermite(pts[0], tangents[0], pts[1], tangents[1], 0.5, 1.0)[0], atol=1e-12)
        assert abs(c[1] - centre[1]) > 1e-3  # the spline bends towards the third key; a chord would not
    with pytest.raises(ValueError, match="interpolation"):
        motion.RigidPoseTrack(times, poses, centre, "cubic")
    with pytest.raises(ValueError, match="poses"):
        motion.RigidPoseTrack(times, poses[:2], centre)


def test_guide_mesh_pose_follows_key_objects_else_fits_the_nodes():
    """The guide mesh's pose in a cache: the key objects' fitted poses where every key gives
    the mesh (same vertex count), else the rigid fit of the nodes to their rest positions."""
    rng = np.random.default_rng(7)
    rest = rng.normal(size=(10, 3))
    nodes0 = rng.normal(size=(5, 3))
    turn = tf.rotation_matrix(0.6, [0, 1, 0])[:3, :3]

    def nodes(t):  # the nodes turn by 0.6 rad about y and move by t along x
        return nodes0 @ turn.T * min(t, 1.0) + nodes0 * (1.0 - min(t, 1.0)) + [t, 0.0, 0.0] if t else nodes0

    keys = [(0.0, rest), (2.0, rest @ turn.T + [0.0, 0.0, 3.0])]
    tracked = motion.GuideMeshPose(rest, nodes, 0.0, keys)
    assert tracked.track is not None
    m = tracked.at(2.0)
    np.testing.assert_allclose(rest @ m[:3, :3].T + m[:3, 3], keys[1][1], atol=1e-10)  # on the key object
    np.testing.assert_allclose(tracked.at(0.0), np.eye(4), atol=1e-10)

    fitted = motion.GuideMeshPose(rest, nodes, 0.0, [(0.0, rest), (2.0, rest[:4])])  # a key of another mesh
    assert fitted.track is None
    np.testing.assert_allclose(fitted.at(3.0), motion.rigid_fit(nodes0, nodes(3.0)), atol=1e-12)
    given = nodes(3.0) + [0.0, 1.0, 0.0]
    np.testing.assert_allclose(fitted.at(3.0, given), motion.rigid_fit(nodes0, given), atol=1e-12)
    assert not np.allclose(fitted.at(3.0), tracked.at(3.0))
