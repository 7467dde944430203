# SPDX-License-Identifier: Apache-2.0
"""Reeb graphs of a mesh: height bands (Table 4-2) and distance shells (Table 4-1).

The surface is cut into K bands of a function f on it (the height along the up axis, eq. (4.1);
or the distance from the surface centroid, the extended Reeb graph); each band is split into
connected components, so that a torus standing on its rim gives a loop (1 -> 2 -> 1 components
per band), not the chain the thesis' per-level centroids would give; one node per component at
its area-weighted centroid; an edge joins components of adjacent bands that touch across the
band boundary. Each node keeps its level contour, the section of its component at the middle of
its band, for the contour weight w_r (eq. (4.2)).

The decomposition is exact for the piecewise-linear interpolation of f on the mesh: triangles
are clipped against the band boundaries (every crossing point on an edge gets one copy per
side), components come from a numpy union-find (:mod:`skelsph_warp._components`), areas and
centroids from closed-form sublevel moments of each triangle, and the contours are plane (or PL
sphere) sections chained into polylines. No scipy, shapely, networkx or rtree.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .. import _validate
from .._components import connected_components
from .graph import Skeleton
from .meshes import load_mesh, surface_centroid
from .paths import drop_repeats

_AXES = {"x": 0, "y": 1, "z": 2}


def reeb_graph_height(mesh, levels: int = 16, up_axis="y") -> Skeleton:
    """Reeb graph of the height function along ``up_axis`` with ``levels`` bands (Table 4-2).

    Band k holds the surface with f in [f_min + k d, f_min + (k + 1) d), d = (f_max - f_min)/K
    (eq. (4.1)); each band is split into connected components, each component gives a node at
    its area-weighted centroid and an edge joins components of adjacent bands that touch.
    Each node's contour is the plane section at the middle of its band (or of its own height
    range, for a component that does not reach the band's middle).

    Args:
        mesh: anything :func:`load_mesh` accepts.
        levels: K >= 2.
        up_axis: ``"x"``, ``"y"``, ``"z"``, an axis index or a 3-vector. Default ``"y"``, the
            library's up axis (the thesis' eq. (4.1) uses z: pass ``up_axis="z"`` for that).
    """
    mesh = load_mesh(mesh)
    k = _validate.integer("levels", levels, 2)
    up = _up_vector(up_axis)
    f = mesh.vertices @ up
    lo, hi = float(f.min()), float(f.max())
    if not hi > lo:
        raise ValueError("mesh: has no extent along the up axis; choose another up_axis")
    bounds = lo + (hi - lo) * np.arange(k + 1) / k
    return _band_skeleton(mesh, f, bounds, "height")


def reeb_graph_extended(mesh, levels: int = 16) -> Skeleton:
    """Extended Reeb graph on the distance from the surface centroid (Table 4-1, [33]).

    Shells between spheres of radii r_k = k d_max / K around the area-weighted surface
    centroid replace the height bands; components, nodes, edges and contours as in
    :func:`reeb_graph_height` (contours are the sphere sections of the piecewise-linear
    distance at the middle of each shell). Rotation-, translation- and scale-invariant.
    """
    mesh = load_mesh(mesh)
    k = _validate.integer("levels", levels, 2)
    centre = surface_centroid(mesh)
    f = np.linalg.norm(mesh.vertices - centre, axis=1)
    d_max = float(f.max())
    if not d_max > 0.0:
        raise ValueError("mesh: all vertices coincide")
    bounds = d_max * np.arange(k + 1) / k
    bounds[0] = min(0.0, float(f.min()))
    return _band_skeleton(mesh, f, bounds, "extended")


def _band_skeleton(mesh: trimesh.Trimesh, f: np.ndarray, bounds: np.ndarray, kind: str) -> Skeleton:
    """Components of the bands [bounds[k], bounds[k+1]) of the PL function f on the mesh."""
    x = mesh.vertices.astype(np.float64)
    faces = mesh.faces.astype(np.int64)
    nv, nf = len(x), len(faces)
    n_bands = len(bounds) - 1
    interior = bounds[1:-1]
    band = np.searchsorted(interior, f, side="right")  # a vertex on a boundary counts as above it

    # unique edges, oriented from lower to higher f
    face_edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 3, 2), axis=2)
    edges, face_edge = np.unique(face_edges.reshape(-1, 2), axis=0, return_inverse=True)
    face_edge = face_edge.reshape(nf, 3)
    swap = f[edges[:, 0]] > f[edges[:, 1]]
    e_lo = np.where(swap, edges[:, 1], edges[:, 0])
    e_hi = np.where(swap, edges[:, 0], edges[:, 1])

    # crossings of band boundaries: edge e crosses boundary l (between bands l-1 and l)
    # for band[e_lo] < l <= band[e_hi]; one point per crossing, one copy per side
    n_cut = band[e_hi] - band[e_lo]
    cut_start = np.concatenate([[0], np.cumsum(n_cut)[:-1]]).astype(np.int64)
    n_cuts = int(n_cut.sum())
    cut_edge = np.repeat(np.arange(len(edges)), n_cut)
    cut_level = band[e_lo][cut_edge] + 1 + (np.arange(n_cuts) - cut_start[cut_edge])
    lower_copy = nv + np.arange(n_cuts)  # belongs to band cut_level - 1
    upper_copy = nv + n_cuts + np.arange(n_cuts)  # belongs to band cut_level
    n_points = nv + 2 * n_cuts

    # membership of points in (face, band) pieces: vertices, and the cuts on the face's edges
    f_idx = np.repeat(np.arange(nf), 3)
    keys = [f_idx * n_bands + band[faces.ravel()]]
    pts = [faces.ravel()]
    slot_edge = face_edge.ravel()
    rep = np.repeat(np.arange(nf * 3), n_cut[slot_edge])
    if rep.size:
        first = np.concatenate([[0], np.cumsum(n_cut[slot_edge])[:-1]])
        c = cut_start[slot_edge[rep]] + (np.arange(rep.size) - first[rep])
        fr = rep // 3
        keys += [fr * n_bands + cut_level[c] - 1, fr * n_bands + cut_level[c]]
        pts += [lower_copy[c], upper_copy[c]]
    keys = np.concatenate(keys)
    pts = np.concatenate(pts)
    order = np.argsort(keys, kind="stable")
    keys, pts = keys[order], pts[order]
    piece_key, piece_start = np.unique(keys, return_index=True)
    piece_of_entry = np.repeat(np.arange(piece_key.size), np.diff(np.append(piece_start, keys.size)))
    _, labels = connected_components(n_points, pts, pts[piece_start][piece_of_entry])

    # compact component ids over the pieces
    piece_label = labels[pts[piece_start]]
    comp_labels, piece_comp = np.unique(piece_label, return_inverse=True)
    n_comp = comp_labels.size
    piece_face = piece_key // n_bands
    piece_band = piece_key % n_bands
    comp_band = np.zeros(n_comp, dtype=np.int64)
    comp_band[piece_comp] = piece_band
    label_to_comp = np.full(n_points, -1, dtype=np.int64)
    label_to_comp[comp_labels] = np.arange(n_comp)

    # area moments of each piece: sublevel measure at the band's top minus at its bottom
    lo_t = np.where(piece_band == 0, -np.inf, bounds[piece_band])
    hi_t = np.where(piece_band == n_bands - 1, np.inf, bounds[np.minimum(piece_band + 1, n_bands)])
    a_hi, m_hi = _sublevel_moments(x, faces[piece_face], f[faces[piece_face]], hi_t)
    a_lo, m_lo = _sublevel_moments(x, faces[piece_face], f[faces[piece_face]], lo_t)
    area = np.zeros(n_comp)
    moment = np.zeros((n_comp, 3))
    np.add.at(area, piece_comp, a_hi - a_lo)
    np.add.at(moment, piece_comp, m_hi - m_lo)

    # range of f over each component (vertices and boundary crossings)
    point_f = np.concatenate([f, bounds[cut_level], bounds[cut_level]]) if n_cuts else f
    entry_comp = label_to_comp[labels[pts]]
    f_min = np.full(n_comp, np.inf)
    f_max = np.full(n_comp, -np.inf)
    np.minimum.at(f_min, entry_comp, point_f[pts])
    np.maximum.at(f_max, entry_comp, point_f[pts])
    point_x = x
    if n_cuts:
        cut_x = _edge_points(x, f, e_lo[cut_edge], e_hi[cut_edge], bounds[cut_level])
        point_x = np.concatenate([x, cut_x, cut_x])
    centroid = np.zeros((n_comp, 3))
    ok = area > 1e-300
    centroid[ok] = moment[ok] / area[ok, None]
    if not ok.all():  # zero-area components: mean of their points
        s = np.zeros((n_comp, 3))
        cnt = np.zeros(n_comp)
        np.add.at(s, entry_comp, point_x[pts])
        np.add.at(cnt, entry_comp, 1.0)
        centroid[~ok] = s[~ok] / cnt[~ok, None]

    # graph edges: the two copies of every crossing belong to touching components
    if n_cuts:
        pairs = np.stack([label_to_comp[labels[lower_copy]], label_to_comp[labels[upper_copy]]], axis=1)
        pairs = np.unique(pairs[(pairs >= 0).all(axis=1)], axis=0)
    else:
        pairs = np.zeros((0, 2), dtype=np.int64)

    # contour level per component: the middle of its band, or of its own range if it misses it
    mid = 0.5 * (bounds[comp_band] + bounds[comp_band + 1])
    inside = (f_min < mid) & (mid <= f_max)
    level_value = np.where(inside, mid, 0.5 * (f_min + f_max))
    contours = _component_sections(x, faces, f, piece_face, piece_comp, level_value, face_edge, e_lo, e_hi, n_comp)

    # node order: by band, then by decreasing area (transform-invariant)
    order = np.lexsort((-area, comp_band))
    rank = np.empty(n_comp, dtype=np.int64)
    rank[order] = np.arange(n_comp)
    nodes = centroid[order]
    contours = [contours[i] for i in order]
    graph_edges = rank[pairs] if len(pairs) else pairs
    radius = np.array([_mean_distance(nodes[i], contours[i]) for i in range(n_comp)])
    return Skeleton(nodes, graph_edges, comp_band[order], contours, radius, 3, kind, mesh)


def _edge_points(x, f, a, b, t):
    """Points where the PL function reaches ``t`` on edges a->b (f[a] < t <= f[b])."""
    s = (t - f[a]) / (f[b] - f[a])
    return x[a] + s[:, None] * (x[b] - x[a])


def _sublevel_moments(x, tri, ft, t):
    """Area and first moment of {f < t} on each triangle, f linear on it.

    Vertices sorted by f (fa <= fb <= fc): empty for t <= fa; the corner triangle at a for
    fa < t <= fb; the whole minus the corner triangle at c for fb < t <= fc; whole above.
    """
    order = np.argsort(ft, axis=1, kind="stable")
    rows = np.arange(len(tri))[:, None]
    v = x[tri[rows, order]]
    fs = ft[rows, order]
    a, b, c = v[:, 0], v[:, 1], v[:, 2]
    fa, fb, fc = fs[:, 0], fs[:, 1], fs[:, 2]
    full_area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    full_c = (a + b + c) / 3.0
    area = np.zeros(len(tri))
    mom = np.zeros((len(tri), 3))
    t = np.broadcast_to(t, fa.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        low = (fa < t) & (t <= fb)  # the corner at a, reaching t on edges a-b and a-c
        s_ab = _edge_fraction(low, t - fa, fb, fa)
        s_ac = _edge_fraction(low, t - fa, fc, fa)
        ar, cen = _corner_triangle(a, b, c, s_ab, s_ac, full_area)
        area = np.where(low, ar, area)
        mom = np.where(low[:, None], ar[:, None] * cen, mom)
        high = (fb < t) & (t <= fc)  # the whole minus the corner at c, above t
        r_ca = _edge_fraction(high, fc - t, fc, fa)
        r_cb = _edge_fraction(high, fc - t, fc, fb)
        ar_top, cen_top = _corner_triangle(c, a, b, r_ca, r_cb, full_area)
        area = np.where(high, full_area - ar_top, area)
        mom = np.where(high[:, None], full_area[:, None] * full_c - ar_top[:, None] * cen_top, mom)
        above = t > fc
        area = np.where(above, full_area, area)
        mom = np.where(above[:, None], full_area[:, None] * full_c, mom)
    return area, mom


def _edge_fraction(active, rise, f_hi, f_lo):
    # rise / (f_hi - f_lo) where ``active`` (0 elsewhere); a flat edge divides by 1, not 0
    return np.where(active, rise / np.where(f_hi > f_lo, f_hi - f_lo, 1.0), 0.0)


def _corner_triangle(apex, p, q, s_p, s_q, full_area):
    # area and centroid of the triangle cut off at ``apex`` by the points at fractions s_p, s_q
    # of its edges towards p and q (a triangle similar to the whole, scaled s_p s_q in area)
    area = s_p * s_q * full_area
    return area, (3 * apex + s_p[:, None] * (p - apex) + s_q[:, None] * (q - apex)) / 3.0


def _component_sections(x, faces, f, piece_face, piece_comp, level_value, face_edge, e_lo, e_hi, n_comp):
    """Level section of each component at its own level, chained into polylines."""
    t = level_value[piece_comp]
    fe = face_edge[piece_face]  # (P, 3) edge ids
    crosses = (f[e_lo[fe]] < t[:, None]) & (t[:, None] <= f[e_hi[fe]])
    seg_rows = np.flatnonzero(crosses.sum(axis=1) == 2)
    contours = [[] for _ in range(n_comp)]
    if seg_rows.size == 0:
        return contours
    cr = crosses[seg_rows]
    first = np.argmax(cr, axis=1)
    second = 2 - np.argmax(cr[:, ::-1], axis=1)
    ea = fe[seg_rows, first]
    eb = fe[seg_rows, second]
    comp = piece_comp[seg_rows]
    tt = t[seg_rows]
    pa = _edge_points(x, f, e_lo[ea], e_hi[ea], tt)
    pb = _edge_points(x, f, e_lo[eb], e_hi[eb], tt)
    for c in np.unique(comp):
        sel = np.flatnonzero(comp == c)
        pos = {}
        for i in sel:
            pos[int(ea[i])] = pa[i]
            pos[int(eb[i])] = pb[i]
        for chain, closed in _chain_segments(ea[sel], eb[sel]):
            line = np.array([pos[e] for e in chain])
            line = drop_repeats(line)
            if closed and len(line) > 2:
                line = np.vstack([line, line[:1]])
            contours[c].append(line)
    return contours


def _chain_segments(a, b):
    """Chain segments (a[i], b[i]) sharing endpoints into polylines; yields (nodes, closed)."""
    adj: dict[int, list[int]] = {}
    for i, (u, v) in enumerate(zip(a.tolist(), b.tolist())):
        adj.setdefault(u, []).append(i)
        adj.setdefault(v, []).append(i)
    used = np.zeros(len(a), dtype=bool)
    ends = [u for u, segs in adj.items() if len(segs) == 1]
    starts = ends + list(adj.keys())
    for s in starts:
        if all(used[i] for i in adj[s]):
            continue
        chain = [s]
        cur = s
        while True:
            nxt_seg = next((i for i in adj[cur] if not used[i]), None)
            if nxt_seg is None:
                break
            used[nxt_seg] = True
            cur = b[nxt_seg] if a[nxt_seg] == cur else a[nxt_seg]
            cur = int(cur)
            chain.append(cur)
            if cur == s:
                break
        closed = len(chain) > 2 and chain[-1] == chain[0]
        yield (chain[:-1] if closed else chain), closed


def _mean_distance(node, lines) -> float:
    if not lines:
        return 0.0
    p = np.concatenate(lines, axis=0)
    return float(np.linalg.norm(p - node, axis=1).mean())


def _up_vector(up_axis) -> np.ndarray:
    if isinstance(up_axis, str):
        if up_axis.lower() not in _AXES:
            raise ValueError(f"up_axis: unknown axis {up_axis!r}; use 'x', 'y', 'z', 0-2 or a 3-vector")
        return np.eye(3)[_AXES[up_axis.lower()]]
    if isinstance(up_axis, (int, np.integer)) and not isinstance(up_axis, bool):
        if not 0 <= up_axis <= 2:
            raise ValueError(f"up_axis: axis index must be 0, 1 or 2, got {up_axis}")
        return np.eye(3)[int(up_axis)]
    v = np.asarray(up_axis, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0.0:
        raise ValueError(f"up_axis: expected 'x', 'y', 'z', 0-2 or a finite non-zero 3-vector, got {up_axis!r}")
    return v / np.linalg.norm(v)
