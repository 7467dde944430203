# SPDX-License-Identifier: Apache-2.0
"""A liquid surface from the particles: a triangle mesh per frame for a renderer.

Method: each particle spreads its volume m/rho with its own smoothing length h (scaled by
``smoothing``) onto a regular grid of spacing ``cube_size``, giving the colour field
phi(x) = sum_j (m_j/rho_j) W(|x - x_j|, s h_j), the SPH interpolant of seed eq. (2.3) with
A = 1 (1 in the bulk, 0 outside); Warp's marching cubes extracts the level phi = ``iso``.
Vertex normals are -grad phi, vertex velocities the Shepard-normalised interpolant of the
particle velocities (for motion blur). The grid covers the particles' bounds plus the splat
reach, so every mesh is closed (the field is 0 on the grid's border) and wound outward.

Why Warp and not splashsurf (pysplashsurf, the SPH field's reconstruction library): splashsurf
takes one particle radius and one smoothing length for all particles, so it cannot follow the
adapted h that this library exists for, and it runs on the CPU only; the Warp path runs where
the simulation runs (CPU and CUDA) on the arrays it already has. The measurements behind the
choice are in ``benchmarks/NOTES.md`` (``benchmarks/surface_timing.py``).

Memory: a frame whose grid over the particles' bounding box fits ``grid_budget`` bytes is
meshed in one dense grid (the fastest). A larger one is cut into blocks of equal size, the
largest that fits the budget: only blocks within a splat radius of some particle are splatted
and marched, one after another in one reused block buffer (a one-node halo keeps the normals'
central differences), and the block meshes are welded along their seams by the grid edge each
seam vertex lies on, so the mesh is the dense one (the same triangles; on the CPU the same
field values) and stays closed. Memory is then one block plus the mesh, whatever the box: two
drops far apart cost two drops' blocks. Each seam plane is copied from the block meshed first
to the next, so both sides see one value per node (on CUDA the float atomics of the splat
could otherwise put a node on different sides of the level in the two blocks).

Limitations: a frame whose box would need more than ``max_nodes`` grid nodes is meshed with a
coarser cube (a warning says so, and :attr:`SurfaceMesh.cube_size` records the size used). The
blocked path's particle-to-block lists take 16 B per (particle, block) pair beside the budget while
they are sorted, then 4 B on the device (and 4 B of block ids on the host) during the block loop. 3D only: a
2D scene has no surface to mesh (its free surface is a curve).
"""

from __future__ import annotations

import ctypes
import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import _validate
from .memory import BYTES_PER_SURFACE_NODE

__all__ = ["SurfaceMesh", "SurfaceReconstructor", "DEFAULT_CUBE_FRACTION", "DEFAULT_ISO",
           "DEFAULT_SMOOTHING", "DEFAULT_MAX_NODES", "DEFAULT_GRID_BUDGET", "BYTES_PER_GRID_NODE"]

DEFAULT_CUBE_FRACTION = 0.5  #: default cube size in units of the scene's particle spacing dx
DEFAULT_ISO = 0.5  #: default iso level of the colour field (half-way between liquid and air)
DEFAULT_SMOOTHING = 1.0  #: default splat length in units of each particle's own h
DEFAULT_MAX_NODES = 2**34  #: bounding-box grid nodes per frame before the cube is coarsened
DEFAULT_GRID_BUDGET = 2**31  #: default grid memory per frame [B] (2 GiB: the 1M frame of surface_timing.py stays dense)
BYTES_PER_GRID_NODE = BYTES_PER_SURFACE_NODE  #: device bytes per grid node while meshed (``memory.BYTES_PER_SURFACE_NODE``)
MIN_BLOCK_CUBES = 8  #: the smallest block [cubes per side] a grid budget must allow


@dataclass(frozen=True)
class SurfaceMesh:
    """One frame's liquid surface.

    Attributes:
        points: (V, 3) float32 vertex positions [m].
        faces: (F, 3) int32 vertex indices, counter-clockwise seen from outside.
        normals: (V, 3) float32 unit outward normals.
        velocities: (V, 3) float32 [m/s], interpolated from the particles.
        cube_size: the grid spacing used [m] (larger than asked where ``max_nodes`` forced it).
    """

    points: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    velocities: np.ndarray
    cube_size: float

    @classmethod
    def empty(cls, cube_size: float) -> "SurfaceMesh":
        z = np.zeros((0, 3), np.float32)
        return cls(z, np.zeros((0, 3), np.int32), z, z, float(cube_size))


class SurfaceReconstructor:
    """Builds :class:`SurfaceMesh` frames from particles (see the module docstring).

    Args:
        dx: the scene's particle spacing [m]; sets the default cube size.
        h: the scene's reference smoothing length h0 [m]; bounds the cube size (a cube wider
            than the splat radius kappa s h0 would let particles fall between grid nodes).
        cube_size: grid spacing [m]; default ``DEFAULT_CUBE_FRACTION * dx``.
        iso: the colour-field level of the surface, in (0, 1); lower fattens the liquid.
        smoothing: the splat length in units of each particle's own h, > 0; larger gives a
            smoother, blobbier surface.
        kernel: "cubic" or "wendland", the smoothing kernel of the splat.
        domain_lo, domain_hi: the scene's domain corners [m], or None; a cube larger than the
            domain's smallest side is rejected.
        max_nodes: the most grid nodes one frame's bounding box may span before the cube is
            coarsened (a guard against particles flying far apart; memory is ``grid_budget``).
        grid_budget: device memory the grid of one frame may use [B]; a bounding-box grid
            larger than this is meshed block by block (``BYTES_PER_GRID_NODE`` per node).
        dim: the scene's dimension; 2 is rejected (no surface to mesh in 2D).
        device: Warp device the grid lives on (default: Warp's current device).

    Raises:
        ValueError: a bad argument, named in the message (``cube_size: ...``).
    """

    def __init__(self, dx, h, *, cube_size=None, iso=DEFAULT_ISO, smoothing=DEFAULT_SMOOTHING,
                 kernel: str = "cubic", domain_lo=None, domain_hi=None, max_nodes=DEFAULT_MAX_NODES,
                 grid_budget=DEFAULT_GRID_BUDGET, dim: int = 3, device=None):
        from .kernels.smoothing import KERNEL_NAMES, SUPPORT

        if _validate.dimension(dim) != 3:
            raise ValueError("dim: a liquid surface needs a 3D scene; this one is 2D (its free surface "
                             "is a curve: render the particles instead)")
        self.dx = _validate.positive("dx", dx)
        self.h = _validate.positive("h", h)
        self.iso = float(iso) if isinstance(iso, (int, float)) and not isinstance(iso, bool) else iso
        if not isinstance(self.iso, float) or not 0.0 < self.iso < 1.0:
            raise ValueError(f"iso: expected a colour-field level strictly between 0 and 1, got {iso!r}")
        self.smoothing = _validate.positive("smoothing", smoothing)
        self.kernel = _validate.choice("kernel", kernel, KERNEL_NAMES)
        self.support = float(SUPPORT)
        if cube_size is None:
            cube_size = DEFAULT_CUBE_FRACTION * self.dx
        self.cube_size = _validate.positive("cube_size", cube_size)
        reach = self.support * self.smoothing * self.h
        if self.cube_size > reach:
            raise ValueError(f"cube_size: {self.cube_size:g} m is wider than the splat radius kappa*smoothing*h = "
                             f"{reach:g} m, so particles would fall between grid nodes; use at most {reach:g} m "
                             f"(the default is {DEFAULT_CUBE_FRACTION:g} dx = {DEFAULT_CUBE_FRACTION * self.dx:g} m)")
        if (domain_lo is None) != (domain_hi is None):
            raise ValueError("domain_lo: give domain_lo and domain_hi together")
        if domain_lo is not None:
            side = float(np.min(np.asarray(domain_hi, np.float64) - np.asarray(domain_lo, np.float64)))
            if self.cube_size > side:
                raise ValueError(f"cube_size: {self.cube_size:g} m is larger than the domain "
                                 f"(smallest side {side:g} m); use a fraction of dx = {self.dx:g} m")
        if isinstance(max_nodes, bool) or not isinstance(max_nodes, (int, np.integer)) or max_nodes < 8:
            raise ValueError(f"max_nodes: expected an integer >= 8, got {max_nodes!r}")
        self.max_nodes = int(max_nodes)
        least = BYTES_PER_GRID_NODE * (MIN_BLOCK_CUBES + 3) ** 3
        if isinstance(grid_budget, bool) or not isinstance(grid_budget, (int, np.integer)) or grid_budget < least:
            raise ValueError(f"grid_budget: expected an integer number of bytes >= {least} (a block of "
                             f"{MIN_BLOCK_CUBES}^3 cubes at {BYTES_PER_GRID_NODE} B per node), got {grid_budget!r}")
        self.grid_budget = int(grid_budget)
        cubes = int(round((self.grid_budget / BYTES_PER_GRID_NODE) ** (1.0 / 3.0))) - 3
        while BYTES_PER_GRID_NODE * (cubes + 3) ** 3 > self.grid_budget:
            cubes -= 1
        self.block_cubes = cubes  #: cubes per side of a block (the grid holds one more node and a halo)
        self.last_grid_nodes = 0  #: nodes of the grid buffer of the last frame (the block's when blocked)
        self.last_blocks = 0  #: grids the last frame splatted and marched (1: dense)
        self.device = wp.get_device(device)
        self._warned = False

    def __repr__(self):
        return (f"SurfaceReconstructor(cube_size={self.cube_size:g}, iso={self.iso:g}, smoothing={self.smoothing:g}, "
                f"kernel={self.kernel!r}, grid_budget={self.grid_budget}, device={str(self.device)!r})")

    def grid_for(self, positions: np.ndarray, reach: float) -> tuple[np.ndarray, float, tuple[int, int, int]]:
        """``(origin [m], cube [m], (nx, ny, nz))`` of the grid covering ``positions`` (N, 3)
        and ``reach`` [m] around them, plus two empty cubes, the origin on multiples of the cube
        (so the grid does not slide between frames)."""
        cube = self.cube_size
        lo, hi = _validate.column_bounds(positions)
        lo = lo.astype(np.float64) - reach
        hi = hi.astype(np.float64) + reach
        while True:
            origin = (np.floor(lo / cube) - 2.0) * cube
            shape = tuple(int(k) for k in np.ceil((hi - origin) / cube) + 3)
            nodes = math.prod(shape)
            if nodes <= self.max_nodes:
                break
            cube *= max(1.01, (nodes / self.max_nodes) ** (1.0 / 3.0))
        if cube != self.cube_size and not self._warned:
            warnings.warn(f"surface: the particles span {hi - lo} m, more than max_nodes = {self.max_nodes} grid "
                          f"nodes at cube_size = {self.cube_size:g} m; meshing with cube_size = {cube:g} m "
                          "(said once per run)", RuntimeWarning, stacklevel=3)
            self._warned = True
        return origin, cube, shape

    def reconstruct(self, positions, velocities, mass, density, smoothing_length) -> SurfaceMesh:
        """The surface of one frame.

        Args:
            positions: (N, 3) [m]; velocities: (N, 3) [m/s]; mass: scalar or (N,) [kg];
            density: (N,) [kg/m^3]; smoothing_length: (N,) [m], each particle's own h.
            numpy or Warp arrays.
        """
        x = _validate.points("positions", positions, 3)
        n = len(x)
        v = _validate.points("velocities", velocities, 3)
        if len(v) != n:
            raise ValueError(f"velocities: expected {n} rows, got {len(v)}")
        rho = _validate.per_particle("density", density, n)
        h = _validate.per_particle("smoothing_length", smoothing_length, n)
        m = _validate.per_particle("mass", mass, n)
        if n == 0:
            return SurfaceMesh.empty(self.cube_size)
        reach = self.support * self.smoothing * float(h.max())
        origin, cube, shape = self.grid_for(x, reach)
        device = self.device
        particles = _ParticleArrays(x, v, (m / rho).astype(np.float32), h.astype(np.float32), device)
        if math.prod(shape) * BYTES_PER_GRID_NODE <= self.grid_budget:
            return self._dense(particles, origin, cube, shape)
        return self._blocked(particles, origin, cube, shape)

    def _splat(self, particles, ids, origin, cube, offset, field, momentum):
        from .kernels.surface import splat_kernel

        wp.launch(splat_kernel(self.kernel), dim=ids.shape[0], device=self.device, inputs=[
            ids, particles.x, particles.v, particles.volume, particles.h, self.smoothing, wp.vec3(*origin),
            float(cube), wp.vec3i(*(int(k) for k in offset))], outputs=[field, momentum])

    def _dense(self, particles, origin, cube, shape) -> SurfaceMesh:
        """One grid over the whole bounding box."""
        from .kernels.surface import surface_vertex_attributes

        device = self.device
        field = wp.zeros(shape, dtype=float, device=device)
        momentum = wp.zeros(shape, dtype=wp.vec3, device=device)
        ids = wp.array(np.arange(particles.n, dtype=np.int32), dtype=int, device=device)
        self._splat(particles, ids, origin, cube, (0, 0, 0), field, momentum)
        self.last_grid_nodes, self.last_blocks = math.prod(shape), 1
        upper = origin + (np.asarray(shape) - 1) * cube
        verts, indices = _marching_cubes(field, -self.iso, origin, upper)
        nv = verts.shape[0]
        if nv == 0 or indices.shape[0] == 0:
            return SurfaceMesh.empty(cube)
        normals = wp.empty(nv, dtype=wp.vec3, device=device)
        vel = wp.empty(nv, dtype=wp.vec3, device=device)
        wp.launch(surface_vertex_attributes, dim=nv, device=device,
                  inputs=[verts, field, momentum, wp.vec3(*origin), float(cube), normals, vel])
        return SurfaceMesh(
            points=verts.numpy().astype(np.float32, copy=False),
            faces=indices.numpy().astype(np.int32, copy=False).reshape(-1, 3),
            normals=normals.numpy(),
            velocities=vel.numpy(),
            cube_size=float(cube),
        )

    def _blocked(self, particles, origin, cube, shape) -> SurfaceMesh:
        """The bounding box cut into blocks of ``block_cubes`` cubes; only blocks within a
        splat radius of a particle are meshed (see the module docstring)."""
        from .kernels.surface import (copy_plane_in, copy_plane_out, crossing_edge_keys, crossing_edges,
                                      surface_vertex_attributes)

        device = self.device
        shape = np.asarray(shape, np.int64)
        cubes = np.minimum(self.block_cubes, shape - 1)  # cubes per block and axis
        nblocks = -(-(shape - 1) // cubes)
        global_shape = nblocks * cubes + 1  # nodes the blocks cover (keys of seam edges)
        blocks, starts, ids_all = bin_particles(particles, self.support * self.smoothing, origin, cube, cubes,
                                                 nblocks, device)
        active = set(int(b) for b in blocks)
        stride = (int(nblocks[1] * nblocks[2]), int(nblocks[2]), 1)
        halo_nodes = tuple(int(c) + 3 for c in cubes)
        field = wp.zeros(halo_nodes, dtype=float, device=device)
        momentum = wp.zeros(halo_nodes, dtype=wp.vec3, device=device)
        self.last_grid_nodes, self.last_blocks = math.prod(halo_nodes), len(blocks)
        mc_nodes = tuple(int(c) + 1 for c in cubes)
        threshold = -self.iso
        planes = {}  # (block, axis) -> its high seam plane, for the block above it on that axis
        parts = []
        for bi, block in enumerate(blocks):
            if bi and not device.is_cuda:
                _trim_host_heap()
            block = int(block)
            index = np.array([block // stride[0], (block // stride[1]) % nblocks[1], block % nblocks[2]], np.int64)
            low = index * cubes  # global node of the block's first marched node
            field.zero_()
            momentum.zero_()
            ids = ids_all[int(starts[bi]):int(starts[bi + 1])]
            self._splat(particles, ids, origin, cube, low - 1, field, momentum)
            view = field[1:mc_nodes[0] + 1, 1:mc_nodes[1] + 1, 1:mc_nodes[2] + 1]
            for axis in range(3):
                plane = planes.pop((block - stride[axis], axis), None) if index[axis] > 0 else None
                if plane is not None:
                    wp.launch(copy_plane_in, dim=plane.shape, device=device, inputs=[plane, axis, 0], outputs=[view])
            for axis in range(3):
                if index[axis] + 1 < nblocks[axis] and block + stride[axis] in active:
                    other = [mc_nodes[a] for a in range(3) if a != axis]
                    plane = wp.empty(tuple(other), dtype=float, device=device)
                    wp.launch(copy_plane_out, dim=plane.shape, device=device,
                              inputs=[view, axis, int(cubes[axis])], outputs=[plane])
                    planes[(block, axis)] = plane  # kept on the device (a plane of nodes) until its block
            lower = origin + low * cube
            verts, indices = _marching_cubes(view, threshold, lower, lower + cubes * cube)
            nv = verts.shape[0]
            if nv == 0 or indices.shape[0] == 0:
                continue
            crossing = wp.empty(math.prod(mc_nodes) * 3, dtype=wp.int32, device=device)
            wp.launch(crossing_edges, dim=(*mc_nodes, 3), device=device, inputs=[view, threshold], outputs=[crossing])
            rank = wp.empty_like(crossing)
            wp.utils.array_scan(crossing, rank, inclusive=True)
            if int(rank[-1:].numpy()[0]) != nv:
                raise RuntimeError(f"surface: Warp's marching cubes made {nv} vertices where {int(rank[-1:].numpy()[0])} "
                                   "grid edges cross the level; this Warp version numbers vertices differently")
            keys = wp.empty(nv, dtype=wp.int64, device=device)
            wp.launch(crossing_edge_keys, dim=crossing.shape[0], device=device, inputs=[
                crossing, rank, wp.vec3i(*mc_nodes), wp.vec3i(*(int(k) for k in low)),
                wp.vec3i(*(int(k) for k in global_shape))], outputs=[keys])
            del crossing, rank
            normals = wp.empty(nv, dtype=wp.vec3, device=device)
            vel = wp.empty(nv, dtype=wp.vec3, device=device)
            wp.launch(surface_vertex_attributes, dim=nv, device=device,
                      inputs=[verts, field, momentum, wp.vec3(*(origin + (low - 1) * cube)), float(cube), normals, vel])
            parts.append(_BlockMesh(low, _host(verts), _host(indices).reshape(-1, 3), _host(normals), _host(vel),
                                    _host(keys)))
            del verts, indices, keys, normals, vel  # before the next block's marching cubes
        if not parts:
            return SurfaceMesh.empty(cube)
        return _weld(parts, cubes, global_shape, origin, cube)


@functools.lru_cache(maxsize=None)
def _malloc_trim():
    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


def _trim_host_heap() -> None:
    """Give the freed pages of the last block's arrays back to the OS (glibc ``malloc_trim``).
    On the CPU the block buffers live on the C heap, where the mesh's small host copies land in
    their freed holes; without this, resident memory grows by about a block's scratch per block."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def _host(a: wp.array) -> np.ndarray:
    """A host copy that does not keep ``a`` alive (on the CPU ``numpy()`` is a view)."""
    return a.numpy() if a.device.is_cuda else a.numpy().copy()


class _ParticleArrays:
    """The particles' device arrays of one frame."""

    def __init__(self, x, v, volume, h, device):
        self.x = wp.array(x, dtype=wp.vec3, device=device)
        self.v = wp.array(v, dtype=wp.vec3, device=device)
        self.volume = wp.array(volume, dtype=float, device=device)
        self.h = wp.array(h, dtype=float, device=device)
        self.n = len(x)


@dataclass
class _BlockMesh:
    low: np.ndarray  # global node of the block's first marched node
    points: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    velocities: np.ndarray
    keys: np.ndarray  # global edge key of each vertex, ((I NY + J) NZ + K) 3 + axis


def bin_particles(particles, reach_per_h, origin, cube, cubes, nblocks, device):
    """``(blocks, starts, ids)``: the sorted linear indices of the blocks some particle's splat
    may reach, and the particles of block ``blocks[b]`` as ``ids[starts[b]:starts[b+1]]`` (a
    device array) in ascending order, the dense grid's summation order (a stable sort of
    pairs listed particle by particle). Conservative by a node, so a block left out holds a zero
    field."""
    from .kernels.surface import SplatBlocks, count_particle_blocks, list_particle_blocks

    n = particles.n
    grid = SplatBlocks()
    grid.reach_per_h, grid.origin, grid.cube = float(reach_per_h), wp.vec3(*origin), float(cube)
    grid.cubes, grid.nblocks = wp.vec3i(*(int(c) for c in cubes)), wp.vec3i(*(int(b) for b in nblocks))
    args = [particles.x, particles.h, grid]
    counts = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(count_particle_blocks, dim=n, device=device, inputs=args, outputs=[counts])
    offsets = wp.empty(n, dtype=wp.int32, device=device)
    wp.utils.array_scan(counts, offsets, inclusive=False)
    total = int(offsets[-1:].numpy()[0]) + int(counts[-1:].numpy()[0])
    del counts
    keys = wp.empty(2 * total, dtype=wp.int32, device=device)  # radix sort scratch: twice the pairs
    ids = wp.empty(2 * total, dtype=wp.int32, device=device)
    wp.launch(list_particle_blocks, dim=n, device=device, inputs=[*args, offsets], outputs=[keys, ids])
    del offsets
    wp.utils.radix_sort_pairs(keys, ids, total)
    block_of = _host(keys[:total])
    del keys
    starts = np.concatenate([[0], np.flatnonzero(np.diff(block_of)) + 1, [total]])
    # a copy of the sorted half: the scratch half is freed before the block loop, not held by a view
    return block_of[starts[:-1]], starts, wp.clone(ids[:total])


def _weld(parts, cubes, global_shape, origin, cube) -> SurfaceMesh:
    """One mesh from the block meshes: a vertex on a block's low seam plane is the vertex of the
    block below, found by its grid edge."""
    gy, gz = int(global_shape[1]), int(global_shape[2])
    owned_masks, on_high, total = [], [], 0
    for part in parts:
        axis = part.keys % 3
        node = part.keys // 3
        g = np.stack([node // (gy * gz), (node // gz) % gy, node % gz], axis=1)
        off_axis = axis[:, None] != np.arange(3)[None, :]  # the plane an edge lies in is across these axes
        low_plane = ((g == part.low) & off_axis).any(axis=1)
        high_plane = ((g == part.low + cubes) & off_axis).any(axis=1)
        owned_masks.append(~low_plane)
        on_high.append(high_plane & ~low_plane)
        _check_seam_vertices(part, g, axis, low_plane | high_plane, origin, cube)
    ids, seam_keys, seam_ids = [], [], []
    for part, owned, high in zip(parts, owned_masks, on_high):
        local = np.full(len(part.keys), -1, np.int64)
        local[owned] = total + np.arange(int(owned.sum()))
        total += int(owned.sum())
        ids.append(local)
        seam_keys.append(part.keys[high])
        seam_ids.append(local[high])
    seam_keys = np.concatenate(seam_keys)
    seam_ids = np.concatenate(seam_ids)
    sort = np.argsort(seam_keys)
    seam_keys, seam_ids = seam_keys[sort], seam_ids[sort]
    faces = []
    for part, owned, local in zip(parts, owned_masks, ids):
        wanted = part.keys[~owned]
        at = np.searchsorted(seam_keys, wanted)
        at = np.minimum(at, max(len(seam_keys) - 1, 0))
        if len(wanted) and (len(seam_keys) == 0 or np.any(seam_keys[at] != wanted)):
            raise RuntimeError("surface: a seam vertex of one block has no partner in the block below "
                               "(the blocks disagree on the field along their seam)")
        local[~owned] = seam_ids[at]
        faces.append(local[part.faces])

    def joined(name):
        return np.concatenate([getattr(p, name)[o] for p, o in zip(parts, owned_masks)]).astype(np.float32, copy=False)

    return SurfaceMesh(points=joined("points"), faces=np.concatenate(faces).astype(np.int32),
                       normals=joined("normals"), velocities=joined("velocities"), cube_size=float(cube))


def _check_seam_vertices(part, g, axis, seam, origin, cube):
    """Each seam vertex lies on the grid edge its key names (guards the vertex numbering of
    Warp's marching cubes that the keys assume)."""
    if not np.any(seam):
        return
    p = part.points[seam].astype(np.float64)
    rel = (p - origin) / cube - g[seam]
    along = np.take_along_axis(rel, axis[seam][:, None], axis=1)[:, 0]
    across = np.abs(rel).sum(axis=1) - np.abs(along)
    tol = 1e-3 + 1e-6 * np.abs(p).max(axis=1) / cube  # float32 positions resolve |p| / 2^24
    if np.any(across > tol) or np.any(along < -tol) or np.any(along > 1.0 + tol):
        raise RuntimeError("surface: a marching-cubes vertex does not lie on the grid edge its index names; "
                           "this Warp version numbers vertices differently")


def _marching_cubes(field, threshold: float, lower, upper):
    """Warp's marching cubes (pure Warp since 1.9, so CPU and CUDA): ``(verts, indices)``."""
    lower, upper = wp.vec3(*map(float, lower)), wp.vec3(*map(float, upper))
    try:  # Warp >= 1.18
        from warp.geometry import IsoSurfaceMarchingCubes
    except ImportError:  # Warp 1.12 - 1.17
        return wp.MarchingCubes.extract_surface_marching_cubes(field, threshold, lower, upper)
    return IsoSurfaceMarchingCubes.extract(field, threshold, lower=lower, upper=upper)
