# SPDX-License-Identifier: Apache-2.0
"""Weakly-compressible SPH solver (seed thesis ch. II, eqs. 2.4 and 2.13-2.18).

Model / state / solver split in the manner of Newton:

- :class:`FluidParams` - the physics and numerics of a run, validated at construction;
- :class:`State` - the device arrays (positions, velocities, density, pressure, h, ...);
- :class:`Simulation` - owns both plus the neighbour grids, and steps them.

A step: build the hash grid -> (smoothing-length update hook) -> summation density with
walls (eq. 2.4/2.23) -> equation of state (eq. 2.15 or 2.16) -> pair accelerations
(pressure eq. 2.14, viscosity eq. 2.17 or Monaghan, walls, gravity) -> external force terms
(hooks, e.g. control) -> time-step choice on the device (CFL, force, viscous limits) ->
symplectic Euler with a no-leak wall clamp. With ``density="continuity"`` the density and
EOS pass goes: one pair pass gives the accelerations and d rho/dt of eq. (2.18) with delta-SPH
diffusion, and rho is integrated with the positions (``docs/density.md``).

Free surface: summation density underestimates density where the kernel is cut by the
surface, which gives negative Tait pressures that pull surface particles together
(tensile clumping). ``clamp_negative_pressure=True`` (default) sets p = max(p, 0); see
``tests/test_solver.py::test_negative_pressure_clamp`` for the measurement that chose it.

Boundaries (the tank and mesh colliders, ``skelsph_warp/boundary/``, ``docs/colliders.md``) are
one set of wall particles (:class:`~skelsph_warp.boundary.walls.WallSet`); particles that reach the
tank's walls through the clamp, or a collider through its safety net, are counted in
:meth:`Simulation.stats`.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np
import warp as wp

from .. import _validate
from .. import eos as eos_host
from ..contracts import ForceTerm, SmoothingUpdate, SortedView, WallView, check_plugin, declared
from ..kernels import boundary as bk
from ..kernels import bundles
from ..kernels import density as dk
from ..kernels import forces as fk
from ..kernels import turbulence as tk
from ..kernels import integrate as ik
from ..kernels import cells as ck
from ..neighbors import CellList, NeighborGrid
from ..boundary.walls import WallSet
from ..kernels import colliders as colk
from ..scene import Scene
from .model import DEFAULT_ROW_SUBCELLS, MAX_FRAME_DT, MAX_SETTLE, FluidParams, derive_model, pair_lanes_for
from . import passes
from .inflow import InflowZones
from .state import State

class SimulationView:
    """The read-only view of a :class:`Simulation` that its plug-ins are handed
    (:class:`~skelsph_warp.contracts.SolverView`): the particles, lengths, walls, clock, gravity
    and time-step limits, nothing else (``Simulation.view``). Its arrays are the simulation's
    live device arrays (see :mod:`skelsph_warp.contracts` for which a plug-in may write)."""

    __slots__ = ("_sim",)

    def __init__(self, sim: "Simulation"):
        self._sim = sim

    device = property(lambda self: self._sim.device, doc="the Warp device")
    dim = property(lambda self: self._sim.dim, doc="2 or 3")
    kernel = property(lambda self: self._sim.kernel, doc="smoothing kernel name")
    support = property(lambda self: self._sim.support, doc="kernel support kappa, in units of h")
    h0 = property(lambda self: self._sim.h0, doc="reference smoothing length [m]")
    n = property(lambda self: self._sim.n, doc="live particle count")
    state = property(lambda self: self._sim.state, doc="the device arrays (first n live)")
    grid_id = property(lambda self: self._sim.grid_id, doc="the solver's HashGrid id")
    walls = property(lambda self: self._sim.walls, doc="the wall particles, or None")
    origin = property(lambda self: self._sim.origin, doc="(3,) float64 [m]: state.x = world - origin")
    sorted_view = property(lambda self: self._sim.sorted_view, doc="this sub-step's cell sort, or None")
    time = property(lambda self: self._sim.time, doc="host time at the last frame boundary [s]")
    time_array = property(lambda self: self._sim.time_array, doc="the device clock (float64[1]) [s]")
    gravity = property(lambda self: self._sim.gravity, doc="this sub-step's g [m/s^2] (a device sync)")
    gravity_array = property(lambda self: self._sim.gravity_array, doc="this sub-step's g on the device")
    limits = property(lambda self: self._sim.limits, doc="device maxima for dt")
    fluid_region = property(lambda self: self._sim.fluid_region, doc="(lo, hi) [m] the walls leave the fluid")
    c0 = property(lambda self: self._sim.c0, doc="the sound speed [m/s]")

    def __repr__(self) -> str:
        return f"SimulationView(n={self.n}, dim={self.dim}, device={self.device})"


class Simulation:
    """A WCSPH simulation of one :class:`Scene` with :class:`FluidParams` on one device.

    Args:
        scene: Initial particles and walls.
        params: Physics and numerics (default :class:`FluidParams`).
        device: Warp device, e.g. ``"cpu"`` or ``"cuda:0"`` (default: Warp's default).
        capacity: Room for particles added later by emitters (default: the initial count).
    """

    #: Where few lengths adapt (far marks) and density is summed: True (default) runs the particles
    #: whose 3^d block holds only lengths h0 in a launch of the fixed-h pair kernels and the rest in
    #: one of the adapted kernels (on CUDA each at its own register count; on the CPU the walls'
    #: scattered sums then add in another order, float32 rounding apart); False, one launch of the
    #: adapted kernels with a branch per particle (the sums of the wide traversal, bit for bit on
    #: the CPU). Read when the smoothing update is set (benchmarks/adaptive_overhead.py
    #: ``--plain-launch`` compares both; benchmarks/NOTES.md has the figures).
    split_plain_cells: bool = True
    #: CUDA ``__maxnreg__`` of the adapted-h density and force kernels (0, default: the compiler's
    #: choice, ~110-120 registers, two blocks of 256 threads per SM; 85 allows three, with spills).
    #: Read when the smoothing update is set (benchmarks/adaptive_overhead.py ``--max-registers``).
    adapted_max_registers: int = 0
    #: True: the adapted-h density and force kernels read the wall table in a launch of their own
    #: for the particles near a wall, after one over the fluid rows (76 / 80 registers each instead
    #: of 111 / 118 on CUDA: three blocks per SM instead of two; rho and a of near-wall particles
    #: then add fluid and wall sums in another float32 order). Default False: one traversal, the
    #: sums as before. Read when the smoothing update is set (adaptive_overhead.py ``--walls-apart``).
    adapted_walls_apart: bool = False
    #: True (default): the cell density and force passes and the walls' gather test each fluid range
    #: into hit masks before their pair terms (``kernels.traversal.kept_slots_func``: the same sums
    #: bit for bit, the pair terms run only for kept candidates), and a smoothing update gathering
    #: through the sort is told so (``SortedView.compact_pairs``); False, the loops that branch per
    #: candidate. Read when the kernels are specialised (benchmarks/throughput.py ``--pair-loops``
    #: times both; benchmarks/NOTES.md, "Compacted pair loops").
    compact_pairs: bool = True
    #: CUDA ``__maxnreg__`` of the fixed-h one-lane density and force kernels (0, default: the
    #: compiler's choice). Read when the kernels are specialised (throughput.py ``--max-registers``).
    fixed_max_registers: int = 0

    def __init__(self, scene: Scene, params: FluidParams | None = None, device=None, capacity: int | None = None):
        if not isinstance(scene, Scene):
            raise ValueError(f"scene: expected a skelsph_warp.scene.Scene, got {type(scene).__name__}")
        self.scene = scene
        self.view = SimulationView(self)  #: what plug-ins are handed (contracts.SolverView)
        self.params = params if params is not None else FluidParams()
        if not isinstance(self.params, FluidParams):
            raise ValueError(f"params: expected FluidParams, got {type(self.params).__name__}")
        p = self.params
        self.device = wp.get_device(device)
        self.dim = scene.dim
        #: the fixed-h rows trimmed by whole cells (1) or half-cells (2): FluidParams.row_subcells
        self.row_subcells = (p.row_subcells if p.row_subcells is not None
                             else DEFAULT_ROW_SUBCELLS[self.dim] if p.neighbor_search == "cells" else 1)
        self.kernel = p.kernel
        m = self.model = derive_model(scene, p)  #: the derived model (solver/model.py)
        self.support, self.dx, self.h0 = m.support, m.dx, m.h0
        self.lattice_sum, self.particle_mass, self.pressure_scale = m.lattice_sum, m.particle_mass, m.pressure_scale
        self.origin, self.c0, self.eos_stiffness = m.origin, m.c0, m.eos_stiffness
        g = np.zeros(3)
        g[: len(p.gravity)] = p.gravity
        if self.dim == 2 and g[2] != 0.0:
            raise ValueError(f"gravity: a 2D scene needs gz = 0, got {p.gravity!r}")
        self._gravity_full = g.copy()
        self._ramping = p.gravity_ramp > 0.0  # fixed for the run: the ramp's state is the device clock
        if scene.colliders:
            if p.neighbor_search != "cells":
                raise ValueError('neighbor_search: colliders run in the cell-list pair passes only; set neighbor_search = '
                                 f'"cells" (got {p.neighbor_search!r})')
            if p.density != "summation":
                raise ValueError('density: colliders run with summation density only; set density = "summation" '
                                 f'(got {p.density!r})')

        # the boundary room: the tank and the colliders as one set of wall particles
        with wp.ScopedDevice(self.device):
            self.boundaries = WallSet(scene, self.dx, self.h0, self.support, self.h0, self.particle_mass, self.origin,
                                      p.wall_velocity, self.device, p.thin_walls, p.density == "continuity",
                                      self.row_subcells)
        x0, v0 = scene.positions, scene.velocities
        self.removed_inside_colliders = 0  #: fluid particles removed at construction: they started in a collider
        if self.boundaries.has_colliders and len(x0):
            local = np.zeros((len(x0), 3))
            local[:, : self.dim] = x0 - self.origin[: self.dim]
            inside = self.boundaries.inside_colliders(local, 0.25 * self.dx)  # d0 of the face repulsion
            self.removed_inside_colliders = int(inside.sum())
            if inside.all():
                raise ValueError(f"colliders: all {len(x0)} fluid particles start inside a collider "
                                 f"({', '.join(self.boundaries.names)}): the colliders leave no room for the fluid")
            x0, v0 = x0[~inside], v0[~inside]
        self._check_colliders_in_domain()

        n = len(x0)
        capacity = n if capacity is None else int(capacity)
        if capacity < n:
            raise ValueError(f"capacity: must be >= the initial particle count {n}, got {capacity}")
        self.n = n
        self._built_capacity = max(capacity, 1)  # pair_lanes "auto" decides by it (FluidParams.pair_lanes)
        self.time = 0.0
        self.dt = 0.0
        self._next_id = n
        self._forces = []
        self.inflows = InflowZones(self.dim, self.origin, self.device)  #: emitter nozzles (add_inflow)
        self._smoothing_update = None
        self._far_marks = False
        self._h0_density = False  # the plain particles take the update's density at h0 (_specialise)
        self._h0_fresh = False  # an update left this sub-step's density at h0 (consumed by the gather)
        self.h0_density_now = False  #: the last gather handed the update's density at h0 to the pair passes
        self._density_pressure_summed = None
        self._presort = False  # the smoothing update reads the cell sort (uses_sim_cells): sort before it
        self._sorted_now = False
        self._continuity_started = False
        self._graphs = {}
        self.use_graphs = True  # CUDA: replay a frame's sub-steps as CUDA graphs where the hooks allow
        self.h_min, self.h_max = self.h0, self.h0

        rho_init = None
        if p.initial_pressure == "hydrostatic" and n and g[1] < 0.0 and p.gravity_ramp == 0.0:
            x0, rho_init = self._hydrostatic_positions(x0, -g[1])
        with wp.ScopedDevice(self.device):
            self.state = State.allocate(max(capacity, 1), self.device)
            self._upload(0, x0, v0, np.arange(n))
            if rho_init is not None:  # the density the compression gives: where continuity density starts
                self.state.rho.assign(np.concatenate([rho_init, np.full(self.state.rho.shape[0] - n,
                                                                        p.rest_density)]).astype(np.float32))
            self.grid = NeighborGrid(self.h_max, dim=self.dim, device=self.device)
            self.cells = CellList(self.h0, dim=self.dim, capacity=max(capacity, 1), device=self.device,
                                  row_subcells=self.row_subcells)
            self._allocate_sorted(max(capacity, 1))
            self._limits = wp.array(np.array([0.0, 0.0, self.h0], np.float32), dtype=float)
            self._term_time_scale = wp.full(1, np.float32(3.0e38), dtype=float)  # the force terms' shortest [s]
            self._term_time_scale_host = math.inf
            self._time = wp.zeros(1, dtype=wp.float64)
            self._gravity_now = wp.array([wp.vec3(*g)], dtype=wp.vec3)  # this sub-step's g [m/s^2]
            self._ramp_gravity()
            self._t_end = wp.full(1, 1.0e300, dtype=wp.float64)
            self._dt = wp.zeros(1, dtype=float)
            self._dt_stats = wp.zeros(ik.DT_STATS_SIZE, dtype=float)
            self._wall_hits = wp.zeros(1, dtype=wp.int32)
            self._collider_corrections = wp.zeros(1, dtype=wp.int32)
            self._reinit_counter = wp.zeros(1, dtype=wp.int32)  # continuity: sub-steps since the start
            self._reinit_flag = wp.zeros(1, dtype=wp.int32)
            self.reset_stats()
            self._set_velocity_limit(v0)
        self._specialise()
        self._prime_walls()

    # -- construction -------------------------------------------------------------------
    def _upload(self, start: int, x, v, ids):
        count = len(x)
        if count == 0:
            return
        x3 = np.zeros((count, 3), dtype=np.float32)
        v3 = np.zeros((count, 3), dtype=np.float32)
        x3[:, : self.dim] = np.asarray(x, dtype=np.float64) - self.origin[: self.dim]  # the local frame
        v3[:, : self.dim] = v
        s = self.state
        for dst, src, dtype in (
            (s.x, x3, wp.vec3),
            (s.v, v3, wp.vec3),
            (s.h, np.full(count, self.h0, np.float32), float),
            (s.mass, np.full(count, self.particle_mass, np.float32), float),
            (s.rho, np.full(count, self.params.rest_density, np.float32), float),
            (s.ids, np.asarray(ids, dtype=np.int32), wp.int32),
        ):
            wp.copy(dst, wp.array(src, dtype=dtype, device=self.device), dest_offset=start, count=count)

    def _allocate_sorted(self, capacity: int):
        """Cell-ordered copies the pair passes read (``neighbor_search="cells"``)."""
        z = lambda dtype: wp.zeros(capacity, dtype=dtype, device=self.device)  # noqa: E731
        self._xh, self._m_sorted = z(wp.vec4), z(float)
        self._h_partial = wp.zeros((capacity + ik.LENGTH_CHUNK - 1) // ik.LENGTH_CHUNK, dtype=wp.vec2,
                                   device=self.device)  # per-chunk (min, max) of h
        self._sorted = bundles.make_sorted_particles(self._xh, self._m_sorted)
        self._vr = z(wp.vec4)  # (v, rho) sorted: one 16-byte load per neighbour
        if self.params.density == "continuity":
            self._drho = z(float)
        else:  # (p/rho^2, m) sorted, from the summation pass: the force pass's other load
            self._pm = z(wp.vec2)

    def _hydrostatic_positions(self, x: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray]:
        """Compress each vertical lattice column so its density matches p = rho0 g depth;
        returns the positions and each particle's density at that pressure.

        The mass above a particle fixes its pressure (rho0 g d0, d0 = uncompressed depth below
        its column's top); its height above the column's bottom becomes
        F(H_c) - F(d0), F(d) = integral_0^d rho0 / rho(rho0 g s) ds (one quadrature table).
        """
        x = np.array(x, dtype=np.float64)
        dx = self.dx
        horiz = [k for k in range(self.dim) if k != 1]
        keys = np.round(x[:, horiz] / (0.5 * dx)).astype(np.int64)
        _, column = np.unique(keys, axis=0, return_inverse=True)
        column = column.ravel()
        y = x[:, 1]
        top = np.full(column.max() + 1, -np.inf)
        bottom = np.full(column.max() + 1, np.inf)
        np.maximum.at(top, column, y + 0.5 * dx)
        np.minimum.at(bottom, column, y - 0.5 * dx)
        rho0 = self.params.rest_density
        depth = np.linspace(0.0, float((top - bottom).max()), 4097)
        ratio = rho0 / eos_host.density(self.params.eos, rho0 * g * depth, rho0, self.eos_stiffness, self.params.gamma)
        F = np.concatenate([[0.0], np.cumsum(0.5 * (ratio[1:] + ratio[:-1]) * np.diff(depth))])
        height = top[column] - bottom[column]
        d0 = top[column] - y
        x[:, 1] = bottom[column] + np.interp(height, depth, F) - np.interp(d0, depth, F)
        return x, eos_host.density(self.params.eos, rho0 * g * d0, rho0, self.eos_stiffness, self.params.gamma)

    def _check_colliders_in_domain(self):
        lo, hi = self.scene.fluid_region()
        for m in self.boundaries.meshes:
            c = m.collider
            times = c.motion.times[:: max(1, len(c.motion.times) // 64)] if c.moving else [0.0]  # a sample of keys
            overlaps = False
            for t in times:
                v = c.world_vertices(float(t))[:, : self.dim]
                overlaps |= bool(np.all(v.max(0) >= lo) and np.all(v.min(0) <= hi))
            if not overlaps:
                raise ValueError(f"colliders: collider {c.name!r} lies outside the domain "
                                 f"[{lo.tolist()}, {hi.tolist()}] at every key time")

    # the walls' arrays, owned by the boundary room (skelsph_warp/boundary/walls.py)
    has_walls = property(lambda self: self.boundaries.count > 0)
    wall_x = property(lambda self: self.boundaries.x, doc="wall particle positions in cell order [m]")
    wall_psi = property(lambda self: self.boundaries.psi, doc="wall particle masses psi_b [kg]")
    wall_sum = property(lambda self: self.boundaries.sums, doc="Adami eq. 27 sums per wall particle")
    wall_pr = property(lambda self: self.boundaries.pressure_terms, doc="p_b / rho_b^2 per wall particle")
    wall_v = property(lambda self: self.boundaries.v, doc="the velocity the viscous terms see per wall particle "
                      "(one element where no pass reads it: walls at rest in a tank)")
    wall_grid = property(lambda self: self.boundaries.hash_grid(), doc="the walls' NeighborGrid (built on first use)")
    wall_cells = property(lambda self: self.boundaries.cells)
    wall_near = property(lambda self: self.boundaries.near)
    _wall_sum_next = property(lambda self: self.boundaries.sums_next)
    _walls = property(lambda self: self.boundaries.bundle)
    box_lo = property(lambda self: self.boundaries.clamp_lo)
    box_hi = property(lambda self: self.boundaries.clamp_hi)

    def _specialise(self):
        p = self.params
        self._eddy_kernels = None  # laminar_sps: (strain-rate pass, eddy-viscosity pass)
        self._pair_lanes = 1
        self._marked_list = False
        self._density_pressure_kernel = dk.density_pressure_kernel(
            self.kernel, self.dim, self.has_walls, p.eos, p.clamp_negative_pressure)
        self._accel_kernel = fk.fluid_acceleration_kernel(
            self.kernel, self.dim, p.viscosity, self.has_walls, p.eos, p.clamp_negative_pressure, self.pressure_scale)
        self._use_cells = p.neighbor_search == "cells"
        if self.has_walls and not self._use_cells:  # the HashGrid passes query the walls' grid
            self.boundaries.hash_grid()
        # the walls gather their Adami sums after the density pass (CUDA) or it scatters them (CPU)
        self._wall_gather = self._use_cells and (
            p.wall_sums == "gather" or (p.wall_sums == "auto" and self.device.is_cuda))
        self._no_slip = False
        # CUDA's approximate division, square root and pow in the cell pair passes (the CPU build
        # ignores the option: passing False there keeps one compiled variant per kernel)
        fast = self._fast_math = bool(p.fast_math) and self.device.is_cuda
        if self._use_cells:
            # cells are kappa*h0 wide; adapted lengths up to h_max need `reach` cells each way
            self._reach = max(1, int(math.ceil(self.h_max / self.h0 - 1e-9)))
            self.cells.set_reach(self._reach)
            adaptive = self._reach > 1
            # the fixed-h rows trimmed by half-cells (FluidParams.row_subcells); the adapted rows
            # read whole cells of the same tables, so they take one variant only
            rows = {"row_subcells": 1 if adaptive else self.row_subcells}
            # far marks pay where few lengths grow past one cell (the updater says so)
            self._far_marks = adaptive and self._smoothing_update is not None and bool(
                self._smoothing_update.grows_few_lengths)
            if self._far_marks:
                self.cells.enable_far_marks()
            self._presort = self._smoothing_update is not None and bool(
                declared(self._smoothing_update, "uses_sim_cells"))
            bw = self.boundaries
            colliders, moving = bw.has_colliders, bw.moving
            sided = colliders and p.thin_walls
            # collider variants (build time): g - a_w and the walls' own velocity where they move,
            # the thin-wall side rule, the viscous coupling per wall particle
            variant = {"moving": moving, "sided": sided} if colliders else {}
            if moving:
                bw.move(self._time, self._reach, rebuild_grid=True)  # places them and flags the near cells
            else:
                bw.mark_near(self._reach)
            # several lanes per particle in the fixed-h summation passes (FluidParams.pair_lanes;
            # one lane where lengths adapt, so the split launches below run one lane each)
            self._pair_lanes = lanes = pair_lanes_for(p, self.device.is_cuda, adaptive, self._built_capacity)
            if lanes > 1:
                variant["lanes"] = True
            # far marks (summation): the particles that meet only lengths h0 run the fixed-h kernel,
            # the others the adapted one, two launches (each at its own register count)
            split = self._far_marks and p.density == "summation" and bool(self.split_plain_cells)
            self._marked_list = split  # the marked launches run over CellList.marked (list_marked)
            subsets = (("plain", False), ("marked", True)) if split else (("all", adaptive),)
            # an update that leaves the density at h0 (contracts: gives_h0_density) hands it to the
            # plain particles through the gather: no second sum for them. Not with thin walls: that
            # density counts every wall particle in reach, the side rule only those facing x_i
            self._h0_density = split and self._presort and not sided and bool(
                declared(self._smoothing_update, "gives_h0_density"))
            # the adapted kernels' wall rows in a launch of their own (adapted_walls_apart)
            apart = ("fluid", "walls") if self.adapted_walls_apart and self.has_walls else ("with",)
            launches = [(subset, adapted, part) for subset, adapted in subsets for part in (apart if adapted else ("with",))]

            def launch_rows(adapted: bool) -> dict:
                # the fixed-h kernels (the plain launch too: the tables are sorted by half-cells
                # whenever row_subcells is 2) trim by half-cells, the adapted ones read whole cells
                return {"row_subcells": 1 if adapted else self.row_subcells}

            def registers(adapted: bool) -> int:
                # the register caps (CUDA experiments, class attributes above); lanes kernels none
                return int(self.adapted_max_registers) if adapted else (int(self.fixed_max_registers) if lanes == 1 else 0)

            def density_kernels(given: bool) -> tuple:
                return tuple(dk.density_pressure_cells_kernel(
                    self.kernel, self.dim, self.has_walls, p.eos, p.clamp_negative_pressure, adapted, self._far_marks,
                    not self._wall_gather, fast, **variant, **launch_rows(adapted), cell_subset=subset,
                    density_given=given and subset == "plain", max_registers=registers(adapted), wall_part=part,
                    compact=bool(self.compact_pairs))
                    for subset, adapted, part in launches)

            self._density_pressure_cells = density_kernels(self._h0_density)
            # pair passes run out of turn (walls' priming, pair_passes()) have no fresh density at h0
            self._density_pressure_summed = density_kernels(False) if self._h0_density else None
            self._no_slip = self.has_walls and p.wall_velocity == "no_slip"
            # the walls' pressure terms p_b/rho_b^2: written by their gather, or from the scattered sums;
            # with far marks a plain wall particle gathers on the fixed-h rows, which trim by half-cells
            gather_rows = {"row_subcells": self.row_subcells} if self._far_marks else rows
            self._wall_pressure_sums = (
                bk.wall_pressure_sums_kernel(self.kernel, self.dim, adaptive, p.eos, p.clamp_negative_pressure, fast,
                                             **variant, **gather_rows, far_marks=self._far_marks,
                                             compact=bool(self.compact_pairs))
                if self.has_walls and self._wall_gather else None)
            self._wall_pressure_terms = (bk.wall_pressure_terms_kernel(p.eos, p.clamp_negative_pressure)
                                         if self.has_walls and not self._wall_gather else None)
            self._accel_cells = tuple(fk.fluid_acceleration_cells_kernel(
                self.kernel, self.dim, p.viscosity, self.has_walls, p.eos, p.clamp_negative_pressure, adapted,
                self._far_marks, self._no_slip, self.pressure_scale, fast, **launch_rows(adapted),
                **({"colliders": True, "sided": sided, "wall_motion": moving or p.wall_velocity == "no_slip",
                    "free_slip": any(m.collider.slip == "free_slip" for m in bw.meshes)} if colliders else {}),
                **({"lanes": True} if lanes > 1 else {}),
                cell_subset=subset, max_registers=registers(adapted), wall_part=part, compact=bool(self.compact_pairs))
                for subset, adapted, part in launches)
            if len(launches) == 1:  # one kernel each
                self._density_pressure_cells, = self._density_pressure_cells
                self._accel_cells, = self._accel_cells
            variant.pop("lanes", None)  # (the no-slip velocity gather runs one lane per wall particle)
            if self._no_slip:
                self._wall_velocity_kernel = bk.wall_velocity_kernel(self.kernel, self.dim, fast, **variant)
            if p.viscosity == "laminar_sps":
                if adaptive or p.density != "summation":
                    raise ValueError("viscosity: 'laminar_sps' needs density = 'summation' and fixed smoothing lengths")
                sps = {"colliders": colliders, "sided": sided, "wall_motion": moving or self._no_slip}
                self._eddy_kernels = (
                    tk.strain_rate_cells_kernel(self.kernel, self.dim, self.has_walls, **sps, **rows),
                    tk.eddy_viscosity_cells_kernel(self.kernel, self.dim, self.has_walls, **sps, **rows, free_slip=colliders and any(
                        m.collider.slip == "free_slip" for m in bw.meshes)))
            self._sided = sided
            if p.density == "continuity":
                self._continuity_pass = fk.continuity_pass_cells_kernel(
                    self.kernel, self.dim, p.viscosity, self.has_walls, p.eos, p.clamp_negative_pressure,
                    p.density_diffusion > 0.0, adaptive, self._far_marks, self._no_slip, self.pressure_scale, fast,
                    **rows)
                # fluid neighbours only: wall particles would pull the filtered density near a wall
                # towards rho0 (their volume psi/rho0), a pressure drop at every re-initialisation
                self._shepard = dk.shepard_density_cells_kernel(self.kernel, self.dim, False, adaptive,
                                                                self._far_marks, fast, **rows)
        # the walls' gathers (Adami sums, no-slip velocities) serve the wall particles with fluid
        # within reach, listed after each cell sort (kernels/wall_activity.py), or all of them
        gathers = self.has_walls and self._use_cells and (self._wall_gather or self._no_slip)
        listed = p.active_wall_list if isinstance(p.active_wall_list, bool) else self._pair_lanes > 1
        self._wall_activity = gathers and listed
        if gathers and not listed:
            self.boundaries.serve_every_wall()
        if p.viscosity == "laminar_sps" and not self._use_cells:
            raise ValueError("viscosity: 'laminar_sps' needs neighbor_search = 'cells'")
        self._continuity = p.density == "continuity"
        # dp/drho at rho0: c0^2 for Tait (gamma B / rho0), k for the linear form
        self._sound_speed_sq = self.c0**2 if p.eos == "tait" else self.eos_stiffness
        self._nu = p.kinematic_viscosity if p.viscosity in ("laminar", "laminar_sps") else 0.0
        self._alpha = p.artificial_viscosity if p.viscosity == "artificial" else 0.0
        self._dt_cap = p.max_dt if p.max_dt is not None else 1.0e30
        self._face_range = 0.25 * self.dx  # d0 of the wall-face repulsion: resting fluid sits dx/2 from a face
        self._net_offset = 0.25 * self.dx  # where the collider safety net puts a particle, off the surface [m]
        # the wall-mass pass, last reader of the wall sums in a sub-step, leaves them ready for the
        # next one (zeroed for a scatter, this step's scatter moved in for continuity, kept where
        # the walls' gather overwrites them): no zeroing or copy of its own per sub-step
        if p.density == "continuity":
            after = "roll"
        else:
            after = "keep" if self._wall_gather else "zero"
        self._wall_mass_kernel = bk.wall_mass_kernel(p.eos, p.clamp_negative_pressure, after)
        # per sub-step: the sums' bookkeeping only; the walls' mass stays as primed. A mass fed back
        # every step from the fluid's pressure closes a loop (fluid density -> wall pressure ->
        # wall mass -> fluid density) that pumped energy into water at rest: a 5-deep ramped tank
        # kept KE ~1e-2 J/m and max |v| ~0.15 m/s for 20 s, 1e-6 J/m with the mass held
        # (benchmarks/NOTES.md, "resting tank")
        # (nothing to do where the walls' gather overwrites the sums: no launch)
        self._wall_bookkeeping_kernel = (None if after == "keep" else
                                         bk.wall_mass_kernel(p.eos, p.clamp_negative_pressure, after, False))
        self._eos = bundles.make_eos(p.rest_density, self.eos_stiffness, p.gamma)
        # the bundle names the device array of this sub-step's g (gravity_array), which the ramp
        # rewrites on the device: built once, no host read per pass, captured graphs follow the ramp
        self._fluid = bundles.make_fluid_constants(self._eos, self._gravity_now, self.support, self.c0, self._nu,
                                                   self._alpha, p.density_diffusion, 1.0 / self._sound_speed_sq)
        # the density scheme (solver/passes.py): this sub-step's density, pressure and pair forces
        wall_velocity = self._wall_velocity_kernel if self._no_slip else None
        if self._continuity:
            self.density_scheme = passes.Continuity(self._continuity_pass, self._shepard, wall_velocity)
        elif self._use_cells:
            self.density_scheme = passes.SummationCells(self._density_pressure_cells, self._accel_cells,
                                                        self._wall_pressure_sums, self._wall_pressure_terms,
                                                        wall_velocity, self._eddy_kernels, self._pair_lanes,
                                                        self._density_pressure_summed)
        else:
            self.density_scheme = passes.SummationHashGrid(self._density_pressure_kernel, self._accel_kernel)

    def _set_velocity_limit(self, v):
        v = np.asarray(v, dtype=np.float64)
        vmax_sq = float((v**2).sum(axis=1).max()) if len(v) else 0.0
        lim = self._limits.numpy()
        lim[ik.V_MAX_SQ] = max(lim[ik.V_MAX_SQ], vmax_sq)
        self._limits.assign(lim)

    # -- hooks ------------------------------------------------------------------------------
    def add_force(self, term: ForceTerm):
        """Add an external force term (:class:`~skelsph_warp.contracts.ForceTerm`):
        ``term.bind(sim)`` now, ``term.apply(sim)`` every step."""
        check_plugin("term", term, ForceTerm)
        self._check_frame("term", term)
        term.bind(self.view)
        self._forces.append(term)
        self._update_term_time_scale()
        self._graphs.clear()

    def _update_term_time_scale(self):
        """The force terms' shortest own time scale (``ForceTerm.time_scale``, optional: +inf where a
        term lacks it) into the device array the time-step choice reads; read again before each
        frame, so a term whose gains change is followed (captured graphs read the array)."""
        scales = [float(scale(self.view)) for scale in (declared(term, "time_scale") for term in self._forces)
                  if scale is not None]
        tau = min([math.inf] + scales)
        if math.isnan(tau) or tau <= 0.0:
            raise ValueError(f"time_scale: a force term declares {tau!r} s; expected a time > 0 [s] or inf")
        if tau != self._term_time_scale_host:
            self._term_time_scale_host = tau
            self._term_time_scale.fill_(np.float32(min(tau, 3.0e38)))

    def _check_frame(self, name: str, hook):
        """Refuse a hook that reads ``state.x`` as world coordinates when the frame is shifted."""
        if np.any(self.origin) and not declared(hook, "local_frame"):
            raise ValueError(
                f"{name}: this simulation works in a local frame around origin {self.origin[: self.dim].tolist()} m "
                f"(the scene lies far from (0, 0, 0), where float32 positions lose precision), and "
                f"{type(hook).__name__} does not declare local_frame = True (it may compare state.x with world "
                f"points). Build the scene near the origin, or pass Scene(origin=[0, 0, 0]) to keep world coordinates")

    def has_inflow(self, source) -> bool:
        """Whether ``source`` (an emitter) has registered its nozzle with :meth:`add_inflow`."""
        return self.inflows.has(source)

    def add_inflow(self, position, direction, speed: float, radius: float, length: float,
                   until: float = math.inf, source=None):
        """Hold the particles inside a nozzle at its exit velocity (emitters register theirs).

        The nozzle is the cylinder from ``length / 2`` behind ``position`` [m] (the exit plane)
        to ``length`` [m] ahead of it along the unit ``direction``, ``radius`` [m] wide;
        particles in it move at ``speed`` [m/s] along ``direction`` with no other
        acceleration, so a stream's back cannot flow into the
        nozzle where the next layer is placed; from time ``until`` [s] on (the emitter's stop
        plus the time its last layer takes to leave) the nozzle holds nothing. ``source``: what
        registers it (see :meth:`has_inflow`)."""
        self.inflows.add(position, direction, speed, radius, length, until, source)
        self._graphs.clear()

    @property
    def smoothing_update(self):
        """The smoothing-length updater set by :meth:`set_smoothing_update` (None: fixed h)."""
        return self._smoothing_update

    def set_smoothing_update(self, updater: SmoothingUpdate | None):
        """Adapt h every step with ``updater`` (a :class:`~skelsph_warp.contracts.SmoothingUpdate`:
        ``h_bounds(sim)``, ``update(sim)``); None: fixed h."""
        if updater is None:
            self._smoothing_update = None
            self.h_min = self.h_max = self.h0
            self._limits[ik.H_MIN:].fill_(self.h0)
            self.cells.h_top.fill_(self.h0)
        else:
            check_plugin("updater", updater, SmoothingUpdate)
            self._check_frame("updater", updater)
            lo, hi = updater.h_bounds(self.view)
            h_min = _validate.positive("h_bounds()[0]", lo)
            h_max = _validate.positive("h_bounds()[1]", hi)
            if h_min > h_max:
                raise ValueError(f"h_bounds: lower bound {lo} exceeds upper bound {hi}")
            if self._use_cells:  # refused before anything changes: lanes need fixed h (as _specialise reads it)
                pair_lanes_for(self.params, self.device.is_cuda, math.ceil(h_max / self.h0 - 1e-9) > 1,
                               self._built_capacity)
            self.h_min, self.h_max = h_min, h_max
            self._smoothing_update = updater
            self._limits[ik.H_MIN:].fill_(self.h_max)  # the length pass sets it each step
            self.cells.h_top.fill_(self.h_max)  # likewise: the bound until the first length pass
        self.grid.set_h_max(self.h_max)
        resized = self.boundaries.has_colliders and self.h_max > self.boundaries.shell_h * (1.0 + 1e-9)
        if resized:  # every length up to h_max must find a full shell: kappa h_max thick
            with wp.ScopedDevice(self.device):
                self.boundaries = WallSet(self.scene, self.dx, self.h0, self.support, self.h_max, self.particle_mass,
                                          self.origin, self.params.wall_velocity, self.device,
                                          self.params.thin_walls, self.params.density == "continuity",
                                          self.row_subcells)
        self._specialise()
        if resized:
            self._prime_walls()
        self._graphs.clear()

    def add_particles(self, positions, velocities=None) -> np.ndarray:
        """Append fluid particles (emitters); returns their ids. Grows capacity as needed."""
        x = _validate.points("positions", positions, self.dim, np.float64)[:, : self.dim]
        k = len(x)
        v = np.zeros((k, self.dim)) if velocities is None else _validate.points("velocities", velocities, self.dim)[:, : self.dim]
        if len(v) != k:
            raise ValueError(f"velocities: expected {k} rows to match positions, got {len(v)}")
        if k == 0:
            return np.zeros(0, dtype=np.int32)
        with wp.ScopedDevice(self.device):
            if self.n + k > self.state.x.shape[0]:
                self.state = self.state.grown(max(2 * self.state.x.shape[0], self.n + k), self.n, self.device)
                self._allocate_sorted(self.state.x.shape[0])
                for term in self._forces:
                    term.on_resize(self.view)
            ids = np.arange(self._next_id, self._next_id + k)
            self._upload(self.n, x, v, ids)
            self.n += k
            self._graphs.clear()
            self._next_id += k
            self._set_velocity_limit(v)
        return ids.astype(np.int32)

    def remove_particles(self, remove) -> int:
        """Remove the live particles where ``remove`` ((n,) bool) is True (sinks), between
        frames: the state arrays are compacted on the host in their order, so survivors keep
        their ids and relative order. Force terms with an ``on_compact(sim, new_index)`` hook
        get the map old index -> new index (-1: removed), e.g. to move a skeletal particle's
        index. Returns how many were removed."""
        kill = np.asarray(remove, dtype=bool).ravel()
        if kill.shape != (self.n,):
            raise ValueError(f"remove: expected {self.n} flags (one per live particle), got shape {kill.shape}")
        k = int(np.count_nonzero(kill))
        if k == 0:
            return 0
        keep = np.flatnonzero(~kill)
        new_index = np.full(self.n, -1, dtype=np.int32)
        new_index[keep] = np.arange(len(keep), dtype=np.int32)
        s = self.state
        with wp.ScopedDevice(self.device):
            for name in s.__dataclass_fields__:
                arr = getattr(s, name)
                kept = arr.numpy()[: self.n][keep]
                if len(kept):
                    wp.copy(arr, wp.array(kept, dtype=arr.dtype, device=self.device), count=len(kept))
            self.n = len(keep)
            self._graphs.clear()
            for term in self._forces:
                compact = declared(term, "on_compact")
                if compact is not None:
                    compact(self.view, new_index)
        return k

    # -- stepping ----------------------------------------------------------------------------
    def _ramp_gravity(self):
        """With a gravity ramp, set this sub-step's g from the device clock, on the device (no
        host read: captured graphs replay it)."""
        if self._ramping:
            wp.launch(ik.ramp_gravity, 1, inputs=[self._time, float(self.params.gravity_ramp),
                                                  wp.vec3d(*self._gravity_full)],
                                          outputs=[self._gravity_now], device=self.device)

    @property
    def gravity(self) -> wp.vec3:
        """This sub-step's gravity [m/s^2] (host copy of :attr:`gravity_array`: a device sync)."""
        return wp.vec3(*self._gravity_now.numpy()[0])

    @property
    def gravity_array(self) -> wp.array:
        """This sub-step's gravity [m/s^2] on the device (vec3[1]): the full g, or the gravity
        ramp's value at the device clock; kernels read it, so captured graphs follow the ramp."""
        return self._gravity_now

    def _substep(self):
        s, p, n = self.state, self.params, self.n
        self._ramp_gravity()
        with wp.ScopedDevice(self.device):
            if self.boundaries.moving:  # the walls at the pose of the device clock, before the pair passes
                self.boundaries.move(self._time, self._reach, rebuild_grid=bool(self._hooks()))
            if n:
                if not self._use_cells or self._hooks_use_grid:
                    self.grid.build(s.x[:n])  # the HashGrid passes, or hooks that gather through sim.grid
                if self._smoothing_update is not None:
                    if self._presort:  # the update gathers through this sub-step's cell sort
                        self._sort_cells()
                    self._smoothing_update.update(self.view)
                    self._h0_fresh = self._h0_density  # its density at h0 is this sub-step's
                    # the smallest h into the time-step limits, the largest into cells.h_top (the
                    # adapted-h rows trim by it): chunk extremes, then one block over them
                    chunk = ik.length_chunk(n)
                    chunks = (n + chunk - 1) // chunk
                    wp.launch_tiled(ik.length_extremes_chunks, dim=[chunks], inputs=[s.h, n, chunk],
                                    outputs=[self._h_partial], block_dim=ik.LENGTH_LANES)
                    wp.launch_tiled(ik.length_extremes_reduce, dim=[1], inputs=[self._h_partial, chunks],
                                    outputs=[self._limits, self.cells.h_top], block_dim=ik.LENGTH_LANES)
                # the wall sums come zeroed (summation) or filled (continuity) by the last
                # sub-step's wall-mass pass (_boundary_terms), or by _prime_walls
                self.density_scheme.run(self)
                self._boundary_terms()
                for term in self._forces:
                    term.apply(self.view)
                self.inflows.hold(s.x, n, self._time, s.v, s.a)
            wp.launch(
                ik.choose_time_step,
                1,
                inputs=[self._limits, self._term_time_scale, self.c0, self._nu, p.cfl, p.force_factor, p.viscous_factor,
                        self._dt_cap, self._time, self._t_end, self._dt, self._dt_stats, self.h_max],
            )
            if n:
                wp.launch(ik.symplectic_euler, n,
                          inputs=[s.a, self._dt, self.box_lo, self.box_hi],
                          outputs=[s.v, s.x, self._limits, self._wall_hits])
                if self.boundaries.has_colliders and p.collider_safety_net:
                    bw = self.boundaries
                    bw.end_poses(self._time)  # the clock now stands at the sub-step's end
                    wp.launch(colk.collider_safety_net, n,
                              inputs=[bw.colliders, bw.poses_end, self.support * bw.shell_h + 2.0 * self.dx,
                                      self._net_offset, self.dim],
                              outputs=[s.x, s.v, self._collider_corrections])
                if self._continuity:
                    wp.launch(ik.integrate_density, n, inputs=[self._drho, self._dt], outputs=[s.rho])

    def _boundary_terms(self):
        """After the pair passes: wall-face repulsion and the wall sums' bookkeeping for the next step
        (``kernels/boundary.py`` says why each is there)."""
        s, n = self.state, self.n
        if self.has_walls:
            wp.launch(bk.wall_face_acceleration, n, inputs=[s.x, self.box_lo, self.box_hi, self._face_range, self.c0],
                      outputs=[s.a, self._limits])  # adds to a
            if self.boundaries.has_colliders:  # the same law against each collider's closest point
                wp.launch(colk.collider_face_acceleration, n,
                          inputs=[self.boundaries.colliders, self.boundaries.poses, self._face_range, self.c0, self.dim,
                                  s.x], outputs=[s.a, self._limits])
            if self._wall_bookkeeping_kernel is not None:
                wp.launch(self._wall_bookkeeping_kernel, self.wall_x.shape[0],
                          inputs=[self.wall_sum, self._eos, self.particle_mass, self._wall_sum_next],
                          outputs=[self.wall_psi])

    def _prime_walls(self):
        """Give the walls their mass from the initial fluid's pressure before the first step; the
        steps hold it (see ``_specialise``: fed back every step it pumped energy into water at rest)."""
        if not (self.has_walls and self.n):
            return
        s = self.state
        with wp.ScopedDevice(self.device):
            if not self._use_cells:
                self.grid.build(s.x[: self.n])
            self.wall_sum.zero_()
            self.density_scheme.run(self)  # continuity: also the first sub-step's Shepard pass, wall sums with no lag
            wp.launch(self._wall_mass_kernel, self.wall_x.shape[0],
                      inputs=[self.wall_sum, self._eos, self.particle_mass, self._wall_sum_next],
                      outputs=[self.wall_psi])
            self._limits[ik.A_MAX_SQ:ik.A_MAX_SQ + 1].zero_()

    def _sort_cells(self):
        """Bin and sort the particles and gather x and mass in cell order before a smoothing
        update that reads the sort (``uses_sim_cells``); :meth:`_gather_sorted` then adds the
        updated lengths instead of sorting again."""
        s, n, c = self.state, self.n, self.cells
        c.build(s.x, n)
        wp.launch(ck.gather_positions_mass, n, inputs=[c.order, s.x, s.h, s.mass], outputs=[self._xh, self._m_sorted])
        self._sorted_now = True

    @property
    def sorted_view(self):
        """This sub-step's cell sort (:class:`~skelsph_warp.contracts.SortedView`) while a
        smoothing update that declares ``uses_sim_cells`` runs; None otherwise."""
        if not self._sorted_now:
            return None
        return SortedView(self.cells.bundle, self._sorted, self._walls, bool(self.has_walls), self._fast_math,
                          int(self.cells.row_subcells), bool(self.compact_pairs))

    def _gather_sorted(self):
        """Bin the particles and gather their cell-ordered copies; returns the cell bundle."""
        s, n, c = self.state, self.n, self.cells
        positions = not self._sorted_now  # else sorted before the smoothing update: put its lengths in
        if positions:
            c.build(s.x, n)
        self._sorted_now = False
        # x (or only the new h), mass, the cells' largest h and (v, rho), in one launch
        # (v, rho) for the pair passes: summation overwrites rho, but the plain particles keep the
        # density at h0 the update left where it gives one (_specialise)
        self.h0_density_now = self._h0_fresh  # (read by the density scheme: which plain kernel)
        self._h0_fresh = False
        rho = declared(self._smoothing_update, "h0_density")() if self.h0_density_now else s.rho
        wp.launch(ck.gather_sorted_kernel(positions), n, inputs=[c.order, c.keys, c.key_shift, s.x, s.h, s.mass, s.v, rho],
                  outputs=[self._xh, self._m_sorted, c.cell_h_max, self._vr])
        cells = c.bundle  # after the build: it may have reallocated the order
        if self._wall_activity:  # the wall particles the walls' gathers serve this sub-step
            self.boundaries.find_active(self._xh, cells, n)
        if self._far_marks:  # flag the cells near lengths other than h0, and those lengths beyond one cell reach
            # the walls' gather reads the mark of a wall particle's cell, which may hold no fluid: every
            # cell is marked then, on a table cleared whole (the build clears only the filled cells)
            every_cell = self._wall_pressure_sums is not None
            if every_cell:
                c.cell_far.zero_()
            wp.launch(ck.mark_far_cells, n, inputs=[self._xh, cells, self.support, self._reach if self.dim == 3 else 0,
                                                    self.h0, int(every_cell)],
                      outputs=[c.cell_far])
            if self._marked_list:
                c.list_marked(n)
        return cells

    def step(self) -> float:
        """One sub-step with dt from the limits; returns dt [s] (reads it back: a host sync)."""
        self._update_term_time_scale()
        self._t_end.fill_(1.0e300)
        self._substep()
        self.dt = float(self._dt.numpy()[0])
        self.time = float(self._time.numpy()[0])
        return self.dt

    def end_frame(self) -> None:
        """Tell every plug-in that an output frame ended at :attr:`time` (their optional
        ``on_frame(t)``, :mod:`skelsph_warp.contracts`): force terms in the order added, then
        the smoothing update."""
        for hook in self._hooks():
            on_frame = declared(hook, "on_frame")
            if on_frame is not None:
                on_frame(self.time)

    @property
    def plugins(self) -> tuple:
        """The plug-ins set on this simulation: the force terms in the order added, then the
        smoothing update (where one is set)."""
        return tuple(self._hooks())

    @property
    def _hooks_use_grid(self) -> bool:
        """Whether a hook reads :attr:`grid_id` (each declares ``uses_sim_grid``)."""
        return any(bool(hook.uses_sim_grid) for hook in self._hooks())

    def _hooks(self) -> list:
        return list(self._forces) + ([self._smoothing_update] if self._smoothing_update is not None else [])

    def _graph_safe(self) -> bool:
        """Capture where every hook declares ``graph_safe`` (an attribute or property of its own)."""
        return (self.device.is_cuda and self.use_graphs and self.n > 0
                and all(bool(hook.graph_safe) for hook in self._hooks()))

    def _graph_key(self, count: int) -> tuple:
        # a hook that replaces an array its launches read bumps its ``graph_epoch``: graphs
        # captured before hold the old array and are not replayed
        return (count,) + tuple(int(declared(hook, "graph_epoch")) for hook in self._hooks())

    def _launch_substeps(self, count: int):
        """``count`` sub-steps, replayed from a captured CUDA graph where the hooks allow."""
        if not self._graph_safe():
            for _ in range(count):
                self._substep()
            return
        graph = self._graphs.get(self._graph_key(count))
        if graph is None:
            self._substep()  # an eager sub-step first: every module loads outside the capture
            if not self._graph_safe():  # the eager step changed a hook's mind
                for _ in range(count - 1):
                    self._substep()
                return
            if len(self._graphs) > 16:  # retired epochs
                self._graphs.clear()
            try:
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    for _ in range(count):
                        self._substep()
            except Exception:  # noqa: BLE001 - something in the step cannot be captured: stay eager
                self.use_graphs = False
                return
            graph = self._graphs[self._graph_key(count)] = capture.graph
        wp.capture_launch(graph)

    def run_substeps(self, count: int, capture: bool = True):
        """``count`` sub-steps at the time-step limits with no frame end and no host sync (benchmarks).

        ``capture`` False: every sub-step's kernels are launched one by one, never from a CUDA
        graph, so that a profiler or a launch counter sees each of them (the frame-end reset is
        one fill before the first).
        """
        self._update_term_time_scale()
        self._t_end.fill_(1.0e300)
        if capture:
            self._launch_substeps(int(count))
        else:
            for _ in range(int(count)):
                self._substep()

    @property
    def captured_graphs(self) -> int:
        """How many CUDA graphs of sub-step batches are held (0 on the CPU, or where a hook is not
        graph safe and every sub-step runs eagerly)."""
        return len(self._graphs)

    def advance(self, frame_dt: float) -> int:
        """Advance by exactly ``frame_dt`` [s] in sub-steps within the limits; returns their count.

        The step size is chosen on the device; sub-steps launched after the frame's end are
        no-ops (dt = 0). On CUDA, batches of sub-steps run as captured CUDA graphs when every
        hook is ``graph_safe``; the host reads the clock once per batch.
        """
        frame_dt = _validate.positive("frame_dt", frame_dt, hi=MAX_FRAME_DT)
        self._update_term_time_scale()
        t_end = self.time + frame_dt
        if not t_end > self.time:
            raise ValueError(f"frame_dt: {frame_dt:g} s is below the clock's resolution at t = {self.time:g} s")
        self._t_end.fill_(t_end)
        steps_before = float(self._dt_stats.numpy()[ik.STEPS])
        batch = 1
        t_before = float(self._time.numpy()[0])
        while True:
            self._launch_substeps(batch)
            t = float(self._time.numpy()[0])
            if t >= t_end:
                break
            self.dt = float(self._dt.numpy()[0])
            self._check_progress(t_before, t, "advance")
            t_before = t
            if self.device.is_cuda and self.dt > 0.0:
                remaining = int((t_end - t) / self.dt)
                batch = 8 if remaining >= 8 else max(1, remaining)
        self.time = t_end
        self._time.fill_(t_end)
        return int(float(self._dt_stats.numpy()[ik.STEPS]) - steps_before)

    def settle(self, duration: float, damping: float = 0.02) -> dict:
        """Bring a resting body to equilibrium before the shot, then restart the clock at 0.

        Runs ``duration`` [s] of simulation with every velocity scaled by ``1 - damping`` after
        each sub-step (the acoustic ringing of weakly-compressible SPH decays only slowly under
        artificial viscosity), then resets time and step statistics. Returns the statistics of
        the settling run.
        """
        duration = _validate.positive("duration", duration, hi=MAX_SETTLE)
        damping = _validate.in_range("damping", damping, 0.0, 1.0)
        self._update_term_time_scale()
        t_end = self.time + duration
        self._t_end.fill_(t_end)
        while self.time < t_end:
            t_before = self.time
            self._substep()
            if self.n:
                wp.launch(ik.damp_velocities, self.n, inputs=[1.0 - damping],
                                                      outputs=[self.state.v], device=self.device)
            self.time = float(self._time.numpy()[0])
            if self.time < t_end:
                self.dt = float(self._dt.numpy()[0])
                self._check_progress(t_before, self.time, "settle")
        stats = self.stats()
        self.time = 0.0
        self._time.zero_()
        self.reset_stats()
        return stats

    def _check_progress(self, t_before: float, t: float, caller: str):
        """Raise where the device clock did not move over a batch of sub-steps (a step of 0, NaN
        or below the clock's float64 resolution): the frame would never end."""
        if t > t_before and math.isfinite(self.dt) and self.dt > 0.0:
            return
        v_max = math.sqrt(max(float(self._limits.numpy()[ik.V_MAX_SQ]), 0.0))
        if not math.isfinite(self.dt) or not math.isfinite(v_max):
            why = ("the velocities or accelerations are no longer finite (the run blew up: a force, "
                   "a stiffness or a sound speed too large for the step)")
        else:
            why = (f"a step of {self.dt:g} s does not move the clock at t = {t:g} s (max |v| {v_max:.3g} m/s, "
                   f"c0 {self.c0:g} m/s, h_min {float(self.h_min):g} m, max_dt {self.params.max_dt})")
        raise RuntimeError(f"{caller}: dt: the clock stopped at t = {t:g} s: {why}")

    @property
    def time_array(self) -> wp.array:
        """The device clock [s] (float64[1]); inside a frame it runs ahead of :attr:`time`."""
        return self._time

    @property
    def grid_id(self) -> wp.uint64:
        """Id of the solver's ``wp.HashGrid`` (cells kappa*h_max), built on the current
        positions each sub-step where the pair passes or a hook (``uses_sim_grid``) need it."""
        return self.grid.id

    @property
    def fluid_region(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` [m], length dim: the box the walls let the fluid occupy (+-inf on open
        sides; see :meth:`Scene.fluid_region`)."""
        return self.scene.fluid_region()

    @property
    def walls(self) -> WallView | None:
        """The wall particles (grid, positions, psi), None where the scene has none. With moving
        colliders the positions change every sub-step (and the grid is rebuilt only where a plug-in
        is set)."""
        return WallView(self.wall_grid.id, self.wall_x, self.wall_psi) if self.has_walls else None

    @property
    def collider_shell(self) -> float:
        """Thickness of the colliders' wall shells [m]: kappa h_max (h_max of the smoothing update,
        h0 for fixed h), so every adapted length finds a full shell and no cap on h is needed."""
        return self.support * self.boundaries.shell_h

    def collider_loads(self) -> dict:
        """The fluid's force and torque on each collider, ``{name: (force (3,), torque (3,))}`` [N],
        [N m] (2D: per metre of depth), the torque about the collider's pose origin T(t).

        The negated sum of the pair forces (pressure and viscous, Adami et al. 2012) the collider's
        wall particles exert on the fluid, at the last sub-step's state (a gather over the wall
        particles, reduced per body; a host sync). Empty without colliders."""
        bw = self.boundaries
        if not bw.has_colliders:
            return {}
        p = self.params
        bw.force.zero_()
        bw.torque.zero_()
        if self.n and self._use_cells:  # the sorted arrays of the last pair passes (or _prime_walls)
            kernel = colk.wall_loads_kernel(self.kernel, self.dim, p.viscosity, p.eos, p.clamp_negative_pressure,
                                            self._sided, self.pressure_scale)
            wp.launch(kernel, bw.count, inputs=[bw.bundle, self._sorted, self.cells.bundle, self._vr, self._pm,
                                                 bw.pressure_terms, self._fluid, bw.poses],
                      outputs=[bw.force, bw.torque], device=self.device)
        f, t = bw.force.numpy().astype(np.float64), bw.torque.numpy().astype(np.float64)
        return {name: (f[k].copy(), t[k].copy()) for k, name in enumerate(bw.names)}

    @property
    def limits(self) -> wp.array:
        """Device maxima for the time-step choice: ``[max |a|^2, max |v|^2]``; force terms
        that add accelerations ``wp.atomic_max`` their |a|^2 into index 0."""
        return self._limits

    # -- the pair passes, public for benchmarks that time one pass ------------------------------
    @property
    def pass_kernels(self) -> MappingProxyType:
        """The kernels of this scene's density scheme (``density_scheme.kernels``, solver/passes.py;
        read-only mapping, name -> Warp kernel, None where the scene does not use one). Summation
        on cells: ``density_pressure`` (eq. 2.4 and the EOS), ``acceleration`` (the force pass),
        ``wall_pressure_sums`` (the walls' Adami gather), ``wall_pressure_terms``,
        ``wall_velocity`` (no-slip walls); on the HashGrid: ``density_pressure``,
        ``acceleration``; continuity: ``continuity`` (eq. 2.18 with the forces), ``shepard`` (its
        re-initialisation), ``wall_velocity``. Their inputs are the bundles below, in the order
        the scheme's ``run`` passes them; ``density_pressure``, ``wall_pressure_sums`` and
        ``acceleration`` of the cells launch with :attr:`pair_lanes` lanes per particle."""
        return self.density_scheme.kernels

    @property
    def pair_lanes(self) -> int:
        """Lanes per particle of the cell path's summation passes (``FluidParams.pair_lanes``, as
        chosen for this run): where it exceeds 1 those kernels launch as
        ``wp.launch_tiled(kernel, dim=n, block_dim=pair_lanes)`` (``solver.passes.launch_pair_pass``)."""
        return self._pair_lanes

    sorted_particles = property(lambda self: self._sorted, doc="the cell-ordered (x, h) and mass "
                                "(:class:`~skelsph_warp.kernels.bundles.SortedParticles`) of the last pair passes")
    sorted_velocity_density = property(lambda self: self._vr, doc="(v [m/s], rho [kg/m^d]) in cell order (vec4) of "
                                       "the last pair passes")
    sorted_pressure_mass = property(lambda self: self.__dict__.get("_pm"), doc="(p/rho^2, m) in cell order (vec2) "
                                    "from the summation pass; None with continuity density")
    density_rate = property(lambda self: self.__dict__.get("_drho"), doc="d rho/dt [kg/(m^d s)] per particle "
                            "(particle order) of the last continuity pair pass (eq. 2.18), which the integration "
                            "adds to rho; None with summation density")
    fluid_constants = property(lambda self: self._fluid, doc="the :class:`~skelsph_warp.kernels.bundles."
                               "FluidConstants` bundle the pair passes read (EOS, g, support, c0, viscosity)")
    far_marks = property(lambda self: self._far_marks, doc="whether the cell passes flag the cells that adapted "
                         "lengths beyond one cell reach (the smoothing update's ``grows_few_lengths``)")

    def pair_passes(self) -> None:
        """This sub-step's pair passes alone (density, wall terms, forces: the scheme the scene
        uses), on the current state; no hooks, no integration (benchmarks time them). The wall
        sums must come zeroed or filled as a sub-step leaves them (``wall_sum.zero_()`` before a
        summation pass run out of turn)."""
        with wp.ScopedDevice(self.device):
            if not self._use_cells:
                self.grid.build(self.state.x[: self.n])
            self.density_scheme.run(self)

    def sort_cells(self) -> SortedView:
        """Bin and sort the particles by cell now and return the sort
        (:class:`~skelsph_warp.contracts.SortedView`), as a smoothing update with
        ``uses_sim_cells`` sees it; the next pair passes sort again (benchmarks time a gather
        on it)."""
        with wp.ScopedDevice(self.device):
            self._sort_cells()
        view = self.sorted_view
        self._sorted_now = False
        return view

    def substep(self) -> None:
        """One sub-step's device work and nothing else: no frame-end reset, no time-scale read,
        no host sync (what :meth:`run_substeps` repeats; call ``run_substeps(0)`` once first to
        clear the frame end). Launch counters and profilers time this."""
        self._substep()

    # -- views and diagnostics ---------------------------------------------------------------
    def _view(self, arr, vector: bool):
        a = arr.numpy()[: self.n]
        return a[:, : self.dim].copy() if vector else a.copy()

    def eddy_viscosity(self) -> np.ndarray:
        """(n,) the ``laminar_sps`` eddy viscosity nu_t [m^2/s] of the last sub-step, per particle."""
        if self._eddy_kernels is None:
            raise ValueError("viscosity: eddy_viscosity() needs viscosity = 'laminar_sps'")
        out = np.zeros(self.n)
        nu_t = self.density_scheme.eddy_viscosity_sorted
        if nu_t is not None:
            out[self.cells.order.numpy()[: self.n]] = nu_t.numpy()[: self.n]
        return out

    def positions(self) -> np.ndarray:
        """(n, d) positions in world coordinates [m] (float64 where the frame is shifted)."""
        x = self._view(self.state.x, True)
        return x + self.origin[: self.dim] if np.any(self.origin) else x

    def to_local(self, points) -> np.ndarray:
        """World points (..., d or 3) [m] in the solver's frame (the frame of ``state.x``)."""
        pts = np.asarray(points, dtype=np.float64)
        return pts - self.origin[: pts.shape[-1]]

    def to_world(self, points) -> np.ndarray:
        """Points (..., d or 3) of the solver's frame (``state.x``) in world coordinates [m]."""
        pts = np.asarray(points, dtype=np.float64)
        return pts + self.origin[: pts.shape[-1]]

    def velocities(self) -> np.ndarray:
        return self._view(self.state.v, True)

    def density(self) -> np.ndarray:
        return self._view(self.state.rho, False)

    def pressure(self) -> np.ndarray:
        return self._view(self.state.p, False)

    def smoothing_length(self) -> np.ndarray:
        return self._view(self.state.h, False)

    def ids(self) -> np.ndarray:
        return self._view(self.state.ids, False)

    def masses(self) -> np.ndarray:
        return self._view(self.state.mass, False)

    def skeletal_flags(self) -> np.ndarray:
        return self._view(self.state.skeletal, False)

    def resume_state(self) -> dict:
        """What a later step reads, as host copies: the live particle arrays ``state.*``
        ([0, n)), the capacity, the clock (host and device), the time-step limits carried from
        the last sub-step, the step statistics, the next particle id, the walls' mass (carried from
        the step before) and the gravity ramp's state. With
        :meth:`restore_state` on a simulation built from the same scene, the next steps are
        bit-identical on the same device (``skelsph run --resume``)."""
        s, n = self.state, self.n
        d = {f"state.{name}": getattr(s, name).numpy()[:n].copy() for name in s.__dataclass_fields__}
        d.update({"n": n, "capacity": int(s.x.shape[0]), "time": float(self.time), "dt": float(self.dt),
                  "next_id": int(self._next_id), "device_time": self._time.numpy().copy(),
                  "device_dt": self._dt.numpy().copy(), "limits": self._limits.numpy().copy(),
                  "dt_stats": self._dt_stats.numpy().copy(), "wall_hits": self._wall_hits.numpy().copy(),
                  "wall_psi": self.wall_psi.numpy().copy(),  # the walls' mass, from the step before
                  "gravity": np.array(tuple(self.gravity), np.float64), "ramping": bool(self._ramping)})
        if self.boundaries.moving:  # the walls' masses by particle: their cell order changes every sub-step
            d["wall_psi_body"] = self.boundaries.masses_by_particle()
        return d

    def restore_state(self, d: dict) -> None:
        """Put back what :meth:`resume_state` returned (same scene and parameters).

        Raises:
            ValueError: an array whose length or width does not fit (named in the message).
        """
        n = int(d["n"])
        capacity = max(int(d["capacity"]), n, 1)
        with wp.ScopedDevice(self.device):
            if capacity != self.state.x.shape[0]:
                self.state = State.allocate(capacity, self.device)
                self._allocate_sorted(capacity)
                for term in self._forces:
                    term.on_resize(self.view)
            for name in self.state.__dataclass_fields__:
                dst = getattr(self.state, name)
                src = np.asarray(d[f"state.{name}"])
                width = 3 if dst.dtype == wp.vec3 else None
                if len(src) != n or (width and src.shape[1:] != (3,)):
                    raise ValueError(f"state.{name}: expected {n} rows{' of 3' if width else ''}, got shape {src.shape}")
                if n:
                    wp.copy(dst, wp.array(src, dtype=dst.dtype, device=self.device), count=n)
            for name, arr in (("device_time", self._time), ("device_dt", self._dt), ("limits", self._limits),
                              ("dt_stats", self._dt_stats), ("wall_hits", self._wall_hits),
                              ("wall_psi", self.wall_psi)):
                src = np.asarray(d[name])
                if src.shape != arr.shape:
                    raise ValueError(f"{name}: expected shape {arr.shape}, got {src.shape}")
                arr.assign(src)
        if self.boundaries.moving and "wall_psi_body" in d:
            self.boundaries.restore_masses(np.asarray(d["wall_psi_body"]))
        self.n = n
        self.time, self.dt, self._next_id = float(d["time"]), float(d["dt"]), int(d["next_id"])
        # the gravity ramp's value at the saved clock (the next sub-step recomputes it from the clock)
        self._gravity_now.assign(np.asarray(d["gravity"], dtype=np.float32).reshape(1, 3))
        self._graphs.clear()

    def reset_stats(self):
        stats = np.zeros(ik.DT_STATS_SIZE, dtype=np.float32)
        stats[ik.DT_MIN] = np.float32(3.0e38)
        self._dt_stats.assign(stats)
        self._wall_hits.zero_()
        self._collider_corrections.zero_()

    def stats(self) -> dict:
        """Time-step statistics since the last :meth:`reset_stats` (a host sync); ``max_speed``
        is the largest |v| a sub-step ended with [m/s] (compare with :attr:`c0`)."""
        s = self._dt_stats.numpy().astype(np.float64)
        steps = int(s[ik.STEPS])
        return {
            "steps": steps,
            "dt_min": float(s[ik.DT_MIN]) if steps else 0.0,
            "dt_mean": float(s[ik.DT_SUM] / steps) if steps else 0.0,
            "dt_max": float(s[ik.DT_MAX]) if steps else 0.0,
            "limited_by": {
                "cfl": int(s[ik.CFL_LIMITED]),
                "force": int(s[ik.FORCE_LIMITED]),
                "viscous": int(s[ik.VISCOUS_LIMITED]),
                "frame_end": int(s[ik.FRAME_LIMITED]),
                "max_dt": int(s[ik.USER_LIMITED]),
            },
            "wall_clamps": int(self._wall_hits.numpy()[0]),
            "collider_corrections": int(self._collider_corrections.numpy()[0]),
            "max_speed": math.sqrt(max(float(s[ik.V_PEAK_SQ]), 0.0)),
        }
