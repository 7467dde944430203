# SPDX-License-Identifier: Apache-2.0
"""Summation density (eq. 2.4) with the symmetrised kernel (eq. 2.23)."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.density import summation_density
from skelsph_warp.kernels.bundles import make_grid_particles
from skelsph_warp.kernels.density import kernel_gradient_sum_kernel
from skelsph_warp.kernels.smoothing import SUPPORT
from skelsph_warp.neighbors import NeighborGrid

RHO0 = 1000.0
# smoothing ratio eta = h/dx at which each kernel sums to rho0 within 1% on a lattice
ETA = {"cubic": 1.2, "wendland": 1.5}


def lattice(n, dim, dx, offset=0.0):
    axes = [np.arange(n) * dx + offset] * dim
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)


def interior(x, dx, h):
    lo, hi = x.min(0) + SUPPORT * h + dx, x.max(0) - SUPPORT * h - dx
    return np.all((x > lo) & (x < hi), axis=1)


@pytest.mark.parametrize("kernel", ["cubic", "wendland"])
@pytest.mark.parametrize("dim,n", [(2, 24), (3, 14)])
@pytest.mark.parametrize("offset", [0.0, -1e4])
def test_lattice_density_is_rest_density(device, kernel, dim, n, offset):
    dx = 0.02
    x = lattice(n, dim, dx, offset)
    h = ETA[kernel] * dx
    rho = summation_density(x, h, RHO0 * dx**dim, kernel=kernel, dim=dim, device=device)
    inside = interior(x, dx, h)
    assert inside.sum() > 10
    np.testing.assert_allclose(rho[inside], RHO0, rtol=0.01)
    assert np.all(rho > 0)


@pytest.mark.parametrize("dim,n", [(2, 24), (3, 12)])
def test_kernel_gradient_sums_to_zero_in_interior(device, dim, n):
    dx, kernel = 0.02, "cubic"
    x_np = np.zeros((n**dim, 3), dtype=np.float32)
    x_np[:, :dim] = lattice(n, dim, dx)
    h = ETA[kernel] * dx
    m = RHO0 * dx**dim
    x = wp.array(x_np, dtype=wp.vec3, device=device)
    hh = wp.full(len(x_np), h, dtype=float, device=device)
    mm = wp.full(len(x_np), m, dtype=float, device=device)
    out = wp.zeros(len(x_np), dtype=wp.vec3, device=device)
    grid = NeighborGrid(h, dim=dim, device=device)
    grid.build(x)
    particles = make_grid_particles(grid.id, x, hh, mm, grid.query_radius)
    wp.launch(kernel_gradient_sum_kernel(kernel, dim), len(x_np), inputs=[particles], outputs=[out], device=device)
    g = out.numpy()
    inside = interior(x_np[:, :dim], dx, h)
    # scale: one neighbour's term, m |grad W| ~ m / h^(d+1)
    scale = m / h ** (dim + 1)
    assert np.abs(g[inside]).max() < 1e-4 * scale
    assert np.abs(g[~inside]).max() > 1e-2 * scale  # the free edge is not balanced: the test can fail


def test_symmetrised_density_matches_numpy(device):
    from skelsph_warp.kernels.smoothing import SUPPORT as kappa

    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, size=(200, 3))
    h = rng.uniform(0.05, 0.2, size=200)
    m = rng.uniform(0.5, 2.0, size=200)
    rho = summation_density(x, h, m, kernel="cubic", dim=3, device=device)

    def w(r, hh):
        q = r / hh
        f = np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < kappa, 0.25 * (2 - q) ** 3, 0.0))
        return f / (np.pi * hh**3)

    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    expected = (m[None, :] * 0.5 * (w(r, h[:, None]) + w(r, h[None, :]))).sum(1)
    np.testing.assert_allclose(rho, expected, rtol=2e-5)


def test_empty_and_single(device):
    assert summation_density(np.zeros((0, 3)), 0.1, 1.0, device=device).shape == (0,)
    rho = summation_density(np.zeros((1, 2)), 0.1, 2.0, dim=2, device=device)
    assert rho[0] == pytest.approx(2.0 * 10 / (7 * np.pi * 0.01), rel=1e-5)


def test_bad_arguments():
    with pytest.raises(ValueError, match="kernel"):
        summation_density(np.zeros((2, 3)), 0.1, 1.0, kernel="poly6")
    with pytest.raises(ValueError, match="mass"):
        summation_density(np.zeros((2, 3)), 0.1, -1.0)
    with pytest.raises(ValueError, match="mass"):
        summation_density(np.zeros((2, 3)), 0.1, np.ones(3))
