# SPDX-License-Identifier: Apache-2.0
"""Concave level contours: their critical points as minor control points (thesis 6.2, Fig. 6-1).

The contour weight w_r (eq. (4.2)) cycles on elongated or concave contours (docs/adaptive_kernels.md);
the thesis' future-work section proposes a Reeb graph of each level contour, i.e. the critical
points of a function on it, as minor control points. :func:`contour_critical_points` finds the
extrema of the distance from a centre along a closed, ordered outline; :func:`minor_control_points`
moves each inward to the middle of the material there, with the local width [m].
"""

from __future__ import annotations

import numpy as np


def _planar_outline(contour, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, 2) coordinates of a closed, ordered contour in its own plane, the plane's origin and
    its (2, D) basis; a 3D contour is projected onto its best-fit plane."""
    p = np.asarray(contour, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3) or len(p) < 3:
        raise ValueError(f"{name}: expected an ordered closed outline of at least 3 points, shape (M, 2|3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: non-finite coordinate (NaN or inf) at point row {int(np.argwhere(~np.isfinite(p))[0][0])}")
    origin = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - origin, full_matrices=False)
    if sv[1] <= 1e-12 * max(sv[0], 1e-300):
        raise ValueError(f"{name}: degenerate outline (all points on one line); it needs an area")
    basis = vt[:2]
    return (p - origin) @ basis.T, origin, basis


def contour_critical_points(contour, centre=None) -> tuple[np.ndarray, np.ndarray]:
    """Critical points of the distance d(s) = |p(s) - c| along a closed, ordered level contour.

    The thesis (section 6.2, Fig. 6-1) proposes a Reeb graph of each level contour, i.e. the
    critical points of a function on it, as minor control points for concave contours; the
    function here is the distance from ``centre`` (default: the points' centroid) [m]. A run of
    equal distances (a plateau, e.g. an arc about c) counts once, at its middle point.

    Returns ``(indices, kinds)``: point indices into ``contour`` and +1 (local maximum) / -1
    (local minimum). Limitation: the outline must be ordered (consecutive points are neighbours,
    the last joins the first); an unordered point cloud gives meaningless extrema.
    """
    p = np.asarray(contour, dtype=np.float64)
    _planar_outline(p, "contour")
    c = p.mean(axis=0) if centre is None else np.asarray(centre, dtype=np.float64).reshape(-1)[: p.shape[1]]
    d = np.linalg.norm(p - c, axis=1)
    tol = 1e-9 * max(float(d.max()), 1e-300)
    # cyclic runs of (near-)equal distance
    start = int(np.argmax(np.abs(d - np.roll(d, 1)) > tol)) if np.any(np.abs(d - np.roll(d, 1)) > tol) else 0
    order = np.roll(np.arange(len(d)), -start)
    runs = [[order[0]]]
    for i in order[1:]:
        if abs(d[i] - d[runs[-1][-1]]) <= tol:
            runs[-1].append(i)
        else:
            runs.append([i])
    if len(runs) < 3:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    value = [d[r[0]] for r in runs]
    idx, kinds = [], []
    for k, r in enumerate(runs):
        before, after = value[k - 1], value[(k + 1) % len(runs)]
        if value[k] > before and value[k] > after:
            idx.append(r[len(r) // 2])
            kinds.append(1)
        elif value[k] < before and value[k] < after:
            idx.append(r[len(r) // 2])
            kinds.append(-1)
    return np.asarray(idx, np.int64), np.asarray(kinds, np.int64)


def minor_control_points(contour, centre=None, merge: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Minor control points of a concave level contour (thesis section 6.2): one per critical
    point of :func:`contour_critical_points`, moved along the outline's inward normal to the
    middle of the material there, with the local width.

    From each critical point p the inward normal ray meets the outline again at q; the minor
    point is (p + q) / 2 and the local width |q - p| [m]. Points closer than ``merge`` times
    their width are merged (the outer and inner extremum of one arm give one point).

    Returns ``(points (K, D), widths (K,))`` in the contour's coordinates. Limitations: planar
    outlines only (a 3D contour is taken in its best-fit plane); a ray that leaves the outline
    without meeting it again (an open contour) drops that critical point.
    """
    p = np.asarray(contour, dtype=np.float64)
    q2, origin, basis = _planar_outline(p, "contour")
    idx, _ = contour_critical_points(p, centre)
    area = 0.5 * np.sum(q2[:, 0] * np.roll(q2[:, 1], -1) - np.roll(q2[:, 0], -1) * q2[:, 1])
    m = len(q2)
    a, b = q2, np.roll(q2, -1, axis=0)  # edges a -> b
    points, widths = [], []
    for i in idx:
        t = q2[(i + 1) % m] - q2[i - 1]
        normal = np.array([-t[1], t[0]]) * (1.0 if area > 0 else -1.0)  # left of the tangent: inside if CCW
        normal /= max(np.linalg.norm(normal), 1e-300)
        # ray q2[i] + s normal against every edge not touching point i
        e = b - a
        denom = normal[0] * e[:, 1] - normal[1] * e[:, 0]
        w = a - q2[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
            u = (w[:, 0] * normal[1] - w[:, 1] * normal[0]) / denom
        ok = (np.abs(denom) > 1e-300) & (s > 1e-9) & (u >= 0.0) & (u <= 1.0)
        ok[[i - 1, i % m]] = False
        if not np.any(ok):
            continue
        width = float(s[ok].min())
        mid = q2[i] + 0.5 * width * normal
        if any(np.linalg.norm(mid - pt) < merge * min(width, wd) for pt, wd in zip(points, widths)):
            continue
        points.append(mid)
        widths.append(width)
    if not points:
        return np.zeros((0, p.shape[1])), np.zeros(0)
    return np.asarray(points) @ basis + origin, np.asarray(widths)
