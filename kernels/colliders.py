# SPDX-License-Identifier: Apache-2.0
"""Mesh colliders on the device: poses at the device clock, rigidly moved wall particles, the
wall shell and the fluid removed from the solid at construction, the no-leak safety net, the
wall-face repulsion against meshes and the fluid's load on each collider.

Frames: wall particles and meshes are stored in each body's frame; the pose of body k maps it to
the solver's (local) frame, ``x = R_k x_body + T_k``. A body with no keys (the tank, a static
collider) has R = I, T = 0. Every kernel runs on ``cpu`` and ``cuda:N``; the pose kernel reads
the device clock, so captured CUDA graphs follow the motion (key tables are uploaded once).
"""

import functools

import warp as wp

from .boundary import wall_face_repulsion
from .bundles import CellGrid, FluidConstants, SortedParticles, Walls
from .cells import adapted_row_visit_func, visit_plan_func
from .forces import pair_acceleration_funcs
from .integrate import raise_running_max
from .keyframes import hermite_position, hermite_velocity
from .smoothing import smoothing_kernel

wp.set_module_options({"enable_backward": False})

SOLID = 0  # the solid is inside the closed surface
CONTAINER = 1  # the solid is outside the closed surface (fluid inside)
SHEET = 2  # the solid is the side opposite the face normals


@wp.struct
class BodyKeys:
    """Key tables of every body's rigid motion, concatenated (``skelsph_warp.boundary.RigidMotion``)."""

    start: wp.array(dtype=wp.int32)  # first key row of body k
    count: wp.array(dtype=wp.int32)  # its number of keys (0: static, identity pose)
    cubic: wp.array(dtype=wp.int32)  # 1: Hermite translation (Catmull-Rom rates), 0: linear
    time: wp.array(dtype=wp.float64)  # key times [s]
    translation: wp.array(dtype=wp.vec3)  # T at each key [m], solver frame
    rate: wp.array(dtype=wp.vec3)  # Catmull-Rom rate of T at each key [m/s]
    rotation: wp.array(dtype=wp.mat33)  # R at each key
    turn: wp.array(dtype=wp.vec3)  # angular velocity of the key interval that starts here [rad/s]


@wp.struct
class BodyPoses:
    """Each body's pose and its rates at one instant (solver frame)."""

    rotation: wp.array(dtype=wp.mat33)
    translation: wp.array(dtype=wp.vec3)  # [m]
    velocity: wp.array(dtype=wp.vec3)  # dT/dt [m/s]
    spin: wp.array(dtype=wp.vec3)  # angular velocity omega [rad/s]
    acceleration: wp.array(dtype=wp.vec3)  # d^2T/dt^2 [m/s^2]


@wp.func
def rotation_about(w: wp.vec3, angle_scale: float) -> wp.mat33:
    # Rot(w * s) by Rodrigues' formula: the turn of a constant angular velocity w over time s
    phi = w * angle_scale
    angle = wp.length(phi)
    if angle < 1.0e-12:
        return wp.identity(3, dtype=float)
    k = phi / angle
    kx = wp.skew(k)
    return wp.identity(3, dtype=float) + wp.sin(angle) * kx + (1.0 - wp.cos(angle)) * (kx @ kx)


@wp.func
def hermite_acceleration(p0: wp.vec3, m0: wp.vec3, p1: wp.vec3, m1: wp.vec3, u: float, span: float) -> wp.vec3:
    # d^2p/dt^2 of hermite_position: the basis' second derivatives / span^2
    return ((12.0 * u - 6.0) * p0 + (6.0 * u - 4.0) * span * m0 + (6.0 - 12.0 * u) * p1
            + (6.0 * u - 2.0) * span * m1) / (span * span)


@wp.kernel
def body_poses(keys: BodyKeys, clock: wp.array(dtype=wp.float64), poses: BodyPoses):
    """Pose of body k at the device clock: slerp of the key rotations (a constant turn per key
    interval), linear or Hermite translation; at rest before the first and after the last key."""
    k = wp.tid()
    n = keys.count[k]
    R = wp.identity(3, dtype=float)
    T = wp.vec3(0.0)
    V = wp.vec3(0.0)
    W = wp.vec3(0.0)
    A = wp.vec3(0.0)
    if n > 0:
        s = keys.start[k]
        t = clock[0]
        if n == 1 or t <= keys.time[s]:
            R = keys.rotation[s]
            T = keys.translation[s]
        elif t >= keys.time[s + n - 1]:
            R = keys.rotation[s + n - 1]
            T = keys.translation[s + n - 1]
        else:
            i = s
            for j in range(s, s + n - 1):
                if t >= keys.time[j]:
                    i = j
            span = float(keys.time[i + 1] - keys.time[i])
            into = float(t - keys.time[i])
            u = into / span
            W = keys.turn[i]
            R = rotation_about(W, into) @ keys.rotation[i]
            p0 = keys.translation[i]
            p1 = keys.translation[i + 1]
            if keys.cubic[k] != 0:
                m0 = keys.rate[i]
                m1 = keys.rate[i + 1]
                T = hermite_position(p0, m0, p1, m1, u, span)
                V = hermite_velocity(p0, m0, p1, m1, u, span)
                A = hermite_acceleration(p0, m0, p1, m1, u, span)
            else:
                T = (1.0 - u) * p0 + u * p1
                V = (p1 - p0) / span
    poses.rotation[k] = R
    poses.translation[k] = T
    poses.velocity[k] = V
    poses.spin[k] = W
    poses.acceleration[k] = A


@wp.kernel
def place_wall_particles(x_body: wp.array(dtype=wp.vec3), body: wp.array(dtype=wp.int32), poses: BodyPoses,
                         x: wp.array(dtype=wp.vec3)):
    """x_b = R_k x_body + T_k of every wall particle (body order), the positions the cell sort bins."""
    b = wp.tid()
    k = body[b]
    x[b] = poses.rotation[k] @ x_body[b] + poses.translation[k]


@wp.kernel
def save_wall_mass(order: wp.array(dtype=wp.int32), psi: wp.array(dtype=float), psi_body: wp.array(dtype=float)):
    """Before a re-sort: each sorted slot's wall mass back to its particle (body order)."""
    s = wp.tid()
    psi_body[order[s]] = psi[s]


@wp.kernel
def gather_moving_walls(order: wp.array(dtype=wp.int32), x_placed: wp.array(dtype=wp.vec3),
                        normal_body: wp.array(dtype=wp.vec4), body: wp.array(dtype=wp.int32),
                        psi_body: wp.array(dtype=float), coupling_body: wp.array(dtype=float), poses: BodyPoses,
                        x: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec4), u: wp.array(dtype=wp.vec3),
                        acc: wp.array(dtype=wp.vec3), body_sorted: wp.array(dtype=wp.int32),
                        psi: wp.array(dtype=float), coupling: wp.array(dtype=float)):
    """Wall particles in cell order with their rigid motion: n = R n_body, u = V + omega x r,
    a = A + omega x (omega x r), r = x - T (angular acceleration zero: slerp turns at a constant
    rate within a key interval)."""
    s = wp.tid()
    b = order[s]
    k = body[b]
    R = poses.rotation[k]
    W = poses.spin[k]
    x_s = x_placed[b]
    r = x_s - poses.translation[k]
    nb = normal_body[b]
    n = R @ wp.vec3(nb[0], nb[1], nb[2])
    x[s] = x_s
    normal[s] = wp.vec4(n[0], n[1], n[2], nb[3])
    u[s] = poses.velocity[k] + wp.cross(W, r)
    acc[s] = poses.acceleration[k] + wp.cross(W, wp.cross(W, r))
    body_sorted[s] = k
    psi[s] = psi_body[b]
    coupling[s] = coupling_body[b]


@wp.func
def planar(v: wp.vec3, dim: int) -> wp.vec3:  # noqa
    # 2D scenes live in the x-y plane: drop z and renormalise a direction
    if dim == 2:
        q = wp.vec3(v[0], v[1], 0.0)
        n = wp.length(q)
        if n > 0.0:
            return q / n
        return q
    return v


@wp.func
def solid_side(mesh: wp.uint64, x: wp.vec3, max_dist: float, mode: int) -> wp.vec4:
    # (direction from the solid into the fluid at the closest point, signed distance: < 0 in the
    # solid, > 0 on the fluid's side; 1e30 where no surface lies within max_dist)
    inside = float(0.0)
    face = int(0)
    u = float(0.0)
    v = float(0.0)
    if mode == SHEET:
        ok = wp.mesh_query_point_no_sign(mesh, x, max_dist, face, u, v)
        if not ok:
            return wp.vec4(0.0, 0.0, 0.0, 1.0e30)
        p = wp.mesh_eval_position(mesh, face, u, v)
        n = wp.mesh_eval_face_normal(mesh, face)
        d = wp.length(x - p)
        if wp.dot(x - p, n) < 0.0:
            d = -d
        return wp.vec4(n[0], n[1], n[2], d)
    ok = wp.mesh_query_point_sign_winding_number(mesh, x, max_dist, inside, face, u, v)
    if not ok:
        return wp.vec4(0.0, 0.0, 0.0, 1.0e30)
    p = wp.mesh_eval_position(mesh, face, u, v)
    d = wp.length(x - p)
    in_solid = inside < 0.0
    if mode == CONTAINER:
        in_solid = inside >= 0.0
    n = wp.mesh_eval_face_normal(mesh, face)
    if mode == CONTAINER:
        n = -n
    if d > 1.0e-9:
        n = (x - p) / d  # from the closest point: well defined at edges and corners
        if in_solid:
            n = -n
    if in_solid:
        d = -d
    return wp.vec4(n[0], n[1], n[2], d)


@wp.func
def far_face(mesh: wp.uint64, x: wp.vec3, direction: wp.vec3, reach: float) -> wp.vec4:
    # along the ray x + s direction (unit) through the solid: where it leaves the solid again within
    # reach [m], as (the exit face's outward normal, s); s < 0: no exit within reach
    s = float(0.0)
    start = x
    for _ in range(2):  # at most an entry and an exit face
        hit = wp.mesh_query_ray(mesh, start, direction, reach - s)
        if not hit.result:
            return wp.vec4(0.0, 0.0, 0.0, -1.0)
        s += hit.t
        n = wp.normalize(hit.normal)
        if wp.dot(n, direction) > 0.0:  # an outward normal along the ray: the exit face
            return wp.vec4(n[0], n[1], n[2], s)
        s += 1.0e-5 * reach
        start = x + s * direction
    return wp.vec4(0.0, 0.0, 0.0, -1.0)


@wp.func
def solid_side_fast(mesh: wp.uint64, x: wp.vec3, max_dist: float, mode: int) -> wp.vec4:
    # solid_side for the per-sub-step safety net: the sign from the angle-weighted pseudo-normals
    # (mesh_query_point_sign_normal: exact for the closed meshes a non-sheet collider must be, and
    # bounded by max_dist, unlike the winding number, which visits the whole mesh)
    if mode == SHEET:
        return solid_side(mesh, x, max_dist, mode)
    q = wp.mesh_query_point_sign_normal(mesh, x, max_dist)
    if not q.result:
        return wp.vec4(0.0, 0.0, 0.0, 1.0e30)
    p = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
    d = wp.length(x - p)
    in_solid = q.sign < 0.0
    if mode == CONTAINER:
        in_solid = q.sign >= 0.0
    n = wp.mesh_eval_face_normal(mesh, q.face)
    if mode == CONTAINER:
        n = -n
    if d > 1.0e-9:
        n = (x - p) / d
        if in_solid:
            n = -n
    if in_solid:
        d = -d
    return wp.vec4(n[0], n[1], n[2], d)


#: the side offset of a wall particle that serves fluid on every side (n . (x_f - x_w) > s always)
ANY_SIDE = wp.constant(-1.0e30)


@wp.func
def thin_split(signed_distance: float, far: float) -> float:
    # the mid-plane of a thin part along the normal n of a lattice point x: the near face lies at
    # -d n (d the signed distance, < 0 in the solid), the far face at -far n; the point's own copy
    # serves n . (x_f - x) > (-d - far) / 2, its twin (far-face normal m) m . (x_f - x) > that times m . n
    return -0.5 * (signed_distance + far)


@wp.kernel
def shell_points(points: wp.array(dtype=wp.vec3), mesh: wp.uint64, thickness: float, mode: int, two_sided: int,
                 keep: wp.array(dtype=wp.int32), normal: wp.array(dtype=wp.vec4), twin: wp.array(dtype=wp.vec4)):
    """Lattice points (body frame) in the solid within ``thickness`` [m] of the surface: the wall
    shell (``keep`` bit 1), with the direction into the fluid at the closest point (``normal``,
    side offset 0).

    ``two_sided`` (thin walls, solids only): where the solid is thinner than ``thickness``, its far
    side needs layers of its own, a full ``thickness`` deep: every lattice point, in the solid or in
    front of it, from which a ray into the solid leaves it again through a far face within
    ``thickness`` becomes a wall particle of the far side (``keep`` bit 2): ``twin`` = (the far
    face's outward normal m, the side offset). The side rule n . (x_f - x_w) > s splits the fluid
    between the two copies at the mid-plane of the near and the far face along n (:func:`thin_split`);
    a point of a solid that is not thin along its normal serves the fluid on every side
    (s = :data:`ANY_SIDE`): the faces of a box a few lattice cells thick (SPHERIC Test 2) are then
    served by every layer within reach, not only by the layers whose closest face they are."""
    i = wp.tid()
    x = points[i]
    q = solid_side(mesh, x, thickness * 1.5, mode)
    flags = int(0)
    n = wp.vec3(q[0], q[1], q[2])
    if q[3] < 0.0 and q[3] >= -thickness:
        flags = 1
        normal[i] = wp.vec4(n[0], n[1], n[2], 0.0)
    if two_sided != 0 and mode == SOLID and q[3] < thickness:
        f = far_face(mesh, x, -n, thickness)  # -n: from x into (or deeper into) the solid
        m = wp.vec3(f[0], f[1], f[2])
        if f[3] > 0.0:
            flags = flags | 2
            split = thin_split(q[3], f[3])
            twin[i] = wp.vec4(m[0], m[1], m[2], split * wp.dot(m, n))
            normal[i] = wp.vec4(n[0], n[1], n[2], split)
        elif flags == 1:
            normal[i] = wp.vec4(n[0], n[1], n[2], ANY_SIDE)
    keep[i] = flags


@wp.kernel
def fluid_in_solid(points: wp.array(dtype=wp.vec3), mesh: wp.uint64, reach: float, margin: float, mode: int,
                   inside: wp.array(dtype=wp.int32)):
    """1 where a point (body frame) lies in the solid (a sheet: behind it within ``reach`` [m];
    a closed mesh: by the winding number, however deep) or within ``margin`` [m] of the surface
    on the fluid's side (where the wall-face repulsion would blast it off)."""
    i = wp.tid()
    q = solid_side(mesh, points[i], reach, mode)
    if mode != SHEET and q[3] > 1.0e29:  # no surface within reach: the winding number alone
        inside_sign = float(0.0)
        face = int(0)
        u = float(0.0)
        v = float(0.0)
        wp.mesh_query_point_sign_winding_number(mesh, points[i], 1.0e6, inside_sign, face, u, v)
        deep = inside_sign < 0.0
        if mode == CONTAINER:
            deep = inside_sign >= 0.0
        if deep:
            q = wp.vec4(0.0, 0.0, 0.0, -1.0)
    if q[3] < margin:
        inside[i] = 1


@wp.struct
class MeshColliders:
    """The colliders' meshes in their body frames and what the safety net needs of each."""

    mesh: wp.array(dtype=wp.uint64)  # wp.Mesh id per collider (built with winding numbers)
    body: wp.array(dtype=wp.int32)  # pose row of each collider
    mode: wp.array(dtype=wp.int32)  # SOLID, CONTAINER or SHEET
    lo: wp.array(dtype=wp.vec3)  # body-frame bounds of the mesh, grown by the query reach [m]
    hi: wp.array(dtype=wp.vec3)
    friction: wp.array(dtype=float)  # Coulomb coefficient
    count: int


@wp.func
def body_point(poses: BodyPoses, k: int, x: wp.vec3) -> wp.vec3:
    # solver frame -> body frame: R^T (x - T)
    return wp.transpose(poses.rotation[k]) @ (x - poses.translation[k])


@wp.func
def in_bounds(p: wp.vec3, lo: wp.vec3, hi: wp.vec3) -> bool:
    return p[0] >= lo[0] and p[1] >= lo[1] and p[2] >= lo[2] and p[0] <= hi[0] and p[1] <= hi[1] and p[2] <= hi[2]


@wp.kernel
def collider_safety_net(colliders: MeshColliders, poses: BodyPoses, reach: float, offset: float, dim: int,
                        x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                        corrections: wp.array(dtype=wp.int32)):
    """After integration: a particle that crossed into a collider's solid goes back to the closest
    surface point plus ``offset`` [m] along the normal; its velocity relative to the wall loses
    its inward normal part, and its tangential part shrinks by Coulomb friction
    |dv_t| <= mu |dv_n|. Only particles inside a collider's (grown) bounds query its mesh
    (within ``reach`` [m]). Counts corrections."""
    i = wp.tid()
    x_i = x[i]
    for c in range(colliders.count):
        k = colliders.body[c]
        p = body_point(poses, k, x_i)
        if in_bounds(p, colliders.lo[c], colliders.hi[c]):
            q = solid_side_fast(colliders.mesh[c], p, reach, colliders.mode[c])
            if q[3] < 0.0:
                R = poses.rotation[k]
                n = planar(R @ wp.vec3(q[0], q[1], q[2]), dim)
                x_i = x_i + (offset - q[3]) * n
                r = x_i - poses.translation[k]
                u_w = poses.velocity[k] + wp.cross(poses.spin[k], r)
                rel = v[i] - u_w
                vn = wp.dot(rel, n)
                if vn < 0.0:
                    rel = rel - vn * n
                    vt = wp.length(rel)
                    if vt > 0.0:
                        rel = rel * wp.max(0.0, 1.0 - colliders.friction[c] * (-vn) / vt)
                v_new = u_w + rel
                if dim == 2:
                    v_new = wp.vec3(v_new[0], v_new[1], 0.0)
                    x_i = wp.vec3(x_i[0], x_i[1], 0.0)
                v[i] = v_new
                wp.atomic_add(corrections, 0, 1)
    x[i] = x_i


@wp.kernel
def collider_face_acceleration(colliders: MeshColliders, poses: BodyPoses, d0: float, c0: float, dim: int,
                               x: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3),
                               a_max_sq: wp.array(dtype=float)):
    """The wall-face repulsion of ``kernels.boundary.wall_face_repulsion`` against the closest
    point of each collider's mesh within ``d0`` [m], for particles on the fluid's side."""
    i = wp.tid()
    x_i = x[i]
    push = wp.vec3(0.0)
    for c in range(colliders.count):
        k = colliders.body[c]
        p = body_point(poses, k, x_i)
        if in_bounds(p, colliders.lo[c], colliders.hi[c]):
            face = int(0)
            fu = float(0.0)
            fv = float(0.0)
            if wp.mesh_query_point_no_sign(colliders.mesh[c], p, d0, face, fu, fv):
                s = p - wp.mesh_eval_position(colliders.mesh[c], face, fu, fv)
                nf = wp.mesh_eval_face_normal(colliders.mesh[c], face)
                if colliders.mode[c] == CONTAINER:
                    nf = -nf
                d = wp.length(s)
                if wp.dot(s, nf) > 0.0 and d > 0.0:
                    push += planar(poses.rotation[k] @ (s / d), dim) * wall_face_repulsion(d, d0, c0)
    if wp.dot(push, push) > 0.0:
        acc = a[i] + push
        a[i] = acc
        raise_running_max(a_max_sq, 0, wp.dot(acc, acc))


@functools.lru_cache(maxsize=None)
def wall_loads_kernel(kernel_name: str, dim: int, viscosity: str, eos: str, clamp_negative: bool, sided: bool,
                      pressure_scale: float = 1.0):
    """Each wall particle's pair force from the fluid, negated and summed per body: the fluid's
    force on a boundary and its torque about the body's pose origin.

    Wall particle b gathers ``F_b = -sum_f m_f a_fb`` over the fluid within kappa h_f (the
    force pass' wall term ``a_fb``: pressure + viscous, Adami et al. 2012) and adds F_b and
    (x_b - T_k) x F_b into ``force[k]``, ``torque[k]`` (atomics: once per frame, on demand).
    Inputs as :func:`kernels.boundary.wall_pressure_sums_kernel` plus ``wall_pr`` and the poses.
    """
    support = float(smoothing_kernel(kernel_name, dim).support)
    visit_plan = visit_plan_func(dim, False, False, False)
    fluid_row = adapted_row_visit_func(dim, True)
    wall_pair = pair_acceleration_funcs(kernel_name, dim, viscosity, eos, clamp_negative, False, pressure_scale)[2]

    @wp.func
    def fluid_load(x_b: wp.vec3, n_b: wp.vec4, v_b: wp.vec3, psi_b: float, pr_b: float, coupling: float, lo: int,
                   hi: int,
                   particles: SortedParticles, vr: wp.array(dtype=wp.vec4), pm: wp.array(dtype=wp.vec2),
                   fluid: FluidConstants) -> wp.vec3:
        xh = particles.xh
        f = wp.vec3(0.0)
        for j in range(lo, hi):
            q = xh[j]
            x_f = wp.vec3(q[0], q[1], q[2])
            r_vec = x_f - x_b
            radius = wp.static(support) * q[3]
            if wp.length_sq(r_vec) < radius * radius:
                facing = True
                if wp.static(sided):
                    facing = wp.dot(wp.vec3(n_b[0], n_b[1], n_b[2]), r_vec) > n_b[3]
                if facing:
                    u = vr[j]
                    m = pm[j]
                    v_fb = wp.vec3(u[0], u[1], u[2]) - v_b
                    f -= m[1] * wall_pair(r_vec, v_fb, q[3], u[3], m[0], psi_b, pr_b, coupling, fluid)
        return f

    @wp.kernel(module="unique", enable_backward=False)
    def wall_loads(walls: Walls, particles: SortedParticles, cells: CellGrid, vr: wp.array(dtype=wp.vec4),
                   pm: wp.array(dtype=wp.vec2), wall_pr: wp.array(dtype=float), fluid: FluidConstants,
                   poses: BodyPoses, force: wp.array(dtype=wp.vec3), torque: wp.array(dtype=wp.vec3)):
        b = wp.tid()
        x_b = walls.x[b]
        n_b = walls.normal[b]
        v_b = walls.v[b]
        t = visit_plan(x_b, 0.0, cells, walls, 0.0)
        bound = wp.static(support) * cells.h_top[0]
        f = wp.vec3(0.0)
        for ra in range(-t.reach, t.reach + 1):
            for rb in range(-t.reach_z, t.reach_z + 1):
                r = fluid_row(x_b, 0.0, t.c, ra, rb, t.reach, cells, wp.static(support), bound)
                f += fluid_load(x_b, n_b, v_b, walls.psi[b], wall_pr[b], walls.coupling[b], r[0], r[1], particles,
                                vr, pm, fluid)
                f += fluid_load(x_b, n_b, v_b, walls.psi[b], wall_pr[b], walls.coupling[b], r[2], r[3], particles,
                                vr, pm, fluid)
        if wp.dot(f, f) > 0.0:
            k = walls.body[b]
            wp.atomic_add(force, k, f)
            wp.atomic_add(torque, k, wp.cross(x_b - poses.translation[k], f))

    return wall_loads
