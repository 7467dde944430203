# SPDX-License-Identifier: Apache-2.0
"""Emitters' boundary condition on the device: the nozzle (inflow zone) that holds the
particles inside it at the exit velocity until its stream has left.

The host side (placing each new layer of particles between frames) is
:class:`skelsph_warp.sampling.Emitter`; the zones are registered with
:meth:`skelsph_warp.solver.Simulation.add_inflow`.
"""

import warp as wp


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
