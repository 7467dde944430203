# SPDX-License-Identifier: Apache-2.0
"""Time-step limits and symplectic Euler integration, all on the device.

The step size lives in a one-element device array so that a frame's sub-steps run without
host synchronisation (and can be captured in a CUDA graph): ``choose_time_step`` reads the
maxima that the force and integration kernels reduce atomically, and clamps the step so the
last sub-step of a frame lands exactly on the frame's end time.
"""

import math

import warp as wp

# indices into the `limits` array
A_MAX_SQ = wp.constant(0)  # max |a|^2 over fluid particles this step [m^2/s^4]
V_MAX_SQ = wp.constant(1)  # max |v|^2 after the last integration [m^2/s^2]
H_MIN = wp.constant(2)  # smallest smoothing length this step [m] (h0 while h is fixed)

# indices into the `dt_stats` array
DT_MIN = wp.constant(0)
DT_MAX = wp.constant(1)
DT_SUM = wp.constant(2)
STEPS = wp.constant(3)
CFL_LIMITED = wp.constant(4)
FORCE_LIMITED = wp.constant(5)
VISCOUS_LIMITED = wp.constant(6)
FRAME_LIMITED = wp.constant(7)
USER_LIMITED = wp.constant(8)
V_PEAK_SQ = wp.constant(9)  # max |v|^2 over the sub-steps since the statistics were reset [m^2/s^2]
DT_STATS_SIZE = 10


@wp.func
def cfl_time_step(h: float, c0: float, v_max: float, cfl: float) -> float:
    # Courant condition dt <= C h / (c0 + |v|_max)
    return cfl * h / (c0 + v_max)


@wp.func
def force_time_step(h: float, a_max: float, factor: float) -> float:
    # body-force condition dt <= C sqrt(h / |a|_max)
    return factor * wp.sqrt(h / wp.max(a_max, 1.0e-12))


@wp.func
def viscous_time_step(h: float, nu: float, factor: float) -> float:
    # viscous diffusion condition dt <= C h^2 / nu
    return factor * h * h / wp.max(nu, 1.0e-12)


LENGTH_CHUNK = 256  # the smallest chunk of length_extremes_chunks (partial buffers: n / 256 entries)
LENGTH_LANES = 256  # lanes of each block of the length extremes' tiled launches (CUDA; one on the CPU)


def length_chunk(n: int) -> int:
    """Lengths per block of :func:`length_extremes_chunks` for n particles: about sqrt(n) (and at
    least ``LENGTH_CHUNK``), so that neither a chunk nor the list of chunks is long (~1,000 each at 1M)."""
    return max(LENGTH_CHUNK, int(math.ceil(math.sqrt(max(n, 1)))))


@wp.func
def strided_extremes(h: wp.array(dtype=float), lo: int, hi: int, lane: int, lanes: int) -> wp.vec2:
    # (min, max) of h[lo + lane], h[lo + lane + lanes], ... below hi, starting from h[lo] (in range
    # for every lane, so a lane with no entry of its own adds nothing new)
    e = wp.vec2(h[lo], h[lo])
    for i in range(lo + lane, hi, lanes):
        v = h[i]
        e = wp.vec2(wp.min(e[0], v), wp.max(e[1], v))
    return e


@wp.func
def block_extremes(e: wp.vec2) -> wp.vec2:
    # the (min, max) over the block's lanes (every lane must call it)
    lo = wp.tile_min(wp.tile(e[0]))
    hi = wp.tile_max(wp.tile(e[1]))
    return wp.vec2(wp.tile_extract(lo, 0), wp.tile_extract(hi, 0))


@wp.kernel
def length_extremes_chunks(h: wp.array(dtype=float), n: int, chunk: int, partial: wp.array(dtype=wp.vec2)):
    """(min, max) of h over chunk t = [t chunk, (t + 1) chunk) of the first n lengths [m]. Launched
    ``wp.launch_tiled(dim=chunks, block_dim=LENGTH_LANES)``: a block per chunk, its lanes striding
    through it (coalesced loads; one thread per chunk took 0.06 ms at 1M on an H200), the lanes'
    extremes reduced by ``wp.tile_min`` / ``wp.tile_max``. No atomics (N atomics on one address
    serialise on CUDA). On the CPU one lane walks the chunk. Exact: min and max round nothing."""
    t, lane = wp.tid()
    lo = t * chunk
    e = block_extremes(strided_extremes(h, lo, wp.min(lo + chunk, n), lane, wp.block_dim()))
    if lane == 0:
        partial[t] = e


@wp.kernel
def length_extremes_reduce(partial: wp.array(dtype=wp.vec2), chunks: int, limits: wp.array(dtype=float),
                           h_top: wp.array(dtype=float)):
    """One block (``wp.launch_tiled(dim=1, block_dim=LENGTH_LANES)``): limits[H_MIN] = the smallest
    length (it sets the step, not the bound) and h_top[0] = the largest (the adapted-h rows trim by
    it), from the chunks' extremes, its lanes striding through them."""
    t, lane = wp.tid()
    lanes = wp.block_dim()
    e = partial[0]
    for k in range(lane, chunks, lanes):
        p = partial[k]
        e = wp.vec2(wp.min(e[0], p[0]), wp.max(e[1], p[1]))
    e = block_extremes(e)
    if lane == 0:
        limits[H_MIN] = e[0]
        h_top[0] = e[1]


@wp.func
def stiffness_time_step(time_scale: float, factor: float) -> float:
    # a force term's own dynamics: dt <= C tau, tau = 1/sqrt(k) of a spring k [1/s^2] or 1/k_v of a
    # velocity gain k_v [1/s], so omega dt and k_v dt stay <= C (< 1: explicit Euler stays stable)
    return factor * time_scale


@wp.kernel
def choose_time_step(
    limits: wp.array(dtype=float),
    term_time_scale: wp.array(dtype=float),
    c0: float,
    nu: float,
    cfl: float,
    force_factor: float,
    viscous_factor: float,
    dt_user_max: float,
    time: wp.array(dtype=wp.float64),
    t_end_arr: wp.array(dtype=wp.float64),
    dt: wp.array(dtype=float),
    dt_stats: wp.array(dtype=float),
    h_reset: float,
):
    """One thread: dt = min(CFL, force, viscous, user cap, time left in the frame), each
    limit at the smallest smoothing length of the step; the force limit also holds the force
    terms' own time scale ``term_time_scale[0]`` [s] (their shortest declared
    ``ForceTerm.time_scale``, +inf without one; :func:`stiffness_time_step` with
    ``force_factor``, at most 1/2, so a gain times dt stays below 1). Resets the maxima for the
    next step, and
    limits[H_MIN] to ``h_reset`` [m] (h0 for fixed h, the bound h_max with adapted h, where
    :func:`length_extremes_reduce` sets it next step)."""
    h_min = limits[H_MIN]
    dt_cfl = cfl_time_step(h_min, c0, wp.sqrt(limits[V_MAX_SQ]), cfl)
    dt_force = wp.min(force_time_step(h_min, wp.sqrt(limits[A_MAX_SQ]), force_factor),
                      stiffness_time_step(term_time_scale[0], wp.min(force_factor, 0.5)))
    dt_visc = viscous_time_step(h_min, nu, viscous_factor)
    step = wp.min(wp.min(dt_cfl, dt_force), wp.min(dt_visc, dt_user_max))
    which = int(0)
    if step == dt_force:
        which = 1
    if step == dt_visc:
        which = 2
    if step == dt_user_max:
        which = 4
    t_end = t_end_arr[0]
    left = t_end - time[0]
    t_new = time[0] + wp.float64(step)
    if wp.float64(step) >= left:
        step = float(wp.max(left, wp.float64(0.0)))
        t_new = t_end  # land exactly on the frame's end
        which = 3
    elif wp.float64(2.0 * step) > left:
        step = float(wp.float64(0.5) * left)  # two equal steps instead of a full one and a sliver
        t_new = time[0] + wp.float64(step)
    dt[0] = step
    if step > 0.0:
        time[0] = t_new
        dt_stats[DT_MIN] = wp.min(dt_stats[DT_MIN], step)
        dt_stats[DT_MAX] = wp.max(dt_stats[DT_MAX], step)
        dt_stats[DT_SUM] = dt_stats[DT_SUM] + step
        dt_stats[STEPS] = dt_stats[STEPS] + 1.0
        dt_stats[CFL_LIMITED + which] = dt_stats[CFL_LIMITED + which] + 1.0
    dt_stats[V_PEAK_SQ] = wp.max(dt_stats[V_PEAK_SQ], limits[V_MAX_SQ])
    limits[A_MAX_SQ] = 0.0
    limits[V_MAX_SQ] = 0.0
    limits[H_MIN] = h_reset


# CUDA (sm_80 and later): the largest of the warp's active lanes' values on its lowest active lane,
# -1 on the others. A non-negative float's bits order as an unsigned integer does, so one
# __reduce_max_sync on the bits gives it (a NaN's bits exceed +inf's: a NaN still wins). Elsewhere
# (the CPU, older cards) every thread keeps its own value.
_WARP_MAX_TO_LEADER = """
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 800)
    const unsigned int active = __activemask();
    const unsigned int best = __reduce_max_sync(active, __float_as_uint(value));
    return ((threadIdx.x & 31u) == (unsigned int)(__ffs(active) - 1)) ? __uint_as_float(best) : -1.0f;
#else
    return value;
#endif
"""


@wp.func_native(_WARP_MAX_TO_LEADER)
def warp_max_to_leader(value: float) -> float:
    """The largest ``value`` (>= 0, or NaN) of the warp's active lanes on one lane, -1 on the rest (CUDA)."""
    ...


@wp.func
def raise_running_max(values: wp.array(dtype=float), k: int, value: float):
    """values[k] = max(values[k], value) for ``value`` >= 0 (a squared norm) or NaN, atomically, with
    one atomic per warp at most: a pass over N particles raises one running maximum, and N atomics on
    one address serialise (the symplectic Euler pass took 0.12-0.14 ms at 1M particles on an H100 and an
    H200 for 60 MB of loads and stores, with a plain read skipping the atomics that could not raise it).
    The warp's largest value goes to the atomic (``warp_max_to_leader``; every thread's own on the
    CPU), and only where a plain read shows it above what is stored. The maximum is the same whichever
    threads write; a NaN still goes to the atomic, as before."""
    top = warp_max_to_leader(value)
    if not (top < 0.0):  # this warp's leader (CUDA), every thread (CPU); a NaN too
        if not (top <= values[k]):
            wp.atomic_max(values, k, top)


@wp.kernel
def symplectic_euler(
    a: wp.array(dtype=wp.vec3),
    dt: wp.array(dtype=float),
    box_lo: wp.vec3,
    box_hi: wp.vec3,
    v: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
    limits: wp.array(dtype=float),
    wall_hits: wp.array(dtype=wp.int32),
):
    """v += a dt; x += v dt; then keep x inside [box_lo, box_hi] (no leaks, ever).

    The clamp is a safety net behind the wall particles: a particle that would cross a wall
    is put back on it with its normal velocity removed, and counted in ``wall_hits``.
    Use +-inf bounds for open sides.
    """
    i = wp.tid()
    step = dt[0]
    v_i = v[i] + a[i] * step
    x_i = x[i] + v_i * step
    hit = int(0)
    for k in range(3):
        if x_i[k] < box_lo[k]:
            x_i[k] = box_lo[k]
            v_i[k] = wp.max(v_i[k], 0.0)
            hit = 1
        if x_i[k] > box_hi[k]:
            x_i[k] = box_hi[k]
            v_i[k] = wp.min(v_i[k], 0.0)
            hit = 1
    v[i] = v_i
    x[i] = x_i
    if hit != 0:
        wp.atomic_add(wall_hits, 0, 1)
    speed_sq = wp.dot(v_i, v_i)
    if not wp.isfinite(speed_sq):  # a NaN would be lost by atomic_max: +inf stops the clock (dt = 0)
        speed_sq = wp.inf
    raise_running_max(limits, V_MAX_SQ, speed_sq)


@wp.kernel
def damp_velocities(factor: float, v: wp.array(dtype=wp.vec3)):
    """v *= factor (settling a resting body before a shot)."""
    i = wp.tid()
    v[i] = v[i] * factor


@wp.kernel
def integrate_density(drho: wp.array(dtype=float), dt: wp.array(dtype=float), rho: wp.array(dtype=float)):
    """rho += (d rho/dt) dt, the continuity density integrated with the positions (explicit Euler,
    rates from the step's start); bounded below by 1e-3 of its value so a violent step cannot
    make it zero or negative."""
    i = wp.tid()
    r = rho[i]
    rho[i] = wp.max(r + drho[i] * dt[0], 1.0e-3 * r)


@wp.kernel
def reinit_flag(counter: wp.array(dtype=wp.int32), every: int, flag: wp.array(dtype=wp.int32)):
    """flag[0] = 1 on every ``every``-th call (the density re-initialisation's sub-steps), else 0;
    the count lives on the device so captured graphs keep the rhythm."""
    n = counter[0]
    flag[0] = 0
    if every > 0:
        if n % every == 0:
            flag[0] = 1
    counter[0] = n + 1


@wp.func
def gravity_ramp_factor(t: wp.float64, duration: wp.float64) -> wp.float64:
    # g(t)/g = (1 + sin(pi (t/T - 1/2))) / 2 for t < T, else 1 (Adami et al. 2012, section 4.1)
    if t >= duration:
        return wp.float64(1.0)
    s = wp.max(t, wp.float64(0.0)) / duration - wp.float64(0.5)
    return wp.float64(0.5) * (wp.float64(1.0) + wp.sin(wp.float64(3.141592653589793) * s))


@wp.kernel
def ramp_gravity(time: wp.array(dtype=wp.float64), duration: wp.float64, g_full: wp.vec3d,
                 gravity_now: wp.array(dtype=wp.vec3)):
    """``gravity_now[0] = g_full gravity_ramp_factor(t, T)`` at the device clock ``time[0]``
    [s]: the g of this sub-step, read by the pair passes and force terms, so the ramp runs
    inside captured CUDA graphs. Computed in float64, stored as float32."""
    f = gravity_ramp_factor(time[0], duration)
    gravity_now[0] = wp.vec3(wp.float32(g_full[0] * f), wp.float32(g_full[1] * f), wp.float32(g_full[2] * f))
