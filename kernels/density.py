# SPDX-License-Identifier: Apache-2.0
"""Density by summation, seed eq. (2.4), with the symmetrised kernel of eq. (2.23).

Wall particles add ``psi_b W(r_ib, h_i)`` (Akinci et al. 2012) so that fluid next to a wall
sees a full neighbourhood; ``psi_b`` is the rest mass a wall particle stands for.

The solver's step uses :func:`density_pressure_cells_kernel`, which fuses the summation and
the equation of state (:func:`density_pressure_kernel` with the HashGrid search). The wall
pressure extrapolation (Adami et al. 2012, eq. 27) needs per wall particle sums over the fluid:
on a CPU the density pass scatters the fluid's share into the wall particles it touches (walls
far from any fluid cost nothing; a 3D tank has about as many wall as fluid particles); on CUDA
the wall particles gather them after the pass (:func:`kernels.boundary.wall_pressure_sums_kernel`),
since atomics from a warp of neighbouring fluid particles on one wall particle serialise
(``FluidParams.wall_sums``; measured in ``benchmarks/NOTES.md`` v9). Kernels read the
``@wp.struct`` bundles of ``kernels/bundles.py``; the arrays they write come last.
"""

import functools

import warp as wp

from .bundles import CellGrid, FluidConstants, GridParticles, SortedParticles, Walls
from .cells import cell_subset_func, listed_slot_func, split_launch_parts, visit_plan_func
from .forces import WallScatterContext, faces_fluid, pressure_func, wall_scatter_func
from .smoothing import pair_kernel_funcs, smoothing_kernel
from .slot_loads import slot_float, slot_vec3, slot_vec4
from .traversal import (cell_pair_traversal_func, fluid_pairs_func, lane_step_func, lane_sum_func, sorted_position,
                        summed_rows_func, visited_rows_func)


@wp.func
def density_contribution(m_j: float, w_ij: float) -> float:
    # m_j W_ij: particle j's share of rho_i = sum_j m_j W_ij, seed eq. (2.4) [kg/m^d]
    return m_j * w_ij


def _summation_density_func(kernel_name: str, dim: int, walls: bool):
    sk = smoothing_kernel(kernel_name, dim)
    w, w_ij = sk.w, sk.w_ij
    has_walls = walls

    @wp.func
    def density_at(particles: GridParticles, walls: Walls, i: int) -> float:
        x = particles.x
        h = particles.h
        mass = particles.mass
        x_i = x[i]
        h_i = h[i]
        rho_i = float(0.0)
        for j in wp.hash_grid_query(particles.grid, x_i, particles.radius):
            # pairs beyond kappa*max(h_i, h_j) contribute W_ij = 0: no branch needed
            rho_i += density_contribution(mass[j], w_ij(wp.length(x_i - x[j]), h_i, h[j]))
        if wp.static(has_walls):
            for b in wp.hash_grid_query(walls.grid, x_i, particles.radius):
                rho_i += density_contribution(walls.psi[b], w(wp.length(x_i - walls.x[b]), h_i))
        return rho_i

    return density_at


@functools.lru_cache(maxsize=None)
def summation_density_kernel(kernel_name: str, dim: int, walls: bool = False, masked: bool = False):
    """``rho_i = sum_j m_j W_ij (+ sum_b psi_b W(r_ib, h_i))`` [kg/m^d], self term included.

    Inputs ``(particles: GridParticles, walls: Walls)``, output ``rho``; ``walls`` False: the
    ``Walls`` bundle is not read (pass an empty one). ``masked``: the kernel takes a ``need``
    (N,) int32 array before ``rho`` and writes only where it is non-zero (a few particles'
    densities without a pass over all of them).
    """
    density_at = _summation_density_func(kernel_name, dim, walls)

    if masked:

        @wp.kernel(module="unique", enable_backward=False)
        def summation_density_where(particles: GridParticles, walls: Walls, need: wp.array(dtype=wp.int32),
                                    rho: wp.array(dtype=float)):
            i = wp.tid()
            if need[i] != 0:
                rho[i] = density_at(particles, walls, i)

        return summation_density_where

    @wp.kernel(module="unique", enable_backward=False)
    def summation_density(particles: GridParticles, walls: Walls, rho: wp.array(dtype=float)):
        i = wp.hash_grid_point_id(particles.grid, wp.tid())
        rho[i] = density_at(particles, walls, i)

    return summation_density


@functools.lru_cache(maxsize=None)
def density_pressure_kernel(kernel_name: str, dim: int, walls: bool, eos: str, clamp_negative: bool):
    """Density (eq. 2.4), pressure (eq. 2.15/2.16) and the wall-pressure sums of Adami eq. 27
    (HashGrid neighbour search).

    Writes ``rho`` [kg/m^d], ``p`` [Pa]; each fluid particle f adds
    ``(p_f + rho_f g.(x_b - x_f)) W_bf`` and ``W_bf`` to the wall particles b it reaches
    (``wall_sum`` x and y, zeroed before the launch).
    """
    density_at = _summation_density_func(kernel_name, dim, walls)
    w = smoothing_kernel(kernel_name, dim).w
    pressure = pressure_func(eos, clamp_negative)
    has_walls = walls

    @wp.kernel(module="unique", enable_backward=False)
    def density_pressure(
        particles: GridParticles,
        walls: Walls,
        fluid: FluidConstants,
        rho: wp.array(dtype=float),
        p: wp.array(dtype=float),
        wall_sum: wp.array(dtype=wp.vec2),
    ):
        gravity = fluid.gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
        i = wp.hash_grid_point_id(particles.grid, wp.tid())
        rho_i = density_at(particles, walls, i)
        p_i = pressure(rho_i, fluid.eos)
        rho[i] = rho_i
        p[i] = p_i
        if wp.static(has_walls):
            x_i = particles.x[i]
            h_i = particles.h[i]
            for b in wp.hash_grid_query(walls.grid, x_i, particles.radius):
                r_vec = walls.x[b] - x_i
                w_bf = w(wp.length(r_vec), h_i)
                if w_bf > 0.0:
                    wp.atomic_add(wall_sum, b, wp.vec2((p_i + rho_i * wp.dot(gravity, r_vec)) * w_bf, w_bf))

    return density_pressure


@functools.lru_cache(maxsize=None)
def kernel_gradient_sum_kernel(kernel_name: str, dim: int):
    """``sum_j m_j grad W_ij`` per particle [kg/m^(d+1)]: zero in a full, uniform neighbourhood."""
    grad_w_ij = smoothing_kernel(kernel_name, dim).grad_w_ij

    @wp.kernel(module="unique", enable_backward=False)
    def kernel_gradient_sum(particles: GridParticles, out: wp.array(dtype=wp.vec3)):
        x = particles.x
        h = particles.h
        i = wp.hash_grid_point_id(particles.grid, wp.tid())
        x_i = x[i]
        s = wp.vec3(0.0)
        for j in wp.hash_grid_query(particles.grid, x_i, particles.radius):
            s += particles.mass[j] * grad_w_ij(x_i - x[j], h[i], h[j])
        out[i] = s

    return kernel_gradient_sum


@wp.struct
class DensityContext:
    """What the density range funcs read of particle i (:func:`density_range_funcs`)."""

    x_i: wp.vec3  # [m]
    h_i: float  # [m]
    particles: SortedParticles
    walls: Walls
    vr: wp.array(dtype=wp.vec4)  # sorted (v, rho): Shepard's denominator reads rho_j
    rho0: float  # [kg/m^d]: a wall particle's density in Shepard's denominator


@functools.lru_cache(maxsize=None)
def density_range_funcs(kernel_name: str, dim: int, uniform_h: bool, sided: bool = False, lanes: bool = False,
                        compact: bool = False):
    """Eq. (2.4) over one range of sorted slots, range funcs ``(ctx: DensityContext, lo, hi)`` of
    ``kernels.traversal``: ``(sum_j m_j W_ij, sum_j (m_j/rho_j) W_ij)`` of fluid slots
    ``[lo, hi)`` and ``(sum_b psi_b W_ib, sum_b (psi_b/rho0) W_ib)`` of wall particles
    ``[lo, hi)`` (the second entries: Shepard's denominator; ``ctx.vr`` holds each slot's (v, rho)).
    ``sided`` (thin walls): only wall particles that face x_i count (``kernels.forces.faces_fluid``).
    ``lanes``: every L-th slot from ``lo`` (``kernels.traversal.lane_step_func``); ``compact``: the
    fluid ranges tested into hit masks first (``kernels.traversal.fluid_pairs_func``)."""
    step = lane_step_func(lanes)
    w = smoothing_kernel(kernel_name, dim).w
    w_ij = pair_kernel_funcs(kernel_name, dim, uniform_h)[0]
    support = float(smoothing_kernel(kernel_name, dim).support)

    @wp.func
    def fluid_density_term(ctx: DensityContext, j: int, r_vec: wp.vec3, r_sq: float, h_j: float) -> float:
        return density_contribution(slot_float(ctx.particles.mass, j), w_ij(wp.sqrt(r_sq), ctx.h_i, h_j))

    @wp.func
    def wall_density_range(ctx: DensityContext, lo: int, hi: int) -> float:
        wall_x = ctx.walls.x
        psi = ctx.walls.psi
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        rho = float(0.0)
        for b in range(lo, hi, step()):
            r_vec = ctx.x_i - slot_vec3(wall_x, b)
            r_sq = wp.length_sq(r_vec)
            if r_sq < radius_sq:
                if wp.static(sided):
                    if faces_fluid(slot_vec4(ctx.walls.normal, b), r_vec):
                        rho += density_contribution(slot_float(psi, b), w(wp.sqrt(r_sq), ctx.h_i))
                else:
                    rho += density_contribution(slot_float(psi, b), w(wp.sqrt(r_sq), ctx.h_i))
        return rho

    @wp.func
    def fluid_shepard_term(ctx: DensityContext, j: int, r_vec: wp.vec3, r_sq: float, h_j: float) -> wp.vec2:
        mw = density_contribution(slot_float(ctx.particles.mass, j), w_ij(wp.sqrt(r_sq), ctx.h_i, h_j))
        return wp.vec2(mw, mw / slot_vec4(ctx.vr, j)[3])

    @wp.func
    def wall_shepard_range(ctx: DensityContext, lo: int, hi: int) -> wp.vec2:
        wall_x = ctx.walls.x
        psi = ctx.walls.psi
        rho0 = ctx.rho0
        radius_sq = wp.static(support * support) * ctx.h_i * ctx.h_i
        out = wp.vec2(0.0)
        for b in range(lo, hi, step()):
            r_sq = wp.length_sq(ctx.x_i - slot_vec3(wall_x, b))
            if r_sq < radius_sq:
                mw = density_contribution(slot_float(psi, b), w(wp.sqrt(r_sq), ctx.h_i))
                out += wp.vec2(mw, mw / rho0)
        return out

    fluid_density_range = fluid_pairs_func(fluid_density_term, support, self_pair=True, lanes=lanes, compact=compact,
                                           uniform_h=uniform_h)
    fluid_shepard_range = fluid_pairs_func(fluid_shepard_term, support, self_pair=True, lanes=lanes, compact=compact,
                                           uniform_h=uniform_h)
    return fluid_density_range, wall_density_range, fluid_shepard_range, wall_shepard_range


@functools.lru_cache(maxsize=None)
def density_pressure_cells_kernel(kernel_name: str, dim: int, walls: bool, eos: str, clamp_negative: bool,
                                  adaptive: bool = False, far_marks: bool = False, wall_scatter: bool = False,
                                  fast_math: bool = False, moving: bool = False, sided: bool = False,
                                  lanes: bool = False, row_subcells: int = 1, cell_subset: str = "all",
                                  density_given: bool = False, max_registers: int = 0, wall_part: str = "with",
                                  compact: bool = False):
    """:func:`density_pressure_kernel` over cell-sorted data (see ``kernels/cells.py``).

    Thread k handles sorted particle k; results go to the sorted arrays (for the force pass)
    and, through ``cells.order``, to the caller's arrays: writes the density rho [kg/m^d] into
    the w of the sorted (v, rho) ``vr`` (its v from the gather), ``pm`` = (p/rho^2, m) per sorted
    slot (the pressure term [Pa m^(2d)/kg^2] and mass the force pass reads per neighbour, with
    ``vr``: two vector loads), and ``rho`` [kg/m^d], ``p`` [Pa] in the caller's order. ``wall_scatter``: also add the fluid's share of the walls'
    Adami sums into ``wall_sum`` (zeroed before the launch) by atomics, the CPU's choice;
    otherwise ``wall_sum`` is not touched and the walls gather their sums after this pass
    (:func:`kernels.boundary.wall_pressure_sums_kernel`, the CUDA choice: atomics on one wall
    particle from a warp of fluid neighbours serialise). The traversal is
    :func:`kernels.traversal.cell_pair_traversal_func`: fixed h reads the 3^d cells as 3^(d-1)
    merged rows; ``adaptive``: h varies, visit ``cells.reach`` cells each way as rows, trimmed to
    the cells in reach.
    ``far_marks`` (with ``adaptive``): only particles that ``cells.far`` or their own length send
    wide visit ``cells.reach`` cells. ``fast_math``: CUDA's approximate division, square root and
    pow (``FluidParams.fast_math``; the CPU build ignores it). ``moving`` (colliders that move):
    the scatter uses g - a_w (``walls.acc``); ``sided`` (thin walls): a wall particle and a fluid
    particle interact only where the fluid is on the wall's side, n_b . (x_i - x_b) > 0.
    ``lanes``: several lanes per particle (only with the next four at their defaults), launched
    ``wp.launch_tiled(kernel, dim=n, block_dim=L)``, ``k, lane = wp.tid()``: each lane sums its
    share of the candidates (``kernels.traversal``), the lanes' sums are added (``wp.tile_sum``)
    before the EOS, lane 0 writes and each lane scatters its share into the walls. The sums run in
    another order than one lane's (not bit-identical).
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``); also the fixed-h rows of a plain particle with ``far_marks``.
    ``cell_subset`` (with ``far_marks``; ``kernels.cells.cell_subset_func``): ``"plain"`` or
    ``"marked"``, this launch's share of the particles (``"plain"`` built with ``adaptive`` False:
    the fixed-h kernel), else ``"all"``. ``density_given`` (with ``"plain"``): rho_i is not summed
    but read from the w of ``vr`` (the gather put there the density at h0 a smoothing update left,
    ``contracts`` ``gives_h0_density``: every length these particles meet is h0, so it is theirs).
    ``max_registers`` (CUDA, 0: the compiler's choice): ``__maxnreg__`` of the kernel, e.g. 85 lets
    three blocks of 256 threads share an SM's 64k registers (the adapted kernels use ~110-120).
    ``wall_part`` (with ``walls``): ``"with"`` sums fluid and wall rows in one traversal; ``"fluid"``
    sums the fluid rows only and, for a particle near a wall, leaves the partial sum in the w of
    ``vr`` for a second launch with ``"walls"``, which adds the wall rows and finishes those particles
    (the adapted kernel's wall rows cost it ~40 registers; apart, rho = fluid sum + wall sum, another
    float32 order than the rows interleaved).
    ``compact``: each fluid range tested into hit masks before its pair terms
    (:func:`kernels.traversal.fluid_pairs_func`; the same sums bit for bit, ``Simulation.compact_pairs``).
    """
    if lanes and (cell_subset != "all" or density_given or max_registers or wall_part != "with"):
        raise ValueError("lanes: only with cell_subset 'all', density_given False, max_registers 0 and "
                         "wall_part 'with'")
    if density_given and cell_subset != "plain":
        raise ValueError("density_given: only for cell_subset 'plain'")
    max_registers, with_fluid, with_walls, walls_later = split_launch_parts(walls, cell_subset, far_marks,
                                                                             max_registers, wall_part)
    fluid_density_range, wall_density_range = density_range_funcs(kernel_name, dim, not adaptive, sided, lanes,
                                                                       compact)[:2]
    pressure = pressure_func(eos, clamp_negative)
    in_subset = cell_subset_func(cell_subset, wall_part)
    visit_plan = visit_plan_func(dim, walls, adaptive, far_marks)
    plain_branch = far_marks and cell_subset == "all"  # (a "marked" launch meets no plain particle)
    density_sum = cell_pair_traversal_func(dim, adaptive, summed_rows_func(fluid_density_range) if with_fluid else None,
                                           summed_rows_func(wall_density_range) if with_walls else None, lanes,
                                           row_subcells, plain_branch, lane_arg=True)
    scatter = walls and wall_scatter and wall_part != "fluid"
    scatter_rows = visited_rows_func(wall_scatter_func(kernel_name, dim, moving, sided, lanes))
    scatter_into_walls = (cell_pair_traversal_func(dim, adaptive, None, scatter_rows, lanes, row_subcells,
                                                   plain_branch, lane_arg=True) if scatter else None)
    lane_sum = lane_sum_func(float, lanes)
    slot_of = listed_slot_func(cell_subset == "marked")  # the marked launch: over the marked cells' list

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math},
               cuda_max_registers=max_registers or None)
    def density_pressure_cells(
        particles: SortedParticles,
        cells: CellGrid,
        walls: Walls,
        fluid: FluidConstants,
        vr: wp.array(dtype=wp.vec4),
        pm: wp.array(dtype=wp.vec2),
        rho: wp.array(dtype=float),
        p: wp.array(dtype=float),
        wall_sum: wp.array(dtype=wp.vec2),
    ):
        if wp.static(lanes):
            k, lane = wp.tid()  # a particle's block of lanes; they leave together
        else:
            k, lane = slot_of(cells, wp.tid()), 0
            if wp.static(cell_subset == "marked"):
                if k < 0:  # past the marked list
                    return
        x_i, h_i = sorted_position(particles, k)
        t = visit_plan(x_i, h_i, cells, walls, fluid.support)
        if not in_subset(t):
            return
        radius_sq = fluid.support * fluid.support * h_i * h_i
        ctx = DensityContext(x_i=x_i, h_i=h_i, particles=particles, walls=walls, vr=vr, rho0=fluid.eos.rho0)
        if wp.static(density_given):
            rho_i = vr[k][3]
        elif wp.static(wall_part == "walls"):  # the fluid launch's partial sum, then the wall rows
            rho_i = density_sum(ctx, vr[k][3], x_i, h_i, t, cells, walls, fluid.support, radius_sq, lane)
        else:
            rho_i = lane_sum(density_sum(ctx, float(0.0), x_i, h_i, t, cells, walls, fluid.support, radius_sq,
                                         lane))
        if wp.static(walls_later):
            if t.near != 0:  # finished by the "walls" launch
                vr[k][3] = rho_i
                return
        p_i = pressure(rho_i, fluid.eos)
        writes = lane == 0 if wp.static(lanes) else True  # lane 0 writes (one lane: no branch, at build time)
        if writes:
            vr[k][3] = rho_i  # (its v from the gather)
            pm[k] = wp.vec2(p_i / (rho_i * rho_i), particles.mass[k])
            i = cells.order[k]
            rho[i] = rho_i
            p[i] = p_i
        if wp.static(scatter):
            if t.near == 0:
                return
            gravity = fluid.gravity_now[0]  # this sub-step's g [m/s^2] (a gravity ramp sets it on the device)
            into = WallScatterContext(x_i=x_i, h_i=h_i, rho_i=rho_i, p_i=p_i, gravity=gravity, walls=walls,
                                      wall_sum=wall_sum)
            scatter_into_walls(into, int(0), x_i, h_i, t, cells, walls, fluid.support, radius_sq, lane)

    return density_pressure_cells


@functools.lru_cache(maxsize=None)
def shepard_density_cells_kernel(kernel_name: str, dim: int, walls: bool, adaptive: bool = False,
                                 far_marks: bool = False, fast_math: bool = False, row_subcells: int = 1):
    """Re-initialise integrated densities with the Shepard filter (Colagrossi & Landrini 2003):
    ``rho_i = (sum_j m_j W_ij + sum_b psi_b W_ib) / (sum_j (m_j/rho_j) W_ij + sum_b (psi_b/rho0) W_ib)``.

    Unlike the plain sum of eq. (2.4) it keeps rho near rho0 where the kernel is cut by the free
    surface (numerator and denominator lose the same neighbours), so a continuity run can reset
    its accumulated drift without the surface deficit. Reads the sorted (v, rho) of ``vr`` and
    writes ``rho[order[k]]`` [kg/m^d]. ``fast_math`` as in :func:`density_pressure_cells_kernel`.
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``).
    """
    fluid_shepard_range, wall_shepard_range = density_range_funcs(kernel_name, dim, not adaptive)[2:]
    visit_plan = visit_plan_func(dim, walls, adaptive, far_marks)
    shepard_sums = cell_pair_traversal_func(dim, adaptive, summed_rows_func(fluid_shepard_range),
                                            summed_rows_func(wall_shepard_range) if walls else None,
                                            subcells=row_subcells, far_marks=far_marks)

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math})
    def shepard_density_cells(
        particles: SortedParticles,
        vr: wp.array(dtype=wp.vec4),
        cells: CellGrid,
        walls: Walls,
        fluid: FluidConstants,
        rho: wp.array(dtype=float),
    ):
        k = wp.tid()
        x_i, h_i = sorted_position(particles, k)
        t = visit_plan(x_i, h_i, cells, walls, fluid.support)
        radius_sq = fluid.support * fluid.support * h_i * h_i
        ctx = DensityContext(x_i=x_i, h_i=h_i, particles=particles, walls=walls, vr=vr, rho0=fluid.eos.rho0)
        sums = shepard_sums(ctx, wp.vec2(0.0), x_i, h_i, t, cells, walls, fluid.support, radius_sq)
        rho[cells.order[k]] = sums[0] / sums[1]  # the self term keeps the denominator positive

    return shepard_density_cells
