# SPDX-License-Identifier: Apache-2.0
"""Sub-particle-scale (SPS) turbulence: a Smagorinsky eddy viscosity (``viscosity = "laminar_sps"``).

Dalrymple & Rogers (2006), "Numerical modeling of water waves with the SPH method" (the SPS
closure of DualSPHysics' "laminar + SPS" viscosity), after Smagorinsky (1963):

    nu_t = (C_s dx)^2 |S|,   |S| = sqrt(2 S_ab S_ab),   S = (grad u + grad u^T) / 2        (eddy viscosity)

with the SPH velocity gradient grad u_i = sum_j V_j (u_j - u_i) (x) grad_i W_ij, V_j = m_j / rho_j
(wall particles: V_b = psi_b / rho0, velocity 0 or the velocity the viscous terms see). The eddy
stress acts through the laminar term of eq. (2.17) (Morris et al. 1997) with the pair viscosity
nu_ij = (nu_t,i + nu_t,j) / 2 between fluid particles and nu_t,i against a wall particle, so the
pair force stays antisymmetric (momentum exact). Departures from Dalrymple & Rogers: their stress
tensor's divergence (tau_i / rho_i^2 + tau_j / rho_j^2) . grad W and the isotropic C_I term are
replaced by this eddy-viscosity (Boussinesq) form, the common SPH-LES simplification (e.g.
Violeau & Issa 2007); its trace-free part is what slows a shear flow.

Two passes over cell-sorted data with fixed h (``kernels/cells.py``), both after the density pass:
:func:`strain_rate_cells_kernel` writes nu_t per sorted slot; :func:`eddy_viscosity_cells_kernel`
adds the eddy-viscous acceleration to ``a``. Built only for scenes that ask for them, so every
other scene runs the same kernels as without this module.
"""

import functools

import warp as wp

from .bundles import CellGrid, FluidConstants, SortedParticles, Walls
from .cells import visit_plan_func
from .forces import laminar_viscosity_acceleration, wall_facing
from .smoothing import pair_kernel_funcs, smoothing_kernel
from .traversal import cell_pair_traversal_func, fluid_pairs_func, sorted_motion, sorted_position, summed_rows_func


@wp.func
def strain_rate_magnitude(grad_u: wp.mat33) -> float:
    # |S| = sqrt(2 S:S), S the symmetric part of grad u (Smagorinsky 1963)
    s = 0.5 * (grad_u + wp.transpose(grad_u))
    return wp.sqrt(2.0 * wp.ddot(s, s))


@wp.func
def smagorinsky_viscosity(length: float, strain_rate: float) -> float:
    # nu_t = (C_s dx)^2 |S| of Dalrymple & Rogers (2006), length = C_s dx [m]
    return length * length * strain_rate


@wp.struct
class StrainRateContext:
    """What the velocity-gradient pass' range funcs read of particle i (sorted slot ``k``)."""

    x_i: wp.vec3  # [m]
    v_i: wp.vec3  # [m/s]
    h_i: float  # [m]
    k: int  # own sorted slot (no self pair)
    particles: SortedParticles
    vr: wp.array(dtype=wp.vec4)  # sorted (v, rho)
    pm: wp.array(dtype=wp.vec2)  # sorted (p/rho^2, m)
    walls: Walls
    fluid: FluidConstants


@wp.struct
class EddyViscosityContext:
    """What the eddy-viscous acceleration pass' range funcs read of particle i (sorted slot ``k``)."""

    x_i: wp.vec3  # [m]
    v_i: wp.vec3  # [m/s]
    h_i: float  # [m]
    rho_i: float  # [kg/m^d]
    nu_i: float  # nu_t,i [m^2/s]
    k: int  # own sorted slot (no self pair)
    particles: SortedParticles
    vr: wp.array(dtype=wp.vec4)  # sorted (v, rho)
    pm: wp.array(dtype=wp.vec2)  # sorted (p/rho^2, m)
    nu_t: wp.array(dtype=float)  # per sorted slot [m^2/s]
    walls: Walls


@functools.lru_cache(maxsize=None)
def strain_rate_cells_kernel(kernel_name: str, dim: int, walls: bool, colliders: bool = False, sided: bool = False,
                             wall_motion: bool = False, row_subcells: int = 1):
    """nu_t [m^2/s] per sorted slot k from the SPH velocity gradient (module docstring).

    Reads the sorted (v, rho) ``vr`` and (p/rho^2, m) ``pm`` of the density pass. Wall particles
    count with velocity 0, or ``walls.v[b]`` where ``wall_motion`` (moving colliders or no-slip
    walls); ``sided``: a wall particle counts only for fluid on its side (thin walls).
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``).
    """
    grad_w_ij = pair_kernel_funcs(kernel_name, dim, True)[1]
    grad_w = smoothing_kernel(kernel_name, dim).grad_w
    support = float(smoothing_kernel(kernel_name, dim).support)
    visit_plan = visit_plan_func(dim, walls, False, False)

    @wp.func
    def fluid_term(ctx: StrainRateContext, j: int, r_vec: wp.vec3, r_sq: float, h_j: float) -> wp.mat33:
        # (m_j/rho_j) (u_j - u_i) (x) grad W_ij: neighbour j's share of the velocity gradient
        u = ctx.vr[j]
        return (ctx.pm[j][1] / u[3]) * wp.outer(wp.vec3(u[0], u[1], u[2]) - ctx.v_i, grad_w_ij(r_vec, ctx.h_i, h_j))

    @wp.func
    def wall_range(ctx: StrainRateContext, lo: int, hi: int) -> wp.mat33:
        rho0 = ctx.fluid.eos.rho0
        g = wp.mat33(0.0)
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        for b in range(lo, hi):
            r_vec = ctx.x_i - ctx.walls.x[b]
            if wp.length_sq(r_vec) < radius_sq:
                facing = True
                if wp.static(colliders and sided):
                    facing = wall_facing(ctx.walls, b, ctx.x_i)
                if facing:
                    u_b = wp.vec3(0.0)
                    if wp.static(wall_motion):
                        u_b = ctx.walls.v[b]
                    g += (ctx.walls.psi[b] / rho0) * wp.outer(u_b - ctx.v_i, grad_w(r_vec, ctx.h_i))
        return g

    gradient_sum = cell_pair_traversal_func(dim, False, summed_rows_func(fluid_pairs_func(fluid_term, support)),
                                            summed_rows_func(wall_range) if walls else None, subcells=row_subcells)

    @wp.kernel(module="unique", enable_backward=False)
    def strain_rate_cells(
        particles: SortedParticles,
        vr: wp.array(dtype=wp.vec4),
        pm: wp.array(dtype=wp.vec2),
        cells: CellGrid,
        walls: Walls,
        fluid: FluidConstants,
        length: float,
        nu_t: wp.array(dtype=float),
    ):
        k = wp.tid()
        x_i, h_i = sorted_position(particles, k)
        v_i, rho_i = sorted_motion(vr, k)  # (rho_i unused here)
        t = visit_plan(x_i, h_i, cells, walls, fluid.support)
        radius_sq = fluid.support * fluid.support * h_i * h_i
        ctx = StrainRateContext(x_i=x_i, v_i=v_i, h_i=h_i, k=k, particles=particles, vr=vr, pm=pm, walls=walls,
                                fluid=fluid)
        g = gradient_sum(ctx, wp.mat33(0.0), x_i, h_i, t, cells, walls, fluid.support, radius_sq)
        nu_t[k] = smagorinsky_viscosity(length, strain_rate_magnitude(g))

    return strain_rate_cells


@functools.lru_cache(maxsize=None)
def eddy_viscosity_cells_kernel(kernel_name: str, dim: int, walls: bool, colliders: bool = False, sided: bool = False,
                                wall_motion: bool = False, free_slip: bool = False, row_subcells: int = 1):
    """Adds the eddy-viscous acceleration (eq. 2.17 with nu_ij = (nu_t,i + nu_t,j) / 2; nu_t,i against
    a wall particle, weighted by its coupling where ``free_slip`` walls exist) to ``a[order[k]]``
    [m/s^2], and max |a|^2 of the sum into ``a_max_sq[0]``. Wall velocities as in
    :func:`strain_rate_cells_kernel`.
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``).
    """
    grad_w_ij = pair_kernel_funcs(kernel_name, dim, True)[1]
    grad_w = smoothing_kernel(kernel_name, dim).grad_w
    support = float(smoothing_kernel(kernel_name, dim).support)
    visit_plan = visit_plan_func(dim, walls, False, False)

    @wp.func
    def fluid_term(ctx: EddyViscosityContext, j: int, r_vec: wp.vec3, r_sq: float, h_j: float) -> wp.vec3:
        u = ctx.vr[j]
        v_ij = ctx.v_i - wp.vec3(u[0], u[1], u[2])
        return laminar_viscosity_acceleration(ctx.pm[j][1], 0.5 * (ctx.rho_i + u[3]), 0.5 * (ctx.nu_i + ctx.nu_t[j]),
                                              v_ij, r_vec, grad_w_ij(r_vec, ctx.h_i, h_j), 0.5 * (ctx.h_i + h_j))

    @wp.func
    def wall_range(ctx: EddyViscosityContext, lo: int, hi: int) -> wp.vec3:
        acc = wp.vec3(0.0)
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        for b in range(lo, hi):
            r_vec = ctx.x_i - ctx.walls.x[b]
            if wp.length_sq(r_vec) < radius_sq:
                facing = True
                if wp.static(colliders and sided):
                    facing = wall_facing(ctx.walls, b, ctx.x_i)
                if facing:
                    v_ib = ctx.v_i
                    if wp.static(wall_motion):
                        v_ib = ctx.v_i - ctx.walls.v[b]
                    coupling = float(1.0)
                    if wp.static(colliders and free_slip):
                        coupling = ctx.walls.coupling[b]
                    acc += coupling * laminar_viscosity_acceleration(ctx.walls.psi[b], ctx.rho_i, ctx.nu_i, v_ib, r_vec,
                                                                     grad_w(r_vec, ctx.h_i), ctx.h_i)
        return acc

    eddy_sum = cell_pair_traversal_func(dim, False, summed_rows_func(fluid_pairs_func(fluid_term, support)),
                                        summed_rows_func(wall_range) if walls else None, subcells=row_subcells)

    @wp.kernel(module="unique", enable_backward=False)
    def eddy_viscosity_cells(
        particles: SortedParticles,
        vr: wp.array(dtype=wp.vec4),
        pm: wp.array(dtype=wp.vec2),
        cells: CellGrid,
        walls: Walls,
        fluid: FluidConstants,
        nu_t: wp.array(dtype=float),
        a: wp.array(dtype=wp.vec3),
        a_max_sq: wp.array(dtype=float),
    ):
        k = wp.tid()
        x_i, h_i = sorted_position(particles, k)
        v_i, rho_i = sorted_motion(vr, k)
        nu_i = nu_t[k]
        t = visit_plan(x_i, h_i, cells, walls, fluid.support)
        radius_sq = fluid.support * fluid.support * h_i * h_i
        ctx = EddyViscosityContext(x_i=x_i, v_i=v_i, h_i=h_i, rho_i=rho_i, nu_i=nu_i, k=k, particles=particles,
                                   vr=vr, pm=pm, nu_t=nu_t, walls=walls)
        acc = eddy_sum(ctx, wp.vec3(0.0), x_i, h_i, t, cells, walls, fluid.support, radius_sq)
        i = cells.order[k]
        total = a[i] + acc
        a[i] = total
        wp.atomic_max(a_max_sq, 0, wp.dot(total, total))

    return eddy_viscosity_cells
