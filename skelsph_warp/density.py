# SPDX-License-Identifier: Apache-2.0
"""Density by summation with per-particle smoothing lengths, as a one-call API."""

from __future__ import annotations

import numpy as np
import warp as wp

from . import _validate
from .kernels import bundles
from .kernels import density as dk
from .kernels.smoothing import KERNEL_NAMES
from .neighbors import NeighborGrid


def summation_density(positions, h, mass, kernel: str = "cubic", dim: int = 3, device=None) -> np.ndarray:
    """Seed eq. (2.4) with the symmetrised kernel of eq. (2.23): rho_i = sum_j m_j W_ij.

    Args:
        positions: (N, dim) particle positions [m].
        h: Smoothing length per particle (N,) or one value [m], > 0.
        mass: Mass per particle (N,) or one value [kg], > 0.
        kernel: ``"cubic"`` or ``"wendland"``.
        dim: 2 or 3.
        device: Warp device.

    Returns:
        (N,) float32 density [kg/m^dim].
    """
    dim = _validate.dimension(dim)
    _validate.choice("kernel", kernel, KERNEL_NAMES)
    x_np = _validate.points("positions", positions, dim)
    n = x_np.shape[0]
    h_np = _validate.per_particle("h", h, n)
    m_np = _validate.per_particle("mass", mass, n)
    if n == 0:
        return np.zeros(0, dtype=np.float32)
    device = wp.get_device(device)
    x = wp.array(x_np, dtype=wp.vec3, device=device)
    h_wp = wp.array(h_np, dtype=float, device=device)
    m_wp = wp.array(m_np, dtype=float, device=device)
    rho = wp.zeros(n, dtype=float, device=device)
    grid = NeighborGrid(float(h_np.max()), dim=dim, device=device)
    grid.build(x)
    particles = bundles.make_grid_particles(grid.id, x, h_wp, m_wp, grid.query_radius)
    wp.launch(dk.summation_density_kernel(kernel, dim), n, inputs=[particles, bundles.Walls()], outputs=[rho],
              device=device)
    return rho.numpy()


def neighbor_pairs(positions, h, dim: int = 3, device=None) -> tuple[np.ndarray, np.ndarray]:
    """All pairs i != j with ``r_ij < 2 * max(h_i, h_j)``, both orders, as numpy arrays."""
    dim = _validate.dimension(dim)
    x_np = _validate.points("positions", positions, dim)
    n = x_np.shape[0]
    h_np = _validate.per_particle("h", h, n)
    if n == 0:
        empty = np.zeros(0, dtype=np.int32)
        return empty, empty
    device = wp.get_device(device)
    x = wp.array(x_np, dtype=wp.vec3, device=device)
    h_wp = wp.array(h_np, dtype=float, device=device)
    return NeighborGrid(float(h_np.max()), dim=dim, device=device).pairs(x, h_wp)
