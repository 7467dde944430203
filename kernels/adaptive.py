# SPDX-License-Identifier: Apache-2.0
"""Adaptive kernel lengths on Warp: AKDE (seed section 2.5) and the thesis' skeletal weights
(section 4.4).

AKDE, one pass each, all on the device (no host read inside a step):

1. pilot density rho~_i = sum_j m_j W(r_ij, h0), eq. (2.19)/(4.3): in a solver on cell passes
   :func:`pilot_density_cells_kernel` over the solver's cell sort (fixed-h rows at h0); else the
   summation kernel of ``kernels/density.py`` run with every h = h0 on a grid of its own (or
   :func:`scatter_density_kernel`);
2. log rho~_i (float64; written by the cell pilot itself, else by ``store_log_density``),
   reduced by ``wp.utils.array_sum`` into a 1-element device array, so log g = mean log rho~ of
   eq. (2.21) stays on the device;
3. ``akde_length_kernel`` reads that sum and sets h_i = clamp(lambda_i h0, h_min, h_max) with
   lambda_i = k (rho~_i / g)^(-alpha), eq. (2.20), counting the clamped particles;
4. the density is recomputed with the new lengths and the symmetrised kernel, eqs. (2.22)-(2.23).

Skeletal particles (the thesis' own rule): ``skeletal_length_kernel(reading)`` sets
h_new = w_r w_d h (reading A) or (w_r + w_d) h (reading B, the literal text), eq. (4.6), with the
density weight w_d = k (rho~_i / rho~_s)^(-alpha), eqs. (4.4)-(4.5), and the contour weight w_r
of eq. (4.2) from the signed distances between the kernel's circumference (radius kappa*h by
default) and the particle's level contour (packed CSR on device); then relaxes,
h <- h + beta (h_new - h). The bare map (beta = 1) has slope -1 in h wherever the contour has
points on both sides of the circumference and cycles; see ``skelsph_warp/adaptive.py``.

Neighbour search with varying h: :func:`scatter_density_kernel` is the exact alternative to
the fixed-radius gather (design option (a)): particle i queries its own support kappa*h_i only,
keeps the half 1/2 m_j W(r, h_i) of every pair and adds the mirror half 1/2 m_i W(r, h_i) to j
by an atomic add. The sum is exact; its float rounding depends on the (device) order of the
atomics.
"""

import functools
import math

import warp as wp

from .bundles import CellGrid, GridParticles, SortedParticles, Walls
from .cells import cell_key, cell_of, visit_plan_func
from .density import density_contribution
from .slot_loads import slot_float, slot_vec3
from .smoothing import pair_within_support, smoothing_kernel
from .traversal import cell_pair_traversal_func, own_radius_row_func, slot_rows_func, slots_func

# slots of the int32 counter array every adaptation kernel writes
CLAMPED_AT_MIN = 0
CLAMPED_AT_MAX = 1
ADAPTED = 2
COUNTER_SIZE = 3


@wp.func
def log_geometric_mean(log_density_sum: wp.float64, count: int) -> float:
    # log g = (1/N) sum_b log rho~_b, eq. (2.21)
    return float(log_density_sum / wp.float64(count))


@wp.func
def akde_bandwidth_factor(pilot_density: float, log_g: float, k: float, alpha: float) -> float:
    # lambda_i = k (rho~_i / g)^(-alpha), eq. (2.20); in logs so that no ratio under/overflows
    return k * wp.exp(-alpha * (wp.log(pilot_density) - log_g))


@wp.func
def neighbor_mean_density(density_sum: float, count: int, own_density: float) -> float:
    # rho_s = (1/|N|) sum_{b in N} rho~_b, eq. (4.5); a particle without neighbours compares to itself
    if count == 0:
        return own_density
    return density_sum / float(count)


@wp.func
def density_weight(density: float, neighbor_mean: float, k: float, alpha: float) -> float:
    # w_d = k (rho_i / rho_s)^(-alpha), eq. (4.4)
    return k * wp.pow(density / neighbor_mean, -alpha)


@wp.func
def signed_contour_distance(center: wp.vec3, contour_point: wp.vec3, circumference: float) -> float:
    # r_i > 0 where the contour lies outside the kernel's circumference, r_i < 0 inside (eq. 4.2)
    return wp.length(contour_point - center) - circumference


@wp.func
def mean_contour_offset(positive_sum: float, positive_count: int, negative_sum: float, negative_count: int) -> float:
    # (1/P) sum_{r>0} r + (1/N) sum_{r<0} r, the bracket of eq. (4.2); an empty side adds 0
    mean_positive = float(0.0)
    mean_negative = float(0.0)
    if positive_count > 0:
        mean_positive = positive_sum / float(positive_count)
    if negative_count > 0:
        mean_negative = negative_sum / float(negative_count)
    return mean_positive + mean_negative


@wp.func
def contour_weight_product(offset: float, circumference: float) -> float:
    # w_r = 1 + (1/h) (mean_P r + mean_N r), eq. (4.2) reading A; h the thesis' influence radius
    return 1.0 + offset / circumference


@wp.func
def contour_weight_sum(offset: float, circumference: float) -> float:
    # w_r = (1/h) (mean_P r + mean_N r), eq. (4.2) reading B (the literal one); h the influence radius
    return offset / circumference


@wp.func
def adapted_length_product(w_r: float, w_d: float, h: float) -> float:
    # h_new = w_r w_d h, eq. (4.6) reading A
    return w_r * w_d * h


@wp.func
def adapted_length_sum(w_r: float, w_d: float, h: float) -> float:
    # h_new = (w_r + w_d) h, eq. (4.6) reading B
    return (w_r + w_d) * h


@wp.func
def relaxed_length(h: float, h_new: float, beta: float) -> float:
    # h <- h + beta (h_new - h): damped eq. (4.6) (our departure: the bare map cycles, slope -1)
    return h + beta * (h_new - h)


@wp.func
def bounded_length(h: float, h_min: float, h_max: float, counters: wp.array(dtype=wp.int32)) -> float:
    # clamp to [h_min, h_max] and count the particles that hit a bound; NaN (never expected) -> h_max
    if h < h_min:
        wp.atomic_add(counters, CLAMPED_AT_MIN, 1)
        return h_min
    if h <= h_max:
        return h
    wp.atomic_add(counters, CLAMPED_AT_MAX, 1)
    return h_max


# module="unique": each mode compiles only the kernels it launches
@wp.kernel(module="unique")
def store_log_density(rho: wp.array(dtype=float), log_rho: wp.array(dtype=wp.float64)):
    """log rho~_i in float64, the summand of eq. (2.21), for ``wp.utils.array_sum``."""
    i = wp.tid()
    log_rho[i] = wp.log(wp.float64(rho[i]))


@functools.lru_cache(maxsize=None)
def akde_length_kernel(select_by_neighbors: bool, select_by_density: bool):
    """h_i = clamp(lambda_i h0) (eq. 2.20) on every particle, or only on the sparse ones.

    With neither selector the kernel adapts every particle (mode ``all``). With a selector
    (mode ``sparse``) a particle is adapted only when it has fewer than ``min_neighbors``
    neighbours within kappa*h0, and/or its pilot density lies below ``density_fraction * g``;
    the others keep h0. The selectors are compile-time, so an unused test costs nothing.
    """
    selective = select_by_neighbors or select_by_density

    @wp.kernel(module="unique")
    def akde_lengths(
        pilot_density: wp.array(dtype=float),
        log_density_sum: wp.array(dtype=wp.float64),
        count: int,
        neighbor_count: wp.array(dtype=wp.int32),
        min_neighbors: int,
        log_density_fraction: float,
        h0: float,
        k: float,
        alpha: float,
        h_min: float,
        h_max: float,
        h: wp.array(dtype=float),
        counters: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        log_g = log_geometric_mean(log_density_sum[0], count)
        rho_i = pilot_density[i]
        adapt = True
        if wp.static(selective):
            adapt = False
            if wp.static(select_by_neighbors):
                if neighbor_count[i] < min_neighbors:
                    adapt = True
            if wp.static(select_by_density):
                if wp.log(rho_i) < log_density_fraction + log_g:
                    adapt = True
        if adapt:
            h[i] = bounded_length(akde_bandwidth_factor(rho_i, log_g, k, alpha) * h0, h_min, h_max, counters)
            if wp.static(selective):
                wp.atomic_add(counters, ADAPTED, 1)  # mode "all" adapts all n: no count needed
        else:
            h[i] = h0

    return akde_lengths


READINGS = ("product", "sum")


@wp.func
def in_contour_band(offset: float, circumference: float, band: float) -> bool:
    # the thesis' distance criterion (section 6.2): the contour point lies within band*H of the circumference
    return wp.abs(offset) <= band * circumference


@wp.struct
class NeighborDensities:
    """What a skeletal particle's own-radius visit for eq. (4.5) reads."""

    x_i: wp.vec3  # [m]
    i: int  # the particle (no self pair)
    radius: float  # kappa h_i [m]
    particles: SortedParticles
    order: wp.array(dtype=wp.int32)  # sorted slot -> particle
    pilot_density: wp.array(dtype=float)  # [kg/m^d], the caller's order


@wp.struct
class NeighborMarks:
    """What marking a skeletal particle's neighbourhood reads and writes."""

    x_i: wp.vec3  # [m]
    radius: float  # kappa h_i [m]
    particles: SortedParticles
    order: wp.array(dtype=wp.int32)  # sorted slot -> particle
    need: wp.array(dtype=wp.int32)  # set to 1 for the particles within the radius
    part: int  # this thread's share of a row: every MARK_PARTS-th slot from the part's own


#: threads a row of a skeletal neighbourhood's marks is shared among (flags only: any order is exact)
MARK_PARTS = 4


@wp.struct
class NeighborDensitySum:
    """sum_j rho~_j over the neighbours j != i within the radius, and their count."""

    density_sum: float
    neighbors: int


@wp.func
def add_neighbor_density(ctx: NeighborDensities, slot: int, acc: NeighborDensitySum) -> NeighborDensitySum:
    j = ctx.order[slot]
    q = ctx.particles.xh[slot]
    if j != ctx.i:
        if wp.length(wp.vec3(q[0], q[1], q[2]) - ctx.x_i) < ctx.radius:
            acc.density_sum = acc.density_sum + ctx.pilot_density[j]
            acc.neighbors = acc.neighbors + 1
    return acc


@wp.func
def mark_neighbor(ctx: NeighborMarks, slot: int, acc: int) -> int:
    q = ctx.particles.xh[slot]
    if wp.length(wp.vec3(q[0], q[1], q[2]) - ctx.x_i) < ctx.radius:
        ctx.need[ctx.order[slot]] = 1
    return acc


@wp.func
def mark_neighbors_of_row(ctx: NeighborMarks, r: wp.vec4i, acc: int) -> int:
    # the row's two ranges, every MARK_PARTS-th slot from ctx.part on
    for seg in range(2):
        for slot in range(r[2 * seg] + ctx.part, r[2 * seg + 1], MARK_PARTS):
            acc = mark_neighbor(ctx, slot, acc)
    return acc


@wp.struct
class SkeletalSupports:
    """What an own-radius visit of the skeletal particles over the solver's cell sort reads: the
    sorted fluid and its cells, the positions ``x`` [m] in the caller's order, each skeletal slot's
    particle id ``skeletal_index`` (-1: unused) and length ``slot_h`` [m], and kappa ``support``."""

    particles: SortedParticles
    cells: CellGrid
    x: wp.array(dtype=wp.vec3)
    skeletal_index: wp.array(dtype=wp.int32)
    slot_h: wp.array(dtype=float)
    support: float


def skeletal_supports(particles, cells, x, skeletal_index, slot_h, support: float) -> SkeletalSupports:
    """The :class:`SkeletalSupports` bundle of one launch."""
    sk = SkeletalSupports()
    sk.particles, sk.cells, sk.x = particles, cells, x
    sk.skeletal_index, sk.slot_h, sk.support = skeletal_index, slot_h, float(support)
    return sk


@functools.lru_cache(maxsize=None)
def skeletal_neighbor_rows_kernel(dim: int):
    """Eq. (4.5)'s neighbour sums of each skeletal particle s, one row at a time: thread (s, row)
    writes ``row_density[s * rows + row]`` = sum of rho~_j and ``row_count[...]`` = the count of the
    particles j != i within kappa ``slot_h[s]`` in own-radius row ``row`` of the solver's cell sort
    (:func:`kernels.traversal.own_radius_row_func`, ``rows`` =
    ``kernels.traversal.own_radius_rows(dim, cells.reach)``). :func:`skeletal_length_kernel` with
    ``on_cells`` adds them up in row order: the rows of a few dozen skeletal particles spread over
    as many threads as there are rows, instead of one thread walking some thousand candidates."""
    neighbor_row = own_radius_row_func(dim, slot_rows_func(add_neighbor_density))

    @wp.kernel(module="unique", enable_backward=False)
    def skeletal_neighbor_rows(
        sk: SkeletalSupports,
        pilot_density: wp.array(dtype=float),
        rows: int,
        row_density: wp.array(dtype=float),
        row_count: wp.array(dtype=wp.int32),
    ):
        s, row = wp.tid()
        i = sk.skeletal_index[s]
        if i < 0:
            return
        x_i = sk.x[i]
        radius = sk.support * sk.slot_h[s]
        ctx = NeighborDensities(x_i=x_i, i=i, radius=radius, particles=sk.particles, order=sk.cells.order,
                                pilot_density=pilot_density)
        sums = neighbor_row(ctx, NeighborDensitySum(density_sum=float(0.0), neighbors=int(0)), x_i, radius, sk.cells,
                            row)
        row_density[s * rows + row] = sums.density_sum
        row_count[s * rows + row] = sums.neighbors

    return skeletal_neighbor_rows


@functools.lru_cache(maxsize=None)
def skeletal_length_kernel(reading: str, banded: bool = False, node_bounds: bool = False, on_cells: int = 0):
    """One thread per skeletal particle s: the relaxed eq. (4.6), h of the previous step.

    ``reading`` picks how the garbled eqs. (4.2)/(4.6) are read (compile time, no branch per
    particle): ``"product"`` (A) h_new = w_r w_d h with w_r = 1 + (1/H)(mean_P r + mean_N r);
    ``"sum"`` (B, the literal text) h_new = (w_r + w_d) h with w_r = (1/H)(mean_P r + mean_N r).
    H = ``circumference`` * h is the radius of the kernel's circumference (the thesis' h is the
    influence radius: kappa*h for our kernels, or h itself with factor 1), r_i = |c_i - x_s| - H.
    The length then moves part way, h <- h + ``beta`` (h_new - h), and is clamped.

    ``slot_h[s]`` carries the length from step to step (it belongs to the skeleton node, so a
    re-chosen particle inherits it); the neighbours of eq. (4.5) are the particles j != i within
    the current support kappa*h: queried on the HashGrid ``grid``, or with ``on_cells`` (the
    dimension, 2 or 3; 0: HashGrid) the ``rows`` per-row sums ``row_density`` / ``row_count`` that
    :func:`skeletal_neighbor_rows_kernel` left from own-radius rows of the solver's cell sort, added
    in row order (the same neighbours; float32 summation order by row). Contour points of slot s: ``contour_start[s]:contour_start[s+1]``.
    A slot whose index is -1 (path guiding: no particle captured yet) is skipped and keeps its length;
    where two slots hold one particle, the lower slot's length is the particle's.

    ``banded`` (compile time; the thesis' future-work distance criterion, section 6.2): only the
    contour points within ``band`` * H of the circumference (|r_i| <= band H) enter eq. (4.2), and
    a slot with none of its points in the band keeps its length (w_d is not applied either, and
    it is not counted as adapted). With every point in the band this is the unbanded kernel.
    ``node_bounds`` (compile time): slot s is clamped to [h_min, max(h_min, min(h_max,
    node_h_max[s]))], per-node upper bounds from the key-frames' contours (item 7c).
    """
    if reading not in READINGS:
        raise ValueError(f"reading: expected one of {READINGS}, got {reading!r}")
    product = reading == "product"
    cells_dim = int(on_cells)  # 0: HashGrid queries on ``grid``; 2 or 3: the row sums over ``cells`` (that dimension)

    @wp.kernel(module="unique", enable_backward=False)  # (no adjoint of the rows' in-place index writes)
    def skeletal_lengths(
        grid: wp.uint64,
        particles: SortedParticles,
        cells: CellGrid,
        x: wp.array(dtype=wp.vec3),
        pilot_density: wp.array(dtype=float),
        support: float,
        skeletal_index: wp.array(dtype=wp.int32),
        contour_start: wp.array(dtype=wp.int32),
        contour_points: wp.array(dtype=wp.vec3),
        k: float,
        alpha: float,
        circumference: float,
        beta: float,
        band: float,
        node_h_max: wp.array(dtype=float),
        h_min: float,
        h_max: float,
        rows: int,
        row_density: wp.array(dtype=float),
        row_count: wp.array(dtype=wp.int32),
        slot_h: wp.array(dtype=float),
        h: wp.array(dtype=float),
        counters: wp.array(dtype=wp.int32),
    ):
        s = wp.tid()
        i = skeletal_index[s]
        if i < 0:
            return
        x_i = x[i]
        h_i = slot_h[s]
        rho_i = pilot_density[i]

        radius = support * h_i
        density_sum = float(0.0)
        neighbors = int(0)
        if wp.static(cells_dim == 0):
            for j in wp.hash_grid_query(grid, x_i, radius):
                if j != i:
                    if wp.length(x[j] - x_i) < radius:
                        density_sum += pilot_density[j]
                        neighbors += 1
        else:  # the rows' sums of skeletal_neighbor_rows_kernel, in row order
            for row in range(rows):
                density_sum += row_density[s * rows + row]
                neighbors += row_count[s * rows + row]
        w_d = density_weight(rho_i, neighbor_mean_density(density_sum, neighbors, rho_i), k, alpha)

        big_h = circumference * h_i
        positive_sum = float(0.0)
        negative_sum = float(0.0)
        positive_count = int(0)
        negative_count = int(0)
        in_band = int(0)
        for m in range(contour_start[s], contour_start[s + 1]):
            r = signed_contour_distance(x_i, contour_points[m], big_h)
            if wp.static(banded):
                if not in_contour_band(r, big_h, band):
                    continue
                in_band += 1
            if r > 0.0:
                positive_sum += r
                positive_count += 1
            elif r < 0.0:
                negative_sum += r
                negative_count += 1
        h_new = w_d * h_i  # no contour: the neutral w_r (1 in A, 0 in B) leaves w_d alone
        if contour_start[s + 1] > contour_start[s]:
            offset = mean_contour_offset(positive_sum, positive_count, negative_sum, negative_count)
            if wp.static(product):
                h_new = adapted_length_product(contour_weight_product(offset, big_h), w_d, h_i)
            else:
                h_new = adapted_length_sum(contour_weight_sum(offset, big_h), w_d, h_i)
        adapt = True
        if wp.static(banded):
            if contour_start[s + 1] > contour_start[s] and in_band == 0:
                adapt = False  # the circumference is far from every contour point: keep the length
        upper = h_max
        if wp.static(node_bounds):
            upper = wp.max(h_min, wp.min(h_max, node_h_max[s]))
        h_next = h_i
        if adapt:
            h_next = bounded_length(relaxed_length(h_i, h_new, beta), h_min, upper, counters)
            wp.atomic_add(counters, ADAPTED, 1)
        slot_h[s] = h_next
        # two nodes may hold one particle (a control's nearest-particle choice on a coarse
        # fluid): the lowest slot writes h, so the result does not depend on thread order
        first = int(1)
        for e in range(s):
            if skeletal_index[e] == i:
                first = 0
        if first == 1:
            h[i] = h_next

    return skeletal_lengths


@wp.kernel(module="unique")
def mark_skeletal_neighborhoods(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    skeletal_index: wp.array(dtype=wp.int32),
    slot_h: wp.array(dtype=float),
    support: float,
    need: wp.array(dtype=wp.int32),
):
    """need[j] = 1 for each skeletal particle and the particles within its support: the only
    pilot densities ``skeletal_length_kernel`` reads (``need`` zeroed before the launch)."""
    s = wp.tid()
    i = skeletal_index[s]
    if i < 0:
        return
    need[i] = 1
    x_i = x[i]
    radius = support * slot_h[s]
    for j in wp.hash_grid_query(grid, x_i, radius):
        if wp.length(x[j] - x_i) < radius:
            need[j] = 1


@functools.lru_cache(maxsize=None)
def mark_skeletal_neighborhoods_cells_kernel(dim: int):
    """:func:`mark_skeletal_neighborhoods` over the solver's cell sort (own-radius rows of
    :func:`kernels.traversal.own_radius_row_func`): ``need[j] = 1`` for each skeletal particle and the particles
    within its support kappa * ``slot_h[s]``. Launched over ``(skeletal particles,
    kernels.traversal.own_radius_rows(dim, cells.reach), MARK_PARTS)`` threads, a share of one row
    each (every ``MARK_PARTS``-th slot of it): a few dozen skeletal particles' whole neighbourhoods,
    one thread each, would leave a GPU almost idle while each walks some thousand candidates in turn
    (a thread a row still took 0.05 ms at 1M on an H200, 64 points x 25 rows). Flags only, so the
    shares' order does not matter."""
    mark_row = own_radius_row_func(dim, mark_neighbors_of_row)

    @wp.kernel(module="unique", enable_backward=False)
    def mark_skeletal_neighborhoods_cells(
        sk: SkeletalSupports,
        need: wp.array(dtype=wp.int32),
    ):
        s, row, part = wp.tid()
        i = sk.skeletal_index[s]
        if i < 0:
            return
        if row == 0 and part == 0:
            need[i] = 1
        x_i = sk.x[i]
        radius = sk.support * sk.slot_h[s]
        ctx = NeighborMarks(x_i=x_i, radius=radius, particles=sk.particles, order=sk.cells.order, need=need,
                            part=part)
        mark_row(ctx, int(0), x_i, radius, sk.cells, row)  # (the flags are its output)

    return mark_skeletal_neighborhoods_cells


KNN_RADIUS_DOUBLINGS = 8  # the search radius grows from kappa*h0 up to 2^8 kappa*h0


@wp.func
def knn_density(mass: float, neighbors: int, distance: float, unit_ball_volume: float, dim: int) -> float:
    # rho~_i = K m_i / (V_d r_K^d), the K-nearest-neighbour density (Loftsgaarden & Quesenberry
    # 1965): a pilot for eq. (2.20) whose scale follows the local spacing, not a fixed h0
    return float(neighbors) * mass / (unit_ball_volume * wp.pow(distance, float(dim)))


@functools.lru_cache(maxsize=None)
def knn_pilot_density_kernel(dim: int, neighbors: int):
    """The kNN pilot rho~_i = K m_i / (V_d r_K,i^d), r_K,i the distance from i to its K-th
    nearest other particle (a pilot option of AKDE: ``AdaptiveSmoothing(pilot="knn")``).

    Each particle keeps its K smallest distances in a register vector (K compile-time, sorted by
    insertion) over a hash-grid query of radius kappa*h0; where fewer than K others lie within
    it, the radius doubles, at most ``KNN_RADIUS_DOUBLINGS`` times (then r_K is that last
    radius: such a particle is anyway far sparser than its neighbours' h_max bound allows).
    Wall particles are not counted (a particle at a wall looks sparser than with eq. 2.19).
    """
    vec_k = wp.types.vector(length=neighbors, dtype=float)
    unit_ball = math.pi if dim == 2 else 4.0 / 3.0 * math.pi

    @wp.kernel(module="unique")
    def knn_pilot_density(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),
        mass: wp.array(dtype=float),
        start_radius: float,
        rho: wp.array(dtype=float),
    ):
        i = wp.hash_grid_point_id(grid, wp.tid())
        x_i = x[i]
        radius = start_radius
        r_k = radius
        for _attempt in range(wp.static(KNN_RADIUS_DOUBLINGS + 1)):
            nearest = vec_k()
            for a in range(neighbors):
                nearest[a] = radius
            found = int(0)
            for j in wp.hash_grid_query(grid, x_i, radius):
                if j != i:
                    d = wp.length(x[j] - x_i)
                    if d < nearest[neighbors - 1]:
                        # insertion into the sorted K smallest
                        a = int(neighbors - 1)
                        for _shift in range(neighbors - 1):
                            if nearest[a - 1] > d:
                                nearest[a] = nearest[a - 1]
                                a -= 1
                            else:
                                break
                        nearest[a] = d
                        found += 1
            r_k = nearest[neighbors - 1]
            if found >= neighbors:
                break
            radius = 2.0 * radius
        rho[i] = knn_density(mass[i], neighbors, r_k, unit_ball, dim)

    return knn_pilot_density


@functools.lru_cache(maxsize=None)
def pilot_density_count_kernel(kernel_name: str, dim: int, walls: bool):
    """The pilot density rho~_i at h0 (eq. 2.19/4.3) and the number of fluid neighbours j != i
    within the support, in one gather (AKDE mode ``sparse`` selects by both).

    Same inputs as ``kernels.density.summation_density_kernel`` (``particles: GridParticles,
    walls: Walls``) plus ``support`` [h units]; outputs ``rho`` and ``count`` (N,) int32. rho~_i
    is summed in the same order as that kernel's, so it is the same float, and the count is
    ``kernels.neighbors.count_neighbors``' (pair rule of ``smoothing.pair_within_support``): one
    pass over the neighbours instead of two.
    """
    sk = smoothing_kernel(kernel_name, dim)
    w, w_ij = sk.w, sk.w_ij
    has_walls = walls

    @wp.kernel(module="unique")
    def pilot_density_count(
        particles: GridParticles,
        walls: Walls,
        support: float,
        rho: wp.array(dtype=float),
        count: wp.array(dtype=wp.int32),
    ):
        x = particles.x
        h = particles.h
        i = wp.hash_grid_point_id(particles.grid, wp.tid())
        x_i = x[i]
        h_i = h[i]
        rho_i = float(0.0)
        n = int(0)
        for j in wp.hash_grid_query(particles.grid, x_i, particles.radius):
            r = wp.length(x_i - x[j])
            h_j = h[j]
            rho_i += density_contribution(particles.mass[j], w_ij(r, h_i, h_j))
            if j != i and pair_within_support(r, h_i, h_j, support):
                n += 1
        if wp.static(has_walls):
            for b in wp.hash_grid_query(walls.grid, x_i, particles.radius):
                rho_i += density_contribution(walls.psi[b], w(wp.length(x_i - walls.x[b]), h_i))
        rho[i] = rho_i
        count[i] = n

    return pilot_density_count


@wp.struct
class PilotContext:
    """What the pilot density's range funcs read of particle i (sorted slot ``k``)."""

    x_i: wp.vec3  # [m]
    h0: float  # the pilot length [m]
    k: int  # own sorted slot (not counted as a neighbour)
    support: float  # kappa
    radius_sq: float  # (kappa h0)^2 [m^2]
    particles: SortedParticles
    walls: Walls


@wp.kernel
def list_needed_slots(particles: SortedParticles, cells: CellGrid, need: wp.array(dtype=wp.int32),
                      needed_count: wp.array(dtype=wp.int32), needed: wp.array(dtype=wp.int32)):
    """Append the sorted slots of the particles with ``need[i]`` != 0 to ``needed`` (``needed_count``
    zeroed before), a thread per sorted slot of the cell sort: the first slot of each cell's run
    (``cells.start``) appends the run's needed slots, in slot order, with one atomic. The list's order
    does not matter to the masked pilot (each thread writes its own particle); on the CPU it is the
    slots' order."""
    k = wp.tid()
    q = particles.xh[k]
    key = cell_key(cell_of(wp.vec3(q[0], q[1], q[2]), 1.0 / cells.width), cells.dims)
    if cells.start[key] != k:  # not the first slot of its cell's run
        return
    end = cells.end[key]
    run = int(0)
    for j in range(k, end):
        if need[cells.order[j]] != 0:
            run += 1
    if run == 0:
        return
    m = wp.atomic_add(needed_count, 0, run)
    for slot in range(k, end):
        if need[cells.order[slot]] != 0:
            needed[m] = slot
            m += 1


@functools.lru_cache(maxsize=None)
def pilot_density_cells_kernel(kernel_name: str, dim: int, walls: bool, count_neighbors: bool, log_density: bool,
                               masked: bool = False, fast_math: bool = False, row_subcells: int = 1,
                               compact: bool = False):
    """The pilot density rho~_i at h0 (eq. 2.19/4.3) over the solver's cell-sorted particles.

    Every pilot length is h0 and the cells are kappa h0 wide, so the fixed-h traversal of
    ``kernels/cells.py`` (3^(d-1) merged rows, :func:`kernels.cells.row_visit_func`) is exact
    whatever bound the adapted lengths have: no grid of its own, no HashGrid build. Thread k reads
    sorted slot k (``particles``, ``cells``: the sort of this sub-step, lengths ignored) and writes
    at particle ``cells.order[k]``: ``rho`` [kg/m^d]; with ``count_neighbors`` also ``count``, the
    fluid neighbours j != i within kappa h0 (AKDE mode ``sparse``); with ``log_density`` also
    ``log_rho`` = log rho~_i in float64, the summand of eq. (2.21) (what ``store_log_density``
    writes in a pass of its own). Walls (``walls``): ``psi_b W(r_ib, h0)``, as the HashGrid pilot.
    Same sums as :func:`pilot_density_count_kernel` / the HashGrid summation, in row order.
    ``masked`` (mode ``skeletal``): only the sorted slots of ``needed`` (the first ``needed_count[0]``,
    :func:`list_needed_slots`) are summed, thread t the slot ``needed[t]`` (both read only then): the
    needed particles side by side in the warps, where a launch over every slot with a test of
    ``need`` left most lanes of the warps it touched idle. ``fast_math``: CUDA's approximate arithmetic, as the solver's pair passes
    (``FluidParams.fast_math``; the float64 log is not affected). ``row_subcells`` 2: the table is
    sorted by half-cells (``SortedView.row_subcells``) and the rows trim by them; ``compact``: the
    fluid candidates tested into hit masks before their terms (``kernels.traversal.kept_slots_func``,
    ``SortedView.compact_pairs``). Neither changes the sums.
    """
    w = smoothing_kernel(kernel_name, dim).w
    visit_plan = visit_plan_func(dim, walls, False, False)  # own cell and near-wall flag; reach 1 below

    @wp.func
    def within_pilot_support(ctx: PilotContext, j: int, s: wp.vec4) -> bool:
        radius = ctx.support * ctx.h0
        return wp.length_sq(ctx.x_i - wp.vec3(s[0], s[1], s[2])) < radius * radius

    @wp.func
    def pilot_term(ctx: PilotContext, j: int, s: wp.vec4) -> wp.vec2:
        # (m_j W(r_ij, h0), 1 for a neighbour j != i): W vanishes beyond kappa h0, so the test
        # comes first (no square root, no mass load for the others)
        r = wp.sqrt(wp.length_sq(ctx.x_i - wp.vec3(s[0], s[1], s[2])))
        n = float(0.0)
        if wp.static(count_neighbors):
            if j != ctx.k:
                n = 1.0
        return wp.vec2(density_contribution(slot_float(ctx.particles.mass, j), w(r, ctx.h0)), n)

    pilot_range = slots_func(within_pilot_support, pilot_term, compact=compact)

    @wp.func
    def wall_pilot_range(ctx: PilotContext, lo: int, hi: int) -> float:
        rho = float(0.0)
        for b in range(lo, hi):
            r_sq = wp.length_sq(ctx.x_i - slot_vec3(ctx.walls.x, b))
            if r_sq < ctx.radius_sq:
                rho += density_contribution(slot_float(ctx.walls.psi, b), w(wp.sqrt(r_sq), ctx.h0))
        return rho

    @wp.func
    def pilot_rows(ctx: PilotContext, r: wp.vec4i, acc: wp.vec2) -> wp.vec2:
        # (rho, count): the row's two ranges summed first
        f = pilot_range(ctx, r[0], r[1])
        f += pilot_range(ctx, r[2], r[3])
        return acc + f

    @wp.func
    def wall_pilot_rows(ctx: PilotContext, r: wp.vec4i, acc: wp.vec2) -> wp.vec2:
        rho = acc[0]
        rho += wall_pilot_range(ctx, r[0], r[1])
        rho += wall_pilot_range(ctx, r[2], r[3])
        return wp.vec2(rho, acc[1])

    pilot_sums = cell_pair_traversal_func(dim, False, pilot_rows, wall_pilot_rows if walls else None,
                                          subcells=row_subcells)

    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": fast_math})
    def pilot_density_cells(
        particles: SortedParticles,
        cells: CellGrid,
        walls: Walls,
        h0: float,
        support: float,
        needed: wp.array(dtype=wp.int32),
        needed_count: wp.array(dtype=wp.int32),
        rho: wp.array(dtype=float),
        count: wp.array(dtype=wp.int32),
        log_rho: wp.array(dtype=wp.float64),
    ):
        k = wp.tid()
        if wp.static(masked):  # over the needed slots' list (list_needed_slots); past its count, nothing
            if k >= needed_count[0]:
                return
            k = needed[k]
        q = particles.xh[k]
        x_i = wp.vec3(q[0], q[1], q[2])
        t = visit_plan(x_i, h0, cells, walls, support)
        t.reach_z = wp.static(1 if dim == 3 else 0)  # every pilot length is h0: one cell each way
        radius_sq = support * support * h0 * h0
        ctx = PilotContext(x_i=x_i, h0=h0, k=k, support=support, radius_sq=radius_sq, particles=particles, walls=walls)
        sums = pilot_sums(ctx, wp.vec2(0.0), x_i, h0, t, cells, walls, support, radius_sq)
        rho_i = sums[0]
        n = sums[1]
        i = cells.order[k]
        rho[i] = rho_i
        if wp.static(count_neighbors):
            count[i] = int(n)
        if wp.static(log_density):
            log_rho[i] = wp.log(wp.float64(rho_i))

    return pilot_density_cells


@functools.lru_cache(maxsize=None)
def scatter_density_kernel(kernel_name: str, dim: int):
    """rho_i = sum_j m_j W_ij (eq. 2.23) by own-radius queries and mirror-half scatter.

    W_ij = 1/2 W(r, h_i) + 1/2 W(r, h_j); the first half vanishes beyond kappa*h_i, so
    particle i, querying only kappa*h_i, adds 1/2 m_j W(r, h_i) to rho_i and the mirror half
    1/2 m_i W(r, h_i) to rho_j (atomic). Every half of every pair is added exactly once, the
    self pair (j = i) gives m_i W(0, h_i). ``rho`` must be zeroed before the launch. The grid
    may have any cell size: a small cell (kappa*h0) keeps small-h particles cheap.
    """
    w = smoothing_kernel(kernel_name, dim).w
    support = smoothing_kernel(kernel_name, dim).support

    @wp.kernel(module="unique")
    def scatter_density(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        rho: wp.array(dtype=float),
    ):
        tid = wp.tid()
        i = wp.hash_grid_point_id(grid, tid)
        x_i = x[i]
        h_i = h[i]
        m_i = mass[i]
        radius = support * h_i
        own = float(0.0)
        for j in wp.hash_grid_query(grid, x_i, radius):
            r = wp.length(x_i - x[j])
            if r < radius:
                half = 0.5 * w(r, h_i)
                own += density_contribution(mass[j], half)
                wp.atomic_add(rho, j, density_contribution(m_i, half))
        wp.atomic_add(rho, i, own)

    return scatter_density


@functools.lru_cache(maxsize=None)
def lattice_density_kernel(kernel_name: str, dim: int):
    """Sample-point estimator f(y) = sum_j m_j W(|y - x_j|, h_j) on a regular lattice.

    Each sample j scatters its own kernel onto the lattice nodes inside its support (exact,
    cost ~ sum_j (kappa h_j / spacing)^d). Node (a, b, c) sits at ``origin + spacing * (a, b, c)``
    and is stored at ``out[(a * shape_y + b) * shape_z + c]``; ``out`` must be zeroed. A 2D
    lattice has shape_z = 1 and origin z = 0.
    """
    w = smoothing_kernel(kernel_name, dim).w
    support = smoothing_kernel(kernel_name, dim).support

    @wp.kernel(module="unique")
    def lattice_density(
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        origin: wp.vec3,
        spacing: float,
        shape_x: int,
        shape_y: int,
        shape_z: int,
        out: wp.array(dtype=float),
    ):
        j = wp.tid()
        x_j = x[j]
        h_j = h[j]
        m_j = mass[j]
        radius = support * h_j
        lo = wp.vec3i(
            wp.max(int(wp.ceil((x_j[0] - radius - origin[0]) / spacing)), 0),
            wp.max(int(wp.ceil((x_j[1] - radius - origin[1]) / spacing)), 0),
            wp.max(int(wp.ceil((x_j[2] - radius - origin[2]) / spacing)), 0),
        )
        hi = wp.vec3i(
            wp.min(int(wp.floor((x_j[0] + radius - origin[0]) / spacing)), shape_x - 1),
            wp.min(int(wp.floor((x_j[1] + radius - origin[1]) / spacing)), shape_y - 1),
            wp.min(int(wp.floor((x_j[2] + radius - origin[2]) / spacing)), shape_z - 1),
        )
        for a in range(lo[0], hi[0] + 1):
            for b in range(lo[1], hi[1] + 1):
                for c in range(lo[2], hi[2] + 1):
                    y = origin + spacing * wp.vec3(float(a), float(b), float(c))
                    r = wp.length(y - x_j)
                    if r < radius:
                        wp.atomic_add(out, (a * shape_y + b) * shape_z + c, density_contribution(m_j, w(r, h_j)))

    return lattice_density
