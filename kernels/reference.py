# SPDX-License-Identifier: Apache-2.0
"""Reference kernels the benchmarks compare against (not used by the solver)."""

import warp as wp

from .bundles import CellGrid
from .cells import cell_key, cell_of, row_visit_func

_row_visit_3d = row_visit_func(3)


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


# --- pieces of the solver's cell density pass, for benchmarks/pair_pass_anatomy.py: each adds
# one thing the production pass does, so a timing difference names its cost.

@wp.func
def range_density(x_i: wp.vec3, h: float, lo: int, hi: int, xh: wp.array(dtype=wp.vec4), mass: float) -> float:
    # sum over sorted slots [lo, hi) of mass W(|x_i - x_j|, h), one mass for all
    s = float(0.0)
    for j in range(lo, hi):
        p = xh[j]
        s += mass * cubic_spline_3d(wp.length(x_i - wp.vec3(p[0], p[1], p[2])), h)
    return s


@wp.func
def range_density_masses(x_i: wp.vec3, h: float, lo: int, hi: int, xh: wp.array(dtype=wp.vec4),
                         m: wp.array(dtype=float)) -> float:
    # as range_density with each particle's own mass
    s = float(0.0)
    for j in range(lo, hi):
        p = xh[j]
        s += m[j] * cubic_spline_3d(wp.length(x_i - wp.vec3(p[0], p[1], p[2])), h)
    return s


@wp.kernel
def cells27_density(xh: wp.array(dtype=wp.vec4), cells: CellGrid, h: float, mass: float, rho: wp.array(dtype=float)):
    """Fixed-h density over the solver's cell sort, the 27 cells one by one, uniform mass."""
    k = wp.tid()
    q = xh[k]
    x_i = wp.vec3(q[0], q[1], q[2])
    c = cell_of(x_i, 1.0 / cells.width)
    s = float(0.0)
    for a in range(-1, 2):
        for b in range(-1, 2):
            for d in range(-1, 2):
                key = cell_key(c + wp.vec3i(a, b, d), cells.dims)
                s += range_density(x_i, h, cells.start[key], cells.end[key], xh, mass)
    rho[k] = s


@wp.kernel
def rows_density(xh: wp.array(dtype=wp.vec4), cells: CellGrid, h: float, mass: float, rho: wp.array(dtype=float)):
    """As :func:`cells27_density`, the 9 merged rows of the production pass (``row_visit_func``)."""
    k = wp.tid()
    q = xh[k]
    x_i = wp.vec3(q[0], q[1], q[2])
    c = cell_of(x_i, 1.0 / cells.width)
    s = float(0.0)
    for a in range(-1, 2):
        for b in range(-1, 2):
            r = _row_visit_3d(x_i, c, a, b, cells, 4.0 * h * h)
            s += range_density(x_i, h, r[0], r[1], xh, mass) + range_density(x_i, h, r[2], r[3], xh, mass)
    rho[k] = s


@wp.kernel
def rows_density_masses(xh: wp.array(dtype=wp.vec4), m: wp.array(dtype=float), cells: CellGrid,
                        rho: wp.array(dtype=float)):
    """As :func:`rows_density` with per-particle mass and each particle's h from ``xh``."""
    k = wp.tid()
    q = xh[k]
    x_i = wp.vec3(q[0], q[1], q[2])
    h = q[3]
    c = cell_of(x_i, 1.0 / cells.width)
    s = float(0.0)
    for a in range(-1, 2):
        for b in range(-1, 2):
            r = _row_visit_3d(x_i, c, a, b, cells, 4.0 * h * h)
            s += range_density_masses(x_i, h, r[0], r[1], xh, m) + range_density_masses(x_i, h, r[2], r[3], xh, m)
    rho[k] = s
