# SPDX-License-Identifier: Apache-2.0
"""The blocked liquid surface: the dense grid's mesh, closed across the seams, skipping empty
blocks, and never more grid memory than ``grid_budget``."""

import numpy as np
import pytest
import trimesh
import warp as wp

from skelsph_warp.surface import BYTES_PER_GRID_NODE, SurfaceReconstructor

RHO0 = 1000.0
DX = 0.05
H = 1.2 * DX
SMALL_BUDGET = 200_000  # blocks of 11 cubes: the scene below needs about 140 of them


def lattice_sphere(radius, centre):
    g = np.arange(-radius, radius + 0.5 * DX, DX)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return (x[np.linalg.norm(x, axis=1) < radius] + np.asarray(centre)).astype(np.float32)


def two_drops():
    """A drop and a smaller one far from it, some particles with a longer h, random velocities."""
    x = np.concatenate([lattice_sphere(0.3, (0.5, 0.5, 0.5)), lattice_sphere(0.2, (6.0, 0.6, 0.45))])
    n = len(x)
    rng = np.random.default_rng(3)
    x = x + rng.uniform(-0.1, 0.1, x.shape).astype(np.float32) * DX
    h = np.where(rng.random(n) < 0.2, 1.5 * H, H).astype(np.float32)
    v = rng.normal(size=(n, 3)).astype(np.float32)
    return x, v, RHO0 * DX**3, np.full(n, RHO0, np.float32), h


def vertex_order(mesh):
    q = np.round(mesh.points / (1e-3 * mesh.cube_size)).astype(np.int64)
    return np.lexsort(q.T)


def test_blocked_mesh_is_the_dense_mesh(device):
    frame = two_drops()
    dense_rec = SurfaceReconstructor(DX, H, device=device)
    dense = dense_rec.reconstruct(*frame)
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALL_BUDGET, device=device)
    blocked = rec.reconstruct(*frame)
    assert dense_rec.last_blocks == 1 and rec.last_blocks > 20
    tm = trimesh.Trimesh(blocked.points, blocked.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0.0
    ref = trimesh.Trimesh(dense.points, dense.faces, process=False)
    assert tm.area == pytest.approx(ref.area, rel=1e-5)
    assert tm.volume == pytest.approx(ref.volume, rel=1e-5)
    assert blocked.cube_size == dense.cube_size
    if device != "cpu":
        return  # float atomics: the two grids may differ in the last bits (and a crossing with them)
    # the same field on the CPU: the same vertices, one per crossed grid edge, and the same triangles
    assert len(blocked.points) == len(dense.points) and len(blocked.faces) == len(dense.faces)
    a, b = vertex_order(dense), vertex_order(blocked)
    np.testing.assert_allclose(blocked.points[b], dense.points[a], atol=1e-6)
    np.testing.assert_allclose(blocked.normals[b], dense.normals[a], atol=1e-4)
    np.testing.assert_allclose(blocked.velocities[b], dense.velocities[a], atol=1e-4)
    rank_a, rank_b = np.empty_like(a), np.empty_like(b)
    rank_a[a], rank_b[b] = np.arange(len(a)), np.arange(len(b))

    def triangles(faces, rank):  # each triangle by its vertices' ranks, rotated to start at the lowest
        t = rank[faces]
        start = np.argmin(t, axis=1)
        rolled = np.stack([t[np.arange(len(t)), (start + k) % 3] for k in range(3)], axis=1)
        return rolled[np.lexsort(rolled.T[::-1])]

    np.testing.assert_array_equal(triangles(blocked.faces, rank_b), triangles(dense.faces, rank_a))


def test_only_blocks_near_particles_are_meshed():
    x, v, m, rho, h = two_drops()
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALL_BUDGET, device="cpu")
    rec.reconstruct(x, v, m, rho, h)
    _, _, shape = rec.grid_for(x, rec.support * float(h.max()))
    box_blocks = np.prod(-(-(np.asarray(shape) - 1) // rec.block_cubes))
    # the gap between the drops is empty: the blocks of two drops, not of the box between them
    assert rec.last_blocks < 0.4 * box_blocks
    assert rec.last_grid_nodes == (rec.block_cubes + 3) ** 3


def test_blocked_grid_memory_stays_within_the_budget(live_warp_bytes):
    x, v, m, rho, h = two_drops()
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALL_BUDGET, device="cpu")
    _, _, shape = rec.grid_for(x, rec.support * float(h.max()))
    assert np.prod(shape) * BYTES_PER_GRID_NODE > 30 * SMALL_BUDGET  # the dense grid would not fit
    live = live_warp_bytes
    mesh = rec.reconstruct(x, v, m, rho, h)
    assert len(mesh.faces) > 1000 and rec.last_blocks > 20
    assert 0.2 * SMALL_BUDGET < live.peak <= SMALL_BUDGET
    # the dense path is taken when the box fits, and counted the same way
    dense = SurfaceReconstructor(DX, H, grid_budget=int(np.prod(shape)) * BYTES_PER_GRID_NODE, device="cpu")
    live.peak = live.live = 0
    dense.reconstruct(x, v, m, rho, h)
    assert dense.last_blocks == 1 and live.peak <= dense.grid_budget


def test_bad_grid_budget():
    for bad in (0, 1000, 2.5e9, True, "1 GiB", None):
        with pytest.raises(ValueError, match=r"grid_budget: expected an integer number of bytes >= 85184"):
            SurfaceReconstructor(DX, H, grid_budget=bad)
    assert SurfaceReconstructor(DX, H, grid_budget=85184).block_cubes == 8


def test_seams_stay_closed_when_blocks_sum_a_shared_node_differently(monkeypatch):
    # on CUDA the splat's float atomics sum in any order, so two blocks may hold a seam node a
    # few ulp apart, on either side of the level: here each block's field gets its own noise
    # (far larger than that), and the seam planes copied from block to block must still agree
    x, v, m, rho, h = two_drops()
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALL_BUDGET, device="cpu")
    splat = SurfaceReconstructor._splat
    rng = np.random.default_rng(7)

    def noisy_splat(self, particles, ids, origin, cube, offset, field, momentum):
        splat(self, particles, ids, origin, cube, offset, field, momentum)
        values = field.numpy()
        values += rng.uniform(-0.02, 0.02, values.shape).astype(np.float32) * (values != 0.0)

    monkeypatch.setattr(SurfaceReconstructor, "_splat", noisy_splat)
    mesh = rec.reconstruct(x, v, m, rho, h)
    tm = trimesh.Trimesh(mesh.points, mesh.faces, process=False)
    assert rec.last_blocks > 20 and tm.is_watertight and tm.is_winding_consistent


def test_particle_block_lists_free_their_sort_scratch(monkeypatch):
    """``bin_particles`` sorts (block, particle) pairs in arrays twice their length (the radix
    sort's scratch); the ids it returns are their own array, so the scratch is freed before the
    block loop instead of being held for the whole frame by a view."""
    import gc
    import weakref

    from skelsph_warp import surface

    made, returned = [], []
    empty, bin_particles = wp.empty, surface.bin_particles

    def recorded_empty(*args, **kwargs):
        a = empty(*args, **kwargs)
        made.append(weakref.ref(a))
        return a

    def recorded_bin(*args, **kwargs):
        monkeypatch.setattr(wp, "empty", recorded_empty)
        try:
            out = bin_particles(*args, **kwargs)
        finally:
            monkeypatch.setattr(wp, "empty", empty)
        returned.append(out)
        return out

    monkeypatch.setattr(surface, "bin_particles", recorded_bin)
    x, v, m, rho, h = two_drops()
    rec = SurfaceReconstructor(DX, H, grid_budget=SMALL_BUDGET, device="cpu")
    rec.reconstruct(x, v, m, rho, h)
    gc.collect()
    blocks, starts, ids = returned[0]
    total = int(starts[-1])
    assert total > len(x) and ids.shape[0] == total
    assert [r for r in made if r() is not None and r().shape[0] == 2 * total] == []
