# SPDX-License-Identifier: Apache-2.0
"""Smoothing kernels: normalisation, gradient, support, behaviour at r = 0."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.kernels.smoothing import KERNEL_NAMES, SUPPORT, kernel_probe, smoothing_kernel

CASES = [(name, dim) for name in KERNEL_NAMES for dim in (2, 3)]


def evaluate(name, dim, r_vec, h, device):
    n = len(r_vec)
    r_wp = wp.array(np.asarray(r_vec, dtype=np.float32), dtype=wp.vec3, device=device)
    h_wp = wp.array(np.broadcast_to(np.float32(h), (n,)).copy(), dtype=float, device=device)
    w = wp.zeros(n, dtype=float, device=device)
    g = wp.zeros(n, dtype=wp.vec3, device=device)
    wp.launch(kernel_probe(name, dim), n, (r_wp, h_wp, w, g), device=device)
    return w.numpy().astype(np.float64), g.numpy().astype(np.float64)


def radial_offsets(r, dim):
    out = np.zeros((len(r), 3))
    out[:, 0] = r / np.sqrt(dim)
    out[:, 1] = r / np.sqrt(dim)
    if dim == 3:
        out[:, 2] = r / np.sqrt(3)
    return out


@pytest.mark.parametrize("name,dim", CASES)
@pytest.mark.parametrize("h", [0.013, 1.0, 7.5])
def test_kernel_integrates_to_one(device, name, dim, h):
    r = np.linspace(0.0, SUPPORT * h, 20001)
    w, _ = evaluate(name, dim, radial_offsets(r, dim), h, device)
    shell = 2.0 * np.pi * r if dim == 2 else 4.0 * np.pi * r**2
    integral = np.trapezoid(w * shell, r)
    assert abs(integral - 1.0) < 1e-3


@pytest.mark.parametrize("name,dim", CASES)
def test_kernel_integrates_to_one_on_cartesian_grid(device, name, dim):
    # independent of the radial form: a Riemann sum over a lattice offset from the centre
    h, step = 0.5, 0.5 / 24
    axis = (np.arange(-2 * 24 - 1, 2 * 24 + 1) + 0.37) * step
    grid = np.stack(np.meshgrid(*[axis] * dim, indexing="ij"), -1).reshape(-1, dim)
    offsets = np.zeros((len(grid), 3))
    offsets[:, :dim] = grid
    w, _ = evaluate(name, dim, offsets, h, device)
    assert abs(w.sum() * step**dim - 1.0) < 1e-3


@pytest.mark.parametrize("name,dim", CASES)
def test_gradient_is_derivative_of_kernel(device, name, dim):
    h = 0.7
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(400, 3))
    if dim == 2:
        directions[:, 2] = 0.0
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    r = rng.uniform(0.02, 1.98, size=400) * h
    eps = 1e-3 * h
    _, grad = evaluate(name, dim, directions * r[:, None], h, device)
    w_plus, _ = evaluate(name, dim, directions * (r + eps)[:, None], h, device)
    w_minus, _ = evaluate(name, dim, directions * (r - eps)[:, None], h, device)
    dw_dr = (w_plus - w_minus) / (2 * eps)
    radial = np.einsum("ij,ij->i", grad, directions)
    scale = np.abs(dw_dr).max()
    np.testing.assert_allclose(radial, dw_dr, atol=2e-3 * scale)
    # the gradient is radial: no tangential part
    tangential = grad - radial[:, None] * directions
    assert np.abs(tangential).max() < 1e-4 * scale


@pytest.mark.parametrize("name,dim", CASES)
def test_compact_support_and_origin(device, name, dim):
    h = 0.3
    r = np.array([0.0, 1e-9, SUPPORT * h * 0.999, SUPPORT * h, SUPPORT * h * 1.001, 10.0])
    offsets = np.zeros((len(r), 3))
    offsets[:, 0] = r  # along an axis, so |r_vec| is exact in float32
    w, grad = evaluate(name, dim, offsets, h, device)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(grad))
    assert w[0] > 0.0 and np.all(grad[0] == 0.0)
    assert np.abs(grad[1]).max() < 1e-3
    assert w[2] > 0.0
    assert np.all(w[3:] == 0.0) and np.all(grad[3:] == 0.0)
    assert np.all(w >= 0.0)


def test_unknown_kernel_and_dimension():
    with pytest.raises(ValueError, match="kernel"):
        smoothing_kernel("gaussian", 3)
    with pytest.raises(ValueError, match="dim"):
        smoothing_kernel("cubic", 1)
