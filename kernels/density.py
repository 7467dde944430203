# SPDX-License-Identifier: Apache-2.0
"""Density by summation, seed eq. (2.4), with the symmetrised kernel of eq. (2.23).

Wall particles add ``psi_b W(r_ib, h_i)`` (Akinci et al. 2012) so that fluid next to a wall
sees a full neighbourhood; ``psi_b`` is the rest mass a wall particle stands for.
"""

import functools

import warp as wp

from .smoothing import smoothing_kernel


@functools.lru_cache(maxsize=None)
def summation_density_kernel(kernel_name: str, dim: int, walls: bool = False):
    """``rho_i = sum_j m_j W_ij (+ sum_b psi_b W(r_ib, h_i))``, self term included."""
    sk = smoothing_kernel(kernel_name, dim)
    w, w_ij = sk.w, sk.w_ij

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
        tid = wp.tid()
        i = wp.hash_grid_point_id(grid, tid)
        x_i = x[i]
        h_i = h[i]
        rho_i = float(0.0)
        for j in wp.hash_grid_query(grid, x_i, query_radius):
            # pairs beyond kappa*max(h_i, h_j) contribute W_ij = 0: no branch needed
            rho_i += mass[j] * w_ij(wp.length(x_i - x[j]), h_i, h[j])  # eq. (2.4)
        if wp.static(walls):
            for b in wp.hash_grid_query(wall_grid, x_i, query_radius):
                rho_i += wall_psi[b] * w(wp.length(x_i - wall_x[b]), h_i)
        rho[i] = rho_i

    return summation_density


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
