# SPDX-License-Identifier: Apache-2.0
"""Skeletal-particle control (seed section 4.3) with scale-separated forces.

One step of control, all on the device:

1. ``keyframe_targets_kernel``: node targets (position, velocity, flow direction) at the
   simulation's device time, interpolated between key-frames (one key: a static skeleton).
2. ``nearest_distance_pass`` / ``nearest_index_pass`` (path-line guiding): the skeletal
   particle of node c is the fluid particle nearest its target within the capture radius,
   re-chosen every step; object guiding picks it once on the host.
3. ``region_extents`` / ``accumulate_regions`` / ``coarse_centres``: each node's region,
   radius R_c = max((radius factor) * h0, R_min) around its skeletal particle s, and the
   region's kernel-weighted (coarse) centre. The reach is set by the reference length h0 and
   the contour (R_min), never by the skeletal particle's adapted h: adapting h changes the SPH
   sums (and so the detail), not how far the control pulls (thesis Fig. 5-7: the outer particles
   are to splash, not to be gathered by a wider region);
   ``smoothed_velocity``: the low-pass velocity v~ at every particle, the coarse part of the
   flow that the velocity term acts on (Thuerey et al. 2006, "Detail-preserving fluid control"),
   as an exact gather (``smoothed_velocity_in_regions``) or from a hashed node grid
   (``coarse_velocity_kernels``: splat, interpolate, clear; O(1) work per particle).
   With the key-frames fed forward (object guiding's default): ``target_rates`` (each target's
   acceleration and angular acceleration, one thread per node) and
   ``target_velocity_field_kernel`` (the key-frames' velocity field at every particle), whose
   deviation the grid low pass filters (``coarse_velocity_kernels(relative=True)``).
4. ``control_acceleration_kernel``: every fluid particle within R_c of a skeletal particle
   gets ``k_a P (x_target - x_from) + k_v (v_target - v~_i)``, weighted by w(r). The velocity
   term acts on the low-pass velocity v~_i, so motion below the filter scale (small-scale
   detail) is left alone. Object guiding attracts the region's coarse centre (x_from =
   x_coarse: the region moves as a whole, keeping its shape); path guiding pulls each particle
   that leaves the tube back across the path (x_from = x_i, P the projection off the flow
   direction), pushes it along at the flow speed, slowed before the path's end, where a
   sink gathers the stream. Attractions are averaged over the nodes that pull, target
   velocities blended by weight; with the feed-forward the key-frames' acceleration at the
   particle (a_c + alpha x r + omega x (omega x r)) is added times the coverage.

Per-node sums run one thread per particle with atomics (a node's region may hold thousands
of particles; K threads with a serial loop each stalled the GPU), so a step costs O(N K).
Float atomics make the coarse centres' last bits depend on the order on a GPU.
"""

import functools

import warp as wp

from .keyframes import hermite_position, hermite_velocity, key_segment, segment_fraction, segment_turn_angle
from .integrate import raise_running_max


@wp.func
def control_weight(r: float, radius: float) -> float:
    # w(r) = (1 - (r/R)^2)^3 on r < R: one at the skeletal particle, smooth to zero at the rim
    q2 = (r * r) / (radius * radius)
    t = wp.max(1.0 - q2, 0.0)
    return t * t * t


@wp.func
def unit_or_zero(d: wp.vec3) -> wp.vec3:
    # flow direction blended between keys, renormalised; a sink (zero) stays a sink
    n = wp.length(d)
    if n < 1.0e-6:
        return wp.vec3(0.0)
    return d / n


@wp.struct
class ControlNodes:
    """The skeleton's K nodes as the per-particle control passes read them, one array slot a node.

    Holds array descriptors: built once per bind (``SkeletalControl._nodes``) over arrays that
    live as long as the control, so a captured graph keeps reading the live arrays. The one-thread-
    per-node passes (targets, regions, centres) write these arrays, the per-particle passes read
    them.
    """

    count: int  # K, the number of nodes
    skeletal_index: wp.array(dtype=wp.int32)  # the node's skeletal particle, -1: none
    min_radius: wp.array(dtype=float)  # floor R_min,c of the region radius [m]
    contour_scale: wp.array(dtype=float)  # s_c of the contour reach (reach="contour" only)
    center: wp.array(dtype=wp.vec3)  # region centre: the node's skeletal particle [m]
    radius: wp.array(dtype=float)  # region radius R_c [m]; 0: the node is inactive
    coarse_x: wp.array(dtype=wp.vec3)  # the region's kernel-weighted centre [m]
    weight_sum: wp.array(dtype=float)  # the region's sum of weights (0: empty region)
    offset: wp.array(dtype=wp.vec3)  # object guiding's rest offset of the coarse centre, node frame [m]
    target_x: wp.array(dtype=wp.vec3)  # target position [m]
    target_v: wp.array(dtype=wp.vec3)  # target velocity [m/s]
    target_dir: wp.array(dtype=wp.vec3)  # unit flow direction (0: sink or object guiding)
    target_r: wp.array(dtype=wp.mat33)  # node frame rotation (turning skeletons)
    target_w: wp.array(dtype=wp.vec3)  # node frame angular velocity [rad/s]
    target_a: wp.array(dtype=wp.vec3)  # target acceleration [m/s^2] (feed-forward)
    target_alpha: wp.array(dtype=wp.vec3)  # angular acceleration [rad/s^2] (feed-forward)
    tube_radius: wp.array(dtype=float)  # path guiding's free radius around the path [m]
    pull_gain: wp.array(dtype=float)  # node's attraction gain (k_a,c = pull_gain_c k_a)
    sink_index: wp.array(dtype=wp.int32)  # the node's downstream sink, -1: none
    capture: wp.array(dtype=float)  # path guiding's capture radius of the skeletal particle [m]


def make_control_nodes(**arrays) -> ControlNodes:
    """A :class:`ControlNodes` from keyword arrays named as its fields (``count`` from ``center``)."""
    nodes = ControlNodes()
    for name, arr in arrays.items():
        if name not in ControlNodes.vars:
            raise TypeError(f"make_control_nodes: unknown field {name!r}")
        setattr(nodes, name, arr)
    nodes.count = int(arrays["center"].shape[0])
    return nodes


@wp.func
def region_distance(nodes: ControlNodes, c: int, x_i: wp.vec3) -> float:
    # distance r of x_i from node c's centre where x_i lies in its region (r < R_c), else -1
    r_c = nodes.radius[c]
    if r_c > 0.0:
        r = wp.length(x_i - nodes.center[c])
        if r < r_c:
            return r
    return -1.0


@wp.func
def region_weight(nodes: ControlNodes, c: int, x_i: wp.vec3) -> float:
    # w(r, R_c) of x_i in node c's region, 0 outside it
    r = region_distance(nodes, c, x_i)
    if r >= 0.0:
        return control_weight(r, nodes.radius[c])
    return 0.0


@wp.func
def in_some_region(nodes: ControlNodes, x_i: wp.vec3) -> bool:
    # whether any node's region holds x_i (only those particles get a control force)
    inside = int(0)
    for c in range(nodes.count):
        if region_distance(nodes, c, x_i) >= 0.0:
            inside = 1
    return inside != 0


@functools.lru_cache(maxsize=None)
def keyframe_targets_kernel(interpolation: str, rotation: bool = False):
    """Node targets at ``time[0]``: ``linear`` or ``catmull-rom`` (tangents ``key_tangent``).

    ``key_flow`` is each node's unit flow direction (zero at sinks and in object guiding);
    ``nodes.target_v`` is the node's own velocity, the flow along the path is added per particle.
    ``rotation=True`` (a turning skeleton) also writes each node frame's rotation
    ``target_r`` (relative to the first key) and angular velocity ``target_w`` [rad/s] from
    ``key_rotation``, the segments' turn axes ``key_axis`` and :func:`segment_turn_angle`
    parameters ``key_turn``, and moves each node on an arc: its neighbourhood centre
    ``key_centre`` (tangents ``key_centre_tangent``) interpolated, its offset from it turned,
    ``key_residual`` added linearly. Otherwise those arrays are not read. Host twin:
    :meth:`skelsph_warp.skeleton.KeyframedSkeleton.positions`.
    """
    if interpolation not in ("linear", "catmull-rom"):
        raise ValueError(f"interpolation: unknown value {interpolation!r}")
    cubic = interpolation == "catmull-rom"
    turning = bool(rotation)

    @wp.kernel(module="unique")
    def keyframe_targets(
        key_time: wp.array(dtype=wp.float64),
        key_position: wp.array2d(dtype=wp.vec3),
        key_tangent: wp.array2d(dtype=wp.vec3),
        key_flow: wp.array2d(dtype=wp.vec3),
        key_rotation: wp.array2d(dtype=wp.mat33),
        key_axis: wp.array2d(dtype=wp.vec3),
        key_turn: wp.array2d(dtype=wp.vec3),
        key_centre: wp.array2d(dtype=wp.vec3),
        key_centre_tangent: wp.array2d(dtype=wp.vec3),
        key_residual: wp.array2d(dtype=wp.vec3),
        time: wp.array(dtype=wp.float64),
        nodes: ControlNodes,
    ):
        c = wp.tid()
        n_keys = key_time.shape[0]
        t = time[0]
        x = key_position[0, c]
        v = wp.vec3(0.0)
        d = key_flow[0, c]
        if wp.static(turning):
            nodes.target_r[c] = key_rotation[0, c]
            nodes.target_w[c] = wp.vec3(0.0)
        if n_keys > 1:
            if t >= key_time[n_keys - 1]:
                x = key_position[n_keys - 1, c]
                d = key_flow[n_keys - 1, c]
                if wp.static(turning):
                    nodes.target_r[c] = key_rotation[n_keys - 1, c]
            elif t > key_time[0]:
                i = key_segment(key_time, t)
                span = float(key_time[i + 1] - key_time[i])
                u = segment_fraction(key_time, i, t)
                p0 = key_position[i, c]
                p1 = key_position[i + 1, c]
                m0 = key_tangent[i, c]
                m1 = key_tangent[i + 1, c]
                if wp.static(turning):  # the interpolated quantity is the node's centre
                    p0 = key_centre[i, c]
                    p1 = key_centre[i + 1, c]
                    m0 = key_centre_tangent[i, c]
                    m1 = key_centre_tangent[i + 1, c]
                if wp.static(cubic):
                    x = hermite_position(p0, m0, p1, m1, u, span)
                    v = hermite_velocity(p0, m0, p1, m1, u, span)
                else:
                    x = (1.0 - u) * p0 + u * p1
                    v = (p1 - p0) / span
                d = (1.0 - u) * key_flow[i, c] + u * key_flow[i + 1, c]
                if wp.static(turning):
                    axis = key_axis[i, c]
                    angle = segment_turn_angle(key_turn[i, c], u, span, wp.static(int(cubic)))
                    turn = wp.quat_to_matrix(wp.quat_from_axis_angle(axis, angle[0]))
                    w = axis * angle[1]
                    arm = turn * (key_position[i, c] - key_centre[i, c])  # the offset turns: an arc
                    x = x + arm + u * key_residual[i, c]
                    v = v + wp.cross(w, arm) + key_residual[i, c] / span
                    nodes.target_r[c] = turn * key_rotation[i, c]
                    nodes.target_w[c] = w
        nodes.target_x[c] = x
        nodes.target_v[c] = v
        nodes.target_dir[c] = unit_or_zero(d)

    return keyframe_targets


@wp.kernel
def set_skeletal_flags(skeletal_index: wp.array(dtype=wp.int32), value: wp.int32,
                       skeletal: wp.array(dtype=wp.int32)):
    """skeletal[i] = value for each node's skeletal particle i (0 unflags last step's choice)."""
    s = skeletal_index[wp.tid()]
    if s >= 0:
        skeletal[s] = value


# nearest-particle search: distances within the capture radius quantised to 2^30 steps, so that
# an int32 atomic_min finds the nearest (and a second pass the lowest index at that distance)
NEAREST_STEPS = wp.constant(1073741824.0)
NOT_FOUND = wp.constant(2147483647)


@wp.kernel
def reset_nearest(skeletal_index: wp.array(dtype=wp.int32), unflag: int, skeletal: wp.array(dtype=wp.int32),
                  best_distance: wp.array(dtype=wp.int32), best_index: wp.array(dtype=wp.int32)):
    """Before the nearest-particle passes: node c's best distance and index to 'none', and with
    ``unflag`` != 0 its last choice's skeletal flag to 0 (what :func:`set_skeletal_flags` with 0
    does, in the same launch)."""
    c = wp.tid()
    if unflag != 0:
        s = skeletal_index[c]
        if s >= 0:
            skeletal[s] = 0
    best_distance[c] = NOT_FOUND
    best_index[c] = NOT_FOUND


@wp.func
def quantised_distance(x_i: wp.vec3, target: wp.vec3, radius: float) -> int:
    # floor(d / radius * 2^30) for d < radius, else NOT_FOUND
    d = wp.length(x_i - target)
    if d < radius:
        return int(wp.min(d / radius * NEAREST_STEPS, NEAREST_STEPS - 1.0))
    return NOT_FOUND


@wp.kernel
def nearest_distance_pass(
    x: wp.array(dtype=wp.vec3),
    nodes: ControlNodes,
    best_distance: wp.array(dtype=wp.int32),
):
    """Pass 1 of the skeletal-particle choice (path guiding), one thread per particle: each
    node's smallest (quantised) distance to a particle within its capture radius."""
    i = wp.tid()
    x_i = x[i]
    for c in range(nodes.count):
        q = quantised_distance(x_i, nodes.target_x[c], nodes.capture[c])
        if q < NOT_FOUND:
            wp.atomic_min(best_distance, c, q)


@wp.kernel
def nearest_index_pass(
    x: wp.array(dtype=wp.vec3),
    nodes: ControlNodes,
    best_distance: wp.array(dtype=wp.int32),
    best_index: wp.array(dtype=wp.int32),
):
    """Pass 2: the lowest particle index at that distance (a deterministic choice)."""
    i = wp.tid()
    x_i = x[i]
    for c in range(nodes.count):
        q = quantised_distance(x_i, nodes.target_x[c], nodes.capture[c])
        if q < NOT_FOUND and q == best_distance[c]:
            wp.atomic_min(best_index, c, i)


@wp.kernel
def store_nearest(best_index: wp.array(dtype=wp.int32), skeletal_index: wp.array(dtype=wp.int32),
                  skeletal: wp.array(dtype=wp.int32)):
    """Skeletal particle of node c: the particle the two passes found, -1 if none is that close."""
    c = wp.tid()
    s = best_index[c]
    if s == NOT_FOUND:
        skeletal_index[c] = -1
    else:
        skeletal_index[c] = s
        skeletal[s] = 1


@wp.func
def open_region(c: int, s: int, x: wp.array(dtype=wp.vec3), nodes: ControlNodes) -> bool:
    # node c's region is centred on its skeletal particle s; s < 0 (none) closes it (R_c = 0)
    if s < 0:
        nodes.radius[c] = 0.0
        return False
    nodes.center[c] = x[s]
    return True


@wp.kernel
def region_extents(
    x: wp.array(dtype=wp.vec3),
    h0: float,
    radius_factor: float,
    nodes: ControlNodes,
):
    """Each node's region, one thread per node: centre (its skeletal particle) and radius
    R_c = max(factor * h0, R_min,c) from the reference length h0 [m] and the contour, not the
    skeletal particle's adapted h; R_c = 0 marks an inactive node."""
    c = wp.tid()
    if open_region(c, nodes.skeletal_index[c], x, nodes):
        nodes.radius[c] = wp.max(radius_factor * h0, nodes.min_radius[c])


@wp.func
def keyed_contour_extent(key_time: wp.array(dtype=wp.float64), key_extent: wp.array2d(dtype=float), t: wp.float64,
                         c: int) -> float:
    # e_c(t): node c's contour extent (largest distance of its contour points from the node)
    # interpolated linearly between the key-frames, held before the first and after the last
    n_keys = key_time.shape[0]
    e = key_extent[0, c]
    if n_keys > 1:
        if t >= key_time[n_keys - 1]:
            e = key_extent[n_keys - 1, c]
        elif t > key_time[0]:
            i = key_segment(key_time, t)
            u = segment_fraction(key_time, i, t)
            e = (1.0 - u) * key_extent[i, c] + u * key_extent[i + 1, c]
    return e


@wp.kernel
def contour_region_extents(
    x: wp.array(dtype=wp.vec3),
    key_time: wp.array(dtype=wp.float64),
    key_extent: wp.array2d(dtype=float),
    time: wp.array(dtype=wp.float64),
    nodes: ControlNodes,
):
    """``region_extents`` with the reach from the node's level contour: R_c = max(s_c e_c(t),
    R_min,c) [m], e_c the contour's extent about the node at the device time (key-frames
    interpolated, :func:`keyed_contour_extent`), s_c the node's contour scale. Still independent
    of the adapted h: a thin part of the skeleton controls the fluid inside its contour, and the
    fluid outside is free."""
    c = wp.tid()
    if open_region(c, nodes.skeletal_index[c], x, nodes):
        nodes.radius[c] = wp.max(nodes.contour_scale[c] * keyed_contour_extent(key_time, key_extent, time[0], c),
                                 nodes.min_radius[c])


# Every particle of a region adds to the same node's sums: tens of thousands of atomics on a few
# addresses serialise (0.65 ms a sub-step for the torus at dx 0.01 on an H100, benchmarks/NOTES.md
# v10), so particle i adds into one of REGION_SLOTS partial sums of its node (slot i % REGION_SLOTS),
# and one thread per node adds the partials up.
REGION_SLOTS = wp.constant(64)


@wp.kernel
def accumulate_regions(
    x: wp.array(dtype=wp.vec3),
    nodes: ControlNodes,
    partial: wp.array(dtype=wp.vec4),
):
    """The regions' weight sums (sum_j w_j x_j, sum_j w_j), one thread per particle, into the
    partial sums ``partial[c * REGION_SLOTS + slot]`` (zero before; :func:`coarse_centres` adds
    them up and zeroes them)."""
    i = wp.tid()
    x_i = x[i]
    slot = i % REGION_SLOTS
    for c in range(nodes.count):
        w = region_weight(nodes, c, x_i)
        if w > 0.0:  # a zero weight at the rim adds nothing
            wp.atomic_add(partial, c * REGION_SLOTS + slot, wp.vec4(w * x_i[0], w * x_i[1], w * x_i[2], w))


@wp.kernel
def coarse_centres(partial: wp.array(dtype=wp.vec4), nodes: ControlNodes):
    """One thread per node: the region's sums from the partials of :func:`accumulate_regions`
    (zeroed for the next sub-step) and its low-pass position sum_j w_j x_j / sum_j w_j that object
    guiding pulls to the target (sum_j w_j >= 1: the skeletal particle itself has w = 1)."""
    c = wp.tid()
    s = wp.vec4(0.0)
    for k in range(REGION_SLOTS):
        s += partial[c * REGION_SLOTS + k]
        partial[c * REGION_SLOTS + k] = wp.vec4(0.0)
    nodes.weight_sum[c] = s[3]
    if s[3] > 0.0:
        nodes.coarse_x[c] = wp.vec3(s[0], s[1], s[2]) / s[3]


@wp.func
def low_pass_velocity(grid: wp.uint64, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), x_i: wp.vec3,
                      r_i: float) -> wp.vec3:
    # v~_i = sum_j w(r_ij, R_i) v_j / sum_j w(r_ij, R_i): the coarse velocity field of Thuerey
    # et al. (2006) where the force acts; v - v~ is the small-scale part the control leaves alone
    sw = float(0.0)
    sv = wp.vec3(0.0)
    for j in wp.hash_grid_query(grid, x_i, r_i):
        w = control_weight(wp.length(x[j] - x_i), r_i)
        sw += w
        sv += w * v[j]
    return sv / sw  # sw >= 1: the particle itself


@wp.kernel
def smoothed_velocity(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    h: wp.array(dtype=float),
    scale: float,
    v_smooth: wp.array(dtype=wp.vec3),
):
    """Low-pass velocity of every particle, filter radius R_i = scale * h_i (metrics)."""
    i = wp.hash_grid_point_id(grid, wp.tid())
    v_smooth[i] = low_pass_velocity(grid, x, v, x[i], scale * h[i])


@wp.kernel
def smoothed_velocity_in_regions(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    filter_radius: float,
    nodes: ControlNodes,
    v_smooth: wp.array(dtype=wp.vec3),
):
    """Low-pass velocity of the particles inside some control region only (the others get no
    control force, so their gather is skipped); one filter radius [m] for all (scale * h0), so
    an adapted h does not change what the control counts as coarse motion."""
    i = wp.hash_grid_point_id(grid, wp.tid())
    x_i = x[i]
    if in_some_region(nodes, x_i):
        v_smooth[i] = low_pass_velocity(grid, x, v, x_i, filter_radius)


# The coarse velocity on a grid (``SkeletalControl(low_pass="grid")``): each particle splats
# (v, 1) with trilinear weights onto the 2^d nodes around it, the node sums are interpolated
# back with the same weights, and v~_i = sum_n w_n(x_i) S_v[n] / sum_n w_n(x_i) S_1[n], i.e. the
# normalised filter of :func:`low_pass_velocity` with the kernel K_ij = sum_n w_n(x_i) w_n(x_j)
# (a tent of tents, support two node spacings each way) in place of w(r_ij, R). Nodes live in
# a hash table keyed by their integer coordinates (int64, linear probing, inserted with
# atomic_cas), so the grid needs no domain bounds; the table holds 2^d slots per particle of
# capacity, every node a step can touch. Each particle records its nodes' slots, so the
# interpolation reads them without probing and the clear empties exactly those slots.
COARSE_EMPTY = wp.constant(wp.int64(-1))
COARSE_BIAS = wp.constant(1048576)  # node coordinates are clamped to [-2^20, 2^20) per axis


@wp.func
def coarse_node_key(ix: int, iy: int, iz: int) -> wp.int64:
    # the node's coordinates packed 21 bits each into one int64
    a = wp.int64(wp.clamp(ix, -COARSE_BIAS, COARSE_BIAS - 1) + COARSE_BIAS)
    b = wp.int64(wp.clamp(iy, -COARSE_BIAS, COARSE_BIAS - 1) + COARSE_BIAS)
    c = wp.int64(wp.clamp(iz, -COARSE_BIAS, COARSE_BIAS - 1) + COARSE_BIAS)
    return (a << wp.int64(42)) | (b << wp.int64(21)) | c


@wp.func
def coarse_node_hash(ix: int, iy: int, iz: int, size: int) -> int:
    # first slot to probe (Teschner et al. 2003's spatial hash) in a table of ``size`` slots
    h = (wp.uint32(ix) * wp.uint32(73856093)) ^ (wp.uint32(iy) * wp.uint32(19349663)) ^ (
        wp.uint32(iz) * wp.uint32(83492791))
    return int(h % wp.uint32(size))


@wp.func
def coarse_node_slot(keys: wp.array(dtype=wp.int64), ix: int, iy: int, iz: int) -> int:
    # the slot holding node (ix, iy, iz), claimed with atomic_cas where it is new; -1 only if
    # the table is full (it is sized so that it cannot be)
    size = keys.shape[0]
    key = coarse_node_key(ix, iy, iz)
    s = coarse_node_hash(ix, iy, iz, size)
    for _probe in range(size):
        if keys[s] == key:
            return s
        old = wp.atomic_cas(keys, s, COARSE_EMPTY, key)
        if old == COARSE_EMPTY or old == key:
            return s
        s = (s + 1) % size
    return -1


@wp.func
def coarse_corner_weight(f: wp.vec3, corner: int) -> float:
    # trilinear weight of corner (bits x, y, z) of the cell, f the position within it in [0, 1)^3
    wx = wp.where((corner & 1) != 0, f[0], 1.0 - f[0])
    wy = wp.where((corner & 2) != 0, f[1], 1.0 - f[1])
    wz = wp.where((corner & 4) != 0, f[2], 1.0 - f[2])
    return wx * wy * wz


@functools.lru_cache(maxsize=None)
def coarse_velocity_kernels(dim: int, relative: bool = False):
    """The grid low-pass velocity's three kernels for ``dim`` (2: bilinear, z ignored; 3: trilinear):
    ``(splat, interpolate_in_regions, clear)``. See the comment above :data:`COARSE_EMPTY`.

    ``relative=True`` (the key-frames' velocity field fed forward): the splat and interpolation
    also read ``v_ref`` (vec4: the target velocity field at each particle, and 1 where some region
    holds the particle, else 0) and filter the deviation v - v_ref of the particles in regions
    only: v~_i = v_ref,i + L[v - v_ref]_i. A fluid that moves with its key-frames (rigidly
    turning, at any scale) then has v~ = v_ref and feels no velocity term, while the deviation's
    small-scale part is still left alone. ``relative=False``: v~_i = L[v]_i, and the extra
    array is not read."""
    if dim not in (2, 3):
        raise ValueError(f"dim: expected 2 or 3, got {dim!r}")
    corners = 8 if dim == 3 else 4
    rel = bool(relative)

    @wp.kernel(module="unique")
    def splat_coarse_velocity(
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        v_ref: wp.array(dtype=wp.vec4),
        inv_spacing: float,
        keys: wp.array(dtype=wp.int64),
        sums: wp.array(dtype=wp.vec4),
        slots: wp.array2d(dtype=wp.int32),
    ):
        """Add (w v_i, w) of particle i to its 2^d nodes (relative: (w m (v_i - v_ref,i), w m),
        m = 1 inside some region); record their slots."""
        i = wp.tid()
        u = x[i] * inv_spacing
        b = wp.vec3(wp.floor(u[0]), wp.floor(u[1]), wp.floor(u[2]))
        f = u - b
        if wp.static(dim == 2):
            f = wp.vec3(f[0], f[1], 0.0)
        v_i = v[i]
        mask = float(1.0)
        if wp.static(rel):
            ref = v_ref[i]
            mask = ref[3]
            v_i = v_i - wp.vec3(ref[0], ref[1], ref[2])
        for corner in range(wp.static(corners)):
            s = coarse_node_slot(keys, int(b[0]) + (corner & 1), int(b[1]) + ((corner >> 1) & 1),
                                 int(b[2]) + ((corner >> 2) & 1))
            slots[i, corner] = s
            if s >= 0:
                w = mask * coarse_corner_weight(f, corner)
                wp.atomic_add(sums, s, wp.vec4(w * v_i[0], w * v_i[1], w * v_i[2], w))

    @wp.kernel(module="unique")
    def coarse_velocity_in_regions(
        x: wp.array(dtype=wp.vec3),
        v_ref: wp.array(dtype=wp.vec4),
        inv_spacing: float,
        sums: wp.array(dtype=wp.vec4),
        slots: wp.array2d(dtype=wp.int32),
        nodes: ControlNodes,
        v_smooth: wp.array(dtype=wp.vec3),
    ):
        """v~_i from the node sums, for the particles inside some control region only."""
        i = wp.tid()
        x_i = x[i]
        if in_some_region(nodes, x_i):
            u = x_i * inv_spacing
            f = u - wp.vec3(wp.floor(u[0]), wp.floor(u[1]), wp.floor(u[2]))
            if wp.static(dim == 2):
                f = wp.vec3(f[0], f[1], 0.0)
            acc = wp.vec4(0.0)
            for corner in range(wp.static(corners)):
                s = slots[i, corner]
                if s >= 0:
                    acc += coarse_corner_weight(f, corner) * sums[s]
            # acc[3] >= sum_n w_n(x_i)^2 >= 2^-d: the particle's own splat (it is in a region)
            v_low = wp.vec3(acc[0], acc[1], acc[2]) / acc[3]
            if wp.static(rel):
                ref = v_ref[i]
                v_low = v_low + wp.vec3(ref[0], ref[1], ref[2])
            v_smooth[i] = v_low

    @wp.kernel(module="unique")
    def clear_coarse_nodes(slots: wp.array2d(dtype=wp.int32), keys: wp.array(dtype=wp.int64),
                           sums: wp.array(dtype=wp.vec4)):
        """Empty the slots particle i filled (the table is empty between steps)."""
        i = wp.tid()
        for corner in range(wp.static(corners)):
            s = slots[i, corner]
            if s >= 0:
                keys[s] = COARSE_EMPTY
                sums[s] = wp.vec4(0.0)

    return splat_coarse_velocity, coarse_velocity_in_regions, clear_coarse_nodes


@wp.kernel
def record_rest_offsets(nodes: ControlNodes):
    """Object guiding: the coarse centre of a region cut by the free surface is not the node;
    remember that offset at the start, in the node's frame (R^T (x~ - x_node); R = I when
    frames do not turn), so the control does not pull the shape out of its rest."""
    c = wp.tid()
    if nodes.weight_sum[c] > 0.0:
        nodes.offset[c] = wp.transpose(nodes.target_r[c]) * (nodes.coarse_x[c] - nodes.target_x[c])
    else:
        nodes.offset[c] = wp.vec3(0.0)


@wp.func
def arrival_factor(x_i: wp.vec3, sink: wp.vec3, flow_dir: wp.vec3, arrival_distance: float) -> float:
    # flow speed factor near a sink: the distance left along the flow over the arrival distance
    # (zero once a particle is level with the sink, so the stream stops there), blended to one
    # between one and two arrival distances from the sink (far away the flow runs at full speed
    # whatever way the path winds)
    near = wp.clamp(wp.dot(sink - x_i, flow_dir) / arrival_distance, 0.0, 1.0)
    far = wp.clamp(wp.length(sink - x_i) / arrival_distance - 1.0, 0.0, 1.0)
    return near + far * (1.0 - near)


@wp.func
def attraction_offset(attract_from: wp.vec3, target_x: wp.vec3, free_radius: float, flow_dir: wp.vec3) -> wp.vec3:
    # e = P (x_target - x_from), beyond free_radius only: P removes the component along the flow
    # direction (path guiding pulls across the path, not back along it; P = I where
    # flow_dir = 0) and inside the free radius (the tube) nothing pulls
    e = target_x - attract_from
    e = e - flow_dir * wp.dot(flow_dir, e)
    dist = wp.length(e)
    if dist > free_radius:
        return e * (1.0 - free_radius / dist)
    return wp.vec3(0.0)


# sum of weights at which a particle counts as fully inside the controlled region: one node's
# weight at half its control radius, w(R/2, R) = (3/4)^3 (the tube lies within R/2 of the path)
FULL_COVERAGE_WEIGHT = wp.constant(0.421875)


@wp.func
def control_coverage(w_sum: float) -> float:
    # how fully a particle is inside the controlled region, in [0, 1]
    return wp.min(w_sum / FULL_COVERAGE_WEIGHT, 1.0)


@wp.func
def gravity_cover(r: float, radius: float) -> float:
    # share of gravity a node's region cancels at distance r: all of it within 3/4 of the
    # control radius, fading linearly to none at the rim (a sagging rim would drip otherwise)
    return wp.clamp(4.0 * (1.0 - r / radius), 0.0, 1.0)


@wp.func
def control_force(attraction: wp.vec3, v_target: wp.vec3, v_coarse: wp.vec3, coverage: float,
                  stiffness: float, damping: float) -> wp.vec3:
    # a_c = k_a e + k_v coverage (v_target - v~): Thuerey et al. 2006, the velocity term on the
    # coarse (low-pass) velocity v~ so that motion below the filter scale survives
    return stiffness * attraction + damping * coverage * (v_target - v_coarse)


@wp.func
def rigid_velocity(v_node: wp.vec3, omega: wp.vec3, x_i: wp.vec3, x_node: wp.vec3) -> wp.vec3:
    # velocity of a node's frame at x_i: v_c + omega_c x (x_i - x_c), translation plus turn
    return v_node + wp.cross(omega, x_i - x_node)


@wp.func
def keys_passed(key_time: wp.array(dtype=wp.float64), t: wp.float64) -> int:
    # how many key times lie at or before t: the same for two times of one key segment
    n = int(0)
    for k in range(key_time.shape[0]):
        if key_time[k] <= t:
            n += 1
    return n


@wp.kernel
def target_rates(
    key_time: wp.array(dtype=wp.float64),
    time: wp.array(dtype=wp.float64),
    last_time: wp.array(dtype=wp.float64),
    last_v: wp.array(dtype=wp.vec3),
    last_w: wp.array(dtype=wp.vec3),
    nodes: ControlNodes,
):
    """Each node target's acceleration [m/s^2] and angular acceleration [rad/s^2], one thread per
    node: the backward difference of its velocity and angular velocity over the last sub-step
    (the targets are smooth in time between keys, so the half-step lag is all the error); zero on
    the first sub-step (``last_time`` below ``time``'s). A sub-step that crosses a key keeps the
    last rates: a velocity that jumps there (linear keys, the start and the end of the motion) is
    not fed forward as one sub-step's impulse."""
    c = wp.tid()
    t = time[0]
    t_last = last_time[c]
    dt = float(t - t_last)
    if t_last <= wp.float64(-1.0e30):
        nodes.target_a[c] = wp.vec3(0.0)
        nodes.target_alpha[c] = wp.vec3(0.0)
    elif dt > 0.0 and keys_passed(key_time, t) == keys_passed(key_time, t_last):
        nodes.target_a[c] = (nodes.target_v[c] - last_v[c]) / dt
        nodes.target_alpha[c] = (nodes.target_w[c] - last_w[c]) / dt
    last_time[c] = t
    last_v[c] = nodes.target_v[c]
    last_w[c] = nodes.target_w[c]


@wp.func
def rigid_acceleration(a_node: wp.vec3, omega: wp.vec3, alpha: wp.vec3, x_i: wp.vec3, x_node: wp.vec3) -> wp.vec3:
    # acceleration of a point moving with a node's frame: a_c + alpha x r + omega x (omega x r)
    r = x_i - x_node
    return a_node + wp.cross(alpha, r) + wp.cross(omega, wp.cross(omega, r))


@functools.lru_cache(maxsize=None)
def target_velocity_field_kernel(rotation: bool = False):
    """Object guiding's target velocity field at every particle (the feed-forward of
    ``SkeletalControl(velocity_target="field")``): v_ref,i = sum_c w_c v_c(x_i) / sum_c w_c over
    the nodes whose regions hold particle i, v_c(x) the node's velocity (``rotation=True``: its
    frame's rigid velocity v_c + omega_c x (x - x_c), :func:`rigid_velocity`), the blend that
    :func:`control_acceleration_kernel` targets; written as vec4 (v_ref, 1), or (0, 0) outside
    every region. The grid low pass filters v - v_ref (``coarse_velocity_kernels(relative=True)``).
    """
    turning = bool(rotation)

    @wp.kernel(module="unique")
    def target_velocity_field(
        x: wp.array(dtype=wp.vec3),
        nodes: ControlNodes,
        v_ref: wp.array(dtype=wp.vec4),
    ):
        i = wp.tid()
        x_i = x[i]
        v_blend = wp.vec3(0.0)
        w_sum = float(0.0)
        for c in range(nodes.count):
            w = region_weight(nodes, c, x_i)
            if w > 0.0:  # a zero weight at the rim adds nothing
                v_target = nodes.target_v[c]
                if wp.static(turning):
                    v_target = rigid_velocity(v_target, nodes.target_w[c], x_i, nodes.target_x[c])
                v_blend += w * v_target
                w_sum += w
        if w_sum > 0.0:
            v_b = v_blend / w_sum
            v_ref[i] = wp.vec4(v_b[0], v_b[1], v_b[2], 1.0)
        else:
            v_ref[i] = wp.vec4(0.0)

    return target_velocity_field


@functools.lru_cache(maxsize=None)
def control_acceleration_kernel(attract_each_particle: bool, rotation: bool = False, feed_forward: bool = False):
    """The control acceleration kernel, specialised on what the attraction pulls.

    ``attract_each_particle=False`` (object guiding): the region's coarse centre is pulled to
    the target (plus its rest offset), so the region moves as a whole and keeps its shape.
    ``True`` (path guiding): each particle farther than the node's tube radius from the path
    is pulled back into the tube, and pushed along the flow at ``flow_speed``, slowed by
    :func:`arrival_factor` before the node's sink (``sink_index``, -1: none); a sink node
    (flow_dir = 0, tube radius 0) pulls each particle to itself, gathering the stream there.
    ``rotation=True`` (object guiding of a turning object): each node's target velocity is
    its frame's rigid velocity at the particle (:func:`rigid_velocity`) and its rest offset
    turns with the frame (``target_r``, ``target_w``); otherwise those arrays are not read.
    ``feed_forward=True`` (object guiding, ``SkeletalControl(velocity_target="field")``): the
    key-frames' own acceleration at the particle, blended over the nodes like the target velocity
    (``target_a``, ``target_alpha``: :func:`rigid_acceleration` with ``rotation``, the node's
    ``target_a`` without), is added times the coverage, so that a fluid moving with its key-frames
    needs no lag to be pulled along (a turning ring needs its centripetal acceleration); otherwise
    those arrays are not read.
    ``pull_gain`` scales node c's attraction (k_a,c = pull_gain_c k_a; ones unless the control
    raises a node's pull, ``SkeletalControl(match_pull=True)``).
    """
    each = bool(attract_each_particle)
    turning = bool(rotation)
    forward = bool(feed_forward)

    @wp.kernel(module="unique")
    def control_acceleration(
        x: wp.array(dtype=wp.vec3),
        nodes: ControlNodes,
        v_smooth: wp.array(dtype=wp.vec3),
        flow_speed: float,
        arrival_distance: float,
        stiffness: float,
        damping: float,
        gravity_reduction: float,
        gravity_now: wp.array(dtype=wp.vec3),
        max_acceleration: float,
        a: wp.array(dtype=wp.vec3),
        a_max_sq: wp.array(dtype=float),
    ):
        """Add the control acceleration [m/s^2] of every node whose region holds particle i.

        Overlapping regions do not add up: attractions are averaged over the nodes that pull,
        target velocities blended by weight, so the strength does not grow with the node
        density; gravity is cancelled by the fraction ``gravity_reduction`` (times
        :func:`gravity_cover`) near nodes (Thuerey et al. 2006). Writes max |a|^2 for the
        time step.
        """
        i = wp.tid()
        x_i = x[i]
        v_coarse = v_smooth[i]
        gravity = gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        attraction = wp.vec3(0.0)  # sum of w e over the nodes whose constraint is violated
        w_attract = float(0.0)
        v_blend = wp.vec3(0.0)  # sum of w v_target
        a_blend = wp.vec3(0.0)  # sum of w a_target (feed-forward)
        w_sum = float(0.0)
        g_cover = float(0.0)
        for c in range(nodes.count):
            r = region_distance(nodes, c, x_i)
            if r >= 0.0:  # every node whose region holds x_i, even at zero weight (its gravity cover)
                r_c = nodes.radius[c]
                w = control_weight(r, r_c)
                d = nodes.target_dir[c]
                rest_offset = nodes.offset[c]
                v_target = nodes.target_v[c]
                if wp.static(turning):
                    rest_offset = nodes.target_r[c] * rest_offset
                    v_target = rigid_velocity(v_target, nodes.target_w[c], x_i, nodes.target_x[c])
                attract_from = nodes.coarse_x[c] - rest_offset
                free_radius = float(0.0)
                if wp.static(each):
                    attract_from = x_i
                    free_radius = nodes.tube_radius[c]
                    speed = flow_speed
                    sink = nodes.sink_index[c]
                    if sink >= 0:
                        speed = flow_speed * arrival_factor(x_i, nodes.target_x[sink], d, arrival_distance)
                    v_target = v_target + speed * d
                e = attraction_offset(attract_from, nodes.target_x[c], free_radius, d)
                if wp.length_sq(e) > 0.0:
                    attraction += (w * nodes.pull_gain[c]) * e
                    w_attract += w
                v_blend += w * v_target
                if wp.static(forward):
                    a_target = nodes.target_a[c]
                    if wp.static(turning):
                        a_target = rigid_acceleration(a_target, nodes.target_w[c], nodes.target_alpha[c], x_i,
                                                      nodes.target_x[c])
                    a_blend += w * a_target
                w_sum += w
                g_cover = wp.max(g_cover, gravity_cover(r, r_c))
        if w_sum > 0.0:
            # overlapping regions: attraction averaged over the violated constraints only (a
            # satisfied tube does not dilute a sink), target velocities blended by weight
            coverage = control_coverage(w_sum)
            acc = control_force(attraction / wp.max(w_attract, 1.0), v_blend / w_sum, v_coarse, coverage,
                                stiffness, damping)
            if wp.static(forward):
                acc = acc + coverage * (a_blend / w_sum)
            acc = acc - (gravity_reduction * g_cover) * gravity
            mag = wp.length(acc)
            if mag > max_acceleration:
                acc = acc * (max_acceleration / mag)
            a_i = a[i] + acc
            a[i] = a_i
            raise_running_max(a_max_sq, 0, wp.dot(a_i, a_i))

    return control_acceleration
