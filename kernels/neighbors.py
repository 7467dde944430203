# SPDX-License-Identifier: Apache-2.0
"""Neighbour search for per-particle smoothing lengths on ``wp.HashGrid``.

Neighbour rule: particles i and j interact when ``r_ij < kappa * max(h_i, h_j)``
(kappa = kernel support in units of h), which is exactly where the symmetrised
W_ij = (W(r, h_i) + W(r, h_j)) / 2 of seed eq. (2.23) is non-zero.

Gather pattern used by every pair kernel (density, forces, control, AKDE)::

    i = wp.hash_grid_point_id(grid, tid)          # visit particles in grid-cell order
    x_i = x[i]
    for j in wp.hash_grid_query(grid, x_i, query_radius):
        r = wp.length(x_i - x[j])
        if pair_within_support(r, h[i], h[j], support):
            ...

``query_radius`` must be at least ``kappa * h_max`` with h_max an upper bound of every
h in the set (a scene's documented bound), so that a particle with a small h still finds
a neighbour whose large h reaches it. The hash grid returns candidates only; the
distance test above is what makes the search exact.

Visiting ``tid`` through ``hash_grid_point_id`` walks particles in cell order, so
neighbouring threads read neighbouring memory; arrays themselves are kept in their
original order and addressed by particle index (the index map).
"""

import warp as wp

from .smoothing import pair_within_support


@wp.kernel
def count_neighbors(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    h: wp.array(dtype=float),
    support: float,
    query_radius: float,
    count: wp.array(dtype=wp.int32),
):
    """Number of neighbours j != i of each particle i under the pair rule."""
    tid = wp.tid()
    i = wp.hash_grid_point_id(grid, tid)
    x_i = x[i]
    h_i = h[i]
    n = int(0)
    for j in wp.hash_grid_query(grid, x_i, query_radius):
        if j != i:
            if pair_within_support(wp.length(x_i - x[j]), h_i, h[j], support):
                n += 1
    count[i] = n


@wp.kernel
def write_neighbor_pairs(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    h: wp.array(dtype=float),
    support: float,
    query_radius: float,
    offset: wp.array(dtype=wp.int32),
    pair_i: wp.array(dtype=wp.int32),
    pair_j: wp.array(dtype=wp.int32),
):
    """Write the (i, j) pairs counted by :func:`count_neighbors` at exclusive-scan offsets."""
    tid = wp.tid()
    i = wp.hash_grid_point_id(grid, tid)
    x_i = x[i]
    h_i = h[i]
    k = offset[i]
    for j in wp.hash_grid_query(grid, x_i, query_radius):
        if j != i:
            if pair_within_support(wp.length(x_i - x[j]), h_i, h[j], support):
                pair_i[k] = i
                pair_j[k] = j
                k += 1
