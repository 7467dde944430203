# SPDX-License-Identifier: Apache-2.0
"""Reference kernels the benchmarks compare against (not used by the solver)."""

import warp as wp


@wp.func
def cubic_spline_3d(r: float, h: float) -> float:
    q = r / h
    sigma = 1.0 / (3.14159265358979 * h * h * h)
    if q < 1.0:
        return sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    if q < 2.0:
        t = 2.0 - q
        return sigma * 0.25 * t * t * t
    return 0.0


@wp.kernel
def bare_hashgrid_density(
    grid: wp.uint64, x: wp.array(dtype=wp.vec3), h: float, mass: float, radius: float, rho: wp.array(dtype=float)
):
    """The plainest density gather through ``wp.hash_grid_query``: one fixed h, nothing else."""
    tid = wp.tid()
    i = wp.hash_grid_point_id(grid, tid)
    x_i = x[i]
    s = float(0.0)
    for j in wp.hash_grid_query(grid, x_i, radius):
        s += mass * cubic_spline_3d(wp.length(x_i - x[j]), h)
    rho[i] = s
