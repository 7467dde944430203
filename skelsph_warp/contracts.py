# SPDX-License-Identifier: Apache-2.0
"""The plug-in contract: what force terms and smoothing updates implement, and what they may
read of the solver.

A :class:`~skelsph_warp.solver.Simulation` takes two kinds of plug-in, in the manner of
SPlisHSPlasH's ``NonPressureForceBase`` (one explicit interface per kind, not duck typing):

- a :class:`ForceTerm` (``sim.add_force(term)``), e.g.
  :class:`~skelsph_warp.control.SkeletalControl`: ``bind`` once, ``apply`` every sub-step after
  the pair passes (it adds accelerations into ``state.a``), ``on_resize`` when the state grows;
- a :class:`SmoothingUpdate` (``sim.set_smoothing_update(updater)``), e.g.
  :class:`~skelsph_warp.adaptive.AdaptiveSmoothing`: ``h_bounds`` once (it sizes the grid and
  the time step), ``update`` every sub-step before the pair passes (it writes ``state.h``).

Each declares three flags the solver reads instead of probing for attributes:

- ``graph_safe``: its per-step call launches device work only (no host reads, no host-side
  state that changes per step), so CUDA may replay a frame's sub-steps as a captured graph;
- ``uses_sim_grid``: it gathers through :attr:`ParticleView.grid_id`, so the solver must build
  its HashGrid on the current positions every sub-step even where the pair passes use cells;
- ``graph_epoch`` (optional, an int, default 0): a graph-safe plug-in that replaces an array
  its launches read (a buffer that grew, re-uploaded contours) bumps it; the solver keys its
  captured graphs by the plug-ins' epochs, so a graph holding the old array is not replayed;
- ``grows_few_lengths`` (smoothing updates only): only some lengths grow past h0, so the cell
  passes flag the cells those reach (far marks) instead of widening every traversal;
- ``uses_sim_cells`` (smoothing updates only, optional, default False): the update gathers
  through :attr:`ParticleView.sorted_view`, so a solver on cell passes sorts the particles
  before the update (instead of after it) and hands it the sort (:class:`SortedView`);
- ``gives_h0_density`` (smoothing updates only, optional, default False): every update leaves
  the density at h0 of this sub-step's positions, walls included (the fixed-h sum of eq. 2.4),
  in ``h0_density()`` (a device array in particle order): a solver with far marks takes rho
  there for the particles whose 3^d cells hold only lengths h0, instead of summing it again
  (not with thin-walled colliders: their side rule, ``FluidParams.thin_walls``, is the solver's);

optional methods of both kinds (declared below with their defaults in :data:`OPTIONAL`,
given by the base classes; the solver reads them through :func:`declared`, never by probing):

- ``on_frame(t)``: called once after each output frame, the clock at ``t`` [s] (e.g.
  :class:`~skelsph_warp.adaptive.AdaptiveSmoothing` moves key-framed contours to their nodes);
- ``resume_state()`` -> dict of numpy arrays / scalars and ``restore_state(d)``: what carries
  from one frame to the next, saved beside a cache and put back by ``skelsph_warp.resume``
  (:mod:`skelsph_warp.plugins` names each plug-in's part of the state file);
- ``on_compact(sim, new_index)`` (force terms): particles were removed between frames
  (``new_index``: old index -> new, -1 removed);

one optional method of a force term (+inf where it is missing):

- ``time_scale(sim)``: the shortest time scale of the term's own dynamics [s] (1/sqrt(k) of a
  spring, 1/k_v of a velocity gain); the solver's time step keeps dt <= min(``force_factor``,
  1/2) times it, through a device array its time-step kernel reads (no per-particle branch), so a stiff
  term cannot outrun the step (:class:`~skelsph_warp.control.SkeletalControl` declares it);

and one optional flag (``False`` where it is missing):

- ``local_frame``: it reads ``state.x`` only relative to other particles, or shifts its own
  world points by ``sim.origin`` (in float64, before any float32 cast); far from the origin the
  solver keeps positions relative to ``sim.origin`` (float32 precision) and refuses plug-ins
  without it. :class:`~skelsph_warp.control.SkeletalControl` and
  :class:`~skelsph_warp.adaptive.AdaptiveSmoothing` declare it (their key-frames and contours
  are shifted at upload).

Plug-ins see the solver through a read-only view, never its private fields:
:class:`ParticleView` (particles, lengths, walls: what a smoothing update reads; also
implemented by :class:`~skelsph_warp.adaptive.ParticleDensity`, which runs an updater without a
solver) and :class:`SolverView` (adds the clock, gravity, the time-step limits: what a force
term reads). The view's arrays are the solver's live device arrays: a plug-in writes only the
ones its kind owns (``state.a[0:n]`` for a force term, ``state.h[0:n]`` for a smoothing update,
``state.skeletal`` where a control flags particles), and holds no reference across
``on_resize`` (the state is reallocated then).

:class:`ForceTermBase` and :class:`SmoothingUpdateBase` give the conservative defaults
(not graph-safe, uses the solver's grid, no resize work), so a new plug-in states only what
differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import warp as wp


@dataclass(frozen=True)
class WallView:
    """The solver's static wall particles (Akinci et al. 2012 boundary particles).

    Attributes:
        grid_id: id of a ``wp.HashGrid`` over ``x`` with cells kappa*h0 wide (query it at a
            radius <= kappa*h0).
        x: (Nb,) wall positions [m] (vec3; z = 0 in 2D).
        psi: (Nb,) boundary masses psi_b [kg]: rho_b dx^d / S, rho_b the density of the wall's
            extrapolated pressure (Adami et al. 2012) from the initial fluid, primed once before
            the first sub-step and then held (``skelsph_warp.kernels.boundary``; fed back every
            sub-step it pumped energy into water at rest).
    """

    grid_id: wp.uint64
    x: wp.array
    psi: wp.array


@dataclass(frozen=True)
class SortedView:
    """The solver's particles sorted by cell for this sub-step (``kernels/cells.py``), as the
    cell pair passes read them: what a smoothing update that declares ``uses_sim_cells`` may
    gather through instead of building a grid of its own.

    Attributes:
        cells: the :class:`~skelsph_warp.kernels.bundles.CellGrid` (cells kappa*h0 wide; its
            ``h_max`` and ``far`` are not filled yet: the update has not written the lengths).
        particles: the :class:`~skelsph_warp.kernels.bundles.SortedParticles` (x [m], mass [kg]
            in cell order; ``xh``'s h entries are the lengths of the step before).
        walls: the :class:`~skelsph_warp.kernels.bundles.Walls` bundle (ranges in the same table,
            near-wall flags); an empty bundle where ``has_walls`` is False.
        has_walls: whether the scene has wall particles.
        fast_math: whether the solver builds its pair passes with CUDA's approximate arithmetic
            (``FluidParams.fast_math`` on a CUDA device), for a gather that should match them.
        row_subcells: 2 where each cell is sorted by its halves along the rows' axis (a fixed-h
            gather may trim its rows by them, ``kernels.cells.row_visit_func``), else 1.
        compact_pairs: whether the solver's pair passes test candidates into hit masks first
            (``kernels.traversal.kept_slots_func``), for a gather that should loop as they do.
    """

    cells: object
    particles: object
    walls: object
    has_walls: bool
    fast_math: bool = False
    row_subcells: int = 1
    compact_pairs: bool = False


@runtime_checkable
class ParticleArrays(Protocol):
    """Device arrays of a particle set (the first ``n`` entries are live)."""

    x: wp.array  # positions [m] (vec3)
    h: wp.array  # smoothing lengths [m]
    mass: wp.array  # [kg]
    rho: wp.array  # density [kg/m^d]
    skeletal: wp.array  # 1 for skeletal particles (int32)


@runtime_checkable
class ParticleView(Protocol):
    """What a smoothing update may read: a particle set, its lengths and its walls."""

    @property
    def device(self) -> wp.context.Device: ...  # Warp device the arrays live on

    @property
    def dim(self) -> int: ...  # 2 or 3

    @property
    def kernel(self) -> str: ...  # smoothing kernel name ("cubic", "wendland")

    @property
    def support(self) -> float: ...  # kernel support radius kappa, in units of h

    @property
    def h0(self) -> float: ...  # reference smoothing length [m]

    @property
    def n(self) -> int: ...  # live particle count

    @property
    def state(self) -> ParticleArrays: ...  # device arrays (first n live)

    @property
    def grid_id(self) -> wp.uint64: ...  # HashGrid over state.x[:n], built this step when uses_sim_grid

    @property
    def walls(self) -> WallView | None: ...  # wall particles, None where there are none

    @property
    def origin(self) -> np.ndarray: ...  # (3,) float64 [m]: state.x = world - origin (0 unless the scene lies far out)

    @property
    def sorted_view(self) -> SortedView | None: ...  # this sub-step's cell sort, during update() of an updater with uses_sim_cells; else None


@runtime_checkable
class SolverView(ParticleView, Protocol):
    """What a force term may read: :class:`ParticleView` plus the clock, gravity and limits.

    ``state`` here also has ``v`` [m/s], ``a`` [m/s^2], ``p`` [Pa] and ``ids``.
    """

    @property
    def time(self) -> float: ...  # host time at the last frame boundary [s]

    @property
    def time_array(self) -> wp.array: ...  # device clock (float64[1]) [s], runs ahead inside a frame

    @property
    def gravity(self) -> wp.vec3: ...  # this sub-step's g [m/s^2], a host copy (a device sync)

    @property
    def gravity_array(self) -> wp.array: ...  # this sub-step's g on the device (vec3[1]), follows a gravity ramp

    @property
    def limits(self) -> wp.array: ...  # device maxima for dt; index 0: max |a|^2, atomic_max into it

    @property
    def fluid_region(self) -> tuple: ...  # (lo, hi) of length dim [m]: where the walls let fluid be, +-inf open

    @property
    def c0(self) -> float: ...  # the sound speed [m/s] (10x the scene's expected top speed by default)


#: the optional members of a plug-in and their defaults (a plug-in may leave them out; the base
#: classes carry these defaults). Flags are read as values; a method default of None means
#: "not called" (``time_scale``: no limit of its own, +inf).
OPTIONAL = {
    "local_frame": False,  # reads state.x only relative to other particles or shifts by sim.origin
    "graph_epoch": 0,  # bumped when a graph-safe plug-in replaces an array its launches read
    "uses_sim_cells": False,  # smoothing updates: gathers through ParticleView.sorted_view
    "gives_h0_density": False,  # smoothing updates: each update leaves rho at h0 in h0_density()
    "h0_density": None,  # smoothing updates: h0_density() -> wp.array (particle order) after update()
    "time_scale": None,  # force terms: time_scale(sim) -> [s], +inf where missing
    "on_compact": None,  # force terms: on_compact(sim, new_index) after particles were removed
    "on_frame": None,  # on_frame(t) after each output frame [s]
    "resume_state": None,  # resume_state() -> dict
    "restore_state": None,  # restore_state(d)
}


def declared(hook, name: str):
    """The value of the optional member ``name`` (a key of :data:`OPTIONAL`) of ``hook``: its own
    where it declares it, else the documented default (a bound method, or None for a method)."""
    try:
        default = OPTIONAL[name]
    except KeyError:
        raise KeyError(f"{name}: not an optional plug-in member (see skelsph_warp.contracts.OPTIONAL)") from None
    return getattr(hook, name, default)


@runtime_checkable
class ForceTerm(Protocol):
    """An external acceleration added every sub-step (``Simulation.add_force``)."""

    graph_safe: bool
    uses_sim_grid: bool
    local_frame: bool  # optional (OPTIONAL gives the defaults)
    graph_epoch: int  # optional

    def bind(self, sim: SolverView) -> None:
        """Called once by ``add_force``: allocate, upload, validate against the simulation."""

    def apply(self, sim: SolverView) -> None:
        """Add accelerations into ``sim.state.a[0:sim.n]`` (device launches only)."""

    def on_resize(self, sim: SolverView) -> None:
        """The state was reallocated to a larger capacity: re-allocate what is sized by it."""

    # -- optional (OPTIONAL gives the defaults; ForceTermBase implements them) --
    def time_scale(self, sim: SolverView) -> float:
        """The shortest time scale of the term's own dynamics [s]: 1/sqrt(k) of a spring of
        stiffness k [1/s^2], 1/k_v of a velocity gain k_v [1/s]. The solver keeps
        dt <= min(force_factor, 1/2) * time_scale (read at add_force and before each frame), so an
        explicit step of the term stays stable whatever its gains; +inf: no limit."""

    def on_compact(self, sim: SolverView, new_index: np.ndarray) -> None:
        """Particles were removed between frames: ``new_index`` maps old index -> new (-1: removed)."""

    def on_frame(self, t: float) -> None:
        """After each output frame, the clock at ``t`` [s]."""

    def resume_state(self) -> dict:
        """What carries from one frame to the next (host copies: numpy arrays and scalars)."""

    def restore_state(self, d: dict) -> None:
        """Put back what :meth:`resume_state` returned (the plug-in is bound)."""


@runtime_checkable
class SmoothingUpdate(Protocol):
    """A per-step smoothing-length update (``Simulation.set_smoothing_update``)."""

    graph_safe: bool
    uses_sim_grid: bool
    grows_few_lengths: bool
    uses_sim_cells: bool  # optional (OPTIONAL gives the defaults)
    local_frame: bool  # optional
    graph_epoch: int  # optional

    def h_bounds(self, sim: ParticleView) -> tuple[float, float]:
        """(lowest, highest) length any particle can get [m]; sizes the grid and the time step."""

    def update(self, sim: ParticleView) -> None:
        """Write new lengths into ``sim.state.h[0:sim.n]`` (device launches only)."""

    # -- optional (OPTIONAL gives the defaults; SmoothingUpdateBase implements them) --
    def on_frame(self, t: float) -> None:
        """After each output frame, the clock at ``t`` [s]."""

    def resume_state(self) -> dict:
        """What carries from one update to the next (host copies)."""

    def restore_state(self, d: dict) -> None:
        """Put back what :meth:`resume_state` returned (before the next update)."""


class _PluginDefaults:
    """What both kinds' bases give: not graph-safe, reads the solver's grid, world coordinates,
    no per-frame work and no state to resume."""

    graph_safe = False
    uses_sim_grid = True
    local_frame = False
    graph_epoch = 0

    def on_frame(self, t: float) -> None:
        pass

    def resume_state(self) -> dict:
        return {}

    def restore_state(self, d: dict) -> None:
        pass


class ForceTermBase(_PluginDefaults):
    """Defaults for a :class:`ForceTerm`: not graph-safe, reads the solver's grid, no resize work,
    no time scale of its own (``time_scale`` returns +inf)."""

    def time_scale(self, sim: SolverView) -> float:
        return math.inf

    def on_resize(self, sim: SolverView) -> None:
        pass

    def on_compact(self, sim: SolverView, new_index: np.ndarray) -> None:
        pass


class SmoothingUpdateBase(_PluginDefaults):
    """Defaults for a :class:`SmoothingUpdate`: not graph-safe, reads the solver's grid, every
    length may grow."""

    grows_few_lengths = False
    uses_sim_cells = False


def check_plugin(name: str, obj, protocol) -> None:
    """Raise a ValueError naming ``name`` and each member of ``protocol`` that ``obj`` lacks."""
    members = [m for m in protocol_members(protocol) if m not in OPTIONAL and not hasattr(obj, m)]
    if members:
        raise ValueError(f"{name}: {type(obj).__name__} does not implement {protocol.__name__}; missing "
                         f"{', '.join(members)} (see skelsph_warp.contracts; {protocol.__name__}Base gives defaults)")


def protocol_members(protocol) -> list[str]:
    """The member names ``protocol`` (e.g. :class:`ForceTerm`) declares, its bases' first, the
    optional ones (:data:`OPTIONAL`) included: what a plug-in of that kind implements."""
    names = []
    for klass in reversed(protocol.__mro__):
        if klass is object or klass is Protocol or not getattr(klass, "_is_protocol", False):
            continue
        for m in list(getattr(klass, "__annotations__", {})) + [k for k in vars(klass) if not k.startswith("_")]:
            if m not in names:
                names.append(m)
    return names
