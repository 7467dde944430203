# SPDX-License-Identifier: Apache-2.0
"""Node correspondence across key-frames, and each node's frame from its neighbourhood.

A key-framed skeleton needs node i of one key to be node i of the next (section 4.3: a skeletal
particle follows one critical point through the animation). :func:`match_nodes` reorders a key's
Reeb-graph nodes to the previous key's, level by level, nearest centroid first;
:func:`node_rotations` fits the rotation of each node's graph neighbourhood from key 0 to every
key (Kabsch, :func:`skelsph_warp.motion.kabsch_rotation`), which turns the node's contour with it
and carries the node on an arc rather than a chord.
"""

from __future__ import annotations

import numpy as np

from .. import motion
from .graph import Skeleton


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
                    out[key, c] = motion.align_vectors(da, db / np.linalg.norm(db))
    return out, centres


def match_nodes(prev: Skeleton, skel: Skeleton, index: int, time: float) -> Skeleton:
    """``skel`` with its nodes reordered to correspond with ``prev``'s (mesh keys).

    Within each level, nodes are paired closest first (greedy), distances taken between node
    positions relative to each skeleton's mean node [m], so that an object that moves between
    keys still matches; edges, levels, contours and radii follow the new order. ``index`` and
    ``time`` [s] are the key's, for the error message.

    Raises:
        ValueError: the node count or a level's component count differs from ``prev`` (the
            topology changed, so no one-to-one correspondence exists).

    Limitation: greedy, not an optimal assignment; a key whose components swap places by more
    than their spacing is matched wrongly. Path-line keys need no matching (arc length orders
    them) and keep no tangents here.
    """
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
