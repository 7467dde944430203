# SPDX-License-Identifier: Apache-2.0
"""Concave level contours: their critical points as minor control points (thesis 6.2, Fig. 6-1).

The contour weight w_r (eq. (4.2)) cycles on elongated or concave contours (docs/adaptive_kernels.md);
the thesis' future-work section proposes a Reeb graph of each level contour, i.e. the critical
points of a function on it, as minor control points. :func:`contour_critical_points` finds the
extrema of the distance from a centre along a closed, ordered outline that survive a persistence
threshold; :func:`minor_control_points` moves each inward to the centre of the largest disc that
fits in the material there, with the local width (that disc's diameter) [m].

Both are properties of the curve, not of its parametrisation: the same outline started at any
point, or walked the other way round, gives the same critical points and the same minor points
(to float rounding; ``tests/test_adaptive.py`` checks every cyclic shift and the reversal).
"""

from __future__ import annotations

import numpy as np

from .. import _validate

#: default persistence threshold of :func:`contour_critical_points`, a fraction of the largest
#: distance from the centre: a min-max pair that differs by less is noise (e.g. the chords of a
#: sampled arc) and cancels
DEFAULT_PERSISTENCE = 0.05

#: default ``spacing`` of :meth:`~skelsph_warp.skeleton.Skeleton.with_minor_nodes` (minor points
#: along the medial line, at most this many local widths apart) [dimensionless]: chosen on the
#: key-framed C (docs/adaptive_kernels.md, "Minor points along the medial line"), where 1.5 held
#: the fluid rigidly (no small-scale energy left) and None left the arms' middles uncovered;
#: :func:`minor_control_points` itself defaults to None (critical points only)
DEFAULT_MEDIAL_SPACING = 2.0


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


def _distinct(p: np.ndarray) -> np.ndarray:
    """Indices of the points that differ from their cyclic predecessor (repeated points, e.g. a
    closing copy of the first, are dropped wherever the outline starts)."""
    keep = np.flatnonzero(np.any(p != np.roll(p, 1, axis=0), axis=1))
    return keep if len(keep) else np.arange(1)


def _lex_first(points: np.ndarray, candidates) -> int:
    """The candidate whose point is lexicographically smallest (x, then y, then z): a tie-break
    that depends on the points, not on where the outline starts or which way it runs."""
    candidates = list(candidates)
    keys = [tuple(points[c]) for c in candidates]
    return candidates[min(range(len(candidates)), key=keys.__getitem__)]


def contour_critical_points(contour, centre=None,
                            persistence: float = DEFAULT_PERSISTENCE) -> tuple[np.ndarray, np.ndarray]:
    """Critical points of the distance d(s) = |p(s) - c| along a closed, ordered level contour.

    The thesis (section 6.2, Fig. 6-1) proposes a Reeb graph of each level contour, i.e. the
    critical points of a function on it, as minor control points for concave contours; the
    function here is the distance from ``centre`` (default: the points' centroid) [m]. The
    outline is treated as a cycle, so the result does not depend on where it starts or which
    way it runs:

    - a run of (near-)equal distances (consecutive points within 1e-9 of the largest distance,
      a plateau such as an arc about c) is one value, its mean, at the run's middle point (of
      two middles, the lexicographically smaller point);
    - an extremum is kept when its persistence reaches ``persistence`` times the largest
      distance [dimensionless fraction]: for a maximum its prominence, the value minus the
      higher of the lowest values met walking either way until a higher one (for a minimum the
      mirror rule); the global maximum and minimum pair with each other, so a contour whose
      distances span less than the threshold (a round or a noisy round contour) has none. This
      is 1D persistence simplification: it cancels exactly the min-max pairs that differ by
      less, e.g. the chords of a sampled arc, and keeps minima and maxima alternating.
      Exactly equal values are ordered by the points' coordinates, not by their index.

    Returns ``(indices, kinds)``, in order along the outline from its lowest index: point
    indices into ``contour`` and +1 (local maximum) / -1 (local minimum). Limitation: the
    outline must be ordered (consecutive points are neighbours, the last joins the first); an
    unordered point cloud gives meaningless extrema.
    """
    p = np.asarray(contour, dtype=np.float64)
    _planar_outline(p, "contour")
    persistence = _validate.positive("persistence", persistence, allow_zero=True)
    none = np.zeros(0, np.int64), np.zeros(0, np.int64)
    keep = _distinct(p)
    q = p[keep]
    c = q.mean(axis=0) if centre is None else np.asarray(centre, dtype=np.float64).reshape(-1)[: p.shape[1]]
    d = np.linalg.norm(q - c, axis=1)
    scale = float(d.max())
    tol = 1e-9 * max(scale, 1e-300)
    # cyclic runs of (near-)equal distance: run k covers starts[k] .. starts[k + 1] - 1 (cyclic)
    starts = np.flatnonzero(np.abs(d - np.roll(d, 1)) > tol)
    if len(starts) < 2:
        return none  # constant distance: a circle about c
    m, n_runs = len(d), len(starts)
    value, rep = np.empty(n_runs), np.empty(n_runs, np.int64)
    for k in range(n_runs):
        run = (starts[k] + np.arange((starts[(k + 1) % n_runs] - starts[k]) % m)) % m
        value[k] = d[run].mean()
        mid = len(run) // 2
        rep[k] = run[mid] if len(run) % 2 else _lex_first(q, (run[mid - 1], run[mid]))
    # a strict total order on the runs: value, then the representative point's coordinates
    order = sorted(range(n_runs), key=lambda k: (value[k], tuple(q[rep[k]])))
    rank = np.empty(n_runs, np.int64)
    rank[order] = np.arange(n_runs)
    threshold = persistence * scale
    lo, hi = float(value.min()), float(value.max())
    idx, kinds = [], []
    for k in range(n_runs):
        before, after = rank[k - 1], rank[(k + 1) % n_runs]
        kind = 1 if rank[k] > before and rank[k] > after else -1 if rank[k] < before and rank[k] < after else 0
        if kind == 0:
            continue
        cols = []
        for step in (-1, 1):  # walk each way until a run beyond this one (higher for a maximum)
            j, extreme = (k + step) % n_runs, value[k]
            while j != k and kind * (rank[j] - rank[k]) < 0:
                extreme = min(extreme, value[j]) if kind > 0 else max(extreme, value[j])
                j = (j + step) % n_runs
            cols.append(extreme if j != k else (lo if kind > 0 else hi))  # global extremum: the other end
        prominence = value[k] - max(cols) if kind > 0 else min(cols) - value[k]
        if prominence >= threshold and prominence > 0.0:
            idx.append(int(keep[rep[k]]))
            kinds.append(kind)
    if not idx:
        return none
    o = np.argsort(idx, kind="stable")
    return np.asarray(idx, np.int64)[o], np.asarray(kinds, np.int64)[o]


def _segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance [m] from each point x (T, 2) to the nearest of the segments a -> b (E, 2)."""
    e = b - a
    ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
    w = x[:, None, :] - a[None, :, :]
    s = np.clip(np.einsum("tij,ij->ti", w, e) / ee, 0.0, 1.0)
    return np.linalg.norm(w - s[..., None] * e[None], axis=2).min(axis=1)


def medial_spacing(name: str, spacing) -> float:
    """``spacing`` of :func:`minor_control_points` checked: None or 0 -> 0.0 (off), else a finite
    number >= 1 [local widths]; ValueError naming ``name`` otherwise."""
    if spacing is None:
        return 0.0
    if isinstance(spacing, bool) or not isinstance(spacing, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number of local widths (or None / 0 for off), got {spacing!r}")
    spacing = float(spacing)
    if spacing == 0.0:
        return 0.0
    if not np.isfinite(spacing) or spacing < 1.0:
        raise ValueError(f"{name}: must be None / 0 (off) or a finite number of local widths >= 1, got {spacing!r}")
    return spacing


def _golden_depth(pt, normal, lo, hi, a, b) -> tuple[float, float]:
    """On the ray pt + t normal, t in [lo, hi]: the t of the largest distance D to the outline
    (edges a -> b) by golden-section search, and that D [m]."""
    def depth(t):
        return _segment_distance(pt + np.asarray(t, dtype=np.float64).reshape(-1, 1) * normal, a, b)

    g = 0.5 * (np.sqrt(5.0) - 1.0)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = depth(x1)[0], depth(x2)[0]
    for _ in range(48):  # golden section: the bracket shrinks to 1e-10 of its length
        if f1 < f2:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = depth(x2)[0]
        else:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = depth(x1)[0]
    best = 0.5 * (lo + hi)
    return best, float(depth(best)[0])


def _medial_fill(q2, sign, a, b, points, widths, spacing):
    """The medial-line points of :func:`minor_control_points` (``spacing``): farthest-point
    sampling of the outline samples' widest-disc centres, seeded with ``points``."""
    m = len(q2)
    e = b - a
    length = np.linalg.norm(e, axis=1)
    step = length.sum() / 256.0
    origins, normals, own = [], [], []
    for i in range(m):
        u_in, u_out = e[i - 1] / max(length[i - 1], 1e-300), e[i] / max(length[i], 1e-300)
        vn = sign * (np.array([-u_in[1], u_in[0]]) + np.array([-u_out[1], u_out[0]]))
        if np.linalg.norm(vn) < 1e-9:
            vn = u_out - u_in
        origins.append(q2[i])
        normals.append(vn / max(np.linalg.norm(vn), 1e-300))
        own.append((i - 1) % m)
        n_e = max(1, int(np.ceil(length[i] / step - 1e-9)))
        en = sign * np.array([-u_out[1], u_out[0]])
        for j in range(1, n_e):  # interior samples at j / n_e: the same set walked either way
            origins.append(a[i] + (j / n_e) * e[i])
            normals.append(en)
            own.append(-1 - i)
    o, nrm = np.asarray(origins), np.asarray(normals)
    # ray o + s n against every edge, not the edges the sample lies on
    denom = nrm[:, None, 0] * e[None, :, 1] - nrm[:, None, 1] * e[None, :, 0]
    w = a[None] - o[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        u = (w[..., 0] * nrm[:, None, 1] - w[..., 1] * nrm[:, None, 0]) / denom
    # u within 1e-9 of the edge's ends: a ray through a vertex meets one of its two edges, whichever
    # way rounding falls
    ok = (np.abs(denom) > 1e-300) & (s > 1e-9) & (u >= -1e-9) & (u <= 1.0 + 1e-9)
    for t_i, k in enumerate(own):
        if k >= 0:  # a vertex: its two edges
            ok[t_i, [k, (k + 1) % m]] = False
        else:
            ok[t_i, -1 - k] = False
    has_exit = ok.any(axis=1)
    exit_s = np.where(ok, s, np.inf).min(axis=1)
    o, nrm, exit_s = o[has_exit], nrm[has_exit], exit_s[has_exit]
    if not len(o):
        return [], []
    frac = np.linspace(0.0, 1.0, 33)
    tt = exit_s[:, None] * frac[None]  # (T, 33)
    depth = _segment_distance((o[:, None] + tt[..., None] * nrm[:, None]).reshape(-1, 2), a, b).reshape(tt.shape)
    scale = float(np.abs(q2).max())
    # the first sample within rounding of the largest (a plateau, e.g. a ray along a straight arm,
    # takes its nearest end)
    k = np.argmax(depth >= depth.max(axis=1, keepdims=True) - 1e-9 * scale, axis=1)
    rows = np.arange(len(o))
    radius = depth[rows, k]
    good = radius > 1e-9 * scale
    o, nrm, tt, k, radius = o[good], nrm[good], tt[good], k[good], radius[good]
    centres = o + tt[np.arange(len(o)), k][:, None] * nrm
    def gap(pt, width):  # how far each sample's disc reaches beyond the disc of a point, in its widths
        return (np.linalg.norm(centres - pt, axis=1) + radius - 0.5 * width) / width

    near = np.min([gap(pt, width) for pt, width in zip(points, widths)], axis=0)
    new_points, new_widths = [], []
    for _ in range(len(centres)):
        worst = np.round(near, 9)
        top = np.flatnonzero(worst == worst.max())
        c = _lex_first(centres, top) if len(top) > 1 else int(top[0])
        if near[c] <= 0.5 * spacing:
            break
        lo_t, hi_t = tt[c, max(k[c] - 1, 0)], tt[c, min(k[c] + 1, tt.shape[1] - 1)]
        best, r = _golden_depth(o[c], nrm[c], lo_t, hi_t, a, b)
        pt = o[c] + best * nrm[c]
        new_points.append(pt)
        new_widths.append(2.0 * r)
        near = np.minimum(near, gap(pt, 2.0 * r))
        near[c] = min(near[c], 0.0)
    return new_points, new_widths


def minor_control_points(contour, centre=None, merge: float = 0.25,
                         persistence: float = DEFAULT_PERSISTENCE,
                         spacing: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Minor control points of a concave level contour (thesis section 6.2): one per critical
    point of :func:`contour_critical_points`, moved inward to the middle of the material there,
    with the local width.

    From each critical point p a ray goes inward along the bisector of the two edges' inward
    normals (the normal on a smooth stretch, the corner's bisector at a corner) until it meets
    the outline again; on that chord the minor point is where the distance D to the outline is
    largest: the centre of the largest disc inside the material along the ray, whose diameter
    2 D is the local width [m]. On a wall of even thickness that is its middle; at the corner of
    an arm's square end it is the middle of the arm, half a width in from the end (a point on
    the ray nearer the corner would sit on the surface). The minor point is therefore at the
    local half-width D from the outline, inside it. Points closer than ``merge`` times the
    smaller width are merged into their mean point and mean width (the outer and inner extremum
    of one wall give one point; groups by single linkage, so a merged point lies within
    ``merge`` widths of a member); the result does not depend on where the outline starts or
    which way it runs.

    ``spacing`` (local widths [dimensionless]; None or 0: off) adds points along the material's
    medial line between the critical points, so that a long arm whose middle is far from every
    critical point is held too: the outline is sampled (every vertex, and each edge at steps of
    at most 1/256 of the perimeter), each sample is moved inward to the centre of its widest
    disc as above (on the edge's inward normal; the vertex's bisector at a vertex), and, starting
    from the critical points' minor points, the sample whose disc reaches farthest beyond every
    point's disc, in units of that point's width, is added (refined like the others) until every
    sample's disc lies within ``spacing / 2`` widths beyond a point's disc: along a wall of even
    width neighbouring points are then at most ``spacing`` widths apart (farthest-point order
    halves the gaps, so they come out between ``spacing / 4`` and ``spacing`` widths), and the
    small discs of the medial axis' branches into convex corners, which lie inside the disc of
    the point next to them, add none.
    A contour without critical points (round) still gets none. It must be at least 1 (closer
    points would overlap by more than half their width, and the corners' branches would get
    points of their own).

    Returns ``(points (K, D), widths (K,))`` in the contour's coordinates, widest first.
    Limitations: planar outlines only (a 3D contour is taken in its best-fit plane); a ray that
    leaves the outline without meeting it again (an open contour) drops that critical point;
    the largest D is found on 64 samples of the chord refined by a golden-section search, so on
    a chord with two near-equal widest places either may be taken.
    """
    p = np.asarray(contour, dtype=np.float64)
    q2_all, origin, basis = _planar_outline(p, "contour")
    merge = _validate.positive("merge", merge, allow_zero=True)
    spacing = medial_spacing("spacing", spacing)
    idx, _ = contour_critical_points(p, centre, persistence)
    keep = _distinct(p)
    where = {int(k): j for j, k in enumerate(keep)}
    q2 = q2_all[keep]
    m = len(q2)
    area = 0.5 * np.sum(q2[:, 0] * np.roll(q2[:, 1], -1) - np.roll(q2[:, 0], -1) * q2[:, 1])
    sign = 1.0 if area > 0 else -1.0  # the left of the walking direction is inside if CCW
    a, b = q2, np.roll(q2, -1, axis=0)  # edges a -> b
    e = b - a
    candidates = []
    for i in (where[int(k)] for k in idx):
        pt = q2[i]
        u_in, u_out = pt - q2[i - 1], q2[(i + 1) % m] - pt
        u_in /= max(np.linalg.norm(u_in), 1e-300)
        u_out /= max(np.linalg.norm(u_out), 1e-300)
        normal = sign * (np.array([-u_in[1], u_in[0]]) + np.array([-u_out[1], u_out[0]]))
        if np.linalg.norm(normal) < 1e-9:  # a needle tip: inward is back along it
            normal = u_out - u_in
        normal /= max(np.linalg.norm(normal), 1e-300)
        # ray pt + s normal against every edge not touching point i
        denom = normal[0] * e[:, 1] - normal[1] * e[:, 0]
        w = a - pt
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
            u = (w[:, 0] * normal[1] - w[:, 1] * normal[0]) / denom
        ok = (np.abs(denom) > 1e-300) & (s > 1e-9) & (u >= 0.0) & (u <= 1.0)
        ok[[i - 1, i % m]] = False
        if not np.any(ok):
            continue
        exit_s = float(s[ok].min())

        t = np.linspace(0.0, exit_s, 65)
        k = int(np.argmax(_segment_distance(pt + t[:, None] * normal, a, b)))
        best, radius = _golden_depth(pt, normal, t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)], a, b)
        if radius <= 0.0:
            continue
        candidates.append((pt + best * normal, 2.0 * radius))
    # merge: the groups of points linked by "closer than merge x the smaller width" (single
    # linkage, so the groups do not depend on the order the critical points come in), each
    # replaced by its mean point and mean width
    n = len(candidates)
    group = list(range(n))

    def root(i):
        while group[i] != i:
            i = group[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            (pi, wi), (pj, wj) = candidates[i], candidates[j]
            if np.linalg.norm(pi - pj) < merge * min(wi, wj):
                group[root(j)] = root(i)
    points, widths = [], []
    for r in sorted({root(i) for i in range(n)}):
        members = [candidates[i] for i in range(n) if root(i) == r]
        points.append(np.mean([c[0] for c in members], axis=0))
        widths.append(float(np.mean([c[1] for c in members])))
    if points and spacing:
        more_points, more_widths = _medial_fill(q2, sign, a, b, points, widths, spacing)
        points, widths = points + more_points, widths + more_widths
    if points:  # widest first, exact ties by position
        order = sorted(range(len(points)), key=lambda k: (-widths[k], tuple(points[k])))
        points, widths = [points[k] for k in order], [widths[k] for k in order]
    if not points:
        return np.zeros((0, p.shape[1])), np.zeros(0)
    return np.asarray(points) @ basis + origin, np.asarray(widths)
