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

The weld runs on the device as the blocks are meshed, so a GPU frame copies its mesh to the
host once instead of block by block, and no numpy weld runs on the host: blocks go in ascending
index, so the block below on each axis is done first and has published the final ids of the
vertices on its high seam plane in a small table (2 int32 a node of the plane, kept until the
block above takes it, like the seam planes of the field); a vertex on a block's low seam plane
takes its id from there, every other vertex is the block's own and is numbered next. The blocks'
owned vertices and faces stay on the device until the frame joins them (the mesh, plus one joined
array while they are copied).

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
        splat radius of a particle are meshed (see the module docstring).

        The weld runs on the device, block by block in ascending block index, so the blocks
        below a block on x, y and z come before it: a vertex on one of the block's low seam
        planes takes the id the block below published in that plane's seam table, every other
        vertex is the block's own and gets the next id. The block keeps its owned vertices and
        its remapped faces on the device, and the frame joins them and copies each output array
        to the host once, at the end (no host copy or numpy weld per block)."""
        from .kernels.surface import SEAM_OFF_EDGE, SEAM_UNPARTNERED, copy_plane_in, copy_plane_out

        device = self.device
        shape = np.asarray(shape, np.int64)
        cubes = np.minimum(self.block_cubes, shape - 1)  # cubes per block and axis
        nblocks = -(-(shape - 1) // cubes)
        blocks, starts, ids_all = bin_particles(particles, self.support * self.smoothing, origin, cube, cubes,
                                                 nblocks, device)
        active = set(int(b) for b in blocks)
        stride = (int(nblocks[1] * nblocks[2]), int(nblocks[2]), 1)
        halo_nodes = tuple(int(c) + 3 for c in cubes)
        field = wp.zeros(halo_nodes, dtype=float, device=device)
        momentum = wp.zeros(halo_nodes, dtype=wp.vec3, device=device)
        self.last_grid_nodes, self.last_blocks = math.prod(halo_nodes), len(blocks)
        mc_nodes = tuple(int(c) + 1 for c in cubes)
        planes = {}  # (block, axis) -> its high seam plane of the field, for the block above it on that axis
        seam_ids = {}  # (block, axis) -> the vertex ids on that plane, for the block above it
        seam_errors = wp.zeros(2, dtype=wp.int32, device=device)  # checked once, after the last block
        parts = _MeshParts()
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
            below, above = [None] * 3, [None] * 3
            for axis in range(3):
                if index[axis] > 0:
                    plane = planes.pop((block - stride[axis], axis), None)
                    if plane is not None:
                        wp.launch(copy_plane_in, dim=plane.shape, device=device, inputs=[plane, axis, 0],
                                  outputs=[view])
                    below[axis] = seam_ids.pop((block - stride[axis], axis), None)
            for axis in range(3):
                if index[axis] + 1 < nblocks[axis] and block + stride[axis] in active:
                    other = tuple(mc_nodes[a] for a in range(3) if a != axis)
                    plane = wp.empty(other, dtype=float, device=device)
                    wp.launch(copy_plane_out, dim=plane.shape, device=device,
                              inputs=[view, axis, int(cubes[axis])], outputs=[plane])
                    planes[(block, axis)] = plane  # kept on the device (a plane of nodes) until its block
                    above[axis] = wp.empty((*other, 2), dtype=wp.int32, device=device)  # the plane's 2 edges a node
                    above[axis].fill_(-1)  # -1: no vertex on that edge
                    seam_ids[(block, axis)] = above[axis]
            lower = origin + low * cube
            verts, indices = _marching_cubes(view, -self.iso, lower, lower + cubes * cube)
            if verts.shape[0] == 0 or indices.shape[0] == 0:
                continue
            self._weld_block(verts, indices, view, field, momentum, origin, cube, low, mc_nodes, below, above,
                             seam_errors, parts)
            del verts, indices  # before the next block's marching cubes
        off_edge, unpartnered = (int(k) for k in seam_errors.numpy()[[SEAM_OFF_EDGE, SEAM_UNPARTNERED]])
        if off_edge:
            raise RuntimeError("surface: a marching-cubes vertex does not lie on the grid edge its index names; "
                               "this Warp version numbers vertices differently")
        if unpartnered:
            raise RuntimeError("surface: a seam vertex of one block has no partner in the block below "
                               "(the blocks disagree on the field along their seam)")
        if parts.vertices == 0:
            return SurfaceMesh.empty(cube)
        return parts.mesh(cube, device)

    def _weld_block(self, verts, indices, view, field, momentum, origin, cube, low, mc_nodes, below, above,
                    seam_errors, parts):
        """One block's mesh welded to the blocks before it, on the device: its vertices' edges,
        owned flags and frame-wide ids (seam ones from the tables ``below``), its high-plane ids
        published in the tables ``above``, and its owned vertices and remapped faces appended to
        ``parts``. One host read: the block's crossing and owned vertex counts."""
        from .kernels.surface import (classify_block_vertices, crossing_edge_vertices, crossing_edges,
                                      owned_block_vertices, publish_seam_ids, remap_faces, resolve_vertex_ids)

        device = self.device
        nv = verts.shape[0]
        shape = wp.vec3i(*mc_nodes)
        crossing = wp.empty(math.prod(mc_nodes) * 3, dtype=wp.int32, device=device)
        wp.launch(crossing_edges, dim=(*mc_nodes, 3), device=device, inputs=[view, -self.iso], outputs=[crossing])
        rank = wp.empty_like(crossing)
        wp.utils.array_scan(crossing, rank, inclusive=True)
        vertex_edges = wp.empty(nv, dtype=wp.int32, device=device)
        wp.launch(crossing_edge_vertices, dim=crossing.shape[0], device=device, inputs=[crossing, rank],
                  outputs=[vertex_edges])
        owned = wp.empty(nv, dtype=wp.int32, device=device)
        wp.launch(classify_block_vertices, dim=nv, device=device, inputs=[
            verts, vertex_edges, shape, wp.vec3i(*(int(k) for k in low)), wp.vec3d(*origin), float(cube)],
            outputs=[owned, seam_errors])
        owned_rank = wp.empty(nv, dtype=wp.int32, device=device)
        wp.utils.array_scan(owned, owned_rank, inclusive=True)
        counts = wp.empty(2, dtype=wp.int32, device=device)
        wp.copy(counts, rank, dest_offset=0, src_offset=rank.shape[0] - 1, count=1)
        wp.copy(counts, owned_rank, dest_offset=1, src_offset=nv - 1, count=1)
        crossings, nowned = (int(k) for k in counts.numpy())
        del crossing, rank
        if crossings != nv:
            raise RuntimeError(f"surface: Warp's marching cubes made {nv} vertices where {crossings} "
                               "grid edges cross the level; this Warp version numbers vertices differently")
        ids = wp.empty(nv, dtype=wp.int32, device=device)
        wp.launch(resolve_vertex_ids, dim=nv, device=device, inputs=[
            vertex_edges, owned_rank, shape, parts.vertices, *below], outputs=[ids, seam_errors])
        wp.launch(publish_seam_ids, dim=nv, device=device, inputs=[vertex_edges, ids, shape], outputs=above)
        points, normals, velocities = (frame_mesh_array(nowned, wp.vec3, device) for _ in range(3))
        wp.launch(owned_block_vertices, dim=nv, device=device, inputs=[
            verts, owned, owned_rank, field, momentum, wp.vec3(*(origin + (low - 1) * cube)), float(cube)],
            outputs=[points, normals, velocities])
        faces = frame_mesh_array(indices.shape[0], wp.int32, device)
        wp.launch(remap_faces, dim=indices.shape[0], device=device, inputs=[indices, ids], outputs=[faces])
        parts.append(points, normals, velocities, faces)


@functools.lru_cache(maxsize=None)
def _malloc_trim():
    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


def _trim_host_heap() -> None:
    """Give the freed pages of the last block's arrays back to the OS (glibc ``malloc_trim``).
    On the CPU the block buffers live on the C heap, where the blocks' small mesh parts land in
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


def frame_mesh_array(n: int, dtype, device) -> wp.array:
    """An array of a blocked frame's mesh on the device: a block's owned vertices or faces, or a
    joined output. Apart from the grid's ``grid_budget``: the mesh grows with the surface, not
    with the block (``benchmarks/surface_timing.py`` counts these apart)."""
    return wp.empty(n, dtype=dtype, device=device)


class _MeshParts:
    """The blocks' meshes of a blocked frame, on the device until :meth:`mesh` joins them."""

    def __init__(self):
        self.points, self.normals, self.velocities, self.faces = [], [], [], []
        self.vertices = 0  # owned vertices so far: the next block's first id

    def append(self, points, normals, velocities, faces):
        self.points.append(points)
        self.normals.append(normals)
        self.velocities.append(velocities)
        self.faces.append(faces)
        self.vertices += points.shape[0]

    def mesh(self, cube, device) -> SurfaceMesh:
        """The frame's mesh: one array per output on the device, filled block by block, then one
        host copy of it. The parts are freed array by array, so the frame holds at most the mesh
        plus one joined array."""
        points, normals, velocities, faces = (
            _joined_host(getattr(self, name), dtype, device) for name, dtype in (
                ("points", wp.vec3), ("normals", wp.vec3), ("velocities", wp.vec3), ("faces", wp.int32)))
        return SurfaceMesh(points=points, faces=faces.reshape(-1, 3), normals=normals, velocities=velocities,
                           cube_size=float(cube))


def _joined_host(parts: list, dtype, device) -> np.ndarray:
    """The parts end to end on the device (emptying ``parts``), as one host array."""
    joined = frame_mesh_array(sum(p.shape[0] for p in parts), dtype, device)
    at = 0
    for i, part in enumerate(parts):
        if part.shape[0]:
            wp.copy(joined, part, dest_offset=at, count=part.shape[0])
        at += part.shape[0]
        parts[i] = None  # freed once copied
    del part
    parts.clear()
    return joined.numpy()  # on the CPU a view that keeps ``joined`` as the output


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


def _marching_cubes(field, threshold: float, lower, upper):
    """Warp's marching cubes (pure Warp since 1.9, so CPU and CUDA): ``(verts, indices)``."""
    lower, upper = wp.vec3(*map(float, lower)), wp.vec3(*map(float, upper))
    try:  # Warp >= 1.18
        from warp.geometry import IsoSurfaceMarchingCubes
    except ImportError:  # Warp 1.12 - 1.17
        return wp.MarchingCubes.extract_surface_marching_cubes(field, threshold, lower, upper)
    return IsoSurfaceMarchingCubes.extract(field, threshold, lower=lower, upper=upper)
