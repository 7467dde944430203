# SPDX-License-Identifier: Apache-2.0
"""The control skeleton: nodes, graph edges and level contours (thesis sections 2.4, 4.2).

:class:`Skeleton` is what every builder returns (Reeb graphs of meshes, :mod:`.reeb`; path-lines,
:mod:`.paths`) and what :class:`~skelsph_warp.skeleton.keyframes.KeyframedSkeleton` interpolates:
the nodes are the thesis' *critical points*, where the skeletal (control) particles are placed
(section 4.3); each node keeps its level contour(s), which the contour weight w_r of the adaptive
kernel reads (eq. (4.2), :mod:`skelsph_warp.kernels.adaptive`). Besides the data it answers the
graph questions the control force asks: degrees, Morse-critical nodes, cycles, the flow direction
at each node and the nearest sink downstream. Host-side numpy, float64.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import _validate
from .._components import connected_components
from .contours import DEFAULT_MEDIAL_SPACING, DEFAULT_PERSISTENCE, medial_spacing, minor_control_points


@dataclass
class Skeleton:
    """Nodes, edges and contours of a control skeleton.

    What the builders return and the control force reads: a skeletal particle is placed at
    each node (section 4.3), and its kernel length adapts to the node's contour (eq. (4.2)).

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

    def contour_extents(self) -> np.ndarray:
        """(K,) float64 largest distance of each node's contour points from the node [m] (0 for a
        node without contour points): the radius of the smallest ball about the node that holds
        its level contour, the reach of :class:`~skelsph_warp.control.SkeletalControl` with
        ``reach="contour"``."""
        out = np.zeros(self.n_nodes)
        for c in range(self.n_nodes):
            pts = self.contour_points(c).astype(np.float64)
            if len(pts):
                out[c] = float(np.linalg.norm(pts - self.nodes[c], axis=1).max())
        return out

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

    def out_degree(self) -> np.ndarray:
        """(K,) number of directed edges leaving each node (0 at a sink)."""
        out = np.zeros(self.n_nodes, dtype=np.int64)
        np.add.at(out, self.edges[:, 0], 1)
        return out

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
        out_deg = self.out_degree()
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
        out_deg = self.out_degree()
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

    def with_minor_nodes(self, cut: float = 1.0, merge: float = 0.25,
                         persistence: float = DEFAULT_PERSISTENCE,
                         spacing: float | None = DEFAULT_MEDIAL_SPACING) -> "Skeleton":
        """This skeleton with the minor control points of its level contours as extra nodes
        (thesis section 6.2, Fig. 6-1: a concave contour's critical points as control points).

        For each closed polyline of each node's contour, :func:`minor_control_points` gives
        points in the middle of the material with the local width w (the critical points of the
        distance from the node that survive ``persistence``, moved to the centre of the widest
        disc along the inward ray; the same points wherever the polyline starts). A point is
        kept as a node where it lies farther than w / 2 from its node: the node (a band's
        centroid) cannot stand for the material there, e.g. it sits in the hole of a U-shaped
        band or the band is a long bean whose ends are wider than its middle; on a convex,
        roughly round contour the minor points gather at the node and none is added. Each new node gets the parent's level, an edge from the parent,
        and as its contour the outline points within ``cut`` w of it (the local cross-section:
        eq. (4.2) over the whole outline would be dominated by the far points); its radius is
        their mean distance. New nodes come after the K old ones, in node order, so old indices
        stay. ``spacing`` [local widths; default :data:`~.contours.DEFAULT_MEDIAL_SPACING`;
        None or 0: the critical points only, as before] also adds points along the material's
        medial line between the critical points, at most about ``spacing`` widths apart
        (:func:`minor_control_points`), so that the middle of a long arm is held too; they are
        kept by the same rule (the C gets 5 per level instead of 3; the torus's 8 stay the same). Limitations: planar outlines only; a key-framed skeleton gets them through
        transform keys only (:class:`KeyframedSkeleton` ``minor_points``).
        """
        cut = _validate.positive("cut", cut)
        merge = _validate.positive("merge", merge, allow_zero=True)
        persistence = _validate.positive("persistence", persistence, allow_zero=True)
        spacing = medial_spacing("spacing", spacing)
        nodes, levels, edges, contours, radius = [], [], [], [], []
        for c in range(self.n_nodes):
            for line in self.contours[c]:
                pts = np.asarray(line, dtype=np.float64).reshape(-1, 3)
                if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
                    pts = pts[:-1]
                if len(pts) < 4:
                    continue
                minor, widths = minor_control_points(pts, centre=self.nodes[c], merge=merge,
                                                     persistence=persistence, spacing=spacing)
                for q, w in zip(minor, widths):
                    if np.linalg.norm(q - self.nodes[c]) <= 0.5 * w:
                        continue
                    local = pts[np.linalg.norm(pts - q, axis=1) <= cut * w]
                    if len(local) < 2:
                        continue
                    nodes.append(q)
                    levels.append(self.levels[c])
                    edges.append((c, self.n_nodes + len(nodes) - 1))
                    contours.append([local])
                    radius.append(float(np.linalg.norm(local - q, axis=1).mean()))
        if not nodes:
            return Skeleton(self.nodes.copy(), self.edges.copy(), self.levels.copy(), list(self.contours),
                            self.radius.copy(), self.dim, self.kind, self.mesh, self.tangents, self.closed)
        return Skeleton(np.vstack([self.nodes, nodes]), np.vstack([self.edges.reshape(-1, 2), edges]),
                        np.concatenate([self.levels, levels]), list(self.contours) + contours,
                        np.concatenate([self.radius, radius]), self.dim, self.kind, self.mesh, None, self.closed)

    def transformed(self, transform) -> "Skeleton":
        """This skeleton moved by a 4x4 affine ``transform`` (rigid or uniformly scaled)."""
        m = _validate.transform_matrix("transform", transform)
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
