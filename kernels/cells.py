# SPDX-License-Identifier: Apache-2.0
"""A cell list over particle data sorted by cell: the solver's fast neighbour traversal.

Each step the particles are binned into cells of size ``kappa * h_max`` (hashed into a fixed
table of ``dims`` cells, as ``wp.HashGrid`` does), sorted by cell with a radix sort, and
their per-particle data is gathered into cell order. A pair loop then visits the 3^d cells
around a particle and reads each cell's particles as one contiguous range of the sorted
arrays: no index indirection inside the loop, and neighbouring threads read neighbouring
memory. ``order[k]`` maps sorted slot k back to the particle index (the index map), so
results are scattered back to the caller's unsorted arrays and external indices stay valid.

Cells are ``kappa * h0`` wide. With fixed h a particle visits the 3^d cells around its own;
with adapted h up to ``h_max`` it visits ``(2R + 1)^d`` cells, R = ceil(h_max / h0), and skips
every cell whose box lies farther than ``kappa * max(h_i, largest h in that cell)``: the exact
pair rule r < kappa max(h_i, h_j) at a cost that follows the lengths actually present, not
the worst case (``cell_h_max`` is filled by :func:`gather_sorted_kernel`).

Only a particle whose support passes one cell (kappa h > cell) can reach beyond the 3^d
cells around a neighbour: :func:`mark_far_cells` flags the non-empty cells (every cell, for the
walls' gather) such particles reach (``CELL_FAR``), and a particle with kappa h_i <= cell in a
cell not flagged far visits
3^d cells. It also flags the 3^d cells around every length other than h0
(``CELL_NEAR_LENGTH``): a particle in a cell left unflagged sees only lengths h0 and reads the
fixed-h rows (no per-cell tests, no largest-h loads). Where few lengths change (skeletal
particles, sparse AKDE) the wide and per-cell traversals stay near them; where most do (AKDE
on all particles) the marks cost more than they save and are left off.

Row sub-cells (``FluidParams.row_subcells`` 2): the sort key's lowest bit is the particle's half
of its cell along the rows' axis (:func:`sort_key`), so each cell is sorted lower half first and
``split`` marks where its upper half begins (:func:`find_cell_ranges`); the fixed-h rows then
trim by half-cells (:func:`row_visit_func` with ``subcells`` 2). The cells, their ranges and
every table keyed on them stay those of whole cells, so every other traversal reads them as before.

The pair kernels read the table as one :class:`~skelsph_warp.kernels.bundles.CellGrid`
(``cells``: start, end, order, h_max, far, split, width, dims, reach). Both traversals read rows: the
cells along the key's fastest axis (z in 3D, y in 2D) are one contiguous range of the sorted
arrays. Pair loop pattern (see :func:`fluid_acceleration_cells_kernel` in forces.py)::

    t = visit_plan(x_i, h_i, cells, walls, support)   # own cell t.c, near a wall t.near, reach
    for a in range(-t.reach, t.reach + 1):            # fixed h: range(-1, 2), row_visit
        for b in range(-t.reach_z, t.reach_z + 1):    # (2D: b = 0 only)
            r = fluid_row(x_i, h_i, t.c, a, b, t.reach, cells, support)   # trimmed to the cells in reach
            for j in range(r[0], r[1]): ...           # and r[2]..r[3] where the table wraps
"""

import functools

import warp as wp

from .bundles import CellGrid, Walls
from .slot_loads import slot_float, slot_int

# forward only: nothing differentiates through the solver, and the adjoints' code is compile
# time spent for nothing (measured in benchmarks/NOTES.md, issue 14)
wp.set_module_options({"enable_backward": False})


@wp.func
def cell_of(x: wp.vec3, inv_cell: float) -> wp.vec3i:
    return wp.vec3i(int(wp.floor(x[0] * inv_cell)), int(wp.floor(x[1] * inv_cell)), int(wp.floor(x[2] * inv_cell)))


@wp.func
def wrap(a: int, n: int) -> int:
    # a mod n in [0, n) for a table side n that is a power of two (``make_cell_grid`` checks): a mask,
    # where a signed remainder by a runtime n costs about 20 instructions (four per row of a pair pass)
    return a & (n - 1)


@wp.func
def cell_key(c: wp.vec3i, dims: wp.vec3i) -> int:
    # cells wrap around a table of dims[0]*dims[1]*dims[2] slots; far cells that share a slot
    # only add candidates, which the distance test rejects
    return (wrap(c[0], dims[0]) * dims[1] + wrap(c[1], dims[1])) * dims[2] + wrap(c[2], dims[2])


@wp.func
def cell_distance_sq(x: wp.vec3, c: wp.vec3i, cell: float) -> float:
    # squared distance from x to the box of cell c (0 inside)
    d2 = float(0.0)
    for a in range(3):
        lo = float(c[a]) * cell
        e = wp.max(wp.max(lo - x[a], x[a] - (lo + cell)), 0.0)
        d2 += e * e
    return d2


@wp.kernel
def clear_cells(keys: wp.array(dtype=wp.int32), key_shift: int, cell_start: wp.array(dtype=wp.int32),
                cell_end: wp.array(dtype=wp.int32), cell_h_max: wp.array(dtype=float)):
    """Empty the cells the previous build filled (cheaper than clearing the whole table);
    ``key_shift``: the sort keys' half-cell bit (:func:`rebin_cells`)."""
    k = wp.tid()
    key = keys[k] >> key_shift
    cell_start[key] = 0
    cell_end[key] = 0
    cell_h_max[key] = 0.0


@wp.kernel
def clear_far_marks(keys: wp.array(dtype=wp.int32), key_shift: int, cell_far: wp.array(dtype=wp.int32)):
    """Clear the far flags of the cells the previous build filled (only filled cells are flagged)."""
    cell_far[keys[wp.tid()] >> key_shift] = 0


#: ``cells.far`` values (:func:`mark_far_cells`): no length other than h0 within the 3^d cells
#: around this cell (the fixed-h rows serve it), a length other than h0 there (the 3^d rows with
#: per-cell lengths), and a length beyond one cell reaches it from farther (the wide rows)
CELL_PLAIN = wp.constant(0)
CELL_NEAR_LENGTH = wp.constant(1)
CELL_FAR = wp.constant(2)


@wp.func
def mark_cells_near_length(q: wp.vec4, cells: CellGrid, support: float, reach_z: int, h0: float, every_cell: int,
                           cell_far: wp.array(dtype=wp.int32)):
    """:func:`mark_far_cells`' marks of one particle ``q`` = (x [m], h [m])."""
    h_j = q[3]
    if h_j == h0:
        return
    radius = support * h_j
    cell = cells.width
    x = wp.vec3(q[0], q[1], q[2])
    c = cell_of(x, 1.0 / cell)
    reach = cells.reach
    if radius <= cell:  # only the 3^d block
        reach = 1
    near_z = wp.min(reach_z, 1)
    far_z = wp.min(reach_z, reach)
    for dz in range(-far_z, far_z + 1):
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                cc = c + wp.vec3i(dx, dy, dz)
                key = cell_key(cc, cells.dims)
                if every_cell != 0 or cells.end[key] > cells.start[key]:
                    if wp.max(wp.abs(dx), wp.abs(dy)) <= 1 and wp.abs(dz) <= near_z:
                        wp.atomic_max(cell_far, key, CELL_NEAR_LENGTH)
                    elif cell_distance_sq(x, cc, cell) < radius * radius:
                        wp.atomic_max(cell_far, key, CELL_FAR)


@wp.kernel
def mark_far_cells(xh: wp.array(dtype=wp.vec4), cells: CellGrid, support: float, reach_z: int, h0: float,
                   every_cell: int, cell_far: wp.array(dtype=wp.int32)):
    """Flag the non-empty cells around each particle j whose length is not ``h0`` [m] in
    ``cell_far`` (the array ``cells.far`` names; this kernel writes it, the pair passes read it):
    ``CELL_NEAR_LENGTH`` for the 3^d cells around j's own (particles there reach j's cell in their
    own 3^d traversal, but must read per-cell lengths), ``CELL_FAR`` where j's support passes one
    cell, for the cells beyond those within kappa h_j of j (only those need the wide traversal).
    Cells left ``CELL_PLAIN`` see only lengths h0 in their 3^d block: the fixed-h rows are exact
    there. The largest flag wins (``atomic_max``). ``reach_z``: ``cells.reach`` in 3D, 0 in 2D.
    ``every_cell`` 1: the empty cells too (``cell_far`` cleared whole before): a wall particle's
    gather reads the mark of its own cell, which may hold no fluid (the walls' gather with far marks,
    ``kernels.boundary.wall_pressure_sums_kernel``); otherwise only the filled cells, whose particles
    read them, and the cell build clears exactly those."""
    mark_cells_near_length(xh[wp.tid()], cells, support, reach_z, h0, every_cell, cell_far)


@wp.func
def particle_reach(h_i: float, key: int, cells: CellGrid, support: float) -> int:
    # cells each way particle i must visit: 1 when its own support fits one cell and no
    # longer-reaching particle flagged its cell far, else the bound's reach
    if support * h_i <= cells.width and cells.far[key] < CELL_FAR:
        return 1
    return cells.reach


@wp.struct
class VisitPlan:
    """How one particle traverses the table (:func:`visit_plan_func`)."""

    c: wp.vec3i  # the particle's own cell
    near: int  # 1: a wall particle lies within reach of the own cell
    reach: int  # cells visited each way in x and y
    reach_z: int  # cells visited each way in z (0 in 2D)
    plain: int  # 1: every length in the 3^d cells around c is h0 (far marks only; the fixed-h rows)


@functools.lru_cache(maxsize=None)
def visit_plan_func(dim: int, has_walls: bool, adaptive: bool, far_marks: bool):
    """The :class:`VisitPlan` of a particle at ``x_i`` with length ``h_i`` [m].

    ``near`` is 0 without walls (``has_walls`` False: no wall work); ``reach`` is
    ``cells.reach`` or, with ``adaptive`` and ``far_marks``, :func:`particle_reach`; ``reach_z``
    equals ``reach`` in 3D and is 0 in 2D; ``plain`` is 1 (``far_marks`` only) where the own
    cell is unflagged (``CELL_PLAIN``: h_i and every length in the 3^d block is h0).
    """
    three_d = dim == 3

    @wp.func
    def visit_plan(x_i: wp.vec3, h_i: float, cells: CellGrid, walls: Walls, support: float) -> VisitPlan:
        plan = VisitPlan()
        c = cell_of(x_i, 1.0 / cells.width)
        plan.c = c
        plan.near = 0
        if wp.static(has_walls):
            plan.near = walls.near[cell_key(c, cells.dims)]
        plan.reach = cells.reach
        plan.plain = 0
        if wp.static(far_marks):
            key = cell_key(c, cells.dims)
            if wp.static(adaptive):
                plan.reach = particle_reach(h_i, key, cells, support)
            if cells.far[key] == CELL_PLAIN:
                plan.plain = 1
        plan.reach_z = 0
        if wp.static(three_d):
            plan.reach_z = plan.reach
        return plan

    return visit_plan


CELL_SUBSETS = ("all", "plain", "marked")
#: how a cell density or force pass reads the wall table (``wall_part``): in the one traversal, or
#: in a launch of the fluid rows and one of the wall rows for the particles near a wall
WALL_PARTS = ("with", "fluid", "walls")


def split_launch_parts(walls: bool, cell_subset: str, far_marks: bool, max_registers: int, wall_part: str):
    """The split-launch options of a cell density or force pass checked (a bad one raises
    ``ValueError`` naming it): ``(max_registers, with_fluid, with_walls, walls_later)``, whether the
    launch reads the fluid rows, the wall rows, and leaves a near-wall particle to a ``"walls"``
    launch."""
    if cell_subset != "all" and not far_marks:
        raise ValueError(f"cell_subset: {cell_subset!r} needs far_marks")
    max_registers = int(max_registers)
    if max_registers < 0:
        raise ValueError(f"max_registers: expected an integer >= 0 (0: the compiler's choice), got {max_registers}")
    if wall_part not in WALL_PARTS:
        raise ValueError(f"wall_part: expected one of {WALL_PARTS}, got {wall_part!r}")
    return max_registers, wall_part != "walls", walls and wall_part != "fluid", walls and wall_part == "fluid"


@wp.kernel
def list_marked_slots(keys: wp.array(dtype=wp.int32), key_shift: int, cells: CellGrid,
                      marked_count: wp.array(dtype=wp.int32), marked: wp.array(dtype=wp.int32)):
    """Append the sorted slots of the particles in cells not ``CELL_PLAIN`` to ``marked`` (the
    array ``cells.marked`` names; ``marked_count`` zeroed before), over the sorted ``keys`` of this
    build: the first slot of each cell's run appends the run with one atomic. The "marked" launches of
    a far-marks split run over this list instead of every slot (``cell_subset_func``): their particles
    sit in the warps side by side, where a launch over every slot left most lanes of the warps it
    touched idle (2 % of the particles marked). The list's order does not matter to the launches (each
    thread writes its own particle); on the CPU it is the slots' order."""
    k = wp.tid()
    key = keys[k] >> key_shift
    if k > 0:
        if (keys[k - 1] >> key_shift) == key:
            return
    if cells.far[key] == CELL_PLAIN:
        return
    run = cells.end[key] - k  # the cell's slots [k, end)
    first = wp.atomic_add(marked_count, 0, run)
    for j in range(run):
        marked[first + j] = k + j


@functools.lru_cache(maxsize=None)
def listed_slot_func(listed: bool):
    """``slot(cells, tid) -> k``: the sorted slot thread ``tid`` of a pair pass handles: ``tid``
    itself, or with ``listed`` (the "marked" launches) entry ``tid`` of ``cells.marked``, -1 past
    ``cells.marked_count[0]`` (the launch keeps its fixed size: graph safe)."""

    @wp.func
    def own_slot(cells: CellGrid, tid: int) -> int:
        return tid

    @wp.func
    def marked_slot(cells: CellGrid, tid: int) -> int:
        if tid >= cells.marked_count[0]:
            return -1
        return cells.marked[tid]

    return marked_slot if listed else own_slot


@functools.lru_cache(maxsize=None)
def cell_subset_func(subset: str, wall_part: str = "with"):
    """``in_subset(plan) -> bool``: whether a pair pass launched for ``subset`` of the particles
    handles this one: ``"all"``; ``"plain"``, the particles in ``CELL_PLAIN`` cells (with far
    marks, a launch of the fixed-h kernel: every length it meets is h0); ``"marked"``, the others
    (a launch of the adapted kernel). The two launches together are one pass over every particle,
    each at its own kernel's register count. ``wall_part`` ``"walls"`` (the wall rows' own launch,
    ``WALL_PARTS``) also leaves out the particles with no wall particle in reach."""
    if subset not in CELL_SUBSETS:
        raise ValueError(f"cell_subset: expected one of {CELL_SUBSETS}, got {subset!r}")
    walls_only = wall_part == "walls"

    @wp.func
    def in_subset(plan: VisitPlan) -> bool:
        if wp.static(walls_only):
            if plan.near == 0:
                return False
        if wp.static(subset == "plain"):
            return plan.plain != 0
        if wp.static(subset == "marked"):
            return plan.plain == 0
        return True

    return in_subset


@wp.func
def sort_key(x: wp.vec3, inv_cell: float, dims: wp.vec3i, key_shift: int, fast_axis: int) -> int:
    # the cell's key, and with key_shift 1 the half of the cell along the rows' axis as its
    # lowest bit: cells stay contiguous in the sorted arrays, each sorted lower half first
    # (floor(2t) - 2 floor(t) is 0 or 1 exactly: the doubling is exact)
    c = cell_of(x, inv_cell)
    key = cell_key(c, dims)
    if key_shift == 0:
        return key
    t = x[fast_axis] * inv_cell
    return (key << 1) + (int(wp.floor(2.0 * t)) - 2 * c[fast_axis])


@wp.kernel
def rebin_cells(x: wp.array(dtype=wp.vec3), inv_cell: float, dims: wp.vec3i, n: int, n_old: int, far_marks: int,
                key_shift: int, fast_axis: int, keys: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32),
                cell_start: wp.array(dtype=wp.int32), cell_end: wp.array(dtype=wp.int32),
                cell_h_max: wp.array(dtype=float), cell_far: wp.array(dtype=wp.int32)):
    """One launch over max(n, n_old) threads: empty the cells the previous build's (sorted)
    ``keys[0:n_old]`` filled (:func:`clear_cells`, and their far flags where ``far_marks`` != 0),
    then key particle i < n by its cell and reset ``order``. Thread i reads and writes only
    ``keys[i]``, and the cell tables are only cleared here, so the two halves do not race.
    ``key_shift`` 1 (row sub-cells): the key's lowest bit is the half-cell along ``fast_axis``
    (the rows' axis: 2 in 3D, 1 in 2D; :func:`sort_key`); 0: the cell's key alone."""
    i = wp.tid()
    if i < n_old:
        old = keys[i] >> key_shift
        cell_start[old] = 0
        cell_end[old] = 0
        cell_h_max[old] = 0.0
        if far_marks != 0:
            cell_far[old] = 0
    if i < n:
        keys[i] = sort_key(x[i], inv_cell, dims, key_shift, fast_axis)
        order[i] = i


@wp.kernel
def find_cell_ranges(keys: wp.array(dtype=wp.int32), n: int, key_shift: int, cell_start: wp.array(dtype=wp.int32),
                     cell_end: wp.array(dtype=wp.int32), cell_split: wp.array(dtype=wp.int32)):
    """Each cell's range ``[start, end)`` of the sorted keys; with ``key_shift`` 1 also
    ``cell_split``, the first slot of the cell's upper half along the rows' axis (``end`` where
    that half is empty): one write per non-empty cell, so no clearing is needed (an empty
    cell's stale split is clamped to its empty range by the readers)."""
    k = wp.tid()
    sub = keys[k]
    key = sub >> key_shift
    first = k == 0 or (keys[k - 1] >> key_shift) != key
    last = k == n - 1 or (keys[k + 1] >> key_shift) != key
    if first:
        cell_start[key] = k
    if last:
        cell_end[key] = k + 1
    if key_shift != 0:
        if (sub & 1) == 1:
            if first or keys[k - 1] != sub:  # the upper half begins here
                cell_split[key] = k
        elif last:  # the cell has no upper half
            cell_split[key] = k + 1


@wp.kernel
def key_points(x: wp.array(dtype=wp.vec3), inv_cell: float, dims: wp.vec3i, key_shift: int, fast_axis: int,
               first: int, keys: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32)):
    """Sort key of point ``first + j`` into ``keys[j]``, its index into ``order[j]`` (the moving
    points of :func:`merge_sorted_runs`; ``x`` holds all points)."""
    j = wp.tid()
    keys[j] = sort_key(x[first + j], inv_cell, dims, key_shift, fast_axis)
    order[j] = first + j


@wp.func
def count_below(keys: wp.array(dtype=wp.int32), n: int, key: int, inclusive: bool) -> int:
    # how many of the sorted keys[0:n] are < key (<= key where inclusive): a binary search
    lo = int(0)
    hi = n
    while lo < hi:
        mid = (lo + hi) >> 1
        k = keys[mid]
        if k < key or (inclusive and k == key):
            lo = mid + 1
        else:
            hi = mid
    return lo


@wp.kernel
def merge_sorted_runs(kept_keys: wp.array(dtype=wp.int32), kept_order: wp.array(dtype=wp.int32), kept_n: int,
                      moved_keys: wp.array(dtype=wp.int32), moved_order: wp.array(dtype=wp.int32), moved_n: int,
                      keys: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32)):
    """Merge two sorted runs of (key, index) into ``keys`` / ``order``: kept entry k lands after the
    moved keys below its key, moved entry j after the kept keys up to its key, so within a key the
    kept entries come first, as a stable sort of all entries puts them when every kept index is
    below every moved one. One thread an entry, no atomics."""
    t = wp.tid()
    if t < kept_n:
        key = kept_keys[t]
        slot = t + count_below(moved_keys, moved_n, key, False)
        keys[slot] = key
        order[slot] = kept_order[t]
    else:
        j = t - kept_n
        key = moved_keys[j]
        slot = j + count_below(kept_keys, kept_n, key, True)
        keys[slot] = key
        order[slot] = moved_order[j]


@wp.kernel
def gather_positions_mass(order: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3), h: wp.array(dtype=float),
                          mass: wp.array(dtype=float), xh: wp.array(dtype=wp.vec4), m_sorted: wp.array(dtype=float)):
    """x (with the lengths of the step before) and mass in cell order, without the cells' largest
    h: the sort a smoothing update reads before it writes new lengths
    (:func:`gather_sorted_kernel` with ``positions`` False then puts the new ones in)."""
    k = wp.tid()
    i = order[k]
    p = x[i]
    xh[k] = wp.vec4(p[0], p[1], p[2], h[i])
    m_sorted[k] = mass[i]


@functools.lru_cache(maxsize=None)
def gather_sorted_kernel(positions: bool):
    """The cell-ordered copies a sub-step's pair passes read, in one launch (thread k, slot k):
    ``xh`` (x and h in one vec4: one 16-byte load per neighbour) and ``m_sorted`` (``positions``;
    else only h goes into ``xh``, whose x a sort before a smoothing update gathered:
    :func:`gather_positions_mass`), each cell's largest h into ``cell_h_max`` (zeroed by the
    build; the adapted-h passes skip cells by it), and (v, rho) packed in one vec4 (``out_vr``:
    one 16-byte load per neighbour; the summation density pass overwrites rho with this
    sub-step's, the continuity pass reads the state's). ``key_shift``: the sort keys' half-cell bit
    (:func:`rebin_cells`)."""

    @wp.kernel(module="unique", enable_backward=False)
    def gather_sorted(order: wp.array(dtype=wp.int32), keys: wp.array(dtype=wp.int32), key_shift: int,
                      x: wp.array(dtype=wp.vec3),
                      h: wp.array(dtype=float), mass: wp.array(dtype=float), v: wp.array(dtype=wp.vec3),
                      rho: wp.array(dtype=float), xh: wp.array(dtype=wp.vec4), m_sorted: wp.array(dtype=float),
                      cell_h_max: wp.array(dtype=float), out_vr: wp.array(dtype=wp.vec4)):
        k = wp.tid()
        i = order[k]
        h_i = h[i]
        if wp.static(positions):
            p = x[i]
            xh[k] = wp.vec4(p[0], p[1], p[2], h_i)
            m_sorted[k] = mass[i]
        else:
            q = xh[k]
            xh[k] = wp.vec4(q[0], q[1], q[2], h_i)
        wp.atomic_max(cell_h_max, keys[k] >> key_shift, h_i)
        u = v[i]
        out_vr[k] = wp.vec4(u[0], u[1], u[2], rho[i])

    return gather_sorted


@wp.kernel
def gather_velocity_density(order: wp.array(dtype=wp.int32), v: wp.array(dtype=wp.vec3), rho: wp.array(dtype=float),
                            vr: wp.array(dtype=wp.vec4)):
    """Sorted (v, rho) packed in one vec4: what the one-pass continuity step loads per neighbour."""
    k = wp.tid()
    i = order[k]
    u = v[i]
    vr[k] = wp.vec4(u[0], u[1], u[2], rho[i])


@wp.kernel
def mark_wall_cells(wall_x: wp.array(dtype=wp.vec3), inv_cell: float, dims: wp.vec3i, reach: int, reach_z: int,
                    near_wall: wp.array(dtype=wp.int32)):
    """Flag every cell within ``reach`` cells of a wall particle: fluid elsewhere skips all wall work."""
    b = wp.tid()
    c = cell_of(wall_x[b], inv_cell)
    for dz in range(-reach_z, reach_z + 1):
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                near_wall[cell_key(c + wp.vec3i(dx, dy, dz), dims)] = 1


@wp.func
def merged_ranges(k0: int, k1: int, k2: int, s0: int, e0: int, s1: int, e1: int, s2: int, e2: int) -> wp.vec4i:
    # three ranges of cells k0, k1, k2, adjacent along the key's fastest axis, hold one
    # contiguous range of the sorted arrays (an empty range is (0, 0), so the ends come from
    # the outer non-empty ones); where the table wraps between two of them, two ranges:
    # (lo_a, hi_a, lo_b, hi_b)
    if k2 == k0 + 2:
        lo = s2
        if e1 > s1:
            lo = s1
        if e0 > s0:
            lo = s0
        hi = e0
        if e1 > s1:
            hi = e1
        if e2 > s2:
            hi = e2
        return wp.vec4i(lo, hi, 0, 0)
    if k1 == k0 + 1:  # the table wraps between k1 and k2
        lo = s1
        if e0 > s0:
            lo = s0
        hi = e0
        if e1 > s1:
            hi = e1
        return wp.vec4i(lo, hi, s2, e2)
    lo = s2  # the table wraps between k0 and k1
    if e1 > s1:
        lo = s1
    hi = e1
    if e2 > s2:
        hi = e2
    return wp.vec4i(s0, e0, lo, hi)


@wp.func
def merged_row(k0: int, k1: int, k2: int, use_0: bool, use_2: bool, cell_start: wp.array(dtype=wp.int32),
               cell_end: wp.array(dtype=wp.int32)) -> wp.vec4i:
    # the three whole cells (:func:`merged_ranges`; empty cells have start = end = 0); an outer
    # cell not used (use_0, use_2 False: out of reach) is read as empty
    s0 = slot_int(cell_start, k0)
    e0 = slot_int(cell_end, k0)
    s2 = slot_int(cell_start, k2)
    e2 = slot_int(cell_end, k2)
    if not use_0:  # read as empty (start = end = 0)
        s0 = 0
        e0 = 0
    if not use_2:
        s2 = 0
        e2 = 0
    return merged_ranges(k0, k1, k2, s0, e0, slot_int(cell_start, k1), slot_int(cell_end, k1), s2, e2)


@wp.func
def half_cells(key: int, use_lower: bool, use_upper: bool, cells: CellGrid) -> wp.vec2i:
    # the slots of cell `key`'s halves in use along the rows' axis, the lower half first in the
    # sorted arrays ([start, split) and [split, end)); (0, 0) when none is used or both are
    # empty. The clamp reads an empty cell's stale split as its empty range.
    s = slot_int(cells.start, key)
    e = slot_int(cells.end, key)
    m = wp.clamp(slot_int(cells.split, key), s, e)
    lo = s
    hi = e
    if not use_lower:
        lo = m
    if not use_upper:
        hi = m
    if hi <= lo:
        return wp.vec2i(0, 0)
    return wp.vec2i(lo, hi)


@wp.func
def merged_half_row(x_f: float, c_f: int, k0: int, k1: int, k2: int, cross: float, cells: CellGrid,
                    radius_sq: float) -> wp.vec4i:
    # the row of cells k0, k1, k2 (own cell c_f along the row, x_f the particle's coordinate
    # there) trimmed to the half-cells whose box lies within the radius: of the six, about five
    # (the row's chord through the support 2 sqrt(r^2 - cross) long, r the cell width)
    cell = cells.width
    half = 0.5 * cell
    lo_c = float(c_f) * cell
    d_own = x_f - lo_c  # to the own cell's lower face
    d_mid = d_own - half  # past the own cell's middle (< 0: in its lower half)
    e_hi = lo_c + cell - x_f  # to the own cell's upper face
    dl = wp.max(d_mid, 0.0)
    du = wp.max(-d_mid, 0.0)
    r0 = half_cells(k0, cross + (d_own + half) * (d_own + half) < radius_sq, cross + d_own * d_own < radius_sq, cells)
    r1 = half_cells(k1, cross + dl * dl < radius_sq, cross + du * du < radius_sq, cells)
    r2 = half_cells(k2, cross + e_hi * e_hi < radius_sq, cross + (e_hi + half) * (e_hi + half) < radius_sq, cells)
    return merged_ranges(k0, k1, k2, r0[0], r0[1], r1[0], r1[1], r2[0], r2[1])


@functools.lru_cache(maxsize=None)
def row_visit_func(dim: int, subcells: int = 1):
    """The fixed-h traversal as rows: ``(lo_a, hi_a, lo_b, hi_b)`` of the row ``(a, b)``.

    A row is the three cells around a particle's own along the key's fastest axis (z in 3D,
    y in 2D): their particles sit next to each other in the sorted arrays, so one loop covers
    them (two where the hash table wraps inside the row). The 3^d cells become 3^(d-1) rows
    (9 in 3D, 3 in 2D): the same candidates, a third of the range look-ups and loops. A row whose
    cross-section lies beyond ``radius`` of ``x_i`` is skipped (returned empty): with cells
    kappa h wide, a corner row of 3D is out of reach for about 21% of the particles. Of the rest,
    each outer cell of the row is left out where it lies beyond ``radius`` (the row's chord
    through the support does not reach it: about a fifth of the outer cells of the side rows,
    more of the corner rows): a prefix or suffix of the range whose candidates the pair rule
    would reject, so the sums are the same, in the same order.

    ``subcells`` 2 (``FluidParams.row_subcells``; the table built with
    ``CellList(row_subcells=2)``, whose ``split`` marks each cell's halves along the row): the
    row is trimmed by half-cells instead, to at most five of its six (2.5 cells instead of 3,
    fewer along the chords of the side and corner rows): fewer candidates, every one within
    ``radius`` still visited, the sums in the table's slot order.
    ``b`` is unused in 2D (loop it over 0 only).
    """
    three_d = dim == 3
    halves = subcells == 2

    @wp.func
    def row_visit(x_i: wp.vec3, c: wp.vec3i, a: int, b: int, cells: CellGrid, radius_sq: float) -> wp.vec4i:
        cell = cells.width
        dims = cells.dims
        if wp.static(three_d):
            # slow axes x, y; the row runs along z
            lo_x = float(c[0] + a) * cell
            lo_y = float(c[1] + b) * cell
            ex = wp.max(wp.max(lo_x - x_i[0], x_i[0] - (lo_x + cell)), 0.0)
            ey = wp.max(wp.max(lo_y - x_i[1], x_i[1] - (lo_y + cell)), 0.0)
            cross = ex * ex + ey * ey
            if cross >= radius_sq:
                return wp.vec4i(0, 0, 0, 0)
            k0 = cell_key(wp.vec3i(c[0] + a, c[1] + b, c[2] - 1), dims)
            k1 = cell_key(wp.vec3i(c[0] + a, c[1] + b, c[2]), dims)
            k2 = cell_key(wp.vec3i(c[0] + a, c[1] + b, c[2] + 1), dims)
            if wp.static(halves):
                return merged_half_row(x_i[2], c[2], k0, k1, k2, cross, cells, radius_sq)
            e_lo = x_i[2] - float(c[2]) * cell  # to the own cell's faces along the row
            e_hi = float(c[2] + 1) * cell - x_i[2]
            return merged_row(k0, k1, k2, cross + e_lo * e_lo < radius_sq, cross + e_hi * e_hi < radius_sq,
                              cells.start, cells.end)
        else:
            # 2D: slow axis x; the row runs along y (z is one cell)
            lo_x = float(c[0] + a) * cell
            ex = wp.max(wp.max(lo_x - x_i[0], x_i[0] - (lo_x + cell)), 0.0)
            cross = ex * ex
            k0 = cell_key(wp.vec3i(c[0] + a, c[1] - 1, c[2]), dims)
            k1 = cell_key(wp.vec3i(c[0] + a, c[1], c[2]), dims)
            k2 = cell_key(wp.vec3i(c[0] + a, c[1] + 1, c[2]), dims)
            if wp.static(halves):
                if cross >= radius_sq:
                    return wp.vec4i(0, 0, 0, 0)
                return merged_half_row(x_i[1], c[1], k0, k1, k2, cross, cells, radius_sq)
            e_lo = x_i[1] - float(c[1]) * cell
            e_hi = float(c[1] + 1) * cell - x_i[1]
            return merged_row(k0, k1, k2, cross + e_lo * e_lo < radius_sq, cross + e_hi * e_hi < radius_sq,
                              cells.start, cells.end)

    return row_visit


@functools.lru_cache(maxsize=None)
def adapted_row_visit_func(dim: int, cell_lengths: bool):
    """The adapted-h traversal as rows: ``(lo_a, hi_a, lo_b, hi_b)`` of row ``(a, b)`` of the
    ``(2 reach + 1)^d`` block around cell ``c`` (``a`` along x, ``b`` along y in 3D, 0 in 2D).

    The generalisation of :func:`row_visit_func` to ``reach`` cells each way: a row is the
    ``2 reach + 1`` cells along the key's fastest axis (z in 3D, y in 2D), contiguous in the sorted
    arrays, so 3D reads ``(2 reach + 1)^2`` ranges instead of ``(2 reach + 1)^3`` cells (2D:
    ``2 reach + 1`` instead of its square). ``bound`` [m] bounds every cell's reach radius for this
    particle (``support * max(h_i, cells.h_top[0])``, the largest length present this sub-step; own
    radius for wall tables): a row whose cross-section lies beyond it is skipped without a read,
    and only its cells within it along the row are looked at, so the traversal follows the lengths
    present, not the bound ``reach`` was sized for. Each cell of the row is in reach when its box lies
    within ``support * max(h_i, cells.h_max[key])`` of ``x_i`` (``cell_lengths``; the pair rule
    r < kappa max(h_i, h_j)) or within ``support * h_i`` (``cell_lengths`` False: wall tables, own-
    radius queries); the range runs from the first to the last non-empty cell in reach, so a cell
    out of reach between two in reach adds candidates whose every term is exactly zero (the pair
    kernels test the pair rule): the same sums as cell by cell, in row order. Two ranges where the
    hash table wraps inside the row (rows of ``2 reach + 1 <= dims`` cells wrap at most once).
    """
    three_d = dim == 3

    @wp.func
    def adapted_row_visit(x_i: wp.vec3, h_i: float, c: wp.vec3i, a: int, b: int, reach: int, cells: CellGrid,
                          support: float, bound: float) -> wp.vec4i:
        cell = cells.width
        dims = cells.dims
        fast = int(1)
        cc = wp.vec3i(c[0] + a, c[1], c[2])
        if wp.static(three_d):
            fast = 2
            cc = wp.vec3i(c[0] + a, c[1] + b, c[2])
        # squared distance from x_i to the row's cross-section (the slow axes)
        cross = float(0.0)
        for ax in range(3):
            if ax != fast:
                lo = float(cc[ax]) * cell
                e = wp.max(wp.max(lo - x_i[ax], x_i[ax] - (lo + cell)), 0.0)
                cross += e * e
        lo_a = int(0)
        hi_a = int(0)
        lo_b = int(0)
        hi_b = int(0)
        f_lo = c[fast] - reach
        f_hi = c[fast] + reach
        if reach > 1:  # (a row of three is cheaper to test cell by cell)
            if cross >= bound * bound:  # no cell of the row lies within the bound
                f_hi = f_lo - 1
            else:
                # the row's cells within the bound along the fast axis (widened by 0.1%: a
                # superset, the per-cell test below decides)
                rr = 1.001 * wp.sqrt(bound * bound - cross)
                f_lo = wp.max(f_lo, int(wp.floor((x_i[fast] - rr) / cell)))
                f_hi = wp.min(f_hi, int(wp.floor((x_i[fast] + rr) / cell)))
        r_own = support * h_i
        n_fast = dims[fast]
        first = wrap(c[fast] - reach, n_fast)
        got_a = int(0)
        got_b = int(0)
        for f in range(f_lo, f_hi + 1):
            cc[fast] = f
            key = cell_key(cc, dims)
            s = slot_int(cells.start, key)
            e_ = slot_int(cells.end, key)
            if e_ > s:
                lo_f = float(f) * cell
                ef = wp.max(wp.max(lo_f - x_i[fast], x_i[fast] - (lo_f + cell)), 0.0)
                r = r_own
                if wp.static(cell_lengths):
                    r = support * wp.max(h_i, slot_float(cells.h_max, key))
                if cross + ef * ef < r * r:
                    if wrap(f, n_fast) >= first:  # before the table wraps
                        if got_a == 0:
                            lo_a = s
                            got_a = 1
                        hi_a = e_
                    else:
                        if got_b == 0:
                            lo_b = s
                            got_b = 1
                        hi_b = e_
        return wp.vec4i(lo_a, hi_a, lo_b, hi_b)

    return adapted_row_visit


@functools.lru_cache(maxsize=None)
def candidate_count_kernel(dim: int, rows: bool, subcells: int = 1):
    """Candidates each particle's fixed-h traversal visits (3^d cells, or the pruned rows of
    :func:`row_visit_func` with ``subcells``) and how many of them lie within ``radius``: the
    benchmark's candidates-per-neighbour figure."""
    row_visit = row_visit_func(dim, subcells)
    three_d = dim == 3

    @wp.kernel(module="unique", enable_backward=False)
    def candidate_count(xh: wp.array(dtype=wp.vec4), cells: CellGrid, radius: float,
                        counts: wp.array(dtype=wp.vec2i)):
        k = wp.tid()
        q = xh[k]
        x_i = wp.vec3(q[0], q[1], q[2])
        c = cell_of(x_i, 1.0 / cells.width)
        visited = int(0)
        inside = int(0)
        rb = int(0)
        if wp.static(three_d):
            rb = 1
        if wp.static(rows):
            for a in range(-1, 2):
                for b in range(-rb, rb + 1):
                    r = row_visit(x_i, c, a, b, cells, radius * radius)
                    visited += (r[1] - r[0]) + (r[3] - r[2])
                    for j in range(r[0], r[1]):
                        s = xh[j]
                        if wp.length(x_i - wp.vec3(s[0], s[1], s[2])) < radius:
                            inside += 1
                    for j in range(r[2], r[3]):
                        s = xh[j]
                        if wp.length(x_i - wp.vec3(s[0], s[1], s[2])) < radius:
                            inside += 1
        else:
            for dz in range(-rb, rb + 1):
                for dy in range(-1, 2):
                    for dx in range(-1, 2):
                        key = cell_key(c + wp.vec3i(dx, dy, dz), cells.dims)
                        visited += cells.end[key] - cells.start[key]
                        for j in range(cells.start[key], cells.end[key]):
                            s = xh[j]
                            if wp.length(x_i - wp.vec3(s[0], s[1], s[2])) < radius:
                                inside += 1
        counts[k] = wp.vec2i(visited, inside)

    return candidate_count
