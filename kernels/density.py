# SPDX-License-Identifier: Apache-2.0
"""Density by summation, seed eq. (2.4), with the symmetrised kernel of eq. (2.23).

Wall particles add ``psi_b W(r_ib, h_i)`` (Akinci et al. 2012) so that fluid next to a wall
sees a full neighbourhood; ``psi_b`` is the rest mass a wall particle stands for.

The solver's step uses :func:`density_pressure_kernel`, which fuses the summation, the
equation of state and the fluid's share of the wall pressure extrapolation (Adami et al. 2012,
eq. 27), scattered by atomics into the wall particles the fluid touches: walls far from any
fluid then cost nothing (a 3D tank has about as many wall as fluid particles).
"""

import functools

import warp as wp

from .cells import cell_key, cell_of, cell_visit_func, particle_reach, row_visit_func
from .forces import linear_pressure, tait_pressure
from .forces import wall_scatter_func as fk_wall_scatter
from .smoothing import pair_kernel_funcs, smoothing_kernel


@wp.func
def density_contribution(m_j: float, w_ij: float) -> float:
    # m_j W_ij: particle j's share of rho_i = sum_j m_j W_ij, seed eq. (2.4) [kg/m^d]
    return m_j * w_ij


def _summation_density_func(kernel_name: str, dim: int, walls: bool):
    sk = smoothing_kernel(kernel_name, dim)
    w, w_ij = sk.w, sk.w_ij

    @wp.func
    def density_at(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        query_radius: float,
        wall_grid: wp.uint64,
        wall_x: wp.array(dtype=wp.vec3),
        wall_psi: wp.array(dtype=float),
        i: int,
    ) -> float:
        x_i = x[i]
        h_i = h[i]
        rho_i = float(0.0)
        for j in wp.hash_grid_query(grid, x_i, query_radius):
            # pairs beyond kappa*max(h_i, h_j) contribute W_ij = 0: no branch needed
            rho_i += density_contribution(mass[j], w_ij(wp.length(x_i - x[j]), h_i, h[j]))
        if wp.static(walls):
            for b in wp.hash_grid_query(wall_grid, x_i, query_radius):
                rho_i += density_contribution(wall_psi[b], w(wp.length(x_i - wall_x[b]), h_i))
        return rho_i

    return density_at


@functools.lru_cache(maxsize=None)
def summation_density_kernel(kernel_name: str, dim: int, walls: bool = False, masked: bool = False):
    """``rho_i = sum_j m_j W_ij (+ sum_b psi_b W(r_ib, h_i))``, self term included.

    ``masked``: the kernel takes a ``need`` (N,) int32 array before ``rho`` and writes only
    where it is non-zero (a few particles' densities without a pass over all of them).
    """
    density_at = _summation_density_func(kernel_name, dim, walls)

    if masked:

        @wp.kernel(module="unique")
        def summation_density_where(
            grid: wp.uint64,
            x: wp.array(dtype=wp.vec3),
            h: wp.array(dtype=float),
            mass: wp.array(dtype=float),
            query_radius: float,
            wall_grid: wp.uint64,
            wall_x: wp.array(dtype=wp.vec3),
            wall_psi: wp.array(dtype=float),
            need: wp.array(dtype=wp.int32),
            rho: wp.array(dtype=float),
        ):
            i = wp.tid()
            if need[i] != 0:
                rho[i] = density_at(grid, x, h, mass, query_radius, wall_grid, wall_x, wall_psi, i)

        return summation_density_where

    @wp.kernel(module="unique")
    def summation_density(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        query_radius: float,
        wall_grid: wp.uint64,
        wall_x: wp.array(dtype=wp.vec3),
        wall_psi: wp.array(dtype=float),
        rho: wp.array(dtype=float),
    ):
        i = wp.hash_grid_point_id(grid, wp.tid())
        rho[i] = density_at(grid, x, h, mass, query_radius, wall_grid, wall_x, wall_psi, i)

    return summation_density


@functools.lru_cache(maxsize=None)
def density_pressure_kernel(kernel_name: str, dim: int, walls: bool, eos: str, clamp_negative: bool):
    """Density (eq. 2.4), pressure (eq. 2.15/2.16) and the wall-pressure sums of Adami eq. 27.

    Each fluid particle f adds ``(p_f + rho_f g.(x_b - x_f)) W_bf`` and ``W_bf`` to the wall
    particles b it reaches (``wall_sum`` x and y, zeroed before the launch).
    """
    density_at = _summation_density_func(kernel_name, dim, walls)
    w = smoothing_kernel(kernel_name, dim).w
    pressure_of = tait_pressure if eos == "tait" else linear_pressure

    @wp.kernel(module="unique")
    def density_pressure(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        query_radius: float,
        wall_grid: wp.uint64,
        wall_x: wp.array(dtype=wp.vec3),
        wall_psi: wp.array(dtype=float),
        rho0: float,
        stiffness: float,
        gamma: float,
        gravity_now: wp.array(dtype=wp.vec3),
        rho: wp.array(dtype=float),
        p: wp.array(dtype=float),
        wall_sum: wp.array(dtype=wp.vec2),
    ):
        gravity = gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        i = wp.hash_grid_point_id(grid, wp.tid())
        rho_i = density_at(grid, x, h, mass, query_radius, wall_grid, wall_x, wall_psi, i)
        p_i = pressure_of(rho_i, rho0, stiffness, gamma)
        if wp.static(clamp_negative):
            p_i = wp.max(p_i, 0.0)
        rho[i] = rho_i
        p[i] = p_i
        if wp.static(walls):
            x_i = x[i]
            h_i = h[i]
            for b in wp.hash_grid_query(wall_grid, x_i, query_radius):
                r_vec = wall_x[b] - x_i
                w_bf = w(wp.length(r_vec), h_i)
                if w_bf > 0.0:
                    wp.atomic_add(wall_sum, b, wp.vec2((p_i + rho_i * wp.dot(gravity, r_vec)) * w_bf, w_bf))

    return density_pressure


@functools.lru_cache(maxsize=None)
def kernel_gradient_sum_kernel(kernel_name: str, dim: int):
    """``sum_j m_j grad W_ij`` per particle: zero in a full, uniform neighbourhood."""
    grad_w_ij = smoothing_kernel(kernel_name, dim).grad_w_ij

    @wp.kernel(module="unique")
    def kernel_gradient_sum(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        query_radius: float,
        out: wp.array(dtype=wp.vec3),
    ):
        tid = wp.tid()
        i = wp.hash_grid_point_id(grid, tid)
        x_i = x[i]
        h_i = h[i]
        s = wp.vec3(0.0)
        for j in wp.hash_grid_query(grid, x_i, query_radius):
            s += mass[j] * grad_w_ij(x_i - x[j], h_i, h[j])
        out[i] = s

    return kernel_gradient_sum


@functools.lru_cache(maxsize=None)
def density_pressure_cells_kernel(kernel_name: str, dim: int, walls: bool, eos: str, clamp_negative: bool,
                                  adaptive: bool = False, far_marks: bool = False):
    """:func:`density_pressure_kernel` over cell-sorted data (see ``kernels/cells.py``).

    Thread k handles sorted particle k; results go to the sorted arrays (for the force pass)
    and, through ``order``, to the caller's arrays. Fixed h: the 3^d cells are read as
    3^(d-1) merged rows (:func:`kernels.cells.row_visit_func`). ``adaptive``: h varies, visit
    ``reach`` cells each way and skip cells out of reach. ``far_marks`` (with ``adaptive``): only
    particles that ``cell_far`` or their own length send wide visit ``reach`` cells.
    """
    w = smoothing_kernel(kernel_name, dim).w
    w_ij = pair_kernel_funcs(kernel_name, dim, not adaptive)[0]
    pressure_of = tait_pressure if eos == "tait" else linear_pressure
    three_d = dim == 3
    cell_visit = cell_visit_func(walls, adaptive)
    row_visit = row_visit_func(dim)
    wall_scatter_range = fk_wall_scatter(kernel_name, dim)

    @wp.func
    def fluid_density_range(x_i: wp.vec3, h_i: float, lo: int, hi: int, xh: wp.array(dtype=wp.vec4),
                            m_sorted: wp.array(dtype=float)) -> float:
        rho = float(0.0)
        for j in range(lo, hi):
            s = xh[j]
            rho += density_contribution(m_sorted[j], w_ij(wp.length(x_i - wp.vec3(s[0], s[1], s[2])), h_i, s[3]))
        return rho

    @wp.func
    def wall_density_range(x_i: wp.vec3, h_i: float, lo: int, hi: int, wall_x: wp.array(dtype=wp.vec3),
                           wall_psi: wp.array(dtype=float)) -> float:
        rho = float(0.0)
        for b in range(lo, hi):
            rho += density_contribution(wall_psi[b], w(wp.length(x_i - wall_x[b]), h_i))
        return rho

    @wp.kernel(module="unique")
    def density_pressure_cells(
        xh: wp.array(dtype=wp.vec4),
        m_sorted: wp.array(dtype=float),
        order: wp.array(dtype=wp.int32),
        cell_start: wp.array(dtype=wp.int32),
        cell_end: wp.array(dtype=wp.int32),
        cell_h_max: wp.array(dtype=float),
        cell_far: wp.array(dtype=wp.int32),
        wall_x: wp.array(dtype=wp.vec3),
        wall_psi: wp.array(dtype=float),
        wall_start: wp.array(dtype=wp.int32),
        wall_end: wp.array(dtype=wp.int32),
        wall_near: wp.array(dtype=wp.int32),
        cell: float,
        dims: wp.vec3i,
        reach: int,
        support: float,
        rho0: float,
        stiffness: float,
        gamma: float,
        gravity_now: wp.array(dtype=wp.vec3),
        rho_sorted: wp.array(dtype=float),
        p_sorted: wp.array(dtype=float),
        rho: wp.array(dtype=float),
        p: wp.array(dtype=float),
        wall_sum: wp.array(dtype=wp.vec2),
    ):
        gravity = gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        k = wp.tid()
        q = xh[k]
        x_i = wp.vec3(q[0], q[1], q[2])
        h_i = q[3]
        c = cell_of(x_i, 1.0 / cell)
        near = int(0)
        if wp.static(walls):
            near = wall_near[cell_key(c, dims)]
        reach_i = reach
        if wp.static(adaptive and far_marks):
            reach_i = particle_reach(h_i, cell_key(c, dims), cell, support, reach, cell_far)
        reach_z = int(0)
        if wp.static(three_d):
            reach_z = reach_i
        rho_i = float(0.0)
        radius_sq = support * support * h_i * h_i
        if wp.static(not adaptive):
            for a in range(-1, 2):
                for b in range(-reach_z, reach_z + 1):
                    r = row_visit(x_i, c, a, b, cell, dims, radius_sq, cell_start, cell_end)
                    rho_i += fluid_density_range(x_i, h_i, r[0], r[1], xh, m_sorted)
                    rho_i += fluid_density_range(x_i, h_i, r[2], r[3], xh, m_sorted)
                    if wp.static(walls):
                        if near != 0:
                            rw = row_visit(x_i, c, a, b, cell, dims, radius_sq, wall_start, wall_end)
                            rho_i += wall_density_range(x_i, h_i, rw[0], rw[1], wall_x, wall_psi)
                            rho_i += wall_density_range(x_i, h_i, rw[2], rw[3], wall_x, wall_psi)
        else:
            for dz in range(-reach_z, reach_z + 1):
                for dy in range(-reach_i, reach_i + 1):
                    for dx in range(-reach_i, reach_i + 1):
                        cc = c + wp.vec3i(dx, dy, dz)
                        r = cell_visit(x_i, h_i, cc, cell_key(cc, dims), cell, support, near, cell_start, cell_end,
                                       cell_h_max, wall_start, wall_end)
                        rho_i += fluid_density_range(x_i, h_i, r[0], r[1], xh, m_sorted)
                        if wp.static(walls):
                            rho_i += wall_density_range(x_i, h_i, r[2], r[3], wall_x, wall_psi)
        p_i = pressure_of(rho_i, rho0, stiffness, gamma)
        if wp.static(clamp_negative):
            p_i = wp.max(p_i, 0.0)
        rho_sorted[k] = rho_i
        p_sorted[k] = p_i
        i = order[k]
        rho[i] = rho_i
        p[i] = p_i
        if wp.static(walls):
            if near == 0:
                return
            if wp.static(not adaptive):
                for a in range(-1, 2):
                    for b in range(-reach_z, reach_z + 1):
                        rw = row_visit(x_i, c, a, b, cell, dims, radius_sq, wall_start, wall_end)
                        wall_scatter_range(x_i, h_i, rho_i, p_i, gravity, rw[0], rw[1], wall_x, wall_sum)
                        wall_scatter_range(x_i, h_i, rho_i, p_i, gravity, rw[2], rw[3], wall_x, wall_sum)
            else:
                for dz in range(-reach_z, reach_z + 1):
                    for dy in range(-reach_i, reach_i + 1):
                        for dx in range(-reach_i, reach_i + 1):
                            key = cell_key(c + wp.vec3i(dx, dy, dz), dims)
                            wall_scatter_range(x_i, h_i, rho_i, p_i, gravity, wall_start[key], wall_end[key], wall_x,
                                               wall_sum)

    return density_pressure_cells


@functools.lru_cache(maxsize=None)
def shepard_density_cells_kernel(kernel_name: str, dim: int, walls: bool, adaptive: bool = False,
                                 far_marks: bool = False):
    """Re-initialise integrated densities with the Shepard filter (Colagrossi & Landrini 2003):
    ``rho_i = (sum_j m_j W_ij + sum_b psi_b W_ib) / (sum_j (m_j/rho_j) W_ij + sum_b (psi_b/rho0) W_ib)``.

    Unlike the plain sum of eq. (2.4) it keeps rho near rho0 where the kernel is cut by the free
    surface (numerator and denominator lose the same neighbours), so a continuity run can reset
    its accumulated drift without the surface deficit. Reads the sorted (v, rho) of ``vr`` and
    writes ``rho[order[k]]``.
    """
    w = smoothing_kernel(kernel_name, dim).w
    w_ij = pair_kernel_funcs(kernel_name, dim, not adaptive)[0]
    three_d = dim == 3
    cell_visit = cell_visit_func(walls, adaptive)
    row_visit = row_visit_func(dim)

    @wp.func
    def fluid_sums(x_i: wp.vec3, h_i: float, lo: int, hi: int, xh: wp.array(dtype=wp.vec4),
                   vr: wp.array(dtype=wp.vec4), m_sorted: wp.array(dtype=float)) -> wp.vec2:
        out = wp.vec2(0.0)
        for j in range(lo, hi):
            s = xh[j]
            mw = density_contribution(m_sorted[j], w_ij(wp.length(x_i - wp.vec3(s[0], s[1], s[2])), h_i, s[3]))
            out += wp.vec2(mw, mw / vr[j][3])
        return out

    @wp.func
    def wall_sums(x_i: wp.vec3, h_i: float, lo: int, hi: int, wall_x: wp.array(dtype=wp.vec3),
                  wall_psi: wp.array(dtype=float), rho0: float) -> wp.vec2:
        out = wp.vec2(0.0)
        for b in range(lo, hi):
            mw = density_contribution(wall_psi[b], w(wp.length(x_i - wall_x[b]), h_i))
            out += wp.vec2(mw, mw / rho0)
        return out

    @wp.kernel(module="unique")
    def shepard_density_cells(
        xh: wp.array(dtype=wp.vec4),
        vr: wp.array(dtype=wp.vec4),
        m_sorted: wp.array(dtype=float),
        order: wp.array(dtype=wp.int32),
        cell_start: wp.array(dtype=wp.int32),
        cell_end: wp.array(dtype=wp.int32),
        cell_h_max: wp.array(dtype=float),
        cell_far: wp.array(dtype=wp.int32),
        wall_x: wp.array(dtype=wp.vec3),
        wall_psi: wp.array(dtype=float),
        wall_start: wp.array(dtype=wp.int32),
        wall_end: wp.array(dtype=wp.int32),
        wall_near: wp.array(dtype=wp.int32),
        cell: float,
        dims: wp.vec3i,
        reach: int,
        support: float,
        rho0: float,
        rho: wp.array(dtype=float),
    ):
        k = wp.tid()
        q = xh[k]
        x_i = wp.vec3(q[0], q[1], q[2])
        h_i = q[3]
        c = cell_of(x_i, 1.0 / cell)
        near = int(0)
        if wp.static(walls):
            near = wall_near[cell_key(c, dims)]
        reach_i = reach
        if wp.static(adaptive and far_marks):
            reach_i = particle_reach(h_i, cell_key(c, dims), cell, support, reach, cell_far)
        reach_z = int(0)
        if wp.static(three_d):
            reach_z = reach_i
        sums = wp.vec2(0.0)
        if wp.static(not adaptive):
            radius_sq = support * support * h_i * h_i
            for a in range(-1, 2):
                for b in range(-reach_z, reach_z + 1):
                    r = row_visit(x_i, c, a, b, cell, dims, radius_sq, cell_start, cell_end)
                    sums += fluid_sums(x_i, h_i, r[0], r[1], xh, vr, m_sorted)
                    sums += fluid_sums(x_i, h_i, r[2], r[3], xh, vr, m_sorted)
                    if wp.static(walls):
                        if near != 0:
                            rw = row_visit(x_i, c, a, b, cell, dims, radius_sq, wall_start, wall_end)
                            sums += wall_sums(x_i, h_i, rw[0], rw[1], wall_x, wall_psi, rho0)
                            sums += wall_sums(x_i, h_i, rw[2], rw[3], wall_x, wall_psi, rho0)
        else:
            for dz in range(-reach_z, reach_z + 1):
                for dy in range(-reach_i, reach_i + 1):
                    for dx in range(-reach_i, reach_i + 1):
                        cc = c + wp.vec3i(dx, dy, dz)
                        r = cell_visit(x_i, h_i, cc, cell_key(cc, dims), cell, support, near, cell_start, cell_end,
                                       cell_h_max, wall_start, wall_end)
                        sums += fluid_sums(x_i, h_i, r[0], r[1], xh, vr, m_sorted)
                        if wp.static(walls):
                            sums += wall_sums(x_i, h_i, r[2], r[3], wall_x, wall_psi, rho0)
        rho[order[k]] = sums[0] / sums[1]  # the self term keeps the denominator positive

    return shepard_density_cells
