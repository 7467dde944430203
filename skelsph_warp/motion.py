# SPDX-License-Identifier: Apache-2.0
"""Host motion library: key-frame interpolation and rigid motions, in float64 numpy.

One copy of the maths that key-framed skeletons (:class:`skelsph_warp.skeleton.KeyframedSkeleton`)
and guide-mesh poses (:class:`RigidPoseTrack`, :class:`GuideMeshPose`, used by
:class:`skelsph_warp.assembly.AssembledShot` for the USD cache) share:

- key segments: which key interval a time falls in, clamped before the first and after the last
  key (:func:`key_segment`);
- linear and cubic Hermite interpolation with Catmull-Rom tangents (Catmull & Rom 1974; the
  non-uniform form m_i = (p_{i+1} - p_{i-1}) / (t_{i+1} - t_{i-1}), one-sided at the ends),
  positions and their exact time derivative (:func:`lerp`, :func:`hermite`,
  :func:`catmull_rom_tangents`);
- rotations: axis-angle <-> matrix (Rodrigues), quaternion slerp (Shoemake 1985), the
  least-squares rotation between two point sets (Kabsch 1976) and the rigid transform built on it,
  the rotation part of an affine matrix (polar decomposition) and the smallest rotation between
  two directions.

The device twin of the Hermite interpolation is ``skelsph_warp.kernels.keyframes``
(``hermite_position``, ``hermite_velocity``, ``segment_turn_angle``), which the control's
target kernel evaluates every step; tests/test_motion.py checks the two agree to float32 rounding.
Quaternions are (w, x, y, z), as trimesh.transformations writes them.
"""

from __future__ import annotations

import math

import numpy as np


def key_segment(times: np.ndarray, t: float) -> tuple[int, float, bool]:
    """``(i, u, clamped)``: time ``t`` [s] lies at fraction ``u`` in [0, 1] of key interval
    [times[i], times[i+1]]. Before the first key (or with one key) ``(0, 0.0, True)``, after the
    last ``(len - 2, 1.0, True)``."""
    t = float(t)
    if len(times) == 1 or t <= times[0]:
        return 0, 0.0, True
    if t >= times[-1]:
        return len(times) - 2, 1.0, True
    i = int(np.searchsorted(times, t, side="right")) - 1
    dt = times[i + 1] - times[i]
    return i, (t - times[i]) / dt, False


def hermite_basis(u: float) -> tuple[float, float, float, float]:
    """Cubic Hermite basis (h00, h10, h01, h11) at ``u`` in [0, 1]."""
    return 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2


def hermite_rate_basis(u: float) -> tuple[float, float, float, float]:
    """d/du of :func:`hermite_basis`."""
    return 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u


def hermite(p0, m0, p1, m1, u: float, span: float):
    """Position and velocity of the cubic Hermite from ``p0`` (rate ``m0`` [/s]) to ``p1``
    (rate ``m1``) over ``span`` [s] at fraction ``u``: x = h00 p0 + h10 span m0 + h01 p1 +
    h11 span m1 and its time derivative. Arrays of any matching shape."""
    h00, h10, h01, h11 = hermite_basis(u)
    d00, d10, d01, d11 = hermite_rate_basis(u)
    x = h00 * p0 + h10 * span * m0 + h01 * p1 + h11 * span * m1
    v = (d00 * p0 + d10 * span * m0 + d01 * p1 + d11 * span * m1) / span
    return x, v


def lerp(p0, p1, u: float, span: float):
    """Position and (constant) velocity of the straight line from ``p0`` to ``p1`` over
    ``span`` [s] at fraction ``u``."""
    return (1.0 - u) * p0 + u * p1, (p1 - p0) / span


def catmull_rom_tangents(times: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rates [/s] at each key of values ``p`` (n_keys, ...) at ``times`` (n_keys,):
    (p_{i+1} - p_{i-1}) / (t_{i+1} - t_{i-1}) inside, one-sided differences at the ends, zero
    with a single key."""
    p = np.asarray(p, dtype=np.float64)
    m = np.zeros_like(p)
    if len(times) < 2:
        return m
    m[0] = (p[1] - p[0]) / (times[1] - times[0])
    m[-1] = (p[-1] - p[-2]) / (times[-1] - times[-2])
    if len(times) > 2:
        m[1:-1] = (p[2:] - p[:-2]) / (times[2:] - times[:-2]).reshape((-1,) + (1,) * (p.ndim - 1))
    return m


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """(..., 3) axis * angle of (..., 3, 3) rotations (angle in [0, pi])."""
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) * 0.5, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    sin = np.sin(angle)
    out = np.zeros(r.shape[:-2] + (3,))
    small = sin > 1e-6
    out[small] = axis[small] * (angle[small] / (2.0 * sin[small]))[:, None]
    near_pi = ~small & (angle > 1.0)  # half-turn: the axis from the symmetric part
    for idx in zip(*np.nonzero(near_pi)):
        b = (r[idx] + np.eye(3)) * 0.5
        k = int(np.argmax(np.diag(b)))
        a = b[:, k] / math.sqrt(max(b[k, k], 1e-300))
        out[idx] = a / np.linalg.norm(a) * angle[idx]
    return out


def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations of (..., 3) axis * angle vectors (Rodrigues)."""
    angle = np.linalg.norm(rotvec, axis=-1)
    axis = rotvec / np.maximum(angle, 1e-300)[..., None]
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def slerp(q0, q1, u: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) a fraction ``u`` of the way from ``q0`` to ``q1`` along the
    shorter great arc, at a constant angular rate (Shoemake 1985). Inputs need not be unit;
    nearly equal quaternions are returned as ``q0`` (the arc is below float64 resolution)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    if u == 0.0:
        return q0
    if u == 1.0:
        return q1
    d = float(np.dot(q0, q1))
    if abs(abs(d) - 1.0) < 1e-14:
        return q0
    if d < 0.0:  # q and -q are the same rotation: take the short way
        d, q1 = -d, -q1
    angle = math.acos(d)
    s = 1.0 / math.sin(angle)
    return math.sin((1.0 - u) * angle) * s * q0 + math.sin(u * angle) * s * q1


def kabsch_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The proper rotation R (det +1) minimising sum |R a_k - b_k|^2 for centred (n, 3) point
    sets ``a`` and ``b`` (Kabsch 1976: SVD of the cross-covariance, the smallest singular
    direction flipped where a reflection would fit better). Undetermined about the line for
    collinear points: callers check the spread first."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def rotation_part(m: np.ndarray) -> np.ndarray:
    """The rotation of an affine 4x4 (or 3x3) ``m``: the orthogonal factor of the polar
    decomposition of its 3x3 part (SVD), so scale and shear are removed; made proper (det +1)."""
    u, _, vt = np.linalg.svd(m[:3, :3])
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def align_vectors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3x3) taking unit vector ``a`` to unit vector ``b``: about a x b by
    the angle between them; a half-turn about some perpendicular of ``a`` when b = -a."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0.0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotation_matrix(perp / np.linalg.norm(perp) * math.pi)
    return rotation_matrix(axis / s * math.atan2(s, c))


def rigid_fit(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """4x4 rigid transform (column vectors) taking points ``p0`` closest to ``p1`` (n, 3)
    [m]: :func:`kabsch_rotation` about the centroids, then the centroid's translation. Only
    the translation where ``p0`` is (nearly) collinear, as a rotation about the line would be
    a guess."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    c0, c1 = p0.mean(axis=0), p1.mean(axis=0)
    r = np.eye(3)
    if len(p0) >= 3:
        spread = np.linalg.svd(p0 - c0, compute_uv=False)
        if spread[1] > 1e-6 * max(spread[0], 1e-300):
            r = kabsch_rotation(p0 - c0, p1 - c1)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = c1 - r @ c0
    return m


class RigidPoseTrack:
    """Rigid poses at key times, interpolated in between: the rotation by quaternion
    :func:`slerp`, the path of a reference point (``centre``, e.g. a mesh's centroid) like a
    skeleton's nodes, :func:`lerp` or cubic :func:`hermite` with :func:`catmull_rom_tangents`
    (``interpolation="catmull-rom"`` with more than two keys). Before the first and after the
    last key it stands still.

    Args:
        times: (n_keys,) increasing key times [s].
        poses: n_keys 4x4 rigid transforms (column vectors) [m], e.g. from :func:`rigid_fit`.
        centre: (3,) the point whose path is interpolated, in the rest frame [m].
        interpolation: ``"linear"`` or ``"catmull-rom"``.

    Limitation: the rotation turns at a constant rate between keys (slerp), so its angular
    velocity jumps at keys even with Catmull-Rom positions.
    """

    def __init__(self, times, poses, centre, interpolation: str = "linear"):
        import trimesh.transformations as tf

        if interpolation not in ("linear", "catmull-rom"):
            raise ValueError(f"interpolation: unknown value {interpolation!r} (choose from linear, catmull-rom)")
        self.times = np.asarray(times, dtype=np.float64)
        if len(self.times) == 0 or len(poses) != len(self.times):
            raise ValueError(f"poses: expected one 4x4 pose per key time ({len(self.times)}), got {len(poses)}")
        if np.any(np.diff(self.times) <= 0.0):
            raise ValueError("times: key times must be strictly increasing")
        self.quats = [tf.quaternion_from_matrix(m) for m in poses]
        self.centre = np.asarray(centre, dtype=np.float64)
        self.points = np.array([m[:3, :3] @ self.centre + m[:3, 3] for m in poses])
        self.cubic = interpolation == "catmull-rom" and len(self.times) > 2
        self.tangents = catmull_rom_tangents(self.times, self.points)

    def at(self, t: float) -> np.ndarray:
        """4x4 pose at time ``t`` [s]."""
        import trimesh.transformations as tf

        ts = self.times
        i, u, _ = key_segment(ts, t)
        j = min(i + 1, len(ts) - 1)
        r = tf.quaternion_matrix(slerp(self.quats[i], self.quats[j], u))[:3, :3]
        if self.cubic:
            c = hermite(self.points[i], self.tangents[i], self.points[j], self.tangents[j], u, ts[j] - ts[i])[0]
        else:
            c = (1.0 - u) * self.points[i] + u * self.points[j]
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = c - r @ self.centre
        return m


class GuideMeshPose:
    """The pose of a guide mesh that moves with a key-framed skeleton: a 4x4 rigid transform
    (column vectors, [m]) at any time, to write as the mesh's ``xformOp:transform``.

    Where the scene gives the object at each key (``targets``, every one with the rest mesh's
    vertex count), the poses fitted to them (:func:`rigid_fit`) are interpolated
    (:class:`RigidPoseTrack`: slerp, and ``interpolation`` for the centroid's path). Otherwise
    the pose at ``t`` is the rigid motion that best fits the skeleton's nodes at ``t`` to the
    nodes at ``rest_time``.

    Args:
        rest_vertices: (V, 3) the mesh at rest [m].
        node_positions: ``t -> (K, 3)`` node positions of the skeleton [m] (e.g.
            ``KeyframedSkeleton.positions``).
        rest_time: time at which the nodes are at rest [s] (the first key).
        targets: ``[(time, (V, 3) vertices)]``, the object at each key, or empty.
        interpolation: ``"linear"`` or ``"catmull-rom"``, the skeleton's.

    Limitation: the node fit is a least-squares rigid motion; a skeleton whose nodes deform
    (not a rigid key-frame) gives the mesh the best rigid pose, not the deformation.
    """

    def __init__(self, rest_vertices, node_positions, rest_time: float, targets=(), interpolation: str = "linear"):
        rest = np.asarray(rest_vertices, dtype=np.float64)
        self._node_positions = node_positions
        self._rest_time = float(rest_time)
        self._rest_nodes = None
        self.track = None  #: the :class:`RigidPoseTrack` of the targets, or None (fit to the nodes)
        targets = list(targets)
        if targets and all(len(v) == len(rest) for _, v in targets):
            poses = [rigid_fit(rest, np.asarray(v, dtype=np.float64)) for _, v in targets]
            self.track = RigidPoseTrack([t for t, _ in targets], poses, rest.mean(axis=0), interpolation)

    def at(self, t: float, nodes=None) -> np.ndarray:
        """4x4 pose at time ``t`` [s]; ``nodes``: the skeleton's nodes at ``t`` where the caller
        has them already (the node fit only)."""
        if self.track is not None:
            return self.track.at(float(t))
        if self._rest_nodes is None:
            self._rest_nodes = self._node_positions(self._rest_time)
        nodes = self._node_positions(t) if nodes is None else nodes
        return rigid_fit(self._rest_nodes, nodes)
