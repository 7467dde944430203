# SPDX-License-Identifier: Apache-2.0
"""Skeletons that steer the fluid: Reeb graphs of meshes, path-lines and key-frames.

The control half of the seed thesis (sections 2.4, 4.1-4.3): the animator gives an object
(mesh), a path-line or a sequence of key-frames; a :class:`Skeleton` holds the nodes (the
thesis' *critical points*, where skeletal particles are placed), the graph edges between them,
each node's level index and its level contour(s) (polylines, for the contour weight w_r of the
adaptive kernel, seed eq. (4.2)).

Builders:

- :func:`reeb_graph_height`: Table 4-2 done with connected components. The surface is cut
  into K bands of the height function along the up axis; each band is split into connected
  components; one node per component at its area-weighted centroid; an edge joins components
  of adjacent bands that touch across the band boundary. A torus standing on its rim gives a
  loop (1 -> 2 -> 1 components per band), not a chain.
- :func:`reeb_graph_extended`: Table 4-1, the same on the distance from the surface centroid
  with K spherical shells, r_k = k d_max / K: invariant under rotation, translation and
  uniform scaling.
- :func:`path_line_skeleton`: a polyline resampled to K nodes by arc length; contours are
  circles (2D) or rings perpendicular to the path (3D) of the tube radius.
- :class:`KeyframedSkeleton`: a skeleton per key (mesh, path-line or 4x4 transform of a base
  mesh), nodes put in correspondence across keys, positions interpolated in time (linear or
  Catmull-Rom) with the velocity as the interpolant's derivative.

The band decomposition is exact for the piecewise-linear interpolation of the function on
the mesh: triangles are clipped against the band boundaries (every crossing point on an edge
gets one copy per side), components come from a numpy union-find, and the level contours are
plane (or PL sphere) sections chained into polylines. No scipy, shapely, networkx or rtree.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import trimesh

from . import _validate, motion
from ._components import connected_components

MESH_FILE_TYPES = ("obj", "stl", "ply", "glb", "gltf", "off")
INTERPOLATIONS = ("linear", "catmull-rom")
_AXES = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------------------------
# Skeleton
# --------------------------------------------------------------------------------------


@dataclass
class Skeleton:
    """Nodes, edges and contours of a control skeleton.

    Attributes:
        nodes: (K, 3) float64 node positions [m] (the critical points; z = 0 in 2D).
        edges: (E, 2) int64 node pairs, directed from lower to higher level (path-lines: from
            the start towards the end).
        levels: (K,) int64 level (band, shell or arc-length) index of each node.
        contours: per node, a list of polylines, each an (M, 3) float64 array [m]; a closed
            polyline repeats its first point at the end.
        radius: (K,) float64 equivalent tube radius of each node [m]: the mean distance of its
            contour points from the node.
        dim: 2 or 3.
        kind: ``"height"``, ``"extended"`` or ``"path"``.
        mesh: the source mesh (``trimesh.Trimesh``) for mesh skeletons, else ``None``.
        tangents: (K, 3) unit path tangents for path-lines, else ``None``.
        closed: whether a path-line is a closed loop.
    """

    nodes: np.ndarray
    edges: np.ndarray
    levels: np.ndarray
    contours: list
    radius: np.ndarray
    dim: int = 3
    kind: str = "height"
    mesh: object = None
    tangents: np.ndarray | None = None
    closed: bool = False
    _contour_cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        self.nodes = np.asarray(self.nodes, dtype=np.float64).reshape(-1, 3)
        k = self.nodes.shape[0]
        self.edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        self.levels = np.asarray(self.levels, dtype=np.int64).reshape(-1)
        self.radius = np.asarray(self.radius, dtype=np.float64).reshape(-1)
        if self.levels.shape != (k,) or self.radius.shape != (k,) or len(self.contours) != k:
            raise ValueError("Skeleton: nodes, levels, radius and contours must all have one entry per node")
        if self.edges.size and (self.edges.min() < 0 or self.edges.max() >= k):
            raise ValueError(f"Skeleton: edges refer to nodes outside [0, {k})")
        if self.tangents is not None:
            self.tangents = np.asarray(self.tangents, dtype=np.float64).reshape(k, 3)

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    # -- the interface shared with KeyframedSkeleton (what the control force reads) --
    is_static = True

    def positions(self, t: float = 0.0) -> np.ndarray:
        """Node positions at time ``t`` [m] (a static skeleton ignores ``t``)."""
        return self.nodes.copy()

    def velocities(self, t: float = 0.0) -> np.ndarray:
        """Node velocities at time ``t`` [m/s]: zero for a static skeleton."""
        return np.zeros_like(self.nodes)

    def contour_points(self, node: int, t: float | None = None) -> np.ndarray:
        """All contour points of ``node`` as one (M, 3) float32 array [m].

        The format agreed with the adaptive-kernel code (contour weight w_r, eq. (4.2)):
        the points of every polyline of the node, closing duplicates removed.
        """
        node = int(node)
        if not 0 <= node < self.n_nodes:
            raise ValueError(f"node: {node} outside [0, {self.n_nodes})")
        if node not in self._contour_cache:
            parts = []
            for line in self.contours[node]:
                line = np.asarray(line, dtype=np.float64).reshape(-1, 3)
                if len(line) > 1 and np.array_equal(line[0], line[-1]):
                    line = line[:-1]
                parts.append(line)
            pts = np.concatenate(parts, axis=0) if parts else np.zeros((0, 3))
            self._contour_cache[node] = pts.astype(np.float32)
        return self._contour_cache[node].copy()

    def contour_csr(self) -> tuple[np.ndarray, np.ndarray]:
        """Contours of all nodes packed for a device upload: ``(points (M, 3) float32,
        offsets (K + 1,) int32)``; node k owns ``points[offsets[k]:offsets[k + 1]]``."""
        pts = [self.contour_points(k) for k in range(self.n_nodes)]
        offsets = np.zeros(self.n_nodes + 1, dtype=np.int32)
        offsets[1:] = np.cumsum([len(p) for p in pts])
        allp = np.concatenate(pts, axis=0) if pts else np.zeros((0, 3), np.float32)
        return allp.astype(np.float32), offsets

    def degree(self) -> np.ndarray:
        """(K,) number of graph edges at each node."""
        deg = np.zeros(self.n_nodes, dtype=np.int64)
        np.add.at(deg, self.edges.ravel(), 1)
        return deg

    def critical_nodes(self) -> np.ndarray:
        """Indices of the Morse-critical nodes: extrema (degree <= 1) and saddles (degree >= 3).

        Every node carries a skeletal particle (the thesis calls them all critical points);
        this is the stricter Reeb-graph sense, where a degree-2 node is a regular point.
        """
        return np.flatnonzero(self.degree() != 2)

    def graph_components(self) -> int:
        """Number of connected components of the skeleton graph."""
        return connected_components(self.n_nodes, self.edges[:, 0], self.edges[:, 1])[0]

    def cycle_rank(self) -> int:
        """Number of independent cycles of the graph (first Betti number): E - K + components."""
        return int(len(self.edges) - self.n_nodes + self.graph_components())

    def flow_directions(self, t: float | None = None) -> np.ndarray:
        """(K, 3) unit direction the fluid should take at each node under path guiding.

        Path-lines use their tangents; other skeletons average the unit vectors along their
        directed edges through the node. A node without an outgoing edge (the end of an open
        path, the top of a height graph) is a *sink*: its direction is zero, so the fluid
        stops and gathers there.
        """
        out_deg = np.zeros(self.n_nodes, dtype=np.int64)
        np.add.at(out_deg, self.edges[:, 0], 1)
        if self.tangents is not None:
            d = self.tangents.copy()
        else:
            d = np.zeros_like(self.nodes)
            for a, b in self.edges:
                u = self.nodes[b] - self.nodes[a]
                n = np.linalg.norm(u)
                if n > 0:
                    d[a] += u / n
                    d[b] += u / n
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        d = np.where(norm > 0, d / np.where(norm > 0, norm, 1.0), 0.0)
        d[out_deg == 0] = 0.0
        return d

    def downstream_sinks(self) -> tuple[np.ndarray, np.ndarray]:
        """Nearest sink downstream of each node along the directed edges.

        Returns ``(sink (K,) int64, distance (K,) float64 [m])``: the sink's node index (-1
        and inf where none is reachable, e.g. on a closed loop; a sink is its own, at 0).
        """
        out_deg = np.zeros(self.n_nodes, dtype=np.int64)
        np.add.at(out_deg, self.edges[:, 0], 1)
        dist = np.where(out_deg == 0, 0.0, np.inf)
        sink = np.where(out_deg == 0, np.arange(self.n_nodes), -1)
        if len(self.edges):
            a, b = self.edges[:, 0], self.edges[:, 1]
            length = np.linalg.norm(self.nodes[b] - self.nodes[a], axis=1)
            for _ in range(self.n_nodes):  # Bellman-Ford: K is small
                changed = False
                for e in np.argsort(length, kind="stable"):
                    if dist[b[e]] + length[e] < dist[a[e]]:
                        dist[a[e]] = dist[b[e]] + length[e]
                        sink[a[e]] = sink[b[e]]
                        changed = True
                if not changed:
                    break
        return sink, dist

    def transformed(self, transform) -> "Skeleton":
        """This skeleton moved by a 4x4 affine ``transform`` (rigid or uniformly scaled)."""
        m = _transform_matrix("transform", transform)
        lin, off = m[:3, :3], m[:3, 3]
        scale = abs(np.linalg.det(lin)) ** (1.0 / 3.0)
        nodes = self.nodes @ lin.T + off
        contours = [[np.asarray(c) @ lin.T + off for c in cl] for cl in self.contours]
        tangents = None
        if self.tangents is not None:
            tangents = self.tangents @ lin.T
            tangents /= np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-300)
        mesh = self.mesh.copy().apply_transform(m) if self.mesh is not None else None
        return Skeleton(nodes, self.edges.copy(), self.levels.copy(), contours, self.radius * scale,
                        self.dim, self.kind, mesh, tangents, self.closed)


def _transform_matrix(name, value) -> np.ndarray:
    m = np.asarray(value, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: contains NaN or inf")
    if np.linalg.matrix_rank(m[:3, :3]) < 3:
        raise ValueError(f"{name}: the 3x3 part is singular")
    return m


# --------------------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------------------


def load_mesh(source) -> trimesh.Trimesh:
    """A checked triangle mesh from a file path, a ``trimesh.Trimesh`` or ``(vertices, faces)``.

    Files: OBJ, STL, PLY, GLB/glTF, OFF through trimesh (scenes are flattened into one mesh).
    Duplicate vertices are merged (STL stores one copy per triangle), so that connectivity and
    watertightness can be read from the faces.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: unknown file type, a file trimesh cannot read as triangles, an empty mesh,
            non-finite vertices or faces indexing missing vertices.
    """
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"mesh: file not found: {path!r}")
        ext = os.path.splitext(path)[1].lower().lstrip(".")
        if ext not in MESH_FILE_TYPES:
            raise ValueError(f"mesh: file {path!r}: unknown file type {ext!r}; supported: {', '.join(MESH_FILE_TYPES)}")
        invalid = f"mesh: file {path!r} is not a valid {ext.upper()} mesh"
        if ext == "stl":
            _check_stl(path, invalid)
        try:
            loaded = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types on broken files
            raise ValueError(f"{invalid} (trimesh: {' '.join(str(exc).split()) or type(exc).__name__})") from exc
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ValueError(f"{invalid}: it holds no triangles")
        vertices, faces, what = loaded.vertices, loaded.faces, f"mesh: file {path!r}"
    elif isinstance(source, trimesh.Trimesh):
        vertices, faces, what = source.vertices, source.faces, "mesh"
    elif isinstance(source, (tuple, list)) and len(source) == 2:
        vertices, faces, what = source[0], source[1], "mesh"
    else:
        raise ValueError(f"mesh: expected a file path, a trimesh.Trimesh or (vertices, faces), got {type(source).__name__}")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.size == 0 or faces.size == 0:
        raise ValueError(f"{what}: empty mesh ({len(vertices)} vertices, {len(faces)} faces)")
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"{what}: vertices must have shape (N, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
        raise ValueError(f"{what}: faces must be (F, 3) integer vertex indices, got {faces.shape} {faces.dtype}")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise ValueError(f"{what}: non-finite vertex coordinates (NaN or inf) at vertex {int(np.argmax(bad))}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"{what}: faces index vertices outside [0, {len(vertices)})")
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    if len(mesh.faces) == 0:
        raise ValueError(f"{what}: every face is degenerate (zero area)")
    return mesh


def _check_stl(path: str, invalid: str) -> None:
    """Refuse a file that is neither a binary STL (80-byte header, triangle count, 50 bytes per
    triangle: the size must match) nor an ASCII STL (text starting with ``solid`` and holding
    ``facet`` records). trimesh would guess instead, and on non-UTF-8 bytes reach for an
    optional text-encoding detector whose absence then becomes the error."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(84)
        if size >= 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
            return  # binary STL
        text = head + f.read(1 << 16)
    if any(b < 9 or 13 < b < 32 or b == 127 for b in text):  # control bytes: not text
        raise ValueError(f"{invalid}: neither a binary STL (its size, {size} bytes, does not match the triangle "
                         "count in its header) nor text") from None
    start = text.decode("latin-1").lower()
    if not start.lstrip().startswith("solid") or "facet" not in start:
        raise ValueError(f"{invalid}: an ASCII STL starts with 'solid' and lists 'facet' records")


def open_edge_count(mesh: trimesh.Trimesh) -> int:
    """Number of edges not shared by exactly two faces (0 for a closed, manifold surface)."""
    e = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int(np.count_nonzero(counts != 2))


def surface_centroid(mesh: trimesh.Trimesh) -> np.ndarray:
    """Area-weighted centroid of the surface [m] (Table 4-1, step 1)."""
    tri = mesh.vertices[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return (area[:, None] * tri.mean(axis=1)).sum(axis=0) / area.sum()


def tube_mesh(points, radius: float, sections: int = 16, closed: bool = False) -> trimesh.Trimesh:
    """A closed tube of ``radius`` around a 3D polyline (rings on rotation-minimising frames,
    end caps on open paths): a guide mesh for path-lines, and a test shape."""
    pts = _validate.points("points", points, 3).astype(np.float64)
    pts = _drop_repeats(pts)
    radius = _validate.positive("radius", radius)
    sections = _int_at_least("sections", sections, 3)
    if len(pts) < 2:
        raise ValueError("points: a tube needs at least 2 distinct points")
    tangents = _polyline_tangents(pts, closed)
    normals, binormals = _rotation_minimising_frames(tangents, closed)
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


# --------------------------------------------------------------------------------------
# Reeb graphs
# --------------------------------------------------------------------------------------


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
    k = _int_at_least("levels", levels, 2)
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
    k = _int_at_least("levels", levels, 2)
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
        low = (fa < t) & (t <= fb)
        s_ab = np.where(low, (t - fa) / np.where(fb > fa, fb - fa, 1.0), 0.0)
        s_ac = np.where(low, (t - fa) / np.where(fc > fa, fc - fa, 1.0), 0.0)
        ar = s_ab * s_ac * full_area
        cen = (3 * a + s_ab[:, None] * (b - a) + s_ac[:, None] * (c - a)) / 3.0
        area = np.where(low, ar, area)
        mom = np.where(low[:, None], ar[:, None] * cen, mom)
        high = (fb < t) & (t <= fc)
        r_ca = np.where(high, (fc - t) / np.where(fc > fa, fc - fa, 1.0), 0.0)
        r_cb = np.where(high, (fc - t) / np.where(fc > fb, fc - fb, 1.0), 0.0)
        ar_top = r_ca * r_cb * full_area
        cen_top = (3 * c + r_ca[:, None] * (a - c) + r_cb[:, None] * (b - c)) / 3.0
        area = np.where(high, full_area - ar_top, area)
        mom = np.where(high[:, None], full_area[:, None] * full_c - ar_top[:, None] * cen_top, mom)
        above = t > fc
        area = np.where(above, full_area, area)
        mom = np.where(above[:, None], full_area[:, None] * full_c, mom)
    return area, mom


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
            line = _drop_repeats(line)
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


# --------------------------------------------------------------------------------------
# Path-lines
# --------------------------------------------------------------------------------------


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
    pts = _drop_repeats(pts)
    if closed and len(pts) > 2 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    if len(pts) < 2:
        raise ValueError(f"points: a path-line needs at least 2 distinct points, got {len(pts)}")
    k = _int_at_least("nodes", nodes, 3 if closed else 2)
    ring_points = _int_at_least("ring_points", ring_points, 3)
    loop = np.vstack([pts, pts[:1]]) if closed else pts
    seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s[-1])
    radius = 0.05 * length if radius is None else _validate.positive("radius", radius)
    targets = length * np.arange(k) / (k if closed else k - 1)
    nodes_xyz = np.stack([np.interp(targets, s, loop[:, d]) for d in range(3)], axis=1)
    tangents = _polyline_tangents(nodes_xyz, closed)
    ang = 2.0 * np.pi * np.arange(ring_points) / ring_points
    if dim == 2:
        normals = np.tile([1.0, 0.0, 0.0], (k, 1))
        binormals = np.tile([0.0, 1.0, 0.0], (k, 1))
    else:
        normals, binormals = _rotation_minimising_frames(tangents, closed)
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


def _drop_repeats(pts: np.ndarray) -> np.ndarray:
    if len(pts) < 2:
        return pts
    keep = np.concatenate([[True], np.any(np.diff(pts, axis=0) != 0.0, axis=1)])
    return pts[keep]


def _polyline_tangents(p: np.ndarray, closed: bool) -> np.ndarray:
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


def _rotation_minimising_frames(t: np.ndarray, closed: bool):
    """Normals/binormals transported along the tangents (double reflection, Wang et al. 2008);
    on loops the holonomy twist is spread evenly so the frame closes."""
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


# --------------------------------------------------------------------------------------
# Key-frames
# --------------------------------------------------------------------------------------


class KeyframedSkeleton:
    """A skeleton moving through key-frames, nodes in correspondence across keys.

    Each key is ``(time, item)`` with item a mesh (anything :func:`load_mesh` takes), a
    path-line ((n, 2) or (n, 3) array) or a 4x4 transform of ``base`` (a mesh). Mesh keys are
    skeletonised with ``builder`` (``"height"`` or ``"extended"``) at ``levels`` levels and
    matched to the previous key level by level, nearest centroid first (centroids taken
    relative to each skeleton's mean node, so a moving object still matches); a level whose
    component count changes cannot be matched and raises. Path keys are resampled to
    ``nodes`` points and correspond by arc length; transform keys move the base skeleton and
    keep its order. The graph edges and levels are those of the first key.

    Node positions are interpolated in time, ``linear`` or ``catmull-rom`` (cubic Hermite
    with tangents (p_{i+1} - p_{i-1}) / (t_{i+1} - t_{i-1}), one-sided at the ends), and
    velocities are the interpolant's exact derivative. Each key is hit exactly; before the
    first and after the last key the skeleton stands still. Linear interpolation is C0 (the
    velocity jumps at keys, taking the following segment's value there), Catmull-Rom is C1.

    Each node also has a frame (:meth:`rotations`, :meth:`angular_velocities`). When frames
    turn (``rotates`` is True), a node travels on an arc: its neighbourhood's centre follows
    the interpolation above, its offset from that centre turns with its frame (see
    :meth:`rotations`), and what a non-rigid key leaves over is added linearly. An object
    that spins about its nodes' centre while it travels is reproduced exactly between keys
    (a chord would cut the turn short); a turn about a far point moves the centre on the
    chosen interpolation, not on the arc.
    """

    is_static = False

    def __init__(self, keys, interpolation: str = "linear", base=None, builder: str = "height",
                 levels: int = 16, up_axis="y", nodes: int = 16, radius: float | None = None,
                 closed: bool = False):
        self.interpolation = _validate.choice("interpolation", interpolation, INTERPOLATIONS)
        _validate.choice("builder", builder, ("height", "extended"))
        keys = list(keys)
        if not keys:
            raise ValueError("keys: at least one key-frame (time, mesh | path | 4x4 transform) is needed")
        times = []
        for i, key in enumerate(keys):
            if not isinstance(key, (tuple, list)) or len(key) != 2:
                raise ValueError(f"keys[{i}]: expected a (time, item) pair")
            t = key[0]
            try:
                t = float(t)
            except (TypeError, ValueError):
                raise ValueError(f"keys[{i}]: time must be a number, got {t!r}") from None
            if not math.isfinite(t):
                raise ValueError(f"keys[{i}]: time must be finite, got {t!r}")
            times.append(t)
        times = np.array(times)
        if np.any(np.diff(times) <= 0.0):
            i = int(np.argmax(np.diff(times) <= 0.0)) + 1
            raise ValueError(f"keys: times must be strictly increasing; key {i} has t={times[i]!r} "
                             f"after t={times[i - 1]!r}")
        self.times = times

        def build(mesh):
            if builder == "height":
                return reeb_graph_height(mesh, levels=levels, up_axis=up_axis)
            return reeb_graph_extended(mesh, levels=levels)

        base_skel = None
        skeletons = []
        for i, (_, item) in enumerate(keys):
            kind = _key_kind(item)
            if kind == "transform":
                if base is None:
                    raise ValueError(f"keys[{i}]: a 4x4 transform key needs base= (the mesh it moves)")
                if base_skel is None:
                    base_skel = build(base)
                skeletons.append(base_skel.transformed(_transform_matrix(f"keys[{i}]", item)))
                continue
            if kind == "path":
                skel = path_line_skeleton(item, nodes=nodes, radius=radius, closed=closed)
            else:
                skel = build(item)
                if skeletons and skeletons[-1].kind != "path":
                    skel = _match_to(skeletons[-1], skel, i, times[i])
            if skeletons and (skeletons[-1].kind == "path") != (skel.kind == "path"):
                raise ValueError(f"keys[{i}]: cannot mix path-line keys with mesh/transform keys")
            if skeletons and skel.n_nodes != skeletons[0].n_nodes:
                raise ValueError(f"keys[{i}] (t={times[i]}): {skel.n_nodes} nodes, key 0 has "
                                 f"{skeletons[0].n_nodes}; the node count must not change")
            skeletons.append(skel)
        self.keys = skeletons
        self.edges = skeletons[0].edges
        self.levels = skeletons[0].levels
        self.dim = skeletons[0].dim
        self.kind = skeletons[0].kind
        self._p = np.stack([s.nodes for s in skeletons])  # (n_keys, K, 3)
        self._m = self._tangents(self._p)
        if all(_key_kind(item) == "transform" for _, item in keys):
            lin = [_rotation_part(_transform_matrix(f"keys[{i}]", item)) for i, (_, item) in enumerate(keys)]
            self._r = np.stack([np.broadcast_to(r @ lin[0].T, (self.n_nodes, 3, 3)) for r in lin])
            self._c = np.broadcast_to(self._p.mean(axis=1, keepdims=True), self._p.shape).copy()
        else:
            self._r, self._c = node_rotations(self._p, self.edges)
        self._omega = self._segment_angular_velocities()
        self.rotates = bool(np.any(np.abs(np.diff(self.times)[:, None, None] * self._omega[:-1]) > 1e-6))
        self._axis, self._turns = self._segment_turns()
        self._mc = self._tangents(self._c)
        self._residual = self._arc_residuals()

    @property
    def n_nodes(self) -> int:
        return int(self._p.shape[1])

    def _tangents(self, p) -> np.ndarray:
        return motion.catmull_rom_tangents(self.times, p)

    def _segment(self, t: float):
        return motion.key_segment(self.times, t)

    def _interpolate(self, p, m, i: int, u: float):
        # position and velocity of the linear / cubic Hermite interpolant of p (tangents m)
        dt = self.times[i + 1] - self.times[i]
        if self.interpolation == "linear":
            return motion.lerp(p[i], p[i + 1], u, dt)
        return motion.hermite(p[i], m[i], p[i + 1], m[i + 1], u, dt)

    def _arc_residuals(self) -> np.ndarray:
        # (n_keys, K, 3): what turning each node's offset from its centre over a segment leaves
        # to the next key (zero for a rigid motion), spread linearly over the segment
        out = np.zeros_like(self._p)
        for i in range(len(self.times) - 1):
            turn = motion.rotation_matrix(self._omega[i] * (self.times[i + 1] - self.times[i]))
            out[i] = (self._p[i + 1] - self._c[i + 1]) - np.einsum("kab,kb->ka", turn, self._p[i] - self._c[i])
        return out

    def _state(self, t: float):
        i, u, clamped = self._segment(t)
        if len(self.times) == 1 or clamped:
            return self._p[0 if u == 0.0 else -1].copy(), np.zeros((self.n_nodes, 3))
        if not self.rotates:
            return self._interpolate(self._p, self._m, i, u)
        # a turning skeleton: each node's offset from its neighbourhood centre turns with its
        # frame (arcs, not chords), the centre follows the chosen interpolation
        dt = self.times[i + 1] - self.times[i]
        c, vc = self._interpolate(self._c, self._mc, i, u)
        turn, omega = self._turn(i, u)
        arm = np.einsum("kab,kb->ka", turn, self._p[i] - self._c[i])
        x = self._p[i].copy() if u == 0.0 else c + arm + u * self._residual[i]  # keys exactly
        return x, vc + np.cross(omega, arm) + self._residual[i] / dt

    def positions(self, t: float) -> np.ndarray:
        """(K, 3) node positions at time ``t`` [m]."""
        return self._state(t)[0]

    def velocities(self, t: float) -> np.ndarray:
        """(K, 3) node velocities at time ``t`` [m/s]: d/dt of :meth:`positions`."""
        return self._state(t)[1]

    def _segment_angular_velocities(self) -> np.ndarray:
        # (n_keys, K, 3): the constant angular velocity [rad/s] of each node's frame from key i
        # to key i + 1 (rotations are interpolated at a constant rate, the shortest way); zero
        # after the last key
        w = np.zeros_like(self._p)
        for i in range(len(self.times) - 1):
            rel = np.einsum("kab,kcb->kac", self._r[i + 1], self._r[i])  # R_{i+1} R_i^T
            w[i] = motion.rotation_vector(rel) / (self.times[i + 1] - self.times[i])
        return w

    def _segment_turns(self):
        # per segment and node: the turn axis, and (n_keys, K, 3) the turn rates [rad/s] along
        # it at the two ends and the segment's whole angle [rad] (the table the device's
        # segment_turn_angle reads). Linear: the segment's constant rate at both ends. Catmull-Rom:
        # the rate at a key is the span-weighted mean of its two segments' rates (one-sided at
        # the ends), as for positions, so a turn about a fixed axis starts and stops smoothly
        # (C1); a turn whose axis changes at a key stays C0 there.
        n, k = len(self.times), self.n_nodes
        axis, turns = np.zeros((n, k, 3)), np.zeros((n, k, 3))
        if n < 2:
            return axis, turns
        spans = np.diff(self.times)
        phi = self._omega[:-1] * spans[:, None, None]  # the segments' rotation vectors
        at_key = np.empty((n, k, 3))  # rate vector at each key
        at_key[0], at_key[-1] = self._omega[0], self._omega[n - 2]
        if n > 2:
            at_key[1:-1] = (phi[:-1] + phi[1:]) / (spans[:-1] + spans[1:])[:, None, None]
        for i in range(n - 1):
            ref = phi[i].copy()
            weak = np.linalg.norm(ref, axis=1) < 1e-9
            ref[weak] = (at_key[i] + at_key[i + 1])[weak]
            length = np.linalg.norm(ref, axis=1)
            axis[i] = np.where(length[:, None] > 1e-12, ref / np.maximum(length, 1e-300)[:, None], 0.0)
            turns[i, :, 2] = np.linalg.norm(phi[i], axis=1)
            if self.interpolation == "linear":
                turns[i, :, :2] = np.linalg.norm(self._omega[i], axis=1)[:, None]
            else:
                turns[i, :, 0] = np.sum(axis[i] * at_key[i], axis=1)
                turns[i, :, 1] = np.sum(axis[i] * at_key[i + 1], axis=1)
        return axis, turns

    def _turn(self, i: int, u: float):
        # each frame's turn into segment i (K, 3, 3) and its angular velocity (K, 3): the
        # angle is the Hermite interpolant from 0 to the segment's angle with the end rates
        dt = self.times[i + 1] - self.times[i]
        r0, r1, total = self._turns[i, :, 0], self._turns[i, :, 1], self._turns[i, :, 2]
        _, h10, h01, h11 = motion.hermite_basis(u)
        _, d10, d01, d11 = motion.hermite_rate_basis(u)
        angle = h10 * dt * r0 + h01 * total + h11 * dt * r1
        rate = (d10 * dt * r0 + d01 * total + d11 * dt * r1) / dt
        axis = self._axis[i]
        return motion.rotation_matrix(axis * angle[:, None]), axis * rate[:, None]

    def key_tables(self) -> dict:
        """Per-key arrays for a device upload (the control's target kernel): times, node
        positions, tangents and flow directions, node frames, turn axes and angles, arc centres
        with their tangents and residuals, float32 except the float64 times."""
        pos = np.stack([key.nodes for key in self.keys])
        spline = self.interpolation == "catmull-rom"
        f32 = {
            "position": pos,
            "tangent": self._m if spline else np.zeros_like(pos),
            # a moving path's tangents follow each key's nodes
            "flow": np.stack([self.skeleton_at(tk).flow_directions() for tk in self.times]),
            "rotation": self._r, "axis": self._axis, "turn": self._turns, "centre": self._c,
            "residual": self._residual,
            "centre_tangent": self._mc if spline else np.zeros_like(pos),
        }
        out = {k: np.asarray(v, dtype=np.float32) for k, v in f32.items()}
        out.update(time=self.times.astype(np.float64), interpolation=self.interpolation)
        return out

    def rotations(self, t: float) -> np.ndarray:
        """(K, 3, 3) rotation of each node's frame at time ``t`` relative to the first key.

        Transform keys give the transforms' rotation (scale removed); mesh and path keys a
        least-squares fit (Kabsch) of the motion of each node's graph neighbourhood (the
        node and the nodes within two edges). Between keys each frame turns about a fixed
        axis, the shortest way: at a constant rate (``linear``) or with the angle a cubic
        Hermite whose rates at the keys are Catmull-Rom's (``catmull-rom``).
        """
        i, u, clamped = self._segment(t)
        if len(self.times) == 1 or clamped:
            return self._r[0 if u == 0.0 else -1].copy()
        return self._turn(i, u)[0] @ self._r[i]

    def angular_velocities(self, t: float) -> np.ndarray:
        """(K, 3) angular velocity of each node's frame at time ``t`` [rad/s] (world axes)."""
        i, u, clamped = self._segment(t)
        if len(self.times) == 1 or clamped:
            return np.zeros((self.n_nodes, 3))
        return self._turn(i, u)[1]

    def nearest_key(self, t: float) -> int:
        return int(np.argmin(np.abs(self.times - float(t))))

    def _contour_motion(self, t: float):
        """(nearest key, node positions at t, per-node rotation from that key's pose to t)."""
        j = self.nearest_key(t)
        p = self.positions(t)
        if not self.rotates:
            return self.keys[j], p, None
        turn = np.einsum("kab,kcb->kac", self.rotations(t), self._r[j])  # R(t) R_j^T per node
        return self.keys[j], p, turn

    def _moved_contour(self, key, node: int, pts: np.ndarray, p: np.ndarray, turn) -> np.ndarray:
        rel = np.asarray(pts, dtype=np.float64) - key.nodes[node]
        if turn is not None:
            rel = rel @ turn[node].T
        return rel + p[node]

    def skeleton_at(self, t: float) -> Skeleton:
        """The nearest key's skeleton with its nodes at ``t`` and its contours carried along
        (moved with their node and turned with its frame, :meth:`rotations`)."""
        key, p, turn = self._contour_motion(t)
        contours = [[self._moved_contour(key, i, c, p, turn) for c in cl] for i, cl in enumerate(key.contours)]
        tangents = None
        if key.tangents is not None:
            tangents = _polyline_tangents(p, key.closed)
        return Skeleton(p, self.edges, self.levels, contours, key.radius, key.dim, key.kind, None,
                        tangents, key.closed)

    def contour_points(self, node: int, t: float = 0.0) -> np.ndarray:
        """(M, 3) float32 contour points of ``node`` at time ``t``: the nearest key's contour
        moved with the node and turned with its frame (exactly the key's contour at a key)."""
        key, p, turn = self._contour_motion(t)
        return self._moved_contour(key, int(node), key.contour_points(node), p, turn).astype(np.float32)

    def contour_csr(self, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Contours of all nodes at time ``t``, packed as :meth:`Skeleton.contour_csr`."""
        return self.skeleton_at(t).contour_csr()

    def flow_directions(self, t: float = 0.0) -> np.ndarray:
        """(K, 3) unit flow directions at time ``t`` (see :meth:`Skeleton.flow_directions`)."""
        return self.skeleton_at(t).flow_directions()

    @property
    def radius(self) -> np.ndarray:
        return self.keys[0].radius


def _rotation_part(m: np.ndarray) -> np.ndarray:
    # the rotation of an affine 4x4 (polar decomposition of its 3x3 part: scale and shear removed)
    u, _, vt = np.linalg.svd(m[:3, :3])
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def node_rotations(positions: np.ndarray, edges: np.ndarray, hops: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(n_keys, K, 3, 3) rotation of each node's neighbourhood from key 0 to each key, and
    (n_keys, K, 3) the neighbourhood's centroid at each key.

    For node c: the nodes within ``hops`` graph edges of c (all nodes when the graph has no
    edges), widened hop by hop while they lie on a line, and the rotation that best maps their
    key-0 offsets from their centroid onto the key's (Kabsch). A neighbourhood that stays on a
    line (a chain skeleton) leaves the turn about it undetermined: it gets the smallest
    rotation that turns the line; a single node, none.
    """
    p = np.asarray(positions, dtype=np.float64)
    n_keys, k = p.shape[:2]
    step = np.eye(k, dtype=np.int64)
    if len(edges):
        step[edges[:, 0], edges[:, 1]] = step[edges[:, 1], edges[:, 0]] = 1
    else:
        step[:] = 1
    scale = max(float(np.ptp(p[0], axis=0).max()), 1e-300)

    def spread(ring):
        a = p[0, ring] - p[0, ring].mean(axis=0)
        _, sa, va = np.linalg.svd(a, full_matrices=False)
        return a, int(np.sum(sa > 1e-6 * scale)), va

    out = np.broadcast_to(np.eye(3), (n_keys, k, 3, 3)).copy()
    centres = np.empty_like(p)
    for c in range(k):
        reach = np.zeros(k, dtype=np.int64)
        reach[c] = 1
        for _ in range(hops):
            reach = step @ reach
        a, rank, va = spread(np.flatnonzero(reach))
        while rank < 2 and np.count_nonzero(reach) < k:  # a line: widen until it spans a plane
            wider = step @ reach
            if np.count_nonzero(wider) == np.count_nonzero(reach):
                break
            reach = wider
            a, rank, va = spread(np.flatnonzero(reach))
        ring = np.flatnonzero(reach)
        centres[:, c] = p[:, ring].mean(axis=1)
        for key in range(1, n_keys):
            b = p[key, ring] - p[key, ring].mean(axis=0)
            if rank >= 2:
                out[key, c] = motion.kabsch_rotation(a, b)
            elif rank == 1:
                da = va[0]
                db = b.T @ (a @ da)
                if np.linalg.norm(db) > 1e-300:
                    out[key, c] = _align(da, db / np.linalg.norm(db))
    return out, centres


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # the smallest rotation taking unit vector a to unit vector b
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0.0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return motion.rotation_matrix(perp / np.linalg.norm(perp) * math.pi)
    return motion.rotation_matrix(axis / s * math.atan2(s, c))


def _key_kind(item) -> str:
    if isinstance(item, (trimesh.Trimesh, str, os.PathLike)):
        return "mesh"
    if isinstance(item, tuple) and len(item) == 2:
        return "mesh"
    arr = np.asarray(item)
    if arr.shape == (4, 4) and arr.dtype.kind in "fiu":
        return "transform"
    if arr.ndim == 2 and arr.shape[1] in (2, 3) and arr.dtype.kind in "fiu":
        return "path"
    raise ValueError(f"key item: expected a mesh, a path-line (n, 2|3) or a 4x4 transform, got {type(item).__name__} {arr.shape}")


def _match_to(prev: Skeleton, skel: Skeleton, index: int, time: float) -> Skeleton:
    """Reorder ``skel``'s nodes to correspond with ``prev``: same level, nearest centroid."""
    if skel.n_nodes != prev.n_nodes:
        raise ValueError(f"keys[{index}] (t={time}): {skel.n_nodes} skeleton nodes, the previous key has "
                         f"{prev.n_nodes}; the topology changed and the nodes cannot be matched "
                         "(try other levels, the extended builder or a transform key)")
    a = prev.nodes - prev.nodes.mean(axis=0)
    b = skel.nodes - skel.nodes.mean(axis=0)
    perm = np.empty(prev.n_nodes, dtype=np.int64)
    for lvl in np.unique(prev.levels):
        pi = np.flatnonzero(prev.levels == lvl)
        si = np.flatnonzero(skel.levels == lvl)
        if len(pi) != len(si):
            raise ValueError(f"keys[{index}] (t={time}): level {int(lvl)} has {len(si)} components, the previous "
                             f"key has {len(pi)}; the topology changed and the nodes cannot be matched")
        d = np.linalg.norm(a[pi][:, None, :] - b[si][None, :, :], axis=2)
        for flat in np.argsort(d, axis=None):  # greedy: closest pairs first
            r, c = np.unravel_index(flat, d.shape)
            if np.isfinite(d[r, c]):
                perm[pi[r]] = si[c]
                d[r, :] = np.inf
                d[:, c] = np.inf
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    edges = inv[skel.edges] if len(skel.edges) else skel.edges
    return Skeleton(skel.nodes[perm], edges, skel.levels[perm], [skel.contours[i] for i in perm],
                    skel.radius[perm], skel.dim, skel.kind, skel.mesh, None, False)


# --------------------------------------------------------------------------------------
# small argument helpers
# --------------------------------------------------------------------------------------


def _int_at_least(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer >= {lo}, got {value!r}")
    if value < lo:
        raise ValueError(f"{name}: must be >= {lo}, got {value}")
    return int(value)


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


# ------------------------------------------------------------------------------------------
# concave level contours: critical points as minor control points (thesis section 6.2, Fig. 6-1)
# ------------------------------------------------------------------------------------------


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
