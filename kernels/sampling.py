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
