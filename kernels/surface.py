# SPDX-License-Identifier: Apache-2.0
"""Warp kernels of the liquid surface: a colour field splatted on a grid, and what a mesh needs.

The surface is the level set phi(x) = iso of the SPH interpolant of the colour A = 1,
seed eq. (2.3) with A_j = 1: phi(x) = sum_j (m_j / rho_j) W(|x - x_j|, s h_j) (1 inside the
bulk, 0 far outside, about 1/2 on the free surface). Each particle spreads its own volume with
its own (adapted) length h_j, scaled by the smoothing factor s, so the surface follows what the
adaptive kernel length keeps: a thin tail whose particles were given a longer h stays joined.

The splat is a scatter: particle j adds to every grid node within kappa s h_j (atomics), so a
particle pays for its own support only, whatever the largest h. Float atomics make the sums
order dependent on CUDA (last-bit differences between runs); the mesh's topology can then differ
where phi touches the iso level exactly, which is harmless for a render.

The grid holds -phi (and -phi u for the velocity), so the inside is negative, the sign
convention of Warp's marching cubes for outward winding.

A grid array may be one block of a larger global grid: ``offset`` is the global index of its
node (0, 0, 0), and node positions are computed from the global index, so a block holds
bit for bit the values the whole grid would hold there (on the CPU, where the splat's sums run
in particle order). The blocked surface also needs the seam planes copied from block to block
(:func:`copy_plane_out`, :func:`copy_plane_in`) so two blocks never classify a shared node
differently (float atomics on CUDA), and welds the block meshes on the device: each
marching-cubes vertex's block-local edge (:func:`crossing_edges`, :func:`crossing_edge_vertices`),
the vertices a block owns (not on its low seam planes: :func:`classify_block_vertices`), their
frame-wide ids, the others' looked up in the seam tables the blocks below published
(:func:`resolve_vertex_ids`, :func:`publish_seam_ids`), and the block's part of the mesh
(:func:`owned_block_vertices`, :func:`remap_faces`).
"""

from __future__ import annotations

import functools

import warp as wp

from .smoothing import smoothing_kernel


@wp.func
def colour_field_weight(volume: float, w: float) -> float:
    # one particle's share of the colour field, seed eq. (2.3) with A_j = 1: (m_j / rho_j) W
    return volume * w


@wp.func
def node_range(lo: float, hi: float, origin: float, cube: float, offset: int, n: int) -> wp.vec2i:
    """Array nodes a whose global node a + offset at origin + (a + offset) cube lies in
    [lo, hi], clipped to [0, n - 1] (empty: a0 > a1)."""
    a0 = wp.max(int(wp.ceil((lo - origin) / cube)) - offset, 0)
    a1 = wp.min(int(wp.floor((hi - origin) / cube)) - offset, n - 1)
    return wp.vec2i(a0, a1)


@functools.lru_cache(maxsize=None)
def splat_kernel(kernel_name: str):
    """Kernel scattering each particle's colour (and colour-weighted velocity) onto the grid.

    Inputs: particles (M,) indices of the particles to splat, x (N,) vec3 [m], v (N,) vec3
    [m/s], volume (N,) m/rho [m^3], h (N,) [m], scale s, origin vec3 [m] (global node
    (0, 0, 0)), cube [m], offset vec3i (global index of the arrays' node (0, 0, 0)); outputs
    field (nx, ny, nz) -= phi and momentum (nx, ny, nz) vec3 -= phi u (both zeroed by the
    caller).
    """
    sk = smoothing_kernel(kernel_name, 3)
    w = sk.w
    support = float(sk.support)

    @wp.kernel(module="unique")
    def splat_colour_field(
        particles: wp.array(dtype=int),
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        volume: wp.array(dtype=float),
        h: wp.array(dtype=float),
        scale: float,
        origin: wp.vec3,
        cube: float,
        offset: wp.vec3i,
        field: wp.array3d(dtype=float),
        momentum: wp.array3d(dtype=wp.vec3),
    ):
        j = particles[wp.tid()]
        p = x[j]
        hj = scale * h[j]
        reach = wp.static(support) * hj
        rx = node_range(p[0] - reach, p[0] + reach, origin[0], cube, offset[0], field.shape[0])
        ry = node_range(p[1] - reach, p[1] + reach, origin[1], cube, offset[1], field.shape[1])
        rz = node_range(p[2] - reach, p[2] + reach, origin[2], cube, offset[2], field.shape[2])
        vol = volume[j]
        vj = v[j]
        for a in range(rx[0], rx[1] + 1):
            for b in range(ry[0], ry[1] + 1):
                for c in range(rz[0], rz[1] + 1):
                    global_node = wp.vec3(float(a + offset[0]), float(b + offset[1]), float(c + offset[2]))
                    node = origin + global_node * cube
                    r = wp.length(node - p)
                    if r < reach:
                        phi = colour_field_weight(vol, w(r, hj))
                        wp.atomic_sub(field, a, b, c, phi)
                        wp.atomic_sub(momentum, a, b, c, phi * vj)

    return splat_colour_field


@wp.func
def node_gradient(field: wp.array3d(dtype=float), a: int, b: int, c: int, cube: float) -> wp.vec3:
    """Central-difference gradient of ``field`` at node (a, b, c) (one-sided on the border)."""
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    a0 = wp.max(a - 1, 0)
    a1 = wp.min(a + 1, nx - 1)
    b0 = wp.max(b - 1, 0)
    b1 = wp.min(b + 1, ny - 1)
    c0 = wp.max(c - 1, 0)
    c1 = wp.min(c + 1, nz - 1)
    return wp.vec3(
        (field[a1, b, c] - field[a0, b, c]) / (float(a1 - a0) * cube),
        (field[a, b1, c] - field[a, b0, c]) / (float(b1 - b0) * cube),
        (field[a, b, c1] - field[a, b, c0]) / (float(c1 - c0) * cube),
    )


@wp.func
def vertex_attributes(p: wp.vec3, field: wp.array3d(dtype=float), momentum: wp.array3d(dtype=wp.vec3),
                      origin: wp.vec3, cube: float):
    """The outward normal -grad phi / |grad phi| and the velocity u = (sum_j V_j u_j W) /
    (sum_j V_j W) (Shepard-normalised eq. (2.3)) at ``p``, both trilinear interpolations of node
    values (node gradients by central differences); ``origin``: the position of node (0, 0, 0)."""
    g = wp.cw_div(p - origin, wp.vec3(cube, cube, cube))
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    a = wp.clamp(int(wp.floor(g[0])), 0, nx - 2)
    b = wp.clamp(int(wp.floor(g[1])), 0, ny - 2)
    c = wp.clamp(int(wp.floor(g[2])), 0, nz - 2)
    fx = wp.clamp(g[0] - float(a), 0.0, 1.0)
    fy = wp.clamp(g[1] - float(b), 0.0, 1.0)
    fz = wp.clamp(g[2] - float(c), 0.0, 1.0)
    grad = wp.vec3(0.0)
    phi = float(0.0)
    mom = wp.vec3(0.0)
    for da in range(2):
        wa = wp.where(da == 0, 1.0 - fx, fx)
        for db in range(2):
            wb = wp.where(db == 0, 1.0 - fy, fy)
            for dc in range(2):
                wc = wp.where(dc == 0, 1.0 - fz, fz)
                wt = wa * wb * wc
                grad += wt * node_gradient(field, a + da, b + db, c + dc, cube)
                phi += wt * field[a + da, b + db, c + dc]
                mom += wt * momentum[a + da, b + db, c + dc]
    # the field holds -phi: its gradient points out of the liquid
    length = wp.length(grad)
    normal = wp.where(length > 0.0, grad / length, wp.vec3(0.0, 1.0, 0.0))
    velocity = wp.where(phi < 0.0, mom / phi, wp.vec3(0.0))
    return normal, velocity


@wp.kernel
def surface_vertex_attributes(
    verts: wp.array(dtype=wp.vec3),
    field: wp.array3d(dtype=float),
    momentum: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    cube: float,
    normals: wp.array(dtype=wp.vec3),
    velocities: wp.array(dtype=wp.vec3),
):
    """Per mesh vertex: its normal and velocity (:func:`vertex_attributes`)."""
    k = wp.tid()
    normal, velocity = vertex_attributes(verts[k], field, momentum, origin, cube)
    normals[k] = normal
    velocities[k] = velocity


@wp.func
def crosses_level(a: float, b: float, threshold: float) -> bool:
    # the test of Warp's marching cubes for an edge that carries a vertex
    return (a >= threshold and b < threshold) or (a < threshold and b >= threshold)


@wp.kernel
def crossing_edges(
    field: wp.array3d(dtype=float),
    threshold: float,
    crossing: wp.array(dtype=wp.int32),
):
    """1 for each grid edge (node (i, j, k), axis) the level ``threshold`` crosses, at the
    linear index ((i ny + j) nz + k) 3 + axis: the order in which Warp's marching cubes
    numbers its vertices, one per crossed edge."""
    i, j, k, axis = wp.tid()
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    i1 = i + wp.where(axis == 0, 1, 0)
    j1 = j + wp.where(axis == 1, 1, 0)
    k1 = k + wp.where(axis == 2, 1, 0)
    flag = 0
    if i1 < nx and j1 < ny and k1 < nz:
        if crosses_level(field[i, j, k], field[i1, j1, k1], threshold):
            flag = 1
    crossing[((i * ny + j) * nz + k) * 3 + axis] = flag


@wp.kernel
def crossing_edge_vertices(
    crossing: wp.array(dtype=wp.int32),
    rank: wp.array(dtype=wp.int32),
    vertex_edges: wp.array(dtype=wp.int32),
):
    """For each crossed edge e (:func:`crossing_edges`), ``vertex_edges[rank[e] - 1] = e``: the
    block-local edge of each marching-cubes vertex (``rank``: inclusive prefix sum of
    ``crossing``). Writes past the vertex count are dropped; the caller compares the counts."""
    e = wp.tid()
    if crossing[e] == 0:
        return
    v = rank[e] - 1
    if v < vertex_edges.shape[0]:
        vertex_edges[v] = e


# slots of the seam-error counters of a blocked frame (checked once on the host at the end)
SEAM_OFF_EDGE = wp.constant(0)  # seam vertices that do not lie on the grid edge they are numbered by
SEAM_UNPARTNERED = wp.constant(1)  # low-seam vertices whose block below holds no vertex on that edge


@wp.func
def edge_node(edge: int, shape: wp.vec3i) -> wp.vec3i:
    """The node (i, j, k) of edge ((i ny + j) nz + k) 3 + axis of a grid of ``shape`` nodes."""
    node = edge / 3
    return wp.vec3i(node / (shape[1] * shape[2]), (node / shape[2]) % shape[1], node % shape[2])


@wp.func
def plane_coords(node: wp.vec3i, axis: int) -> wp.vec2i:
    """The node's indices along the two axes other than ``axis``, in order: its place in a
    seam plane across ``axis``."""
    u = wp.where(axis == 0, node[1], node[0])
    w = wp.where(axis == 2, node[1], node[2])
    return wp.vec2i(u, w)


@wp.func
def plane_slot(plane_axis: int, edge_axis: int) -> int:
    """The slot of an edge along ``edge_axis`` in a seam table across ``plane_axis``: 0 for the
    first of the plane's two axes, 1 for the second (the edge across the plane is in no table)."""
    return wp.where(edge_axis == wp.where(plane_axis == 0, 1, 0), 0, 1)


@wp.func
def low_seam_axis(node: wp.vec3i, edge_axis: int) -> int:
    """The first axis other than the edge's own along which the edge lies in the block's low
    plane (local index 0): the vertex's id comes from the block below on that axis (on two such
    planes either table holds the same id). -1: in none, the block owns the vertex."""
    found = int(-1)
    for b in range(3):
        if found < 0 and b != edge_axis and node[b] == 0:
            found = b
    return found


@wp.func
def on_seam(node: wp.vec3i, edge_axis: int, shape: wp.vec3i) -> bool:
    """The edge lies in a low or high plane of the block (across an axis other than its own)."""
    seam = bool(False)
    for b in range(3):
        if b != edge_axis and (node[b] == 0 or node[b] == shape[b] - 1):
            seam = True
    return seam


@wp.func
def lies_on_edge(p: wp.vec3, node: wp.vec3i, edge_axis: int, origin: wp.vec3d, cube: wp.float64) -> bool:
    """``p`` lies on the grid edge from global ``node`` along ``edge_axis``, within float32
    rounding (positions resolve |p| / 2^24): the check that Warp's marching cubes numbers its
    vertices by edge as :func:`crossing_edges` does."""
    along = wp.float64(0.0)
    across = wp.float64(0.0)
    largest = wp.float64(0.0)
    for a in range(3):
        pa = wp.float64(p[a])
        rel = (pa - origin[a]) / cube - wp.float64(node[a])
        if a == edge_axis:
            along = rel
        else:
            across += wp.abs(rel)
        largest = wp.max(largest, wp.abs(pa))
    tol = wp.float64(1.0e-3) + wp.float64(1.0e-6) * largest / cube
    return across <= tol and along >= -tol and along <= wp.float64(1.0) + tol


@wp.kernel
def classify_block_vertices(
    verts: wp.array(dtype=wp.vec3),
    vertex_edges: wp.array(dtype=wp.int32),
    shape: wp.vec3i,
    low: wp.vec3i,
    origin: wp.vec3d,
    cube: wp.float64,
    owned: wp.array(dtype=wp.int32),
    seam_errors: wp.array(dtype=wp.int32),
):
    """Per vertex of a block of ``shape`` marched nodes whose node (0, 0, 0) is global node
    ``low``: owned = 1 unless its edge lies in a low seam plane (then it is the vertex of the
    block below); a seam vertex off its grid edge counts in ``seam_errors[SEAM_OFF_EDGE]``."""
    v = wp.tid()
    e = vertex_edges[v]
    axis = e % 3
    node = edge_node(e, shape)
    owned[v] = wp.where(low_seam_axis(node, axis) < 0, 1, 0)
    if on_seam(node, axis, shape):
        if not lies_on_edge(verts[v], low + node, axis, origin, cube):
            wp.atomic_add(seam_errors, SEAM_OFF_EDGE, 1)


@wp.func
def seam_table_id(table: wp.array3d(dtype=wp.int32), place: wp.vec2i, slot: int) -> int:
    """The id a seam table holds for the edge at ``place`` and ``slot`` (:func:`plane_slot`);
    -1 where the table is absent (an empty array: no block below) or holds none."""
    found = int(-1)
    if table.shape[0] > 0:
        found = table[place[0], place[1], slot]
    return found


@wp.kernel
def resolve_vertex_ids(
    vertex_edges: wp.array(dtype=wp.int32),
    owned_rank: wp.array(dtype=wp.int32),
    shape: wp.vec3i,
    base: int,
    below_x: wp.array3d(dtype=wp.int32),
    below_y: wp.array3d(dtype=wp.int32),
    below_z: wp.array3d(dtype=wp.int32),
    ids: wp.array(dtype=wp.int32),
    seam_errors: wp.array(dtype=wp.int32),
):
    """The frame-wide id of each vertex of a block: ``base + owned_rank - 1`` for an owned one
    (``owned_rank``: inclusive prefix sum of the owned flags), else the id the block below
    published for the same edge (``below_*``: the seam tables of the blocks below on x, y, z,
    see :func:`publish_seam_ids`; empty where there is no block); none counts in
    ``seam_errors[SEAM_UNPARTNERED]``."""
    v = wp.tid()
    e = vertex_edges[v]
    axis = e % 3
    node = edge_node(e, shape)
    b = low_seam_axis(node, axis)
    if b < 0:
        ids[v] = base + owned_rank[v] - 1
        return
    place = plane_coords(node, b)
    slot = plane_slot(b, axis)
    found = int(-1)
    if b == 0:
        found = seam_table_id(below_x, place, slot)
    elif b == 1:
        found = seam_table_id(below_y, place, slot)
    else:
        found = seam_table_id(below_z, place, slot)
    if found < 0:
        wp.atomic_add(seam_errors, SEAM_UNPARTNERED, 1)
    ids[v] = found


@wp.func
def publish_id(table: wp.array3d(dtype=wp.int32), place: wp.vec2i, slot: int, vertex_id: int):
    if table.shape[0] > 0:
        table[place[0], place[1], slot] = vertex_id


@wp.kernel
def publish_seam_ids(
    vertex_edges: wp.array(dtype=wp.int32),
    ids: wp.array(dtype=wp.int32),
    shape: wp.vec3i,
    above_x: wp.array3d(dtype=wp.int32),
    above_y: wp.array3d(dtype=wp.int32),
    above_z: wp.array3d(dtype=wp.int32),
):
    """The seam tables for the blocks above on x, y, z (empty where none is meshed): table[u, w,
    slot] = the frame-wide id of the vertex on the edge of the block's high plane from node (u, w)
    (its indices along the plane's two axes) along the plane's first (slot 0) or second axis
    (:func:`plane_slot`); the caller fills them with -1 first."""
    v = wp.tid()
    e = vertex_edges[v]
    axis = e % 3
    node = edge_node(e, shape)
    vertex_id = ids[v]
    if axis != 0 and node[0] == shape[0] - 1:
        publish_id(above_x, plane_coords(node, 0), plane_slot(0, axis), vertex_id)
    if axis != 1 and node[1] == shape[1] - 1:
        publish_id(above_y, plane_coords(node, 1), plane_slot(1, axis), vertex_id)
    if axis != 2 and node[2] == shape[2] - 1:
        publish_id(above_z, plane_coords(node, 2), plane_slot(2, axis), vertex_id)


@wp.kernel
def owned_block_vertices(
    verts: wp.array(dtype=wp.vec3),
    owned: wp.array(dtype=wp.int32),
    owned_rank: wp.array(dtype=wp.int32),
    field: wp.array3d(dtype=float),
    momentum: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    cube: float,
    points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
    velocities: wp.array(dtype=wp.vec3),
):
    """The block's owned vertices, in its vertex order: position, normal and velocity
    (:func:`vertex_attributes` in the block's halo grid, node (0, 0, 0) at ``origin``)."""
    v = wp.tid()
    if owned[v] == 0:
        return
    slot = owned_rank[v] - 1
    p = verts[v]
    normal, velocity = vertex_attributes(p, field, momentum, origin, cube)
    points[slot] = p
    normals[slot] = normal
    velocities[slot] = velocity


@wp.kernel
def remap_faces(indices: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32), faces: wp.array(dtype=wp.int32)):
    """The block's triangle corners as frame-wide vertex ids."""
    t = wp.tid()
    faces[t] = ids[indices[t]]


@wp.kernel
def copy_plane_out(field: wp.array3d(dtype=float), axis: int, index: int, plane: wp.array2d(dtype=float)):
    """plane[u, w] = the field's plane ``index`` across ``axis`` (u, w: the other two axes in order)."""
    u, w = wp.tid()
    if axis == 0:
        plane[u, w] = field[index, u, w]
    elif axis == 1:
        plane[u, w] = field[u, index, w]
    else:
        plane[u, w] = field[u, w, index]


@wp.kernel
def copy_plane_in(plane: wp.array2d(dtype=float), axis: int, index: int, field: wp.array3d(dtype=float)):
    """The field's plane ``index`` across ``axis`` = plane (the inverse of :func:`copy_plane_out`)."""
    u, w = wp.tid()
    if axis == 0:
        field[index, u, w] = plane[u, w]
    elif axis == 1:
        field[u, index, w] = plane[u, w]
    else:
        field[u, w, index] = plane[u, w]


@wp.struct
class SplatBlocks:
    """The blocked grid a frame's splats are binned into: splat radius ``reach_per_h`` h [m per m
    of h], the grid's ``origin`` [m] and ``cube`` size [m], ``cubes`` per block along each axis
    and ``nblocks`` along each axis."""

    reach_per_h: float
    origin: wp.vec3
    cube: float
    cubes: wp.vec3i
    nblocks: wp.vec3i


@wp.func
def splat_blocks(p: wp.vec3, h: float, grid: SplatBlocks):
    """The first and last block along x, y, z whose nodes (with their one-node halo) the splat of
    particle ``p`` with length ``h`` may touch; block b holds global nodes b cubes - 1 .. (b + 1)
    cubes + 1 along an axis. A node of slack each way covers float32 rounding."""
    reach = grid.reach_per_h * h
    first = wp.vec3i(0)
    last = wp.vec3i(0)
    for ax in range(3):
        lo = int(wp.floor((p[ax] - reach - grid.origin[ax]) / grid.cube)) - 1
        hi = int(wp.ceil((p[ax] + reach - grid.origin[ax]) / grid.cube)) + 1
        first[ax] = wp.clamp((lo - 2) / grid.cubes[ax], 0, grid.nblocks[ax] - 1)  # at 0: truncation is the floor here
        last[ax] = wp.clamp((hi + 1) / grid.cubes[ax], 0, grid.nblocks[ax] - 1)
    return first, last


@wp.kernel
def count_particle_blocks(x: wp.array(dtype=wp.vec3), h: wp.array(dtype=float), grid: SplatBlocks,
                          counts: wp.array(dtype=wp.int32)):
    """The number of blocks each particle's splat may touch."""
    j = wp.tid()
    first, last = splat_blocks(x[j], h[j], grid)
    span = last - first
    counts[j] = (span[0] + 1) * (span[1] + 1) * (span[2] + 1)


@wp.kernel
def list_particle_blocks(x: wp.array(dtype=wp.vec3), h: wp.array(dtype=float), grid: SplatBlocks,
                         offsets: wp.array(dtype=wp.int32), block_keys: wp.array(dtype=wp.int32),
                         particle_ids: wp.array(dtype=wp.int32)):
    """(block, particle) pairs from ``offsets[j]`` on (the exclusive prefix sum of
    :func:`count_particle_blocks`); block key (bx ny + by) nz + bz."""
    j = wp.tid()
    a, b = splat_blocks(x[j], h[j], grid)
    o = offsets[j]
    nblocks = grid.nblocks
    for bx in range(a[0], b[0] + 1):
        for by in range(a[1], b[1] + 1):
            for bz in range(a[2], b[2] + 1):
                block_keys[o] = (bx * nblocks[1] + by) * nblocks[2] + bz
                particle_ids[o] = j
                o += 1
