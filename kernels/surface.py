# SPDX-License-Identifier: Apache-2.0
"""Warp kernels of the liquid surface: a colour field splatted on a grid, and what a mesh needs.

The surface is the level set phi(x) = iso of the SPH interpolant of the colour A = 1,
seed eq. (2.3) with A_j = 1: phi(x) = sum_j (m_j / rho_j) W(|x - x_j|, s h_j) (1 inside the
bulk, 0 far outside, about 1/2 on the free surface). Each particle spreads its own volume with
its own (adapted) length h_j, scaled by the smoothing factor s, so the surface follows what the
adaptive kernel length keeps: a thin tail whose particles were given a longer h stays joined.

The splat is a scatter: particle j adds to every grid node within kappa s h_j (atomics), so a
particle pays for its own support only, whatever the largest h. Float atomics make the sums
order dependent on CUDA (last-bit differences between runs); the mesh's topology can then differ
where phi touches the iso level exactly, which is harmless for a render.

The grid holds -phi (and -phi u for the velocity), so the inside is negative, the sign
convention of Warp's marching cubes for outward winding.
"""

from __future__ import annotations

import functools

import warp as wp

from .smoothing import smoothing_kernel


@wp.func
def colour_field_weight(volume: float, w: float) -> float:
    # one particle's share of the colour field, seed eq. (2.3) with A_j = 1: (m_j / rho_j) W
    return volume * w


@wp.func
def node_range(lo: float, hi: float, origin: float, cube: float, n: int) -> wp.vec2i:
    """Grid nodes a with origin + a cube in [lo, hi], clipped to [0, n - 1] (empty: a0 > a1)."""
    a0 = wp.max(int(wp.ceil((lo - origin) / cube)), 0)
    a1 = wp.min(int(wp.floor((hi - origin) / cube)), n - 1)
    return wp.vec2i(a0, a1)


@functools.lru_cache(maxsize=None)
def splat_kernel(kernel_name: str):
    """Kernel scattering each particle's colour (and colour-weighted velocity) onto the grid.

    Inputs: x (N,) vec3 [m], v (N,) vec3 [m/s], volume (N,) m/rho [m^3], h (N,) [m], scale s,
    origin vec3 [m] (node (0, 0, 0)), cube [m]; outputs field (nx, ny, nz) -= phi and
    momentum (nx, ny, nz) vec3 -= phi u (both zeroed by the caller).
    """
    sk = smoothing_kernel(kernel_name, 3)
    w = sk.w
    support = float(sk.support)

    @wp.kernel(module="unique")
    def splat_colour_field(
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        volume: wp.array(dtype=float),
        h: wp.array(dtype=float),
        scale: float,
        origin: wp.vec3,
        cube: float,
        field: wp.array3d(dtype=float),
        momentum: wp.array3d(dtype=wp.vec3),
    ):
        j = wp.tid()
        p = x[j]
        hj = scale * h[j]
        reach = wp.static(support) * hj
        rx = node_range(p[0] - reach, p[0] + reach, origin[0], cube, field.shape[0])
        ry = node_range(p[1] - reach, p[1] + reach, origin[1], cube, field.shape[1])
        rz = node_range(p[2] - reach, p[2] + reach, origin[2], cube, field.shape[2])
        vol = volume[j]
        vj = v[j]
        for a in range(rx[0], rx[1] + 1):
            for b in range(ry[0], ry[1] + 1):
                for c in range(rz[0], rz[1] + 1):
                    node = origin + wp.vec3(float(a), float(b), float(c)) * cube
                    r = wp.length(node - p)
                    if r < reach:
                        phi = colour_field_weight(vol, w(r, hj))
                        wp.atomic_sub(field, a, b, c, phi)
                        wp.atomic_sub(momentum, a, b, c, phi * vj)

    return splat_colour_field


@wp.func
def node_gradient(field: wp.array3d(dtype=float), a: int, b: int, c: int, cube: float) -> wp.vec3:
    """Central-difference gradient of ``field`` at node (a, b, c) (one-sided on the border)."""
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    a0 = wp.max(a - 1, 0)
    a1 = wp.min(a + 1, nx - 1)
    b0 = wp.max(b - 1, 0)
    b1 = wp.min(b + 1, ny - 1)
    c0 = wp.max(c - 1, 0)
    c1 = wp.min(c + 1, nz - 1)
    return wp.vec3(
        (field[a1, b, c] - field[a0, b, c]) / (float(a1 - a0) * cube),
        (field[a, b1, c] - field[a, b0, c]) / (float(b1 - b0) * cube),
        (field[a, b, c1] - field[a, b, c0]) / (float(c1 - c0) * cube),
    )


@wp.kernel
def surface_vertex_attributes(
    verts: wp.array(dtype=wp.vec3),
    field: wp.array3d(dtype=float),
    momentum: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    cube: float,
    normals: wp.array(dtype=wp.vec3),
    velocities: wp.array(dtype=wp.vec3),
):
    """Per mesh vertex: the outward normal -grad phi / |grad phi| and the velocity
    u = (sum_j V_j u_j W) / (sum_j V_j W) (Shepard-normalised eq. (2.3)), both trilinear
    interpolations of node values (node gradients by central differences)."""
    k = wp.tid()
    g = wp.cw_div(verts[k] - origin, wp.vec3(cube, cube, cube))
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    a = wp.clamp(int(wp.floor(g[0])), 0, nx - 2)
    b = wp.clamp(int(wp.floor(g[1])), 0, ny - 2)
    c = wp.clamp(int(wp.floor(g[2])), 0, nz - 2)
    fx = wp.clamp(g[0] - float(a), 0.0, 1.0)
    fy = wp.clamp(g[1] - float(b), 0.0, 1.0)
    fz = wp.clamp(g[2] - float(c), 0.0, 1.0)
    grad = wp.vec3(0.0)
    phi = float(0.0)
    mom = wp.vec3(0.0)
    for da in range(2):
        wa = wp.where(da == 0, 1.0 - fx, fx)
        for db in range(2):
            wb = wp.where(db == 0, 1.0 - fy, fy)
            for dc in range(2):
                wc = wp.where(dc == 0, 1.0 - fz, fz)
                wt = wa * wb * wc
                grad += wt * node_gradient(field, a + da, b + db, c + dc, cube)
                phi += wt * field[a + da, b + db, c + dc]
                mom += wt * momentum[a + da, b + db, c + dc]
    # the field holds -phi: its gradient points out of the liquid
    length = wp.length(grad)
    normals[k] = wp.where(length > 0.0, grad / length, wp.vec3(0.0, 1.0, 0.0))
    velocities[k] = wp.where(phi < 0.0, mom / phi, wp.vec3(0.0))
