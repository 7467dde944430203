# SPDX-License-Identifier: Apache-2.0
"""Wall and start-up terms: a wall-face repulsion for sparse fluid and the wall particles'
density from their extrapolated pressure (both after the pair passes), and the lattice sum
that calibrates the particle mass.

Why each exists (causes: ``docs/validation.md``):

- **Wall-face repulsion.** The Adami et al. (2012) wall pressure is extrapolated from the
  fluid around a wall particle. A lone particle, a coincident pair or a one-particle sheet has
  a deficient neighbourhood: its summation density is below rho0, its pressure is clamped to
  zero, and the wall sees only the hydrostatic term rho_f g.(x_b - x_f) of a single particle,
  far too little to hold it: it sinks through the wall layers onto the no-leak clamp. A
  short-range repulsion from the wall faces themselves, in the manner of the boundary forces
  of Monaghan & Kajtar (2009) but against the (axis-aligned) face plane, acts only within
  d0 = dx/4 of a face; resting fluid sits dx/2 from it (the first lattice layer), so a tank at
  rest never feels it. Its potential per unit mass is (c0^2 / 12)(1 - d/d0)^3: it stops a
  particle arriving at up to c0/sqrt(6), far above the weakly-compressible regime.
- **Wall density.** Adami et al. (2012) give a wall particle the density rho_b of its
  extrapolated pressure (EOS inverse) and the mass rho_b V_b; with the rest mass rho0 V_b the
  wall under a compressed column reads as uncompressed water and the fluid layers next to it
  are pulled into it (measured in benchmarks/NOTES.md, issue 16).
  The solver primes the wall mass once from the initial fluid's sums and then holds it: fed back
  every step (from the step before's sums) it closed a loop fluid density -> wall pressure ->
  wall mass -> fluid density that pumped energy into water at rest (a 5-deep ramped tank kept
  KE ~1e-2 J/m for 20 s; 5e-7 J/m with the mass held: benchmarks/NOTES.md, issue 29).
- **No-slip walls** (a scene option, ``FluidParams.wall_velocity = "no_slip"``). The wall
  particles are at rest, so the viscous terms see a velocity that falls from u_i to 0 over the
  wall layers, not at the face: the wall's friction depends on the layers' depth and on h.
  Adami et al. (2012) give each wall particle the fluid's velocity mirrored through the wall
  (:func:`wall_velocity_kernel`), so the interpolated velocity vanishes at the face itself.
- **Lattice sum.** A perfect lattice of spacing dx sums to S rho0, not rho0, with m = rho0 dx^d
  (S for each kernel and ratio: benchmarks/NOTES.md). Under a Tait EOS with c0 = 10 v_max, 0.5%
  of density is about rho0 g H of pressure, enough to set a resting tank ringing. The solver
  divides the mass by S.
"""

import functools
import math

import warp as wp

from .bundles import CellGrid, EquationOfState, FluidConstants, SortedParticles, Walls
from .cells import visit_plan_func
from .forces import wall_pressure_func, wall_pressure_term_func
from .integrate import raise_running_max
from .smoothing import smoothing_kernel
from .slot_loads import slot_vec2, slot_vec4
from .traversal import (cell_pair_traversal_func, context_and_result, lane_sum_func, slots_func,
                        summed_rows_func)

# forward only: nothing differentiates through the solver, and the adjoints' code is compile
# time spent for nothing (measured in benchmarks/NOTES.md, issue 14)
wp.set_module_options({"enable_backward": False})


@wp.func
def wall_face_repulsion(d: float, d0: float, c0: float) -> float:
    # (c0^2 / (4 d0)) (1 - d/d0)^2 for 0 <= d < d0: short-range wall force [m/s^2], after
    # Monaghan & Kajtar (2009), against the face plane; its work over d0 is c0^2/12
    if d >= d0:
        return 0.0
    t = 1.0 - wp.max(d, 0.0) / d0
    return 0.25 * c0 * c0 / d0 * t * t


@wp.kernel
def wall_face_acceleration(
    x: wp.array(dtype=wp.vec3),
    box_lo: wp.vec3,
    box_hi: wp.vec3,
    d0: float,
    c0: float,
    a: wp.array(dtype=wp.vec3),
    a_max_sq: wp.array(dtype=float),
):
    """Add the face repulsion of every wall face within ``d0`` [m] to ``a`` (open sides have
    +-inf bounds and never act); max |a|^2 feeds the force time-step limit."""
    i = wp.tid()
    x_i = x[i]
    push = wp.vec3(0.0)
    for k in range(3):
        push[k] = wall_face_repulsion(x_i[k] - box_lo[k], d0, c0) - wall_face_repulsion(box_hi[k] - x_i[k], d0, c0)
    if wp.dot(push, push) > 0.0:
        acc = a[i] + push
        a[i] = acc
        raise_running_max(a_max_sq, 0, wp.dot(acc, acc))


WALL_SUM_AFTER = ("keep", "zero", "roll")


@functools.lru_cache(maxsize=None)
def wall_mass_kernel(eos: str, clamp_negative: bool, after: str = "keep", write_mass: bool = True):
    """psi_b = rho_b V_b / S [kg] from the wall's Adami sums, rho_b the density of its
    extrapolated pressure (:func:`~skelsph_warp.kernels.forces.wall_pressure_func`; the rest mass
    where no fluid reaches it). ``rest_mass``: rho0 V_b / S [kg].

    ``after`` (build time) says what the kernel leaves in the sums, so the next sub-step needs no
    pass of its own to prepare them: ``"keep"`` reads ``wall_sum`` and leaves it; ``"zero"``
    (summation density) reads ``wall_sum`` and zeroes it, ready for the next density pass to add
    into; ``"roll"`` (continuity, whose pair pass reads the sums of the step before) reads
    ``pending`` (this sub-step's scatter), moves it into ``wall_sum`` for the next pass and zeroes
    it. ``pending`` is read only by ``"roll"`` (pass ``wall_sum`` otherwise).

    ``write_mass`` False (build time): the sums' bookkeeping only, ``psi`` left as it is (the
    solver's per-step pass: the mass is primed once, see ``Simulation._prime_walls``)."""
    if after not in WALL_SUM_AFTER:
        raise ValueError(f"after: expected one of {WALL_SUM_AFTER}, got {after!r}")
    wall_pressure = wall_pressure_func(eos, clamp_negative)
    zero = after == "zero"
    roll = after == "roll"

    @wp.kernel(module="unique", enable_backward=False)
    def wall_mass_from_pressure(
        wall_sum: wp.array(dtype=wp.vec2),
        law: EquationOfState,
        rest_mass: float,
        pending: wp.array(dtype=wp.vec2),
        psi: wp.array(dtype=float),
    ):
        b = wp.tid()
        s = wall_sum[b]
        if wp.static(roll):
            s = pending[b]
            wall_sum[b] = s
            pending[b] = wp.vec2(0.0)
        if wp.static(zero):
            wall_sum[b] = wp.vec2(0.0)
        if wp.static(write_mass):
            rho_b = law.rho0
            if s[1] > 0.0:  # fluid reaches it: Adami et al. (2012) eq. (27), then the EOS inverse
                rho_b = wall_pressure(s, law)[1]
            psi[b] = rest_mass * rho_b / law.rho0

    return wall_mass_from_pressure


@functools.lru_cache(maxsize=None)
def wall_pressure_terms_kernel(eos: str, clamp_negative: bool):
    """``wall_pr[b] = p_b / rho_b^2`` of every wall particle from its sums (Adami et al. 2012, eq. 27,
    and the EOS inverse: ``kernels.forces.wall_pressure_term_func``), once per wall particle, so the
    force pass does not evaluate the EOS inverse (a pow) for every fluid-wall pair. The scatter's
    step (``FluidParams.wall_sums``); the gather writes the same terms itself
    (:func:`wall_pressure_sums_kernel`)."""
    wall_pressure_term = wall_pressure_term_func(eos, clamp_negative)

    @wp.kernel(module="unique", enable_backward=False)
    def wall_pressure_terms(wall_sum: wp.array(dtype=wp.vec2), law: EquationOfState, wall_pr: wp.array(dtype=float)):
        b = wp.tid()
        wall_pr[b] = wall_pressure_term(wall_sum[b], law)

    return wall_pressure_terms


@functools.lru_cache(maxsize=None)
def lattice_sum_kernel(kernel_name: str, dim: int):
    """dx^d sum_j W(|x_j|, h) over lattice offsets x_j (atomic into ``out[0]``)."""
    w = smoothing_kernel(kernel_name, dim).w

    @wp.kernel(module="unique", enable_backward=False)
    def lattice_sum(offsets: wp.array(dtype=wp.vec3), h: float, cell_volume: float, out: wp.array(dtype=float)):
        wp.atomic_add(out, 0, cell_volume * w(wp.length(offsets[wp.tid()]), h))

    return lattice_sum


@functools.lru_cache(maxsize=None)
def lattice_gradient_moment_kernel(kernel_name: str, dim: int):
    """dx^d sum_j (x_j - x_i)_x dW_ij/dx_i over lattice offsets o = x_j - x_i (atomic into ``out[0]``):
    the first moment of grad W, 1 for the continuous kernel, a little off it on a lattice."""
    grad_w = smoothing_kernel(kernel_name, dim).grad_w

    @wp.kernel(module="unique", enable_backward=False)
    def lattice_gradient_moment(offsets: wp.array(dtype=wp.vec3), h: float, cell_volume: float,
                                out: wp.array(dtype=float)):
        o = offsets[wp.tid()]
        wp.atomic_add(out, 0, cell_volume * o[0] * grad_w(-o, h)[0])

    return lattice_gradient_moment


def lattice_offsets_extent(smoothing_ratio: float, support: float) -> int:
    """How many lattice cells each way the support kappa*h reaches (h = ratio*dx)."""
    return int(math.ceil(support * smoothing_ratio)) + 1


@wp.func
def moving_no_slip_wall_velocity(sums: wp.vec4, u_wall: wp.vec3) -> wp.vec3:
    # u_b = 2 u_wall - u~_b (Adami, Hu & Adams 2012, eqs. 22-23) for a moving wall; u_wall where no fluid reaches it
    if sums[3] > 0.0:
        return 2.0 * u_wall - wp.vec3(sums[0], sums[1], sums[2]) / sums[3]
    return u_wall


@wp.func
def facing_fluid(n_b: wp.vec4, r_vec: wp.vec3) -> bool:
    # thin walls: r_vec = x_b - x_f; the wall particle sees the fluid on its side, n_b . (x_f - x_b) > s_b
    return -wp.dot(wp.vec3(n_b[0], n_b[1], n_b[2]), r_vec) > n_b[3]


@wp.func
def no_slip_wall_velocity(sums: wp.vec4) -> wp.vec3:
    # u_b = 2 u_wall - u~_b, u~_b = sum_f u_f W_bf / sum_f W_bf (Adami, Hu & Adams 2012, eqs. 22-23), u_wall = 0
    if sums[3] > 0.0:
        return -wp.vec3(sums[0], sums[1], sums[2]) / sums[3]
    return wp.vec3(0.0)


@wp.struct
class WallVelocityGather:
    """What a wall particle's gather of the fluid velocity reads (:func:`wall_velocity_kernel`)."""

    x_b: wp.vec3  # [m]
    n_b: wp.vec4  # side rule of thin walls (normal, offset)
    particles: SortedParticles
    order: wp.array(dtype=wp.int32)  # sorted slot -> particle
    v: wp.array(dtype=wp.vec3)  # [m/s], the caller's order


@wp.struct
class WallPressureGather:
    """What a wall particle's gather of the Adami sums reads (:func:`wall_pressure_sums_kernel`)."""

    x_b: wp.vec3  # [m]
    n_b: wp.vec4  # side rule of thin walls (normal, offset)
    gravity: wp.vec3  # g (- a_w) [m/s^2]
    particles: SortedParticles
    vr: wp.array(dtype=wp.vec4)  # sorted (v, rho)
    pm: wp.array(dtype=wp.vec2)  # sorted (p/rho^2, m)


@functools.lru_cache(maxsize=None)
def gathered_fluid_func(kernel_name: str, dim: int, sided: bool, gather_term, lanes: bool = False,
                        compact: bool = False):
    """A wall particle's gather over one range of fluid slots, a range func ``(ctx, lo, hi) -> T``
    of ``kernels.traversal``: the sum of ``gather_term(ctx, j, r_vec, W(r, h_j)) -> T`` over the
    fluid slots j of ``[lo, hi)`` within kappa h_j of ``ctx.x_b`` with W > 0 (the pair rule of the
    Adami sums: the fluid particle's own support), ``r_vec = x_b - x_j`` [m]; ``sided``: only fluid
    on the wall particle's side (``ctx.n_b``, :func:`facing_fluid`); ``lanes``: every L-th slot from
    ``lo`` (``kernels.traversal.lane_step_func``); ``compact``: the candidates tested into hit masks
    first (``kernels.traversal.slots_func``; the same sum bit for bit)."""
    w = smoothing_kernel(kernel_name, dim).w
    support = float(smoothing_kernel(kernel_name, dim).support)
    context, accumulator = context_and_result(gather_term)

    @wp.func
    def kept(ctx: context, j: int, q: wp.vec4) -> bool:
        r_vec = ctx.x_b - wp.vec3(q[0], q[1], q[2])
        radius = wp.static(support) * q[3]
        facing = True
        if wp.static(sided):
            facing = facing_fluid(ctx.n_b, r_vec)
        return wp.length_sq(r_vec) < radius * radius and facing

    @wp.func
    def kept_term(ctx: context, j: int, q: wp.vec4) -> accumulator:
        r_vec = ctx.x_b - wp.vec3(q[0], q[1], q[2])
        w_bf = w(wp.sqrt(wp.length_sq(r_vec)), q[3])
        if w_bf > 0.0:
            return gather_term(ctx, j, r_vec, w_bf)
        return accumulator(0.0)  # (adds nothing: W vanishes at the support's edge)

    return slots_func(kept, kept_term, lanes, compact)


@functools.lru_cache(maxsize=None)
def wall_velocity_kernel(kernel_name: str, dim: int, fast_math: bool = False, moving: bool = False,
                         sided: bool = False):
    """The no-slip velocity of every (static) wall particle from the fluid around it.

    Each wall particle b gathers ``sum_f u_f W(r_bf, h_f)`` and ``sum_f W(r_bf, h_f)`` over the
    fluid's cell list (``kernels/cells.py``; ``reach`` cells each way, kappa*h_f the pair rule as
    in the Adami pressure sums) and stores ``u_b = -u~_b``: the fluid's velocity mirrored through
    the wall, so a viscous term between fluid particle i and b sees ``u_i - u_b ~ 2 u_i`` next to
    the face and the velocity interpolated across the face is zero there (no slip). A gather, not
    a scatter: the sums do not depend on the order threads run in. Launched over every wall slot,
    it serves only the wall particles of ``walls.active`` (fluid within reach this sub-step,
    ``kernels/wall_activity.py``); the others keep their last u_b, which no fluid particle reads
    (the reach argument there).

    Inputs ``(walls: Walls, particles: SortedParticles, cells: CellGrid, v)`` (``v`` [m/s] in the
    caller's order, read through ``cells.order``), output ``wall_v`` [m/s]: the array ``walls.v``
    names, which the no-slip pair passes read. ``fast_math`` as in
    :func:`kernels.density.density_pressure_cells_kernel`. ``moving`` (colliders): u_b = 2 u_w - u~_b,
    u_w the wall's own velocity ``walls.u``; ``sided``: only fluid on the wall particle's side counts.
    """
    support = float(smoothing_kernel(kernel_name, dim).support)
    # the (2 reach + 1)^d block around the wall particle's cell as rows, each trimmed to the cells
    # within kappa * (largest h in the cell) of x_b: no wall ranges, no far marks
    visit_plan = visit_plan_func(dim, False, False, False)

    @wp.func
    def velocity_term(ctx: WallVelocityGather, j: int, r_vec: wp.vec3, w_bf: float) -> wp.vec4:
        u = ctx.v[ctx.order[j]]
        return wp.vec4(u[0] * w_bf, u[1] * w_bf, u[2] * w_bf, w_bf)

    fluid_range = gathered_fluid_func(kernel_name, dim, sided, velocity_term)
    velocity_sums = cell_pair_traversal_func(dim, True, summed_rows_func(fluid_range))

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math})
    def wall_no_slip_velocity(
        walls: Walls,
        particles: SortedParticles,
        cells: CellGrid,
        v: wp.array(dtype=wp.vec3),
        wall_v: wp.array(dtype=wp.vec3),
    ):
        tid = wp.tid()  # over every wall slot; the wall particles with fluid within reach only
        if tid >= walls.active_count[0]:
            return
        b = walls.active[tid]
        x_b = walls.x[b]
        n_b = wp.vec4(0.0)
        if wp.static(sided):
            n_b = walls.normal[b]
        t = visit_plan(x_b, 0.0, cells, walls, 0.0)
        ctx = WallVelocityGather(x_b=x_b, n_b=n_b, particles=particles, order=cells.order, v=v)
        s = velocity_sums(ctx, wp.vec4(0.0), x_b, 0.0, t, cells, walls, wp.static(support), 0.0)
        if wp.static(moving):
            wall_v[b] = moving_no_slip_wall_velocity(s, walls.u[b])
        else:
            wall_v[b] = no_slip_wall_velocity(s)

    return wall_no_slip_velocity


@functools.lru_cache(maxsize=None)
def wall_pressure_sums_kernel(kernel_name: str, dim: int, adaptive: bool = True, eos: str = "tait",
                              clamp_negative: bool = True, fast_math: bool = False, moving: bool = False,
                              sided: bool = False, lanes: bool = False, row_subcells: int = 1,
                              far_marks: bool = False, compact: bool = False):
    """The Adami et al. (2012) eq. 27 sums of every (static) wall particle from the fluid around it.

    Wall particle b gathers ``wall_sum[b] = (sum_f (p_f + rho_f g.(x_b - x_f)) W(r_bf, h_f),
    sum_f W(r_bf, h_f))`` over the fluid's cell list, the traversal of
    :func:`wall_velocity_kernel`. The CUDA alternative to the density pass' fluid-side scatter
    (atomics on ``wall_sum``, which serialise there where a warp of neighbouring fluid particles
    adds to the same wall particle); on a CPU the scatter is the cheaper, since it never visits
    the wall particles no fluid reaches (``FluidParams.wall_sums``; measured in
    ``benchmarks/NOTES.md`` v9, ``pair_pass_anatomy.py``). A gather, so the sums do not depend
    on thread order. Launched over every wall slot, it serves only the wall particles of
    ``walls.active`` (fluid within reach this sub-step, ``kernels/wall_activity.py``); the others
    keep their last sums and terms, which no fluid particle reads (the reach argument there), and
    (0, 0) from the priming pass of construction, hence the rest mass.

    ``adaptive`` False (every length h0): the 3^(d-1) merged rows of the fixed-h passes within
    the cell width kappa h0, cheaper for the many wall particles no fluid reaches; True: the
    adapted rows within kappa * (largest h of each cell).

    Inputs ``(walls, particles, cells, vr, pm, fluid)``: the sorted (v, rho) and (p/rho^2, m) of
    the density pass just run (p_f = (p/rho^2)_f rho_f^2); outputs
    ``wall_sum`` and ``wall_pr``, each wall particle's p_b/rho_b^2 under the scene's EOS (``eos``,
    ``clamp_negative``; :func:`wall_pressure_terms_kernel`), which the force pass reads.
    ``fast_math`` as in :func:`kernels.density.density_pressure_cells_kernel`. ``moving`` (colliders):
    p_w = [sum_f p_f W_wf + (g - a_w) . sum_f rho_f (x_w - x_f) W_wf] / sum_f W_wf with the wall's
    acceleration ``walls.acc``; ``sided``: only fluid on the wall particle's side counts.
    ``lanes``: several lanes per wall particle, launched ``wp.launch_tiled(kernel, dim=n_walls,
    block_dim=L)``: each lane gathers its share of the fluid candidates (``kernels.traversal``),
    the lanes' sums are added (``wp.tile_sum``) and lane 0 writes. The sums run in another order
    than one lane's (not bit-identical).
    ``row_subcells`` (fixed h): 2 trims the rows by half-cells (:func:`kernels.cells.row_visit_func`;
    ``FluidParams.row_subcells``); with ``far_marks`` also the rows of a plain wall particle.
    ``far_marks`` (with ``adaptive``; ``kernels.cells.mark_far_cells``): a wall particle in a cell
    the marks leave plain (every fluid length within a cell is h0, and no longer one reaches it)
    reads the fixed-h rows within kappa h0, the others the adapted rows: where few lengths adapt,
    most wall particles skip the wide block's per-cell tests (the same sums: the cells it drops
    hold no fluid in reach). A wall particle's cell may hold no fluid, so the marks must cover every
    cell (``mark_far_cells`` with ``every_cell``, as the solver launches it where the walls gather). ``compact``: the candidates tested into hit masks first
    (``kernels.traversal.kept_slots_func``; the same sums bit for bit).
    """
    support = float(smoothing_kernel(kernel_name, dim).support)
    visit_plan = visit_plan_func(dim, False, False, far_marks and adaptive)
    wall_pressure_term = wall_pressure_term_func(eos, clamp_negative)

    @wp.func
    def pressure_term(ctx: WallPressureGather, j: int, r_vec: wp.vec3, w_bf: float) -> wp.vec2:
        rho_j = slot_vec4(ctx.vr, j)[3]
        return wp.vec2((slot_vec2(ctx.pm, j)[0] * rho_j * rho_j + rho_j * wp.dot(ctx.gravity, r_vec)) * w_bf, w_bf)

    fluid_range = gathered_fluid_func(kernel_name, dim, sided, pressure_term, lanes, compact)
    pressure_sums = cell_pair_traversal_func(dim, adaptive, summed_rows_func(fluid_range), None, lanes, row_subcells,
                                             far_marks=far_marks and adaptive, lane_arg=True)
    lane_sum = lane_sum_func(wp.vec2, lanes)

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math})
    def wall_pressure_sums(
        walls: Walls,
        particles: SortedParticles,
        cells: CellGrid,
        vr: wp.array(dtype=wp.vec4),
        pm: wp.array(dtype=wp.vec2),
        fluid: FluidConstants,
        wall_sum: wp.array(dtype=wp.vec2),
        wall_pr: wp.array(dtype=float),
    ):
        # over every wall slot; the wall particles with fluid within reach only (a block's lanes leave together)
        if wp.static(lanes):
            tid, lane = wp.tid()
        else:
            tid, lane = wp.tid(), 0
        if tid >= walls.active_count[0]:
            return
        b = walls.active[tid]
        x_b = walls.x[b]
        gravity = fluid.gravity_now[0]
        if wp.static(moving):
            gravity = gravity - walls.acc[b]  # Adami et al. (2012) eq. 27: the wall's own acceleration
        n_b = wp.vec4(0.0)
        if wp.static(sided):
            n_b = walls.normal[b]
        t = visit_plan(x_b, 0.0, cells, walls, 0.0)
        ctx = WallPressureGather(x_b=x_b, n_b=n_b, gravity=gravity, particles=particles, vr=vr, pm=pm)
        # fixed h: the merged rows within the cell width kappa h0; adapted: the bound is kappa * the largest length
        s = lane_sum(pressure_sums(ctx, wp.vec2(0.0), x_b, 0.0, t, cells, walls, wp.static(support),
                                   cells.width * cells.width, lane))
        writes = lane == 0 if wp.static(lanes) else True  # lane 0 writes (one lane: no branch, at build time)
        if writes:
            wall_sum[b] = s
            wall_pr[b] = wall_pressure_term(s, fluid.eos)

    return wall_pressure_sums
