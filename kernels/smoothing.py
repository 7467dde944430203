# SPDX-License-Identifier: Apache-2.0
"""Smoothing kernels W(r, h) and their gradients, 2D and 3D, on Warp.

Each kernel is written as a dimensionless shape f(q), q = r/h, and a normalisation
sigma_d / h^d, so that W(r, h) = sigma_d / h^d * f(r/h) integrates to one over R^d.
The gradient is evaluated as grad W = r_vec * sigma_d / h^(d+2) * g(q) with
g(q) = f'(q)/q, which is finite at q = 0 (both kernels have f'(0) = 0), so
grad W(0) = 0 exactly and no division by r is ever taken.

Kernel choice and dimension are compile-time: :func:`smoothing_kernel` returns a
:class:`SmoothingKernel` whose ``w``/``grad_w``/``w_ij``/``grad_w_ij`` are Warp functions
specialised for one (kernel, dimension) pair, to be captured by kernel factories.

Support: both kernels vanish for q >= 2, i.e. kappa = 2 (support radius kappa*h).

References: Monaghan (1992) "Smoothed particle hydrodynamics" (cubic spline);
Wendland (1995), Dehnen & Aly (2012) (Wendland C2); seed thesis eqs. (2.22)-(2.23)
for the symmetrised pair forms.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import warp as wp

KERNEL_NAMES = ("cubic", "wendland")
SUPPORT = 2.0  # kappa: support radius in units of h, for both kernels


@wp.func
def cubic_spline_shape(q: float) -> float:
    # Monaghan's M4 cubic B-spline f(q), zero for q >= 2
    if q < 1.0:
        return 1.0 - 1.5 * q * q + 0.75 * q * q * q
    if q < 2.0:
        t = 2.0 - q
        return 0.25 * t * t * t
    return 0.0


@wp.func
def cubic_spline_shape_gradient_over_q(q: float) -> float:
    # f'(q)/q of the cubic spline, finite at q = 0
    if q < 1.0:
        return -3.0 + 2.25 * q
    if q < 2.0:
        t = 2.0 - q
        return -0.75 * t * t / q  # q >= 1 here
    return 0.0


@wp.func
def wendland_c2_shape(q: float) -> float:
    # Wendland C2 f(q) = (1 - q/2)^4 (2q + 1) on q in [0, 2)
    if q < 2.0:
        t = 1.0 - 0.5 * q
        t2 = t * t
        return t2 * t2 * (2.0 * q + 1.0)
    return 0.0


@wp.func
def wendland_c2_shape_gradient_over_q(q: float) -> float:
    # f'(q)/q of Wendland C2 = -5 (1 - q/2)^3, finite at q = 0
    if q < 2.0:
        t = 1.0 - 0.5 * q
        return -5.0 * t * t * t
    return 0.0


@wp.func
def inv_h_pow_2(h: float) -> float:
    return 1.0 / (h * h)


@wp.func
def inv_h_pow_3(h: float) -> float:
    return 1.0 / (h * h * h)


@wp.func
def mean_smoothing_length(h_i: float, h_j: float) -> float:
    # h_ij = (h_i + h_j) / 2, seed eq. (2.22)
    return 0.5 * (h_i + h_j)


@wp.func
def pair_within_support(r: float, h_i: float, h_j: float, support: float) -> bool:
    # neighbour rule: (i, j) interact when r_ij < kappa * max(h_i, h_j)
    return r < support * wp.max(h_i, h_j)


@wp.func
def pair_within_support_sq(r_sq: float, h_i: float, h_j: float, support: float) -> bool:
    # the rule of pair_within_support on r^2: the pair loops reject most candidates (about 5 of
    # every 6 in a 3D cell traversal) before taking a square root or loading anything else
    radius = support * wp.max(h_i, h_j)
    return r_sq < radius * radius


# normalisation sigma_d so that the kernel integrates to one
_SIGMA = {
    ("cubic", 2): 10.0 / (7.0 * math.pi),
    ("cubic", 3): 1.0 / math.pi,
    ("wendland", 2): 7.0 / (4.0 * math.pi),
    ("wendland", 3): 21.0 / (16.0 * math.pi),
}
_SHAPES = {
    "cubic": (cubic_spline_shape, cubic_spline_shape_gradient_over_q),
    "wendland": (wendland_c2_shape, wendland_c2_shape_gradient_over_q),
}


@dataclass(frozen=True)
class SmoothingKernel:
    """A smoothing kernel specialised for one dimension (compile-time constants).

    Attributes:
        name: ``"cubic"`` or ``"wendland"``.
        dim: Spatial dimension, 2 or 3. In 2D, positions are ``wp.vec3`` with z = 0.
        support: kappa, support radius in units of h.
        sigma: Normalisation constant sigma_d.
        w: ``wp.func (r: float, h: float) -> float``, W(r, h) [1/m^d].
        grad_w: ``wp.func (r_vec: vec3, h: float) -> vec3``, grad_i W(x_i - x_j, h) [1/m^(d+1)].
        w_ij: ``wp.func (r, h_i, h_j)``, symmetrised W_ij of eq. (2.23).
        grad_w_ij: ``wp.func (r_vec, h_i, h_j)``, symmetrised grad W_ij of eq. (2.23).
    """

    name: str
    dim: int
    support: float
    sigma: float
    w: object
    grad_w: object
    w_ij: object
    grad_w_ij: object


@functools.lru_cache(maxsize=None)
def smoothing_kernel(name: str = "cubic", dim: int = 3) -> SmoothingKernel:
    """Return the Warp functions of kernel ``name`` in ``dim`` dimensions (cached)."""
    if name not in KERNEL_NAMES:
        raise ValueError(f"kernel: unknown smoothing kernel {name!r}; choose one of {KERNEL_NAMES}")
    if dim not in (2, 3):
        raise ValueError(f"dim: must be 2 or 3, got {dim!r}")
    shape, shape_gradient_over_q = _SHAPES[name]
    sigma = _SIGMA[(name, dim)]
    inv_h_pow_dim = inv_h_pow_2 if dim == 2 else inv_h_pow_3

    @wp.func
    def w(r: float, h: float) -> float:
        return sigma * inv_h_pow_dim(h) * shape(r / h)

    @wp.func
    def grad_w(r_vec: wp.vec3, h: float) -> wp.vec3:
        q = wp.length(r_vec) / h
        return r_vec * (sigma * inv_h_pow_dim(h) / (h * h) * shape_gradient_over_q(q))

    @wp.func
    def w_ij(r: float, h_i: float, h_j: float) -> float:
        # W_ij = (W(r, h_i) + W(r, h_j)) / 2, seed eq. (2.23); equal lengths: one evaluation,
        # bit for bit the same value (where few lengths adapt, most pairs have h_i = h_j)
        if h_i == h_j:
            return w(r, h_i)
        return 0.5 * (w(r, h_i) + w(r, h_j))

    @wp.func
    def grad_w_ij(r_vec: wp.vec3, h_i: float, h_j: float) -> wp.vec3:
        # grad W_ij = (grad W(r, h_i) + grad W(r, h_j)) / 2, seed eq. (2.23); one evaluation if h_i = h_j
        if h_i == h_j:
            return grad_w(r_vec, h_i)
        return 0.5 * (grad_w(r_vec, h_i) + grad_w(r_vec, h_j))

    return SmoothingKernel(name, dim, SUPPORT, sigma, w, grad_w, w_ij, grad_w_ij)


@functools.lru_cache(maxsize=None)
def pair_kernel_funcs(name: str, dim: int, uniform_h: bool):
    """``(w_pair, grad_w_pair)`` with the signatures of ``w_ij`` and ``grad_w_ij``.

    ``uniform_h``: every particle has the same h (no adaptation), so W_ij = W(r, h_i) and one
    kernel evaluation per pair replaces the two of eq. (2.23) (same value: (W + W)/2 = W).
    """
    sk = smoothing_kernel(name, dim)
    if not uniform_h:
        return sk.w_ij, sk.grad_w_ij
    w, grad_w = sk.w, sk.grad_w

    @wp.func
    def w_uniform(r: float, h_i: float, h_j: float) -> float:
        return w(r, h_i)

    @wp.func
    def grad_w_uniform(r_vec: wp.vec3, h_i: float, h_j: float) -> wp.vec3:
        return grad_w(r_vec, h_i)

    return w_uniform, grad_w_uniform


@functools.lru_cache(maxsize=None)
def kernel_probe(name: str, dim: int):
    """A kernel evaluating W and grad W at offsets ``r_vec`` with lengths ``h`` (tests, plots)."""
    sk = smoothing_kernel(name, dim)
    w, grad_w = sk.w, sk.grad_w

    @wp.kernel(module="unique")
    def probe(
        r_vec: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        w_out: wp.array(dtype=float),
        grad_out: wp.array(dtype=wp.vec3),
    ):
        i = wp.tid()
        w_out[i] = w(wp.length(r_vec[i]), h[i])
        grad_out[i] = grad_w(r_vec[i], h[i])

    return probe
