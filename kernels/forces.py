# SPDX-License-Identifier: Apache-2.0
"""WCSPH pair forces: pressure (eq. 2.14), viscosity (eq. 2.17, Monaghan), walls.

All pair terms use the symmetrised gradient grad W_ij of eq. (2.23), so each pair
contributes equal and opposite momentum and total momentum is conserved.

Walls are static boundary particles b of rest mass psi_b (Akinci et al. 2012 for their
share of the fluid density) whose pressure is extrapolated from the fluid around them each
step, Adami, Hu & Adams (2012) "A generalized wall boundary condition for SPH", eq. (27):
p_b = (sum_f p_f W_bf + g . sum_f rho_f (x_b - x_f) W_bf) / sum_f W_bf, rho_b from the EOS.
The fluid-wall pair then uses the same symmetric pressure term as fluid pairs.
Mirrored wall pressure (p_b = p_i) and Akinci's one-sided term were tried and rejected (energy
gain, doubled floor pressure): see benchmarks/NOTES.md, "Measurements moved from docstrings".

The kernels read their particles, cells, walls and constants as the ``@wp.struct`` bundles of
``kernels/bundles.py`` and take the arrays they write as separate arguments, last.
"""

import functools

import warp as wp

from .bundles import CellGrid, EquationOfState, FluidConstants, GridParticles, SortedParticles, Walls
from .cells import cell_subset_func, listed_slot_func, split_launch_parts, visit_plan_func
from .integrate import raise_running_max
from .smoothing import mean_smoothing_length, pair_kernel_funcs, pair_within_support_sq, smoothing_kernel
from .slot_loads import slot_float, slot_vec2, slot_vec3, slot_vec4
from .traversal import (cell_pair_traversal_func, fluid_pairs_func, lane_step_func, lane_sum_func, sorted_motion,
                        sorted_position, summed_rows_func)

VISCOSITY_MODELS = ("none", "laminar", "artificial", "laminar_sps")  # laminar_sps: + kernels/turbulence.py


@wp.func
def tait_pressure(rho: float, rho0: float, stiffness: float, gamma: float) -> float:
    # p = rho0 c0^2 / gamma ((rho/rho0)^gamma - 1), seed eq. (2.16); stiffness = rho0 c0^2 / gamma
    return stiffness * (wp.pow(rho / rho0, gamma) - 1.0)


@wp.func
def linear_pressure(rho: float, rho0: float, stiffness: float, gamma: float) -> float:
    # p = k (rho - rho0), seed eq. (2.15)
    return stiffness * (rho - rho0)


@wp.func
def tait_density(p: float, rho0: float, stiffness: float, gamma: float) -> float:
    # inverse of eq. (2.16)
    return rho0 * wp.pow(wp.max(1.0 + p / stiffness, 1.0e-6), 1.0 / gamma)


@wp.func
def linear_density(p: float, rho0: float, stiffness: float, gamma: float) -> float:
    # inverse of eq. (2.15)
    return rho0 + p / stiffness


@functools.lru_cache(maxsize=None)
def pressure_func(eos: str, clamp_negative: bool):
    """p(rho) [Pa] of the scene's equation of state (eq. 2.16 or 2.15), clamped at p >= 0 where
    ``clamp_negative`` (the solver's free-surface treatment)."""
    pressure_of = tait_pressure if eos == "tait" else linear_pressure

    @wp.func
    def pressure(rho: float, law: EquationOfState) -> float:
        p = pressure_of(rho, law.rho0, law.stiffness, law.gamma)
        if wp.static(clamp_negative):
            p = wp.max(p, 0.0)
        return p

    return pressure


@functools.lru_cache(maxsize=None)
def wall_pressure_func(eos: str, clamp_negative: bool):
    """(p_b [Pa], rho_b [kg/m^d]) of a wall particle from its sums (Adami et al. 2012, eq. 27):
    p_b = sum_f (p_f + rho_f g.(x_b - x_f)) W_bf / sum_f W_bf (0 where no fluid reaches it), rho_b
    its density under the EOS inverse."""
    density_of = tait_density if eos == "tait" else linear_density

    @wp.func
    def wall_pressure(wall_sum: wp.vec2, law: EquationOfState) -> wp.vec2:
        p_b = float(0.0)
        if wall_sum[1] > 0.0:
            p_b = wall_sum[0] / wall_sum[1]
        if wp.static(clamp_negative):
            p_b = wp.max(p_b, 0.0)
        return wp.vec2(p_b, density_of(p_b, law.rho0, law.stiffness, law.gamma))

    return wall_pressure


@functools.lru_cache(maxsize=None)
def wall_pressure_term_func(eos: str, clamp_negative: bool):
    """p_b/rho_b^2 of a wall particle from its sums (:func:`wall_pressure_func`)."""
    wall_pressure = wall_pressure_func(eos, clamp_negative)

    @wp.func
    def wall_pressure_term(wall_sum: wp.vec2, law: EquationOfState) -> float:
        pb = wall_pressure(wall_sum, law)
        return pb[0] / (pb[1] * pb[1])

    return wall_pressure_term


@wp.func
def pressure_acceleration(m_j: float, p_over_rho2_i: float, p_over_rho2_j: float, grad_w: wp.vec3) -> wp.vec3:
    # -m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij, seed eq. (2.14) divided by rho_i
    return -m_j * (p_over_rho2_i + p_over_rho2_j) * grad_w


@wp.func
def calibrated_pressure_acceleration(acc: wp.vec3, inv_moment: float) -> wp.vec3:
    # the pressure term over M = sum_j V_j (x_j - x_i)_x dW_ij/dx_i on the rest lattice (V_j = dx^d / S): the
    # symmetric form of eq. (2.14) then gives exactly -grad p / rho for a linear pressure field on that lattice
    return inv_moment * acc


@wp.func
def laminar_viscosity_acceleration(
    m_j: float, rho_ij: float, nu: float, v_ij: wp.vec3, r_vec: wp.vec3, grad_w: wp.vec3, h_ij: float
) -> wp.vec3:
    # nu lap(u) of seed eq. (2.17), lap W as in Morris et al. (1997): 2 (r.gradW)/(r^2 + 0.01 h^2)
    return (2.0 * nu * m_j / rho_ij) * wp.dot(r_vec, grad_w) / (wp.dot(r_vec, r_vec) + 0.01 * h_ij * h_ij) * v_ij


@wp.func
def artificial_viscosity_acceleration(
    m_j: float, rho_ij: float, alpha: float, c0: float, v_ij: wp.vec3, r_vec: wp.vec3, grad_w: wp.vec3, h_ij: float
) -> wp.vec3:
    # Monaghan (1992): -m_j Pi_ij grad W_ij, Pi_ij = -alpha c0 mu_ij / rho_ij for approaching pairs
    vr = wp.dot(v_ij, r_vec)
    if vr >= 0.0:
        return wp.vec3(0.0)
    mu = h_ij * vr / (wp.dot(r_vec, r_vec) + 0.01 * h_ij * h_ij)
    return (m_j * alpha * c0 * mu / rho_ij) * grad_w


@functools.lru_cache(maxsize=None)
def viscosity_acceleration_func(viscosity: str):
    """The scene's viscosity term (eq. 2.17 or Monaghan's; none: zero) for one pair, with the
    pair means rho_ij and h_ij that keep it antisymmetric (momentum exact)."""
    laminar = viscosity in ("laminar", "laminar_sps")  # the SPS eddy part is a pass of its own
    artificial = viscosity == "artificial"

    @wp.func
    def viscosity_acceleration(m_j: float, rho_ij: float, v_ij: wp.vec3, r_vec: wp.vec3, grad_w: wp.vec3,
                               h_ij: float, fluid: FluidConstants) -> wp.vec3:
        acc = wp.vec3(0.0)
        if wp.static(laminar):
            acc += laminar_viscosity_acceleration(m_j, rho_ij, fluid.nu, v_ij, r_vec, grad_w, h_ij)
        if wp.static(artificial):
            acc += artificial_viscosity_acceleration(m_j, rho_ij, fluid.alpha, fluid.c0, v_ij, r_vec, grad_w, h_ij)
        return acc

    return viscosity_acceleration


@wp.struct
class FluidPairTerms:
    """The acceleration parts a fluid neighbour j gives particle i, and the gradient they use."""

    pressure: wp.vec3  # eq. (2.14) over rho_i (times 1/M where calibrated) [m/s^2]
    viscous: wp.vec3  # the scene's viscosity term [m/s^2]
    grad_w: wp.vec3  # grad_i W_ij of eq. (2.23) [1/m^(d+1)]


@functools.lru_cache(maxsize=None)
def pair_acceleration_funcs(kernel_name: str, dim: int, viscosity: str, eos: str, clamp_negative: bool,
                            uniform_h: bool = False, pressure_scale: float = 1.0):
    """The acceleration one fluid neighbour j, or one wall particle b, gives particle i.

    Both take a pair the caller found within support (``pair_within_support_sq``; a wall
    particle within kappa h_i) and the neighbour's pressure term p/rho^2 (``pr_j``, ``pr_b``),
    which the passes compute once per particle instead of once per pair.
    ``pressure_scale`` (1: off) multiplies the pressure term: 1/M, M the lattice's gradient
    moment (:func:`calibrated_pressure_acceleration`), a build-time constant. The fourth func,
    ``fluid_pair_terms``, returns the fluid pair's parts (:class:`FluidPairTerms`) for a pass that
    also needs grad W_ij (the continuity pass); ``fluid_pair_acceleration`` is their sum."""
    grad_w = smoothing_kernel(kernel_name, dim).grad_w
    grad_w_ij = pair_kernel_funcs(kernel_name, dim, uniform_h)[1]
    viscosity_acceleration = viscosity_acceleration_func(viscosity)
    scaled = pressure_scale != 1.0
    scale = float(pressure_scale)

    @wp.func
    def fluid_pair_terms(r_vec: wp.vec3, v_ij: wp.vec3, h_i: float, h_j: float, rho_i: float, rho_j: float,
                         pr_i: float, pr_j: float, m_j: float, fluid: FluidConstants) -> FluidPairTerms:
        terms = FluidPairTerms()
        gw = grad_w_ij(r_vec, h_i, h_j)
        terms.grad_w = gw
        acc = pressure_acceleration(m_j, pr_i, pr_j, gw)
        if wp.static(scaled):
            acc = calibrated_pressure_acceleration(acc, wp.static(scale))
        terms.pressure = acc
        rho_ij = 0.5 * (rho_i + rho_j)
        terms.viscous = viscosity_acceleration(m_j, rho_ij, v_ij, r_vec, gw, mean_smoothing_length(h_i, h_j), fluid)
        return terms

    @wp.func
    def fluid_pair_acceleration(r_vec: wp.vec3, v_ij: wp.vec3, h_i: float, h_j: float, rho_i: float, rho_j: float,
                                pr_i: float, pr_j: float, m_j: float, fluid: FluidConstants) -> wp.vec3:
        terms = fluid_pair_terms(r_vec, v_ij, h_i, h_j, rho_i, rho_j, pr_i, pr_j, m_j, fluid)
        acc = terms.pressure
        acc += terms.viscous
        return acc

    @wp.func
    def wall_pair_acceleration(r_vec: wp.vec3, v_i: wp.vec3, h_i: float, rho_i: float, pr_i: float, psi: float,
                               pr_b: float, fluid: FluidConstants) -> wp.vec3:
        gw = grad_w(r_vec, h_i)
        acc = pressure_acceleration(psi, pr_i, pr_b, gw)
        if wp.static(scaled):
            acc = calibrated_pressure_acceleration(acc, wp.static(scale))
        acc += viscosity_acceleration(psi, rho_i, v_i, r_vec, gw, h_i, fluid)
        return acc

    @wp.func
    def coupled_wall_pair_acceleration(r_vec: wp.vec3, v_ib: wp.vec3, h_i: float, rho_i: float, pr_i: float,
                                       psi: float, pr_b: float, coupling: float, fluid: FluidConstants) -> wp.vec3:
        # wall_pair_acceleration with the viscous part weighted by the wall's coupling (1 no-slip, 0 free-slip)
        gw = grad_w(r_vec, h_i)
        acc = pressure_acceleration(psi, pr_i, pr_b, gw)
        if wp.static(scaled):
            acc = calibrated_pressure_acceleration(acc, wp.static(scale))
        acc += coupling * viscosity_acceleration(psi, rho_i, v_ib, r_vec, gw, h_i, fluid)
        return acc

    return fluid_pair_acceleration, wall_pair_acceleration, coupled_wall_pair_acceleration, fluid_pair_terms


@functools.lru_cache(maxsize=None)
def fluid_acceleration_kernel(kernel_name: str, dim: int, viscosity: str, walls: bool, eos: str = "tait",
                              clamp_negative: bool = True, pressure_scale: float = 1.0):
    """Pressure + viscosity + wall + gravity acceleration, specialised for one scene's terms
    (HashGrid neighbour search; ``p`` from :func:`~skelsph_warp.kernels.density.density_pressure_kernel`).

    Writes ``a`` [m/s^2] and max |a|^2 into ``a_max_sq[0]`` (atomic) for the force time-step limit.
    """
    fluid_pair, wall_pair = pair_acceleration_funcs(kernel_name, dim, viscosity, eos, clamp_negative,
                                                    pressure_scale=pressure_scale)[:2]
    wall_pressure_term = wall_pressure_term_func(eos, clamp_negative)
    has_walls = walls

    @wp.kernel(module="unique", enable_backward=False)
    def fluid_acceleration(
        particles: GridParticles,
        v: wp.array(dtype=wp.vec3),
        rho: wp.array(dtype=float),
        p: wp.array(dtype=float),
        walls: Walls,
        wall_sum: wp.array(dtype=wp.vec2),
        fluid: FluidConstants,
        a: wp.array(dtype=wp.vec3),
        a_max_sq: wp.array(dtype=float),
    ):
        gravity = fluid.gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        x = particles.x
        h = particles.h
        mass = particles.mass
        i = wp.hash_grid_point_id(particles.grid, wp.tid())
        x_i = x[i]
        v_i = v[i]
        h_i = h[i]
        rho_i = rho[i]
        pr_i = p[i] / (rho_i * rho_i)
        acc = gravity
        for j in wp.hash_grid_query(particles.grid, x_i, particles.radius):
            if j != i:
                r_vec = x_i - x[j]
                h_j = h[j]
                if pair_within_support_sq(wp.length_sq(r_vec), h_i, h_j, fluid.support):
                    rho_j = rho[j]
                    acc += fluid_pair(r_vec, v_i - v[j], h_i, h_j, rho_i, rho_j, pr_i, p[j] / (rho_j * rho_j),
                                      mass[j], fluid)
        if wp.static(has_walls):
            radius_sq = fluid.support * fluid.support * h_i * h_i
            for b in wp.hash_grid_query(walls.grid, x_i, particles.radius):
                r_vec = x_i - walls.x[b]
                if wp.length_sq(r_vec) < radius_sq:
                    acc += wall_pair(r_vec, v_i, h_i, rho_i, pr_i, walls.psi[b],
                                     wall_pressure_term(wall_sum[b], fluid.eos), fluid)
        a[i] = acc
        raise_running_max(a_max_sq, 0, wp.dot(acc, acc))

    return fluid_acceleration


@wp.func
def faces_fluid(n_b: wp.vec4, x_fb: wp.vec3) -> bool:
    # thin walls: wall particle b sees only fluid on its own side, n_b . (x_f - x_b) > s_b (s_b: a thin part's
    # mid-plane, kernels.colliders.thin_split; -1e30 where the solid is not thin along n_b; 0 for the tank)
    return wp.dot(wp.vec3(n_b[0], n_b[1], n_b[2]), x_fb) > n_b[3]


@wp.func
def wall_facing(walls: Walls, b: int, x_f: wp.vec3) -> bool:
    # faces_fluid of wall particle b for fluid at x_f (the pair loops that hold x_f - x_b call faces_fluid)
    return faces_fluid(slot_vec4(walls.normal, b), x_f - slot_vec3(walls.x, b))


@wp.struct
class WallScatterContext:
    """What fluid particle i's share of the wall sums reads (:func:`wall_scatter_func`)."""

    x_i: wp.vec3  # [m]
    h_i: float  # [m]
    rho_i: float  # [kg/m^d]
    p_i: float  # [Pa]
    gravity: wp.vec3  # this sub-step's g [m/s^2]
    walls: Walls
    wall_sum: wp.array(dtype=wp.vec2)  # the sums scattered into


@functools.lru_cache(maxsize=None)
def wall_scatter_func(kernel_name: str, dim: int, moving: bool = False, sided: bool = False, lanes: bool = False):
    """Fluid particle i's share of the wall sums of Adami et al. (2012), eq. 27, for the wall
    particles in ``[lo, hi)``: ``wall_sum[b] += ((p_i + rho_i g.(x_b - x_i)) W_bi, W_bi)``, a
    range func ``(ctx: WallScatterContext, lo, hi)`` of ``kernels.traversal``.
    ``moving`` (build time): g - a_b in place of g, a_b the wall's acceleration (``walls.acc``);
    ``sided``: only wall particles that face x_i (:func:`wall_facing`); ``lanes``: every L-th wall
    particle from ``lo`` (``kernels.traversal.lane_step_func``)."""
    w = smoothing_kernel(kernel_name, dim).w
    support = float(smoothing_kernel(kernel_name, dim).support)
    step = lane_step_func(lanes)
    if moving or sided:

        @wp.func
        def wall_scatter_moving(ctx: WallScatterContext, lo: int, hi: int):
            wall_x = ctx.walls.x
            radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
            for b in range(lo, hi, step()):
                r_vec = wall_x[b] - ctx.x_i
                r_sq = wp.length_sq(r_vec)
                if r_sq < radius_sq:
                    facing = True
                    if wp.static(sided):
                        facing = wall_facing(ctx.walls, b, ctx.x_i)
                    w_bf = w(wp.sqrt(r_sq), ctx.h_i)
                    if w_bf > 0.0 and facing:
                        g_rel = ctx.gravity
                        if wp.static(moving):
                            g_rel = ctx.gravity - ctx.walls.acc[b]  # Adami et al. (2012) eq. 27 with the wall's a_w
                        wp.atomic_add(ctx.wall_sum, b, wp.vec2((ctx.p_i + ctx.rho_i * wp.dot(g_rel, r_vec)) * w_bf,
                                                               w_bf))

        return wall_scatter_moving

    @wp.func
    def wall_scatter_range(ctx: WallScatterContext, lo: int, hi: int):
        wall_x = ctx.walls.x
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        for b in range(lo, hi, step()):
            r_vec = wall_x[b] - ctx.x_i
            r_sq = wp.length_sq(r_vec)
            if r_sq < radius_sq:
                w_bf = w(wp.sqrt(r_sq), ctx.h_i)
                if w_bf > 0.0:
                    wp.atomic_add(ctx.wall_sum, b, wp.vec2((ctx.p_i + ctx.rho_i * wp.dot(ctx.gravity, r_vec)) * w_bf,
                                                           w_bf))

    return wall_scatter_range


@wp.struct
class AccelerationContext:
    """What the acceleration pass' range funcs read of particle i (sorted slot ``k``)."""

    x_i: wp.vec3  # [m]
    v_i: wp.vec3  # [m/s]
    h_i: float  # [m]
    rho_i: float  # [kg/m^d]
    pr_i: float  # p_i / rho_i^2
    k: int  # own sorted slot (no self pair)
    particles: SortedParticles
    vr: wp.array(dtype=wp.vec4)  # sorted (v, rho)
    pm: wp.array(dtype=wp.vec2)  # sorted (p/rho^2, m)
    walls: Walls
    wall_pr: wp.array(dtype=float)  # each wall particle's p_b/rho_b^2
    fluid: FluidConstants


@functools.lru_cache(maxsize=None)
def fluid_acceleration_cells_kernel(kernel_name: str, dim: int, viscosity: str, walls: bool, eos: str = "tait",
                                    clamp_negative: bool = True, adaptive: bool = False, far_marks: bool = False,
                                    no_slip: bool = False, pressure_scale: float = 1.0, fast_math: bool = False,
                                    colliders: bool = False, sided: bool = False, wall_motion: bool = True,
                                    free_slip: bool = True, lanes: bool = False, row_subcells: int = 1,
                                    cell_subset: str = "all", max_registers: int = 0, wall_part: str = "with",
                                    compact: bool = False):
    """:func:`fluid_acceleration_kernel` over cell-sorted data (``kernels/cells.py``);
    fixed h reads merged rows, ``adaptive``, ``far_marks`` and ``fast_math`` as in
    :func:`density_pressure_cells_kernel`. Reads per neighbour the sorted (v, rho) ``vr`` and
    (p/rho^2, m) ``pm`` the density pass left (two vector loads), and each wall particle's
    p_b/rho_b^2 (``wall_pr``:
    :func:`kernels.boundary.wall_pressure_sums_kernel` or
    :func:`kernels.boundary.wall_pressure_terms_kernel`); writes ``a[order[k]]`` [m/s^2] and
    max |a|^2 into ``a_max_sq[0]``. ``no_slip``: the viscous terms against wall particle b use
    ``u_i - walls.v[b]`` (the mirrored velocity of ``kernels.boundary.wall_velocity_kernel``)
    instead of ``u_i`` (walls at rest); ``walls.v`` is read only then. ``colliders`` (scenes with
    mesh colliders): the viscous terms see ``u_i - walls.v[b]`` (the wall's own velocity or its
    no-slip ghost) weighted by the wall's coupling ``walls.coupling[b]`` (0: free slip);
    ``sided``: a wall particle acts only on fluid on its side (thin walls,
    :func:`wall_facing`). With ``colliders``, ``wall_motion`` False (static walls at rest) skips
    reading ``walls.v`` (zero) and ``free_slip`` False (every wall no-slip) the coupling (one).
    ``lanes``: several lanes per particle (only with the next three at their defaults), launched
    ``wp.launch_tiled(kernel, dim=n, block_dim=L)``: each lane sums its share of the pair terms,
    the lanes' sums are added (``wp.tile_sum``) to g and lane 0 writes. The sums run in another
    order than one lane's (not bit-identical).
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``); also the fixed-h rows of a plain particle with ``far_marks``.
    ``cell_subset``, ``max_registers`` and ``wall_part`` as in
    :func:`kernels.density.density_pressure_cells_kernel` (``"fluid"`` leaves a near-wall particle's
    partial acceleration in ``a``, ``"walls"`` adds the wall rows to it and finishes it).
    ``compact``: the fluid ranges tested into hit masks before their pair terms, as in
    :func:`kernels.density.density_pressure_cells_kernel`.
    """
    if lanes and (cell_subset != "all" or max_registers or wall_part != "with"):
        raise ValueError("lanes: only with cell_subset 'all', max_registers 0 and wall_part 'with'")
    max_registers, with_fluid, with_walls, walls_later = split_launch_parts(walls, cell_subset, far_marks,
                                                                             max_registers, wall_part)
    in_subset = cell_subset_func(cell_subset, wall_part)
    fluid_pair, wall_pair, coupled_wall_pair = pair_acceleration_funcs(kernel_name, dim, viscosity, eos,
                                                                       clamp_negative, not adaptive,
                                                                       pressure_scale)[:3]
    support = float(smoothing_kernel(kernel_name, dim).support)
    visit_plan = visit_plan_func(dim, walls, adaptive, far_marks)
    step = lane_step_func(lanes)

    @wp.func
    def fluid_term(ctx: AccelerationContext, j: int, r_vec: wp.vec3, r_sq: float, h_j: float) -> wp.vec3:
        u = slot_vec4(ctx.vr, j)
        q = slot_vec2(ctx.pm, j)
        return fluid_pair(r_vec, ctx.v_i - wp.vec3(u[0], u[1], u[2]), ctx.h_i, h_j, ctx.rho_i, u[3], ctx.pr_i, q[0],
                          q[1], ctx.fluid)

    @wp.func
    def wall_range(ctx: AccelerationContext, lo: int, hi: int) -> wp.vec3:
        wall_x = ctx.walls.x
        psi = ctx.walls.psi
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        acc = wp.vec3(0.0)
        for b in range(lo, hi, step()):
            r_vec = ctx.x_i - slot_vec3(wall_x, b)
            if wp.length_sq(r_vec) < radius_sq:
                if wp.static(colliders):
                    facing = True
                    if wp.static(sided):
                        facing = faces_fluid(slot_vec4(ctx.walls.normal, b), r_vec)
                    if facing:
                        v_ib = ctx.v_i
                        if wp.static(wall_motion):
                            v_ib = ctx.v_i - slot_vec3(ctx.walls.v, b)
                        coupling = float(1.0)
                        if wp.static(free_slip):
                            coupling = slot_float(ctx.walls.coupling, b)
                        acc += coupled_wall_pair(r_vec, v_ib, ctx.h_i, ctx.rho_i, ctx.pr_i, slot_float(psi, b),
                                                 slot_float(ctx.wall_pr, b), coupling, ctx.fluid)
                else:
                    v_ib = ctx.v_i
                    if wp.static(no_slip):
                        v_ib = ctx.v_i - slot_vec3(ctx.walls.v, b)
                    acc += wall_pair(r_vec, v_ib, ctx.h_i, ctx.rho_i, ctx.pr_i, slot_float(psi, b),
                                     slot_float(ctx.wall_pr, b), ctx.fluid)
        return acc

    acceleration_sum = cell_pair_traversal_func(
        dim, adaptive, summed_rows_func(fluid_pairs_func(fluid_term, support, lanes=lanes, compact=compact,
                                                          uniform_h=not adaptive))
        if with_fluid else None,
        summed_rows_func(wall_range) if with_walls else None, lanes, row_subcells,
        far_marks=far_marks and cell_subset == "all", lane_arg=True)
    lane_sum = lane_sum_func(wp.vec3, lanes)
    slot_of = listed_slot_func(cell_subset == "marked")  # the marked launch: over the marked cells' list

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math},
               cuda_max_registers=max_registers or None)
    def fluid_acceleration_cells(
        particles: SortedParticles,
        vr: wp.array(dtype=wp.vec4),
        pm: wp.array(dtype=wp.vec2),
        cells: CellGrid,
        walls: Walls,
        wall_pr: wp.array(dtype=float),
        fluid: FluidConstants,
        a: wp.array(dtype=wp.vec3),
        a_max_sq: wp.array(dtype=float),
    ):
        gravity = fluid.gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        if wp.static(lanes):
            k, lane = wp.tid()  # a particle's block of lanes; they leave together
        else:
            k, lane = slot_of(cells, wp.tid()), 0
            if wp.static(cell_subset == "marked"):
                if k < 0:  # past the marked list
                    return
        x_i, h_i = sorted_position(particles, k)
        v_i, rho_i = sorted_motion(vr, k)
        pr_i = pm[k][0]
        t = visit_plan(x_i, h_i, cells, walls, fluid.support)
        if not in_subset(t):
            return
        radius_sq = fluid.support * fluid.support * h_i * h_i
        ctx = AccelerationContext(x_i=x_i, v_i=v_i, h_i=h_i, rho_i=rho_i, pr_i=pr_i, k=k, particles=particles, vr=vr,
                                  pm=pm, walls=walls, wall_pr=wall_pr, fluid=fluid)
        start = gravity
        if wp.static(wall_part == "walls"):  # the fluid launch's partial sum
            start = a[cells.order[k]]
        if wp.static(lanes):  # g added to the lanes' sum
            start = wp.vec3(0.0)
        acc = acceleration_sum(ctx, start, x_i, h_i, t, cells, walls, fluid.support, radius_sq, lane)
        if wp.static(lanes):
            acc = gravity + lane_sum(acc)
        if wp.static(walls_later):
            if t.near != 0:  # finished by the "walls" launch
                a[cells.order[k]] = acc
                return
        writes = lane == 0 if wp.static(lanes) else True  # lane 0 writes (one lane: no branch, at build time)
        if writes:
            a[cells.order[k]] = acc
            raise_running_max(a_max_sq, 0, wp.dot(acc, acc))

    return fluid_acceleration_cells


@wp.func
def continuity_density_rate(volume_j: float, v_ij: wp.vec3, grad_w: wp.vec3) -> float:
    # neighbour j's term of d rho_i/dt = rho_i sum_j (m_j/rho_j) (u_i - u_j).grad_i W_ij, seed eq. (2.18);
    # the caller multiplies the sum by rho_i
    return volume_j * wp.dot(v_ij, grad_w)


@wp.func
def density_diffusion_rate(volume_j: float, rho_i: float, rho_j: float, rho_h_ji: float, r_vec: wp.vec3,
                           grad_w: wp.vec3, h_ij: float) -> float:
    # delta-SPH density diffusion (Molteni & Colagrossi 2009), its hydrostatic part removed (Fourtakas et al.
    # 2019): 2 (rho_j - rho_i - rho^H_ji) (x_j - x_i).grad_i W_ij / (r^2 + 0.01 h^2) V_j; the caller scales
    # the sum by delta h c0
    return 2.0 * (rho_j - rho_i - rho_h_ji) * wp.dot(-r_vec, grad_w) / (wp.dot(r_vec, r_vec) + 0.01 * h_ij * h_ij) * volume_j


@wp.struct
class ContinuityContext:
    """What the continuity pass' range funcs read of particle i (sorted slot ``k``)."""

    x_i: wp.vec3  # [m]
    v_i: wp.vec3  # [m/s]
    h_i: float  # [m]
    rho_i: float  # [kg/m^d]
    pr_i: float  # p_i / rho_i^2
    k: int  # own sorted slot (no self pair)
    particles: SortedParticles
    vr: wp.array(dtype=wp.vec4)  # sorted (v, rho)
    wall_sum: wp.array(dtype=wp.vec2)  # the wall sums of the sub-step before (wall pressure)
    fluid: FluidConstants
    scatter: WallScatterContext  # the walls, g, and where the current wall sums go


@wp.struct
class ContinuitySums:
    """The continuity pass' sums over particle i's neighbours."""

    acc: wp.vec3  # acceleration [m/s^2], from g
    cont: float  # sum_j (m_j/rho_j) u_ij.grad W_ij (eq. 2.18, over rho_i) [1/s]
    diff: float  # the delta-SPH sum (:func:`density_diffusion_rate`)


@functools.lru_cache(maxsize=None)
def continuity_pass_cells_kernel(kernel_name: str, dim: int, viscosity: str, walls: bool, eos: str = "tait",
                                 clamp_negative: bool = True, diffusion: bool = True, adaptive: bool = False,
                                 far_marks: bool = False, no_slip: bool = False, pressure_scale: float = 1.0,
                                 fast_math: bool = False, row_subcells: int = 1):
    """The whole pair work of a step in one pass: accelerations and d rho/dt (eq. 2.18).

    Reads each particle's density from the state (integrated with the positions) instead of
    summing it, so a step needs no density pass: pressure follows from rho in the kernel
    (eq. 2.15/2.16), accelerations as :func:`fluid_acceleration_cells_kernel`, and
    ``drho[i] = rho_i sum_j (m_j/rho_j) u_ij.grad W_ij + delta h_i c0 D_i`` [kg/m^d/s]
    (``diffusion``: the delta-SPH term of :func:`density_diffusion_rate`; the wall particles, at
    rest, add ``rho_i (psi_b/rho0) u_i.grad W_ib`` and take no part in the diffusion).

    Walls: the wall pressure (Adami eq. 27) reads ``wall_sum``, filled the step before, and this
    pass scatters the current sums into ``wall_sum_next`` (zeroed before the launch; the solver
    copies it into ``wall_sum`` after): the wall pressure lags the fluid by one sub-step.
    ``vr``: sorted (v, rho) packed in a vec4, one 16-byte load per neighbour. Writes ``a``,
    ``drho``, ``p`` (the EOS of the state's rho) at ``order[k]``, ``a_max_sq`` and ``wall_sum_next``.
    ``no_slip``: as in :func:`fluid_acceleration_cells_kernel` (the viscous terms see ``walls.v``);
    ``fast_math`` as in :func:`kernels.density.density_pressure_cells_kernel`.
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``).
    """
    grad_w = smoothing_kernel(kernel_name, dim).grad_w
    pressure = pressure_func(eos, clamp_negative)
    pair_funcs = pair_acceleration_funcs(kernel_name, dim, viscosity, eos, clamp_negative, not adaptive, pressure_scale)
    wall_pair = pair_funcs[1]  # (walls of colliders are refused with continuity)
    fluid_pair_terms = pair_funcs[3]
    wall_pressure_term = wall_pressure_term_func(eos, clamp_negative)
    support = float(smoothing_kernel(kernel_name, dim).support)
    wall_scatter = wall_scatter_func(kernel_name, dim)
    visit_plan = visit_plan_func(dim, walls, adaptive, far_marks)

    @wp.func
    def fluid_range(ctx: ContinuityContext, lo: int, hi: int) -> wp.spatial_vector:
        # (acceleration, (continuity sum, diffusion sum, 0))
        gravity = ctx.scatter.gravity
        xh = ctx.particles.xh
        m_sorted = ctx.particles.mass
        rho0 = ctx.fluid.eos.rho0
        acc = wp.vec3(0.0)
        cont = float(0.0)
        diff = float(0.0)
        for j in range(lo, hi):
            if j != ctx.k:
                s = slot_vec4(xh, j)
                r_vec = ctx.x_i - wp.vec3(s[0], s[1], s[2])
                h_j = s[3]
                if pair_within_support_sq(wp.length_sq(r_vec), ctx.h_i, h_j, wp.static(support)):
                    u = slot_vec4(ctx.vr, j)
                    rho_j = u[3]
                    m_j = slot_float(m_sorted, j)
                    v_ij = ctx.v_i - wp.vec3(u[0], u[1], u[2])
                    p_j = pressure(rho_j, ctx.fluid.eos)
                    pr_j = p_j / (rho_j * rho_j)
                    terms = fluid_pair_terms(r_vec, v_ij, ctx.h_i, h_j, ctx.rho_i, rho_j, ctx.pr_i, pr_j, m_j,
                                             ctx.fluid)
                    acc += terms.pressure
                    acc += terms.viscous
                    volume_j = m_j / rho_j
                    cont += continuity_density_rate(volume_j, v_ij, terms.grad_w)
                    if wp.static(diffusion):
                        rho_h_ji = -rho0 * wp.dot(gravity, r_vec) * ctx.fluid.inv_cs2
                        diff += density_diffusion_rate(volume_j, ctx.rho_i, rho_j, rho_h_ji, r_vec, terms.grad_w,
                                                       mean_smoothing_length(ctx.h_i, h_j))
        return wp.spatial_vector(acc, wp.vec3(cont, diff, 0.0))

    @wp.func
    def wall_range(ctx: ContinuityContext, lo: int, hi: int) -> wp.vec4:
        # (acceleration, continuity sum)
        walls = ctx.scatter.walls
        wall_sum = ctx.wall_sum
        fluid = ctx.fluid
        wall_x = walls.x
        psi = walls.psi
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        acc = wp.vec3(0.0)
        cont = float(0.0)
        for b in range(lo, hi):
            r_vec = ctx.x_i - slot_vec3(wall_x, b)
            if wp.length_sq(r_vec) < radius_sq:
                v_ib = ctx.v_i
                if wp.static(no_slip):
                    v_ib = ctx.v_i - walls.v[b]
                psi_b = slot_float(psi, b)
                acc += wall_pair(r_vec, v_ib, ctx.h_i, ctx.rho_i, ctx.pr_i, psi_b,
                                 wall_pressure_term(slot_vec2(wall_sum, b), fluid.eos), fluid)
                cont += continuity_density_rate(psi_b / fluid.eos.rho0, ctx.v_i, grad_w(r_vec, ctx.h_i))
        return wp.vec4(acc[0], acc[1], acc[2], cont)

    @wp.func
    def fluid_rows(ctx: ContinuityContext, r: wp.vec4i, sums: ContinuitySums) -> ContinuitySums:
        f = fluid_range(ctx, r[0], r[1])
        f += fluid_range(ctx, r[2], r[3])
        sums.acc = sums.acc + wp.spatial_top(f)
        sums.cont = sums.cont + wp.spatial_bottom(f)[0]
        sums.diff = sums.diff + wp.spatial_bottom(f)[1]
        return sums

    @wp.func
    def wall_rows(ctx: ContinuityContext, r: wp.vec4i, sums: ContinuitySums) -> ContinuitySums:
        g = wall_range(ctx, r[0], r[1])
        g += wall_range(ctx, r[2], r[3])
        sums.acc = sums.acc + wp.vec3(g[0], g[1], g[2])
        sums.cont = sums.cont + g[3]
        wall_scatter(ctx.scatter, r[0], r[1])  # the current sums, for the next sub-step's wall pressure
        wall_scatter(ctx.scatter, r[2], r[3])
        return sums

    continuity_sums = cell_pair_traversal_func(dim, adaptive, fluid_rows, wall_rows if walls else None,
                                               subcells=row_subcells, far_marks=far_marks)

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math})
    def continuity_pass_cells(
        particles: SortedParticles,
        vr: wp.array(dtype=wp.vec4),
        cells: CellGrid,
        walls: Walls,
        wall_sum: wp.array(dtype=wp.vec2),
        fluid: FluidConstants,
        a: wp.array(dtype=wp.vec3),
        drho: wp.array(dtype=float),
        p: wp.array(dtype=float),
        a_max_sq: wp.array(dtype=float),
        wall_sum_next: wp.array(dtype=wp.vec2),
    ):
        gravity = fluid.gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        k = wp.tid()
        x_i, h_i = sorted_position(particles, k)
        v_i, rho_i = sorted_motion(vr, k)
        p_i = pressure(rho_i, fluid.eos)
        pr_i = p_i / (rho_i * rho_i)
        t = visit_plan(x_i, h_i, cells, walls, fluid.support)
        radius_sq = fluid.support * fluid.support * h_i * h_i
        into = WallScatterContext(x_i=x_i, h_i=h_i, rho_i=rho_i, p_i=p_i, gravity=gravity, walls=walls,
                                  wall_sum=wall_sum_next)
        ctx = ContinuityContext(x_i=x_i, v_i=v_i, h_i=h_i, rho_i=rho_i, pr_i=pr_i, k=k, particles=particles, vr=vr,
                                wall_sum=wall_sum, fluid=fluid, scatter=into)
        sums = ContinuitySums(acc=gravity, cont=float(0.0), diff=float(0.0))
        sums = continuity_sums(ctx, sums, x_i, h_i, t, cells, walls, fluid.support, radius_sq)
        acc = sums.acc
        cont = sums.cont
        diff = sums.diff
        i = cells.order[k]
        a[i] = acc
        rate = rho_i * cont
        if wp.static(diffusion):
            rate += fluid.delta * h_i * fluid.c0 * diff
        drho[i] = rate
        p[i] = p_i
        raise_running_max(a_max_sq, 0, wp.dot(acc, acc))

    return continuity_pass_cells
