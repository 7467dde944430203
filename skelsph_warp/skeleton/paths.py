# SPDX-License-Identifier: Apache-2.0
"""Path-lines: the path-defining input of the thesis (section 4.1) as a skeleton, and tubes.

:func:`path_line_skeleton` resamples an animator's polyline to K nodes equally spaced in arc
length; each node's contour is a circle (2D) or a ring perpendicular to the path (3D) of the
tube radius, so that the contour weight w_r (eq. (4.2)) reads the tube's radius. Under path
guiding the skeletal particles are re-chosen every step as the fluid particles nearest each node
(section 4.3). :func:`tube_mesh` builds the closed tube around a 3D polyline (a guide mesh, a test
shape). The polyline helpers (tangents, rotation-minimising frames) serve the key-frames too.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from .. import _validate
from .graph import Skeleton


def path_line_skeleton(points, nodes: int = 16, radius: float | None = None, closed: bool = False,
                       dim: int | None = None, ring_points: int = 24) -> Skeleton:
    """A path-line resampled to ``nodes`` points equally spaced in arc length.

    Args:
        points: (n, 2) or (n, 3) polyline [m], n >= 2 distinct points.
        nodes: K >= 2 (>= 3 for a closed loop).
        radius: tube radius of the contours [m]; default 5 % of the path length.
        closed: treat the polyline as a loop (the last point joins the first).
        dim: 2 or 3; default 2 for (n, 2) input, else 3.
        ring_points: points per contour circle/ring.

    Open paths put nodes at s_k = k L / (K - 1) (both ends included), loops at s_k = k L / K.
    Contours: a circle of the radius in the xy plane (2D) or a ring perpendicular to the
    tangent (3D), so that the contour weight w_r reads the tube's radius.
    """
    arr = np.asarray(points) if not hasattr(points, "numpy") else points.numpy()
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise ValueError(f"points: expected a polyline of shape (n, 2) or (n, 3), got {arr.shape}")
    if dim is None:
        dim = 2 if arr.shape[1] == 2 else 3
    dim = _validate.dimension(dim)
    pts = _validate.points("points", arr, dim).astype(np.float64)
    pts = drop_repeats(pts)
    if closed and len(pts) > 2 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    if len(pts) < 2:
        raise ValueError(f"points: a path-line needs at least 2 distinct points, got {len(pts)}")
    k = _validate.integer("nodes", nodes, 3 if closed else 2)
    ring_points = _validate.integer("ring_points", ring_points, 3)
    loop = np.vstack([pts, pts[:1]]) if closed else pts
    seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s[-1])
    radius = 0.05 * length if radius is None else _validate.positive("radius", radius)
    targets = length * np.arange(k) / (k if closed else k - 1)
    nodes_xyz = np.stack([np.interp(targets, s, loop[:, d]) for d in range(3)], axis=1)
    tangents = polyline_tangents(nodes_xyz, closed)
    ang = 2.0 * np.pi * np.arange(ring_points) / ring_points
    if dim == 2:
        normals = np.tile([1.0, 0.0, 0.0], (k, 1))
        binormals = np.tile([0.0, 1.0, 0.0], (k, 1))
    else:
        normals, binormals = rotation_minimising_frames(tangents, closed)
    rings = nodes_xyz[:, None, :] + radius * (np.cos(ang)[None, :, None] * normals[:, None, :]
                                              + np.sin(ang)[None, :, None] * binormals[:, None, :])
    contours = [[np.vstack([r, r[:1]])] for r in rings]
    edges = np.stack([np.arange(k - 1), np.arange(1, k)], axis=1)
    if closed:
        edges = np.vstack([edges, [[k - 1, 0]]])
    return Skeleton(nodes_xyz, edges, np.arange(k), contours, np.full(k, radius), dim, "path",
                    None, tangents, closed)


def arc_length(points, closed: bool = False) -> np.ndarray:
    """Cumulative arc length at each point of a polyline [m] (the loop's closing segment
    added at the end for ``closed``)."""
    p = np.asarray(points, dtype=np.float64)
    if closed:
        p = np.vstack([p, p[:1]])
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def drop_repeats(pts: np.ndarray) -> np.ndarray:
    """``pts`` without consecutive exact repeats (a zero-length segment has no tangent)."""
    if len(pts) < 2:
        return pts
    keep = np.concatenate([[True], np.any(np.diff(pts, axis=0) != 0.0, axis=1)])
    return pts[keep]


def polyline_tangents(p: np.ndarray, closed: bool) -> np.ndarray:
    """Unit tangents by central differences (one-sided at open ends)."""
    if closed:
        d = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
    else:
        d = np.empty_like(p)
        d[1:-1] = p[2:] - p[:-2]
        d[0] = p[1] - p[0]
        d[-1] = p[-1] - p[-2]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    bad = n[:, 0] == 0.0  # a cusp: fall back to the forward segment
    if bad.any():
        fwd = np.roll(p, -1, axis=0) - p
        d[bad] = fwd[bad]
        n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.maximum(n, 1e-300)


def rotation_minimising_frames(t: np.ndarray, closed: bool):
    """Normals and binormals (K, 3) transported along unit tangents ``t`` without twisting:
    each normal is the previous one projected onto the plane normal to the next tangent (the
    first-order rotation-minimising transport; Wang et al. 2008's double reflection is the
    second-order one). On loops the holonomy twist is spread evenly so the frame closes."""
    k = len(t)
    helper = np.eye(3)[np.argmin(np.abs(t[0]))]
    n = np.zeros_like(t)
    n[0] = np.cross(t[0], helper)
    n[0] /= np.linalg.norm(n[0])
    for i in range(1, k):
        prev = n[i - 1] - np.dot(n[i - 1], t[i]) * t[i]
        norm = np.linalg.norm(prev)
        if norm < 1e-12:  # tangent reversed: keep any perpendicular
            prev = np.cross(t[i], np.eye(3)[np.argmin(np.abs(t[i]))])
            norm = np.linalg.norm(prev)
        n[i] = prev / norm
    if closed and k > 2:
        end = n[-1] - np.dot(n[-1], t[0]) * t[0]
        end /= max(np.linalg.norm(end), 1e-300)
        twist = math.atan2(np.dot(np.cross(end, n[0]), t[0]), np.dot(end, n[0]))
        for i in range(k):
            a = twist * i / k
            b = np.cross(t[i], n[i])
            n[i] = math.cos(a) * n[i] + math.sin(a) * b
    b = np.cross(t, n)
    return n, b


def tube_mesh(points, radius: float, sections: int = 16, closed: bool = False) -> trimesh.Trimesh:
    """A closed tube of ``radius`` [m] around a 3D polyline ``points`` [m]: rings of
    ``sections`` vertices on rotation-minimising frames, end caps on open paths, outward
    normals. A guide mesh for path-lines, and a test shape."""
    pts = _validate.points("points", points, 3).astype(np.float64)
    pts = drop_repeats(pts)
    radius = _validate.positive("radius", radius)
    sections = _validate.integer("sections", sections, 3)
    if len(pts) < 2:
        raise ValueError("points: a tube needs at least 2 distinct points")
    tangents = polyline_tangents(pts, closed)
    normals, binormals = rotation_minimising_frames(tangents, closed)
    ang = 2.0 * np.pi * np.arange(sections) / sections
    rings = (pts[:, None, :] + radius * (np.cos(ang)[None, :, None] * normals[:, None, :]
                                         + np.sin(ang)[None, :, None] * binormals[:, None, :]))
    n = len(pts)
    verts = rings.reshape(-1, 3)
    faces = []
    seg = n if closed else n - 1
    j = np.arange(sections)
    jn = (j + 1) % sections
    for i in range(seg):
        a, b = i * sections, ((i + 1) % n) * sections
        faces.append(np.stack([a + j, b + jn, b + j], axis=1))
        faces.append(np.stack([a + j, a + jn, b + jn], axis=1))
    if not closed:
        c0, c1 = len(verts), len(verts) + 1
        verts = np.vstack([verts, pts[0], pts[-1]])
        faces.append(np.stack([np.full(sections, c0), jn, j], axis=1))
        last = (n - 1) * sections
        faces.append(np.stack([np.full(sections, c1), last + j, last + jn], axis=1))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh
