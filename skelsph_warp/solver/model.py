# SPDX-License-Identifier: Apache-2.0
"""The model of a run: :class:`FluidParams` (physics and numerics, validated at construction),
the limits of its fields (:data:`FLUID_LIMITS`), and what the solver derives from it before it
allocates anything: the lattice sum S (``lattice_density_factor``, for m = rho0 dx^d / S), the
pressure-gradient moment M (``lattice_gradient_moment``) and the solver's frame origin
(``scene_origin``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .. import _validate
from ..eos import EOS_NAMES, eos_stiffness
from ..kernels import boundary as bk
from ..kernels import forces as fk
from ..kernels.smoothing import KERNEL_NAMES, SUPPORT
from ..scene import Scene

DENSITY_MODES = ("summation", "continuity")
WALL_VELOCITIES = ("rest", "no_slip")
WALL_SUMS = ("auto", "gather", "scatter")
NEIGHBOR_SEARCHES = ("cells", "hashgrid")
PAIR_LANE_COUNTS = (1, 2, 4, 8, 16, 32, 64)  # lanes per particle FluidParams.pair_lanes takes besides "auto"
#: pair_lanes "auto": on CUDA, scenes of fewer particles (the capacity at construction) than this
#: run AUTO_PAIR_LANES lanes per particle in the fixed-h summation passes; larger ones fill the card
#: with one lane. The crossover measured on an H100 (benchmarks/NOTES.md, "Lanes per particle:
#: the crossover"): 32 lanes 0.65x one lane's step at 10,648 particles, 1.24x at 28,830
PAIR_LANES_BELOW = 20_000
AUTO_PAIR_LANES = 32
DEFAULT_SMOOTHING_RATIO = {"cubic": 1.2, "wendland": 1.5}  # h/dx giving <1% lattice density error

#: (lo, hi) of each numeric :class:`FluidParams` field, inclusive (0 where 0 is allowed): what a
#: float32 run can represent and what is physical. Tait's B = rho0 c0^2 / gamma and the
#: rho^gamma of a compressed particle stay far inside float32 (rho0 c0^2 <= 1e16); c0 <= 1e5 m/s
#: and k <= 1e10 m^2/s^2 (c <= 1e5 m/s) are beyond any liquid's sound speed; |g| <= 1e4 m/s^2 per
#: component; a step cap of 1 ns or more, ramps up to 1e6 s. The scene file's ``[fluid]`` keys
#: are checked against the same table (``skelsph_warp.config``).
FLUID_LIMITS = {
    "smoothing_ratio": (0.5, 10.0),
    "rest_density": (1.0e-3, 1.0e6),
    "gamma": (1.0, 20.0),
    "sound_speed": (1.0e-3, 1.0e5),
    "linear_stiffness": (1.0e-6, 1.0e10),
    "kinematic_viscosity": (0.0, 1.0e4),
    "artificial_viscosity": (0.0, 10.0),
    "smagorinsky_constant": (0.0, 1.0),
    "gravity": (0.0, 1.0e4),
    "max_dt": (1.0e-9, 1.0e3),
    "gravity_ramp": (0.0, 1.0e6),
    "density_diffusion": (0.0, 1.0),
    "density_reinit_every": (0, 2**31 - 1),
}


def _bounded(name: str, value, allow_zero: bool = False) -> float:
    lo, hi = FLUID_LIMITS[name]
    return _validate.positive(name, value, allow_zero=allow_zero, lo=lo, hi=hi)


#: ``FluidParams.row_subcells`` where it is None, by dimension: half-cell rows in 3D (a fifth fewer
#: candidates; the CPU step 7-14 % faster at 1e4-1e5; benchmarks/NOTES.md "row sub-cells"), whole
#: cells in 2D (faster there too, 6-8 %, but the 2D validation tables were made with them)
DEFAULT_ROW_SUBCELLS = {2: 1, 3: 2}


@dataclass
class FluidParams:
    """Physics and numerics of a WCSPH run (SI units).

    Attributes:
        kernel: Smoothing kernel, ``"cubic"`` or ``"wendland"``.
        smoothing_ratio: eta = h0/dx; default 1.2 (cubic) or 1.5 (Wendland), the ratios at
            which a lattice sums to rho0 within 1%.
        rest_density: rho0 [kg/m^d].
        eos: ``"tait"`` (eq. 2.16) or ``"linear"`` (eq. 2.15).
        gamma: Tait exponent (7 for water).
        sound_speed: c0 [m/s]; default 10x the scene's expected top speed.
        linear_stiffness: k of eq. (2.15) [m^2/s^2]; default c0^2.
        viscosity: ``"none"``, ``"laminar"`` (eq. 2.17, kinematic nu), ``"artificial"`` (Monaghan alpha)
            or ``"laminar_sps"`` (laminar nu plus the Smagorinsky sub-particle-scale eddy viscosity
            nu_t = (C_s dx)^2 |S| of Dalrymple & Rogers 2006, ``kernels/turbulence.py``; cell
            search, summation density and fixed h only).
        kinematic_viscosity: nu [m^2/s] for ``"laminar"`` and ``"laminar_sps"``.
        smagorinsky_constant: C_s of ``"laminar_sps"`` (0.12, DualSPHysics' value).
        artificial_viscosity: alpha for ``"artificial"``; 0.1, chosen by the 2D dam-break
            front error (benchmarks/NOTES.md).
        gravity: (gx, gy[, gz]) [m/s^2]; y is up.
        clamp_negative_pressure: Clamp p >= 0 (free-surface treatment, see module doc).
        cfl: Courant factor of dt <= cfl h/(c0 + |v|).
        force_factor: factor of dt <= f sqrt(h/|a|).
        viscous_factor: factor of dt <= f h^2/nu.
        max_dt: Optional user cap on dt [s].
        initial_pressure: ``"hydrostatic"`` (default) compresses each vertical column of the
            initial fluid to the density its weight gives under the EOS, so a resting body
            starts in equilibrium (with a ``gravity_ramp`` the weight at t = 0 is zero, so
            nothing is compressed); ``"zero"`` starts at rest density (the column then falls
            by ~g H/c0^2 of its height and rings acoustically).
        gravity_ramp: T [s]: gravity rises smoothly from 0 to g over the first T seconds,
            g (1 + sin(pi (t/T - 1/2))) / 2 (Adami et al. 2012; PySPH's hydrostatic tank), so a
            body at rest settles without a start-up shock or damping; 0 (default): full g
            from t = 0. Use it with ``initial_pressure="zero"`` (the ramp compresses the
            fluid itself). The ramp runs on the device (``kernels.integrate.ramp_gravity`` at
            the start of each sub-step, from the device clock), so its sub-steps are captured in
            CUDA graphs like any other; plug-ins read the ramped g from ``sim.gravity_array``.
        neighbor_search: ``"cells"`` (default): the pair passes read cell-sorted copies of the
            particle data (``kernels/cells.py``); ``"hashgrid"``: they gather through
            ``wp.HashGrid`` queries (the reference). Same pairs, same results up to summation order.
        density: ``"summation"`` (default): rho from eq. (2.4) each step, in a pass of its own
            before the forces; ``"continuity"``: rho integrated from eq. (2.18) in the force pass
            (one pair pass per step, ``neighbor_search="cells"`` only), with delta-SPH diffusion
            and optional re-initialisation. See ``docs/density.md`` for when each is right.
        density_diffusion: delta of the delta-SPH term (Molteni & Colagrossi 2009, hydrostatic
            part removed as Fourtakas et al. 2019) for ``"continuity"``; 0.1 as DualSPHysics; 0 off.
        density_reinit_every: ``"continuity"``: every n-th sub-step (the first included) the
            densities are reset by a Shepard filter (Colagrossi & Landrini 2003); 0 = only at the
            first sub-step.
        wall_velocity: what the viscous term (laminar or artificial) sees of a wall particle:
            ``"rest"`` (default) its own velocity, zero, so the fluid's velocity falls to zero over
            the wall layers and the wall's friction depends on h and on the layers' depth;
            ``"no_slip"``: the fluid's velocity mirrored through the wall, u_b = -sum_f u_f W_bf /
            sum_f W_bf (Adami, Hu & Adams 2012, eqs. 22-23), so the velocity interpolated across
            the face vanishes at the face (a no-slip wall; one gather over the wall particles per
            sub-step, ``neighbor_search="cells"`` only). Static walls only. See
            ``docs/validation.md`` for what it does to the dam break.
        wall_sums: how the walls' Adami et al. (2012) eq. 27 sums are made in the cell path:
            ``"scatter"`` from the density pass by atomics (fluid particles near walls only),
            ``"gather"`` by one pass over the wall particles after it (no atomics), ``"auto"``
            (default) gather on CUDA, where a warp's atomics on one wall particle serialise, and
            scatter on the CPU, where the gather's visit of every wall particle (most of them far
            from any fluid) costs more (measured: ``benchmarks/NOTES.md`` v9). The same sums either
            way, to float rounding. The HashGrid path always scatters.
        fast_math: on CUDA, build the cell pair passes (density, forces, continuity, the walls'
            gathers) with approximate division, square root and pow (nvcc's ``--use_fast_math``:
            a few ulp per operation, denormals flushed to zero) instead of IEEE-rounded ones. The
            pair loops divide several times per pair, and the IEEE forms also cost registers.
            Default on; off reproduces the IEEE arithmetic (the CPU build ignores the option:
            its results are the same either way). Speed and error of both: ``benchmarks/NOTES.md``.
        thin_walls: in scenes with colliders, a wall particle interacts only with fluid on its own
            side, n_w . (x_f - x_w) > 0 (density, Adami sums, forces), so a wall thinner than the
            kernel support neither leaks nor averages the pressures of its two sides. Default on;
            scenes without colliders never build it (``docs/colliders.md``).
        collider_safety_net: after each sub-step, put a particle that crossed into a collider's
            solid back on its surface (mesh query near colliders only; Coulomb friction of
            ``Collider.friction``), counted in ``stats()["collider_corrections"]``. Default on.
        active_wall_list: list the wall particles with fluid within reach after each cell sort
            and run the walls' gathers (Adami sums, no-slip velocities) over that list only
            (``kernels/wall_activity.py``; three more launches a sub-step): True, False, or
            ``"auto"`` (default): on where the walls' gather runs several lanes per wall particle
            (``pair_lanes`` > 1: an idle wall particle would hold a whole block of lanes), off
            otherwise. On an H200 with one lane the gather over the list took as long as over every
            wall particle (an idle wall particle's rows are empty cells, cheap to read) while the
            list cost 0.066 ms a sub-step at 1M particles; the small scene of 32 lanes was measured
            with the list (``benchmarks/NOTES.md``, "GPU at 3ceb536"). The results are the same
            either way, bit for bit: an unlisted wall particle is read by no fluid particle.
        pair_lanes: lanes (threads) per particle in the fixed-h summation pair passes of the cell
            path (density with its EOS and wall scatter, the walls' gather of their Adami sums, the
            forces): L lanes share one particle's candidates (lane l takes every L-th slot of each
            row) and their partial sums are added with ``wp.tile_sum`` before the particle's
            epilogue, so a small scene puts L times more threads on the card. ``"auto"`` (default):
            ``AUTO_PAIR_LANES`` (32, one warp per particle) on CUDA where the capacity at construction
            is below ``PAIR_LANES_BELOW`` (20,000 particles) and the lengths are fixed, else 1; an integer
            of ``PAIR_LANE_COUNTS`` sets it (1: one lane, the sums bit-identical to the solver before
            the option). The sums run in another order with L > 1 (float rounding, about 1e-6
            relative). On the CPU a tiled launch runs one lane per particle (unless
            ``wp.config.enable_cpu_blocks`` is set: cooperative fibers, slower there), so ``"auto"``
            keeps one lane there. Summation density, ``neighbor_search="cells"`` and fixed h only
            (an explicit L > 1 with adapted lengths is refused when the simulation specialises its
            passes). Measured: ``benchmarks/NOTES.md``.
        row_subcells: 1, 2 or None (default: ``DEFAULT_ROW_SUBCELLS``, 2 in 3D and 1 in 2D): the
            fixed-h pair passes (density, forces, continuity, Shepard, SPS, the walls' Adami gather;
            the no-slip velocity gather reads the adapted rows either way)
            read each row of three cells along the rows' axis (z in 3D, y in 2D) trimmed by whole
            cells (1) or by half-cells (2: the cell tables are sorted by half-cell and keep each
            cell's split, ``kernels/cells.py``), which visits about a fifth fewer candidates per
            neighbour (3D dam break at 1M: 4.89 -> 3.95 a neighbour; ``benchmarks/NOTES.md``,
            "row sub-cells"). The neighbours found are the same; the order of the sums within a cell
            changes, so 1 and 2 agree to float rounding, not bit for bit (1 is the path of the
            solver before the option). Costs one int32 per cell-table slot of the fluid's and the
            walls' tables (8 MiB each in 3D, 4 MiB in 2D). Adapted-h passes read whole cells
            either way; ``neighbor_search="hashgrid"`` reads no rows, so None means 1 there (2 is
            refused). The value a run uses: ``Simulation.row_subcells``.
        calibrate_pressure_gradient: divide the pair pressure force by M
            (:func:`lattice_gradient_moment`), the share of -grad p / rho that the symmetric form
            of eq. (2.14) recovers on the rest lattice: with M < 1 a resting column needs a
            pressure gradient 1/M steeper to hold its weight (the bottom of a 2D tank read 0.7%
            high with either kernel). A constant, so momentum stays exactly conserved; it is exact
            on the lattice only (a disordered neighbourhood has its own M). Default off.
    """

    kernel: str = "cubic"
    smoothing_ratio: float | None = None
    rest_density: float = 1000.0
    eos: str = "tait"
    gamma: float = 7.0
    sound_speed: float | None = None
    linear_stiffness: float | None = None
    viscosity: str = "artificial"
    kinematic_viscosity: float = 1.0e-6
    artificial_viscosity: float = 0.1
    smagorinsky_constant: float = 0.12
    gravity: tuple = (0.0, -9.81, 0.0)
    clamp_negative_pressure: bool = True
    cfl: float = 0.25
    force_factor: float = 0.25
    viscous_factor: float = 0.125
    max_dt: float | None = None
    initial_pressure: str = "hydrostatic"
    gravity_ramp: float = 0.0
    neighbor_search: str = "cells"
    density: str = "summation"
    density_diffusion: float = 0.1
    density_reinit_every: int = 0
    wall_velocity: str = "rest"
    calibrate_pressure_gradient: bool = False
    wall_sums: str = "auto"
    pair_lanes: int | str = "auto"
    fast_math: bool = True
    row_subcells: int | None = None
    thin_walls: bool = True
    collider_safety_net: bool = True
    active_wall_list: bool | str = "auto"

    def __post_init__(self):
        _validate.choice("kernel", self.kernel, KERNEL_NAMES)
        if self.smoothing_ratio is None:
            self.smoothing_ratio = DEFAULT_SMOOTHING_RATIO[self.kernel]
        self.smoothing_ratio = _bounded("smoothing_ratio", self.smoothing_ratio)
        self.rest_density = _bounded("rest_density", self.rest_density)
        _validate.choice("eos", self.eos, EOS_NAMES)
        self.gamma = _bounded("gamma", self.gamma)
        if self.sound_speed is not None:
            self.sound_speed = _bounded("sound_speed", self.sound_speed)
        if self.linear_stiffness is not None:
            self.linear_stiffness = _bounded("linear_stiffness", self.linear_stiffness)
        _validate.choice("viscosity", self.viscosity, fk.VISCOSITY_MODELS)
        self.kinematic_viscosity = _bounded("kinematic_viscosity", self.kinematic_viscosity, allow_zero=True)
        self.artificial_viscosity = _bounded("artificial_viscosity", self.artificial_viscosity, allow_zero=True)
        self.smagorinsky_constant = _bounded("smagorinsky_constant", self.smagorinsky_constant)
        g = np.asarray(self.gravity, dtype=np.float64).ravel()
        if g.size not in (2, 3) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity: expected 2 or 3 finite components, got {self.gravity!r}")
        g_max = FLUID_LIMITS["gravity"][1]
        if np.any(np.abs(g) > g_max):
            raise ValueError(f"gravity: each component must lie in [{-g_max:g}, {g_max:g}] m/s^2, got {self.gravity!r}")
        self.gravity = tuple(_validate.finite("gravity", c) for c in g)
        self.cfl = _validate.in_range("cfl", self.cfl, 1e-6, 1.0)
        self.force_factor = _validate.in_range("force_factor", self.force_factor, 1e-6, 1.0)
        self.viscous_factor = _validate.in_range("viscous_factor", self.viscous_factor, 1e-6, 1.0)
        if self.max_dt is not None:
            self.max_dt = _bounded("max_dt", self.max_dt)
        _validate.choice("initial_pressure", self.initial_pressure, ("hydrostatic", "zero"))
        self.gravity_ramp = _bounded("gravity_ramp", self.gravity_ramp, allow_zero=True)
        _validate.choice("neighbor_search", self.neighbor_search, NEIGHBOR_SEARCHES)
        _validate.choice("density", self.density, DENSITY_MODES)
        if self.density == "continuity" and self.neighbor_search != "cells":
            raise ValueError('density: "continuity" runs in the cell-list pair pass only; '
                             f'set neighbor_search = "cells" (got {self.neighbor_search!r})')
        self.density_diffusion = _bounded("density_diffusion", self.density_diffusion, allow_zero=True)
        every = self.density_reinit_every
        if isinstance(every, bool) or not isinstance(every, (int, float, np.integer, np.floating)) \
                or not math.isfinite(every) or not float(every).is_integer() or every < 0 \
                or every > FLUID_LIMITS["density_reinit_every"][1]:
            raise ValueError(f"density_reinit_every: expected an integer in [0, 2^31 - 1], got "
                             f"{self.density_reinit_every!r}")
        self.density_reinit_every = int(self.density_reinit_every)
        _validate.choice("wall_velocity", self.wall_velocity, WALL_VELOCITIES)
        _validate.choice("wall_sums", self.wall_sums, WALL_SUMS)
        lanes = self.pair_lanes
        if lanes != "auto" and (isinstance(lanes, bool) or not isinstance(lanes, (int, np.integer))
                                or int(lanes) not in PAIR_LANE_COUNTS):
            raise ValueError(f'pair_lanes: expected "auto" or one of {", ".join(map(str, PAIR_LANE_COUNTS))}, '
                             f"got {lanes!r}")
        if lanes != "auto":
            self.pair_lanes = int(lanes)
            if self.pair_lanes > 1 and (self.density != "summation" or self.neighbor_search != "cells"):
                raise ValueError(f'pair_lanes: {self.pair_lanes} lanes per particle run in the cell path\'s summation '
                                 f'passes only; set density = "summation" and neighbor_search = "cells" (got '
                                 f'{self.density!r}, {self.neighbor_search!r}) or pair_lanes = 1')
        self.fast_math = _validate.boolean("fast_math", self.fast_math)
        if self.row_subcells is not None:
            self.row_subcells = _validate.integer_choice("row_subcells", self.row_subcells, (1, 2))
            if self.row_subcells == 2 and self.neighbor_search != "cells":
                raise ValueError(f"row_subcells: 2 trims the rows of the cell path's pair passes; neighbor_search "
                                 f"{self.neighbor_search!r} reads none (set neighbor_search = \"cells\" or leave "
                                 "row_subcells unset)")
        self.thin_walls = _validate.boolean("thin_walls", self.thin_walls)
        self.collider_safety_net = _validate.boolean("collider_safety_net", self.collider_safety_net)
        if not (isinstance(self.active_wall_list, str) and self.active_wall_list == "auto"):
            if not isinstance(self.active_wall_list, (bool, np.bool_)):
                raise ValueError(f"active_wall_list: expected true, false or \"auto\", got {self.active_wall_list!r}")
            self.active_wall_list = bool(self.active_wall_list)
        self.calibrate_pressure_gradient = _validate.boolean("calibrate_pressure_gradient",
                                                             self.calibrate_pressure_gradient)
        if self.wall_velocity == "no_slip" and self.neighbor_search != "cells":
            raise ValueError('wall_velocity: "no_slip" runs in the cell-list pair passes only; '
                             f'set neighbor_search = "cells" (got {self.neighbor_search!r})')



def pair_lanes_for(params: FluidParams, cuda: bool, adaptive: bool, capacity: int) -> int:
    """Lanes per particle of the fixed-h summation pair passes (``FluidParams.pair_lanes``) for a
    run with ``capacity`` particle slots on a CUDA device (``cuda``) or the CPU; ``adaptive``: the
    lengths vary (the cell traversal visits more than one cell each way). Raises ValueError naming
    ``pair_lanes`` where an explicit L > 1 meets adapted lengths."""
    lanes = params.pair_lanes
    if lanes == "auto":
        small = capacity < PAIR_LANES_BELOW
        return AUTO_PAIR_LANES if (cuda and small and not adaptive
                                   and params.density == "summation" and params.neighbor_search == "cells") else 1
    if lanes > 1 and adaptive:
        raise ValueError(f"pair_lanes: {lanes} lanes per particle need fixed smoothing lengths (this run adapts "
                         "them); set pair_lanes = 1 or \"auto\"")
    return lanes


def _lattice_offsets(dim: int, smoothing_ratio: float) -> np.ndarray:
    reach = bk.lattice_offsets_extent(smoothing_ratio, SUPPORT)
    axes = [np.arange(-reach, reach + 1, dtype=np.float64)] * dim
    offsets = np.zeros(((2 * reach + 1) ** dim, 3), np.float32)
    offsets[:, :dim] = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    return offsets


def _lattice_reduce(kernel_factory, kernel: str, dim: int, smoothing_ratio: float) -> float:
    offsets = _lattice_offsets(dim, smoothing_ratio)
    cpu = wp.get_device("cpu")
    out = wp.zeros(1, dtype=float, device=cpu)
    wp.launch(kernel_factory(kernel, dim), len(offsets),
              inputs=[wp.array(offsets, dtype=wp.vec3, device=cpu), float(smoothing_ratio), 1.0],
              outputs=[out], device=cpu)
    return float(out.numpy()[0])


def lattice_density_factor(kernel: str, dim: int, smoothing_ratio: float) -> float:
    """S = dx^d sum_j W(|x_j|, h) over an infinite lattice of spacing dx, h = ratio dx: what
    a lattice of rest mass rho0 dx^d sums to, in units of rho0 (kernels/boundary.py)."""
    return _lattice_reduce(bk.lattice_sum_kernel, kernel, dim, smoothing_ratio)


def lattice_gradient_moment(kernel: str, dim: int, smoothing_ratio: float) -> float:
    """M = (dx^d / S) sum_j (x_j - x_i)_x dW_ij/dx_i over the lattice, V_j = dx^d / S the volume
    of the calibrated mass at rest: the share of -grad p / rho that the symmetric pressure term
    of eq. (2.14) gives a lattice under a linear pressure field (1 for the continuous kernel;
    values per kernel and ratio in docs/validation.md)."""
    moment = _lattice_reduce(bk.lattice_gradient_moment_kernel, kernel, dim, smoothing_ratio)
    return moment / lattice_density_factor(kernel, dim, smoothing_ratio)


#: the longest frame interval (advance) and settling time (settle) [s]: beyond them the run has
#: nothing physical left to show, and a clock at 1e6 s still resolves a 1e-10 s step in float64
MAX_FRAME_DT = 1.0e6
MAX_SETTLE = 1.0e6

# the solver works in a frame around the scene when float32 positions would resolve less
# than this fraction of dx at the scene's farthest coordinate
FRAME_PRECISION = 1.0e-3


def scene_origin(scene: Scene) -> np.ndarray:
    """(3,) float64 origin of the solver's frame [m]: ``scene.origin`` if given, else 0 when
    float32 resolves the scene to ``FRAME_PRECISION`` dx, else the domain centre (or the
    initial fluid's bounding-box centre without walls)."""
    origin = np.zeros(3)
    if getattr(scene, "origin", None) is not None:
        origin[: scene.dim] = scene.origin
        return origin
    pts = [scene.positions]
    if scene.walls != "none":
        pts += [scene.domain_lo[None], scene.domain_hi[None]]
    pts = np.concatenate(pts) if sum(len(q) for q in pts) else np.zeros((1, scene.dim))
    far = float(np.abs(pts).max())
    if far * np.finfo(np.float32).eps <= FRAME_PRECISION * scene.dx:
        return origin
    if scene.walls != "none":
        centre = 0.5 * (scene.domain_lo + scene.domain_hi)
        if scene.walls != "box":
            centre[1] = scene.domain_lo[1]  # an open box or floor: the floor height
        if scene.walls == "floor":
            centre = np.where(np.arange(scene.dim) == 1, centre, 0.5 * (pts.min(0) + pts.max(0)))
    else:
        centre = 0.5 * (pts.min(0) + pts.max(0))
    origin[: scene.dim] = centre
    return origin


@dataclass(frozen=True)
class DerivedModel:
    """What a :class:`FluidParams` and a scene's spacing fix before anything is allocated
    (:func:`derive_model`; ``Simulation.model``).

    Attributes:
        dim: 2 or 3.
        dx: particle spacing [m].
        h0: reference smoothing length, ``smoothing_ratio`` dx [m].
        support: kernel support kappa, in units of h.
        lattice_sum: S, what a rest lattice of spacing dx sums to in units of rho0.
        particle_mass: m = rho0 dx^d / S [kg] (the lattice then sums to rho0 exactly).
        pressure_scale: 1/M of the symmetric pressure term on that lattice with
            ``calibrate_pressure_gradient``, else 1.
        c0: the sound speed [m/s]: ``sound_speed``, else 10x the scene's expected top speed.
        eos_stiffness: Tait's B [Pa] or the linear k [m^2/s^2] (``eos.eos_stiffness``).
        origin: (3,) float64 [m]: the solver's frame origin (:func:`scene_origin`).
    """

    dim: int
    dx: float
    h0: float
    support: float
    lattice_sum: float
    particle_mass: float
    pressure_scale: float
    c0: float
    eos_stiffness: float
    origin: np.ndarray


def derive_model(scene: Scene, p: FluidParams) -> DerivedModel:
    """The :class:`DerivedModel` of ``scene`` with ``p`` (the lattice reductions run on the CPU)."""
    dim = scene.dim
    lattice_sum = lattice_density_factor(p.kernel, dim, p.smoothing_ratio)
    c0 = p.sound_speed if p.sound_speed is not None else 10.0 * scene.expected_max_speed
    return DerivedModel(
        dim=dim, dx=scene.dx, h0=p.smoothing_ratio * scene.dx, support=SUPPORT, lattice_sum=lattice_sum,
        # m = rho0 dx^d / S: the lattice of spacing dx then sums to rho0 exactly (kernels/boundary.py)
        particle_mass=p.rest_density * scene.dx**dim / lattice_sum,
        # 1/M of the symmetric pressure term on that lattice (calibrate_pressure_gradient), else 1
        pressure_scale=(1.0 / lattice_gradient_moment(p.kernel, dim, p.smoothing_ratio)
                        if p.calibrate_pressure_gradient else 1.0),
        c0=c0, eos_stiffness=eos_stiffness(p.eos, p.rest_density, c0, p.gamma, p.linear_stiffness),
        origin=scene_origin(scene))
