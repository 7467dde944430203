# SPDX-License-Identifier: Apache-2.0
"""The blocked surface's weld on the device (``kernels/surface.py``): vertices where four blocks
meet are welded once, the guards against a seam vertex without a partner and against a vertex
off the grid edge it is numbered by still fire, and the frame's mesh on the device stays the
mesh plus one joined array."""

import numpy as np
import pytest
import trimesh
import warp as wp

from skelsph_warp.kernels import surface as sk
from skelsph_warp.surface import SurfaceReconstructor

RHO0 = 1000.0
DX = 0.05
H = 1.2 * DX
SMALLEST_BUDGET = 85184  # blocks of 8 cubes (0.2 m): a drop of 0.6 m spans four blocks a side


def drop(radius=0.3, centre=(0.5, 0.5, 0.5), seed=5):
    g = np.arange(-radius, radius + 0.5 * DX, DX)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    x = (x[np.linalg.norm(x, axis=1) < radius] + np.asarray(centre)).astype(np.float32)
    rng = np.random.default_rng(seed)
    x = x + rng.uniform(-0.1, 0.1, x.shape).astype(np.float32) * DX
    n = len(x)
    return x, rng.normal(size=(n, 3)).astype(np.float32), RHO0 * DX**3, np.full(n, RHO0, np.float32), \
        np.full(n, H, np.float32)


def triangles(mesh):
    """The triangles as sorted rows of their vertices' ranks in a position order (rotated to
    start at the lowest rank), comparable between two numberings of one mesh."""
    q = np.round(mesh.points / (1e-3 * mesh.cube_size)).astype(np.int64)
    order = np.lexsort(q.T)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    t = rank[mesh.faces]
    start = np.argmin(t, axis=1)
    rolled = np.stack([t[np.arange(len(t)), (start + k) % 3] for k in range(3)], axis=1)
    return rolled[np.lexsort(rolled.T[::-1])], order


def test_vertices_where_four_blocks_meet_are_welded_once():
    frame = drop()
    dense = SurfaceReconstructor(DX, H, device="cpu").reconstruct(*frame)
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALLEST_BUDGET, device="cpu")
    blocked = rec.reconstruct(*frame)
    assert rec.block_cubes == 8 and rec.last_blocks >= 27
    # dense vertices on the edges where four blocks meet: both coordinates across the edge on a
    # block boundary, so the vertex lies in two seam planes (two low planes of the block above both)
    origin, cube, _ = rec.grid_for(frame[0], rec.support * rec.smoothing * float(frame[4].max()))
    q = (dense.points.astype(np.float64) - origin) / cube
    on_node_plane = np.abs(q - np.round(q)) < 1e-3
    on_block_plane = on_node_plane & (np.round(q).astype(np.int64) % rec.block_cubes == 0)
    assert np.count_nonzero(on_block_plane.sum(axis=1) == 2) >= 8
    # one vertex each, the dense mesh's, and the same closed triangles
    assert len(blocked.points) == len(dense.points) and len(blocked.faces) == len(dense.faces)
    (tb, ob), (td, od) = triangles(blocked), triangles(dense)
    np.testing.assert_allclose(blocked.points[ob], dense.points[od], atol=1e-6)
    np.testing.assert_allclose(blocked.normals[ob], dense.normals[od], atol=1e-4)
    np.testing.assert_array_equal(tb, td)
    tm = trimesh.Trimesh(blocked.points, blocked.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent


def spy_launches(monkeypatch, after):
    """Wraps ``wp.launch``: ``after(kernel, inputs, outputs)`` runs after each launch, and may
    change the arrays it gets (on the CPU device their ``numpy()`` is a view)."""
    launch = wp.launch

    def spied(kernel, *args, **kwargs):
        launch(kernel, *args, **kwargs)
        after(kernel, kwargs.get("inputs", []), kwargs.get("outputs", []))

    monkeypatch.setattr(wp, "launch", spied)


def test_a_seam_vertex_without_a_partner_in_the_block_below_is_an_error(monkeypatch):
    dropped = []

    def drop_one_published_id(kernel, inputs, outputs):
        if kernel is not sk.publish_seam_ids or dropped:
            return
        for table in outputs:
            ids = table.numpy() if table is not None else np.zeros(0)
            if np.any(ids >= 0):  # the block above has the same vertex on its low plane
                ids[np.unravel_index(np.argmax(ids >= 0), ids.shape)] = -1
                dropped.append(True)
                return

    spy_launches(monkeypatch, drop_one_published_id)
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALLEST_BUDGET, device="cpu")
    with pytest.raises(RuntimeError, match="a seam vertex of one block has no partner in the block below"):
        rec.reconstruct(*drop())
    assert dropped


def test_a_seam_vertex_whose_block_below_published_no_table_is_an_error(monkeypatch):
    launch = wp.launch

    def without_tables(kernel, *args, **kwargs):
        if kernel is sk.resolve_vertex_ids:  # the seam tables left out, as where no block below was meshed
            kwargs["inputs"] = [None if isinstance(a, wp.array) and a.ndim == 3 else a for a in kwargs["inputs"]]
        launch(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", without_tables)
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALLEST_BUDGET, device="cpu")
    with pytest.raises(RuntimeError, match="a seam vertex of one block has no partner in the block below"):
        rec.reconstruct(*drop())


def test_a_vertex_numbering_unlike_the_edges_is_an_error(monkeypatch):
    # as a Warp whose marching cubes numbered its vertices in another order would give: the
    # counts agree, but a seam vertex no longer lies on the edge its index names
    reversed_blocks = []
    launch = wp.launch

    def reversing(kernel, *args, **kwargs):
        if kernel is sk.classify_block_vertices:
            verts = kwargs["inputs"][0].numpy()
            verts[:] = verts[::-1].copy()
            reversed_blocks.append(True)
        launch(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", reversing)
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALLEST_BUDGET, device="cpu")
    with pytest.raises(RuntimeError, match="does not lie on the grid edge its index names"):
        rec.reconstruct(*drop())
    assert reversed_blocks


def test_the_frame_mesh_on_the_device_is_the_mesh_plus_one_joined_array(live_warp_bytes):
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALLEST_BUDGET, device="cpu")
    live = live_warp_bytes
    mesh = rec.reconstruct(*drop())
    arrays = (mesh.points, mesh.normals, mesh.velocities, mesh.faces)
    mesh_bytes = sum(a.nbytes for a in arrays)
    assert rec.last_blocks >= 27 and len(mesh.faces) > 1000
    # the blocks' parts (the mesh) and, while they are joined, one output array beside them
    assert mesh_bytes < live.mesh_peak <= mesh_bytes + max(a.nbytes for a in arrays)
    # the block's grid and scratch, the seam planes and their id tables stay in the budget
    assert live.peak <= SMALLEST_BUDGET
