# SPDX-License-Identifier: Apache-2.0
"""Inside/outside tests against a triangle mesh (``wp.Mesh``) for filling and metrics.

The sign comes from the mesh's generalised winding number (Jacobson et al. 2013, evaluated
with Barill et al. 2018's fast dipole approximation inside Warp): robust to small cracks and
self-intersections, unlike ray parity. The mesh must be built with
``support_winding_number=True``.
"""

import warp as wp


@wp.kernel
def classify_points_against_mesh(
    mesh: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    max_dist: float,
    inside: wp.array(dtype=wp.int32),
    surface_distance: wp.array(dtype=float),
):
    """``inside[i]`` = 1 where the winding number of the surface around ``x[i]`` exceeds 1/2;
    ``surface_distance[i]`` = distance to the closest surface point [m] (``max_dist`` if none
    lies closer)."""
    i = wp.tid()
    p = x[i]
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist, 2.0, 0.5)
    d = max_dist
    s = int(0)
    if q.result:
        d = wp.length(wp.mesh_eval_position(mesh, q.face, q.u, q.v) - p)
        if q.sign < 0.0:
            s = 1
    inside[i] = s
    surface_distance[i] = d


@wp.kernel
def hold_inflow_particles(
    x: wp.array(dtype=wp.vec3),
    zone_position: wp.array(dtype=wp.vec3),
    zone_direction: wp.array(dtype=wp.vec3),
    zone_speed: wp.array(dtype=float),
    zone_radius: wp.array(dtype=float),
    zone_length: wp.array(dtype=float),
    zone_until: wp.array(dtype=wp.float64),
    n_zones: int,
    time: wp.array(dtype=wp.float64),
    v: wp.array(dtype=wp.vec3),
    a: wp.array(dtype=wp.vec3),
):
    """Particles inside an emitter's nozzle (a cylinder from half a ``length`` behind the exit
    plane to ``length`` [m] ahead of it, radius ``radius`` [m]) move at the exit velocity:
    v = speed * direction, a = 0. The stream's rear free surface would otherwise expand back into the nozzle and meet
    the next layer being placed there (particles 1e-3 spacings apart: a blast). A nozzle lets
    go at ``zone_until`` [s] (its last layer has left), so fluid coming back later is free."""
    i = wp.tid()
    x_i = x[i]
    t = time[0]
    for z in range(n_zones):
        if t >= zone_until[z]:
            continue
        d = zone_direction[z]
        rel = x_i - zone_position[z]
        along = wp.dot(rel, d)
        length = zone_length[z]
        if along > -0.5 * length and along < length:
            if wp.length(rel - along * d) < zone_radius[z]:
                v[i] = zone_speed[z] * d
                a[i] = wp.vec3(0.0)
