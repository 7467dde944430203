# SPDX-License-Identifier: Apache-2.0
"""The cell-pair traversal of the pair passes, written once.

A pair pass sums, for the particle (or wall particle) at ``x_i``, a term over the sorted slots
near it: the fluid's cell table (``cells``) and, next to walls, the walls' (``walls.cells``).
``kernels/cells.py`` turns the block of cells around ``x_i`` into rows, each one or two ranges
``(lo_a, hi_a, lo_b, hi_b)`` of sorted slots; this module loops over those rows, picks the
fixed-h merged rows (:func:`kernels.cells.row_visit_func`) or the adapted-h rows
(:func:`kernels.cells.adapted_row_visit_func`) at build time, and reads the wall table only
where the visit plan says a wall particle is in reach (``plan.near``).

What a pass brings (closed over at build time, so the generated code is the pass' own loop):

- a ``@wp.struct`` *context*: what its terms need per particle (``x_i``, ``h_i``, own slot,
  the bundles and arrays it reads), built once in the kernel;
- an accumulator type (``float``, a vector, a matrix or a ``@wp.struct``);
- per table a *row* func ``(ctx, r: wp.vec4i, acc) -> acc`` that adds row ``r``'s two ranges.
  The factories read the context and accumulator types from the funcs' annotations
  (``ctx: Context``, ``-> T``).
  Most passes sum a range func ``(ctx, lo, hi) -> T`` over both ranges
  (:func:`summed_rows_func` makes that row func) or call one that writes on both
  (:func:`visited_rows_func`, e.g. a scatter); a fluid range func is most often
  :func:`fluid_pairs_func` of the pass' pair term.

The sums run in the row order of the tables, the two ranges of a row in order, so a pass on
this traversal sums exactly as one written out by hand.

Several lanes per particle (``lanes``, build time): a pass launched with
``wp.launch_tiled(kernel, dim=n, block_dim=L)`` gives each particle a block of L threads; lane
l takes the slots ``lo + l, lo + l + L, ...`` of every range (:func:`lane_rows`; the range funcs
step by :func:`lane_step_func`) and the kernel adds the lanes' partial sums with
:func:`lane_sum_func` before its per-particle epilogue. A small scene then puts L times more
threads on the card (a pair pass at 1e4 particles fills 2.5 warps per SM with one lane). The
sums' order changes (not bit-identical to one lane). On the CPU a tiled launch runs one lane per
particle unless ``wp.config.enable_cpu_blocks`` is set; the kernels read the lane count of the
launch (``wp.block_dim()``), so they are right either way.
"""

import functools
import inspect

import warp as wp

from .bundles import CellGrid, SortedParticles, Walls
from .cells import VisitPlan, adapted_row_visit_func, cell_of, row_visit_func
from .slot_loads import slot_vec4
from .smoothing import pair_within_support_sq


# the pass kernel calls its traversal once per particle: left to the compiler's heuristic, a large
# traversal (the continuity pass') stays out of line and copies its context and bundles by value
# for each particle (a Warp without the inline hint keeps that heuristic)
inlined_func = functools.partial(wp.func, inline=True) if "inline" in inspect.signature(wp.func).parameters else wp.func


@wp.func
def one_lane() -> int:
    return 1


@wp.func
def launch_lanes() -> int:
    # the lanes per particle of a tiled launch: its block (1 on a CPU without wp.config.enable_cpu_blocks)
    return wp.block_dim()


def lane_step_func(lanes: bool):
    """The step of a range func's slot loop: 1, or with ``lanes`` the launch's lanes per particle."""
    return launch_lanes if lanes else one_lane


@wp.func
def whole_rows(r: wp.vec4i, lane: int) -> wp.vec4i:
    return r


@wp.func
def lane_rows(r: wp.vec4i, lane: int) -> wp.vec4i:
    # lane l's share of a row starts l slots in (its range func steps by the lane count); an empty
    # range stays empty
    return wp.vec4i(r[0] + lane, r[1], r[2] + lane, r[3])


@functools.lru_cache(maxsize=None)
def lane_sum_func(value_type, lanes: bool = True):
    """``lane_sum(x) -> T``: the sum of ``x`` over the lanes of the block (every lane gets it), by
    ``wp.tile_sum``; every lane of the block must call it. ``value_type``: a scalar or vector type.
    ``lanes`` False: ``x`` itself (one lane per particle), for a kernel built either way."""

    @wp.func
    def lane_sum(x: value_type) -> value_type:
        return wp.tile_extract(wp.tile_sum(wp.tile(x, preserve_type=True)), 0)

    @wp.func
    def own_sum(x: value_type) -> value_type:
        return x

    return lane_sum if lanes else own_sum


@wp.func
def sorted_position(particles: SortedParticles, k: int):
    """x_i [m] and h_i [m] of sorted slot k (one vec4 load of ``particles.xh``): a pair pass' prologue."""
    q = particles.xh[k]
    return wp.vec3(q[0], q[1], q[2]), q[3]


@wp.func
def sorted_motion(vr: wp.array(dtype=wp.vec4), k: int):
    """v_i [m/s] and rho_i [kg/m^d] of sorted slot k (one vec4 load of the sorted (v, rho))."""
    u = vr[k]
    return wp.vec3(u[0], u[1], u[2]), u[3]


def context_and_result(func):
    """The types a pass' ``@wp.func`` declares: its ``ctx`` argument's and its result's (None)."""
    annotations = func.func.__annotations__
    return annotations["ctx"], annotations.get("return")


#: slots one test phase of a compacted range loop covers: the bits of its hit mask
HIT_MASK_SLOTS = 32


@wp.func
def lowest_bit_index(m: wp.uint32) -> int:
    # the index of m's lowest set bit (m != 0): the count of the zeros below it
    return wp.bit_count((m - wp.uint32(1)) & ~m)


@wp.func
def uniform_within_support_sq(r_sq: float, h_i: float, h_j: float, support: float) -> bool:
    # pair_within_support_sq where h_j = h_i: its radius without the per-slot max
    radius = support * h_i
    return r_sq < radius * radius


@functools.lru_cache(maxsize=None)
def kept_slots_func(keep, slot_term, lanes: bool = False):
    """The range func ``(ctx, lo, hi) -> T``: the sum of ``slot_term(ctx, j, xh_j) -> T`` over the
    sorted slots j of ``[lo, hi)`` (every L-th from ``lo`` with ``lanes``) that
    ``keep(ctx, j, xh_j) -> bool`` keeps, in slot order; ``xh_j`` is ``ctx.particles.xh[j]``.

    The range runs in chunks of ``HIT_MASK_SLOTS`` slots, each tested first into a bit mask of the
    slots kept, then the term on the set bits alone, lowest first: a warp no longer steps through
    the term for every candidate that one of its 32 particles keeps (one lane in four keeps a
    candidate of the 3D rows; ``benchmarks/NOTES.md``, "Compacted pair loops"). A kept slot's
    ``xh`` is loaded again for its term (an L1 hit). The sum is the direct loop's bit for bit."""
    context, accumulator = context_and_result(slot_term)
    step = lane_step_func(lanes)

    @wp.func
    def kept_slots(ctx: context, lo: int, hi: int) -> accumulator:
        acc = accumulator(0.0)
        stride = step()
        for base in range(lo, hi, wp.static(HIT_MASK_SLOTS) * stride):
            top = wp.min(base + wp.static(HIT_MASK_SLOTS) * stride, hi)
            hits = wp.uint32(0)
            bit = wp.uint32(1)
            for j in range(base, top, stride):  # test phase: candidates into the hit mask
                if keep(ctx, j, slot_vec4(ctx.particles.xh, j)):
                    hits = hits | bit
                bit = bit << wp.uint32(1)
            while hits != wp.uint32(0):  # term phase: the kept slots, in slot order
                j = base + lowest_bit_index(hits) * stride
                hits = hits & (hits - wp.uint32(1))
                acc += slot_term(ctx, j, slot_vec4(ctx.particles.xh, j))
        return acc

    return kept_slots


@functools.lru_cache(maxsize=None)
def direct_slots_func(keep, slot_term, lanes: bool = False):
    """:func:`kept_slots_func`'s sum with the term under a branch per candidate slot (the loop
    before the hit masks, ``Simulation.compact_pairs`` False): the same sum bit for bit."""
    context, accumulator = context_and_result(slot_term)
    step = lane_step_func(lanes)

    @wp.func
    def direct_slots(ctx: context, lo: int, hi: int) -> accumulator:
        acc = accumulator(0.0)
        for j in range(lo, hi, step()):
            s = slot_vec4(ctx.particles.xh, j)
            if keep(ctx, j, s):
                acc += slot_term(ctx, j, s)
        return acc

    return direct_slots


def slots_func(keep, slot_term, lanes: bool = False, compact: bool = False):
    """The range func summing ``slot_term`` over the slots ``keep`` keeps: with the hit masks of
    :func:`kept_slots_func` (``compact``) or the branch per slot of :func:`direct_slots_func`."""
    return (kept_slots_func if compact else direct_slots_func)(keep, slot_term, lanes)


@functools.lru_cache(maxsize=None)
def fluid_pairs_func(pair_term, support: float, self_pair: bool = False, lanes: bool = False,
                     compact: bool = False, uniform_h: bool = False):
    """The range func ``(ctx, lo, hi) -> T``: the sum of ``pair_term(ctx, j, r_vec, r_sq, h_j) -> T``
    over the fluid slots j of ``[lo, hi)`` within the pair rule r < ``support`` max(h_i, h_j)
    (``kernels.smoothing.pair_within_support_sq``), in slot order; ``r_vec = x_i - x_j`` [m],
    ``r_sq`` its squared length [m^2], ``h_j`` [m]. Particle i's own slot ``ctx.k`` is left out
    unless ``self_pair`` (the density's self term). The context has the fields ``x_i``, ``h_i``,
    ``k`` and ``particles`` (``SortedParticles``); ``T(0.0)`` is the empty sum. ``lanes``: every
    L-th slot from ``lo`` (:func:`lane_step_func`). ``compact`` (build time): the candidates tested
    into hit masks before the pair terms (:func:`slots_func`; the same sum bit for bit).
    ``uniform_h`` (every length the particle meets is its own, as in the fixed-h passes): the test
    reads r^2 < (support h_i)^2, the pair rule's value when h_j = h_i, from h_i alone
    (loop-invariant) instead of a max with each slot's h_j."""
    context, accumulator = context_and_result(pair_term)
    within_support = uniform_within_support_sq if uniform_h else pair_within_support_sq

    @wp.func
    def within_with_self(ctx: context, j: int, s: wp.vec4) -> bool:
        r_sq = wp.length_sq(ctx.x_i - wp.vec3(s[0], s[1], s[2]))
        return within_support(r_sq, ctx.h_i, s[3], wp.static(support))

    @wp.func
    def within_other(ctx: context, j: int, s: wp.vec4) -> bool:
        r_sq = wp.length_sq(ctx.x_i - wp.vec3(s[0], s[1], s[2]))
        return j != ctx.k and within_support(r_sq, ctx.h_i, s[3], wp.static(support))

    @wp.func
    def slot_pair_term(ctx: context, j: int, s: wp.vec4) -> accumulator:
        r_vec = ctx.x_i - wp.vec3(s[0], s[1], s[2])
        return pair_term(ctx, j, r_vec, wp.length_sq(r_vec), s[3])

    return slots_func(within_with_self if self_pair else within_other, slot_pair_term, lanes, compact)


@functools.lru_cache(maxsize=None)
def summed_rows_func(range_func):
    """The row func ``acc += range_func(ctx, lo_a, hi_a); acc += range_func(ctx, lo_b, hi_b)``
    for ``range_func(ctx: Context, lo: int, hi: int) -> T`` (any T with ``+``)."""
    context, accumulator = context_and_result(range_func)

    @wp.func
    def summed_rows(ctx: context, r: wp.vec4i, acc: accumulator) -> accumulator:
        acc += range_func(ctx, r[0], r[1])
        acc += range_func(ctx, r[2], r[3])
        return acc

    return summed_rows


@functools.lru_cache(maxsize=None)
def visited_rows_func(range_func):
    """The row func calling ``range_func(ctx: Context, lo: int, hi: int)`` (no result: it writes,
    e.g. a scatter) on both ranges of the row; its accumulator, an ``int``, passes through."""
    context = context_and_result(range_func)[0]
    accumulator = int

    @wp.func
    def visited_rows(ctx: context, r: wp.vec4i, acc: accumulator) -> accumulator:
        range_func(ctx, r[0], r[1])
        range_func(ctx, r[2], r[3])
        return acc

    return visited_rows


@functools.lru_cache(maxsize=None)
def slot_rows_func(slot_func):
    """The row func ``acc = slot_func(ctx, slot, acc)`` for every sorted slot of both ranges of
    the row, in order (``slot_func(ctx: Context, slot: int, acc: T) -> T``): for a pass whose
    running sum must go slot by slot rather than range by range."""
    context, accumulator = context_and_result(slot_func)

    @wp.func
    def slot_rows(ctx: context, r: wp.vec4i, acc: accumulator) -> accumulator:
        for seg in range(2):
            for slot in range(r[2 * seg], r[2 * seg + 1]):
                acc = slot_func(ctx, slot, acc)
        return acc

    return slot_rows


@functools.lru_cache(maxsize=None)
def cell_pair_traversal_func(dim: int, adaptive: bool, fluid_rows=None, wall_rows=None, lanes: bool = False,
                             subcells: int = 1, far_marks: bool = False, plain_fluid_rows=None,
                             lane_arg: bool = False):
    """``traverse(ctx, acc, x_i, h_i, plan, cells, walls, support, radius_sq) -> acc``: ``acc``
    after the row funcs of every row of the block around ``plan.c``.

    ``fluid_rows`` (None: the fluid table is not read) gets the fluid table's rows,
    ``wall_rows`` (None: no wall table) the wall table's, the latter only where ``plan.near``
    is set; both ``(ctx: Context, r: wp.vec4i, acc: T) -> T`` (one Context, one T). Fixed h
    (``adaptive`` False): the 3 x (2 ``plan.reach_z`` + 1) merged rows, each trimmed to
    ``radius_sq`` [m^2] of ``x_i`` (both tables). ``adaptive``: the rows of ``plan.reach`` cells
    each way, fluid rows trimmed to ``support * max(h_i, h_max of the cell)`` within the bound
    ``support * max(h_i, cells.h_top[0])``, wall rows to the own radius ``support * h_i``
    (``radius_sq`` unused). A wall particle gathering from the fluid passes ``h_i = 0``: the
    bound is then the largest length present. ``far_marks`` (with ``adaptive``; the plan's
    ``plain``, ``kernels.cells.mark_far_cells``): a particle whose 3^d block holds only lengths h0
    reads the fixed-h rows trimmed to ``radius_sq`` (its own kappa h_i = kappa h0, so the
    candidates the per-cell tests would keep, the sums in the same order), with
    ``plain_fluid_rows`` for the fluid table where given (e.g. one kernel evaluation per pair:
    every h_j there equals h_i), else ``fluid_rows``. The fixed-h rows visit one cell each way
    whatever ``plan.reach`` says (a plain particle's plan, or one of a fixed-h pass in an
    adapted run, may carry the bound's reach).

    ``lanes`` (build time): ``traverse(..., radius_sq, lane)`` with this thread's lane of the
    particle's block last, passing each row to the row funcs as the lane's share
    (:func:`lane_rows`; their range funcs must step by the lane count, as ``lanes=True`` of
    :func:`fluid_pairs_func` does). ``lane_arg``: that signature also without ``lanes`` (the lane
    unused), for a kernel built either way.
    ``subcells``: the fixed-h rows trimmed by whole cells (1) or by half-cells (2: both tables
    built with ``row_subcells=2``; :func:`kernels.cells.row_visit_func`); the adapted rows read
    whole cells either way (a half-sorted table keeps each cell's range).
    """
    visit_fluid = fluid_rows is not None
    visit_walls = wall_rows is not None
    context, accumulator = context_and_result(fluid_rows if visit_fluid else wall_rows)
    row_visit = row_visit_func(dim, subcells)
    fluid_row_visit = adapted_row_visit_func(dim, True)
    wall_row_visit = adapted_row_visit_func(dim, False)
    plain_rows = adaptive and far_marks
    # the fluid rows of the fixed-h traversal (fixed h, or a plain particle's)
    fluid_rows_plain = plain_fluid_rows if plain_rows and plain_fluid_rows is not None else fluid_rows
    share = lane_rows if lanes else whole_rows

    @inlined_func
    def fixed_row(ctx: context, acc: accumulator, x_i: wp.vec3, c: wp.vec3i, a: int, b: int, plan: VisitPlan,
                  cells: CellGrid, walls: Walls, radius_sq: float, lane: int) -> accumulator:
        if wp.static(visit_fluid):
            acc = fluid_rows_plain(ctx, share(row_visit(x_i, c, a, b, cells, radius_sq), lane), acc)
        if wp.static(visit_walls):
            if plan.near != 0:
                acc = wall_rows(ctx, share(row_visit(x_i, c, a, b, walls.cells, radius_sq), lane), acc)
        return acc

    @inlined_func
    def fixed_rows(ctx: context, acc: accumulator, x_i: wp.vec3, plan: VisitPlan, cells: CellGrid, walls: Walls,
                   radius_sq: float, lane: int) -> accumulator:
        c = plan.c
        reach_z = wp.min(plan.reach_z, 1)  # (a plan may carry the bound's reach)
        if wp.static(subcells == 1):
            for a in range(-1, 2):
                for b in range(-reach_z, reach_z + 1):
                    acc = fixed_row(ctx, acc, x_i, c, a, b, plan, cells, walls, radius_sq, lane)
        else:
            # the same rows by half-cells; the loop over a kept rolled (its bound is not a
            # constant, so Warp does not unroll it): unrolled, the larger body made the CPU build
            # of the walled passes slower than whole cells (benchmarks/NOTES.md)
            reach = wp.min(plan.reach, 1)
            for a in range(-reach, reach + 1):
                for b in range(-reach_z, reach_z + 1):
                    acc = fixed_row(ctx, acc, x_i, c, a, b, plan, cells, walls, radius_sq, lane)
        return acc

    @inlined_func
    def traverse_lane(ctx: context, acc: accumulator, x_i: wp.vec3, h_i: float, plan: VisitPlan, cells: CellGrid,
                      walls: Walls, support: float, radius_sq: float, lane: int) -> accumulator:
        c = plan.c
        if wp.static(not adaptive):
            acc = fixed_rows(ctx, acc, x_i, plan, cells, walls, radius_sq, lane)
        else:
            if wp.static(plain_rows):
                if plan.plain != 0:
                    return fixed_rows(ctx, acc, x_i, plan, cells, walls, radius_sq, lane)
            reach = plan.reach
            bound = support * wp.max(h_i, cells.h_top[0])  # no length this sub-step reaches farther
            for a in range(-reach, reach + 1):
                for b in range(-plan.reach_z, plan.reach_z + 1):
                    if wp.static(visit_fluid):
                        acc = fluid_rows(ctx, share(fluid_row_visit(x_i, h_i, c, a, b, reach, cells, support, bound),
                                                    lane), acc)
                    if wp.static(visit_walls):
                        if plan.near != 0:
                            acc = wall_rows(ctx, share(wall_row_visit(x_i, h_i, c, a, b, reach, walls.cells, support,
                                                                      support * h_i), lane), acc)
        return acc

    if lanes or lane_arg:
        return traverse_lane

    @inlined_func
    def traverse(ctx: context, acc: accumulator, x_i: wp.vec3, h_i: float, plan: VisitPlan, cells: CellGrid,
                 walls: Walls, support: float, radius_sq: float) -> accumulator:
        return traverse_lane(ctx, acc, x_i, h_i, plan, cells, walls, support, radius_sq, 0)

    return traverse


@functools.lru_cache(maxsize=None)
def own_radius_row_func(dim: int, fluid_rows):
    """``visit(ctx, acc, x, radius, cells, row) -> acc``: row ``row`` of the fluid table's block of
    ``cells.reach`` cells each way around a point ``x`` [m] (a skeletal particle's position, not a
    sorted slot), ``row`` in ``[0, own_radius_rows(dim, cells.reach))`` (row-major over (a, b)),
    trimmed to the cells within ``radius`` [m] of ``x`` (the adapted rows with the own radius;
    ``radius`` must not exceed ``cells.reach`` cells). ``fluid_rows`` as in
    :func:`cell_pair_traversal_func`; the caller tests each slot's distance. One thread per row
    shares a point's rows out (a launch of ``(points, rows)`` threads, each row's work its own)."""
    three_d = dim == 3
    own_rows = adapted_row_visit_func(dim, False)
    context, accumulator = context_and_result(fluid_rows)

    @wp.func
    def visit(ctx: context, acc: accumulator, x: wp.vec3, radius: float, cells: CellGrid, row: int) -> accumulator:
        c = cell_of(x, 1.0 / cells.width)
        side = 2 * cells.reach + 1
        a = row - cells.reach
        b = int(0)
        if wp.static(three_d):
            a = row // side - cells.reach
            b = row % side - cells.reach
        return fluid_rows(ctx, own_rows(x, radius, c, a, b, cells.reach, cells, 1.0, radius), acc)

    return visit


def own_radius_rows(dim: int, reach: int) -> int:
    """Rows of :func:`own_radius_row_func`'s block: (2 reach + 1)^(d - 1)."""
    return (2 * int(reach) + 1) ** (int(dim) - 1)
