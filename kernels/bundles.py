# SPDX-License-Identifier: Apache-2.0
"""Argument bundles of the pair passes: what a pass reads, grouped by physics.

The pair kernels (``density.py``, ``forces.py``) read the same groups of arrays and constants:
the particles (sorted by cell, or under a ``wp.HashGrid``), the cell table, the wall particles
and the fluid's constants. Each group is one ``@wp.struct`` here, so a kernel signature names
a few bundles plus the arrays it writes, and a launch reads
``inputs=[bundles..., arrays read], outputs=[arrays written]``.

Structs are passed to kernels by value and hold array *descriptors*: a bundle built before an
array is reallocated still points at the old one, so whoever owns the arrays rebuilds the bundle
when it reallocates them (``skelsph_warp.neighbors.CellList.bundle``, the solver's
``_allocate_sorted`` and ``_build_walls``). Every kernel and ``@wp.func`` here runs on ``cpu``
and ``cuda:N``.

The ``make_*`` helpers fill a bundle from keyword arguments (Warp structs take no constructor
arguments), so a field set is written once.
"""

from __future__ import annotations

import warp as wp

from .slot_loads import unchecked_slot_array


@wp.struct
class CellGrid:
    """Particles binned into a hashed table of cells and sorted by cell (``kernels/cells.py``).

    A pair pass visits ``reach`` cells each way around a particle's own (1 for fixed h) and reads
    each cell's particles as the range ``[start[key], end[key])`` of the sorted arrays.
    """

    start: wp.array(dtype=wp.int32)  # first sorted slot of each cell (by hashed key)
    end: wp.array(dtype=wp.int32)  # one past the last sorted slot of each cell (start = end: empty)
    order: wp.array(dtype=wp.int32)  # order[k]: particle index of sorted slot k
    h_max: wp.array(dtype=float)  # largest h in each cell [m] (adapted h; filled by the gather)
    far: wp.array(dtype=wp.int32)  # 1: a particle whose support passes one cell reaches this cell
    h_top: wp.array(dtype=float)  # [1]: the largest h of this sub-step's particles [m] (adapted h; the solver's length pass)
    split: wp.array(dtype=wp.int32)  # first slot of each cell's upper half along the rows' axis (row sub-cells 2)
    width: float  # cell width kappa h0 [m]
    dims: wp.vec3i  # cells in the hash table along x, y, z (each a power of two)
    reach: int  # cells each way a pair pass visits: ceil(h_max / h0)
    # far marks split: the sorted slots of the particles in cells not CELL_PLAIN, the first
    # marked_count[0] valid (``kernels.cells.list_marked_slots``); the "marked" launches run over them
    marked: wp.array(dtype=wp.int32)
    marked_count: wp.array(dtype=wp.int32)  # [1]


@wp.struct
class SortedParticles:
    """Per-particle data in cell order (slot k holds particle ``order[k]``)."""

    xh: wp.array(dtype=wp.vec4)  # (x, y, z, h) [m]: position and smoothing length in one 16-byte load
    mass: wp.array(dtype=float)  # [kg]


@wp.struct
class GridParticles:
    """Particles under a ``wp.HashGrid`` (unsorted, the caller's order)."""

    grid: wp.uint64  # id of the HashGrid built on x
    x: wp.array(dtype=wp.vec3)  # positions [m]
    h: wp.array(dtype=float)  # smoothing lengths [m]
    mass: wp.array(dtype=float)  # [kg]
    radius: float  # query radius kappa h_max [m]: bounds every pair's support


@wp.struct
class Walls:
    """Static wall (boundary) particles, Akinci et al. (2012), with their pressure of Adami et
    al. (2012) (``kernels/forces.py``); both neighbour searches' views of them."""

    x: wp.array(dtype=wp.vec3)  # positions [m], in cell order
    psi: wp.array(dtype=float)  # boundary mass psi_b [kg] each wall particle stands for
    grid: wp.uint64  # HashGrid over x (HashGrid passes; 0: none)
    cells: CellGrid  # their ranges in a table of the fluid's width and dims (cell passes)
    near: wp.array(dtype=wp.int32)  # 1 for each cell with a wall particle within reach
    v: wp.array(dtype=wp.vec3)  # velocity [m/s] the viscous terms see: 0, the wall's own, or the no-slip ghost's
    # read only by passes built for colliders (``skelsph_warp.boundary``):
    normal: wp.array(dtype=wp.vec4)  # (unit normal n into the fluid, s): the thin-wall rule n . (x_f - x_w) > s
    coupling: wp.array(dtype=float)  # weight of the viscous terms: 1 no-slip, 0 free-slip
    u: wp.array(dtype=wp.vec3)  # the wall's own (rigid) velocity [m/s]
    acc: wp.array(dtype=wp.vec3)  # the wall's acceleration [m/s^2] (Adami's g - a_w)
    body: wp.array(dtype=wp.int32)  # which boundary each wall particle belongs to (loads per body)
    # the wall particles with fluid within reach this sub-step (``kernels/wall_activity.py``):
    active: wp.array(dtype=wp.int32)  # their slots, the first active_count[0] valid
    active_count: wp.array(dtype=wp.int32)  # [1]


@wp.struct
class EquationOfState:
    """Constants of the equation of state: Tait, eq. (2.16), or linear, eq. (2.15)."""

    rho0: float  # rest density [kg/m^d]
    stiffness: float  # Tait B = rho0 c0^2 / gamma [Pa], or linear k [m^2/s^2]
    gamma: float  # Tait exponent (7 for water; unused by the linear form)


@wp.struct
class FluidConstants:
    """What every pair pass of one sub-step reads besides particles and walls."""

    eos: EquationOfState
    gravity_now: wp.array(dtype=wp.vec3)  # this sub-step's g [m/s^2] (vec3[1]; a gravity ramp sets it on the device)
    support: float  # kappa: a pair interacts when r < kappa max(h_i, h_j)
    c0: float  # speed of sound [m/s]
    nu: float  # kinematic viscosity of eq. (2.17) [m^2/s] (0 unless laminar)
    alpha: float  # Monaghan artificial viscosity alpha (0 unless artificial)
    delta: float  # delta-SPH density diffusion coefficient (continuity density)
    inv_cs2: float  # 1 / (dp/drho at rho0) [s^2/m^2]: the hydrostatic part removed from the diffusion


def make_cell_grid(start, end, order, h_max, far, width: float, dims, reach: int = 1, h_top=None,
                   split=None, marked=None, marked_count=None) -> CellGrid:
    """``dims``: each a power of two (the keys wrap by a mask, ``kernels.cells.wrap``); the per-cell
    tables (``start``, ``end``, ``h_max``, ``split``) contiguous, as the pair passes read them by slot
    (``kernels.slot_loads``). A ValueError names the argument otherwise."""
    sides = [int(d) for d in dims]
    if any(d < 1 or d & (d - 1) for d in sides):
        raise ValueError(f"dims: each side of the cell table must be a power of two, got {sides}")
    g = CellGrid()
    g.start = unchecked_slot_array(start, "CellGrid.start", 4)
    g.end = unchecked_slot_array(end, "CellGrid.end", 4)
    g.h_max = unchecked_slot_array(h_max, "CellGrid.h_max", 4)
    g.order, g.far = order, far
    if h_top is not None:
        g.h_top = h_top
    if split is not None:
        g.split = unchecked_slot_array(split, "CellGrid.split", 4)
    if marked is not None:
        g.marked, g.marked_count = marked, marked_count
    g.width, g.dims, g.reach = float(width), dims, int(reach)
    return g


def make_sorted_particles(xh, mass) -> SortedParticles:
    """The pair passes read ``xh`` and ``mass`` by slot (``kernels.slot_loads``): both must be contiguous,
    ``xh`` 16-byte aligned (a ValueError names the field otherwise)."""
    s = SortedParticles()
    s.xh = unchecked_slot_array(xh, "SortedParticles.xh", 16)
    s.mass = unchecked_slot_array(mass, "SortedParticles.mass", 4)
    return s


def make_grid_particles(grid, x, h, mass, radius: float) -> GridParticles:
    g = GridParticles()
    g.grid, g.x, g.h, g.mass, g.radius = grid, x, h, mass, float(radius)
    return g


def make_walls(x, psi, grid=0, cells: CellGrid | None = None, near=None, v=None, normal=None, u=None, acc=None,
               body=None, coupling=None, active=None, active_count=None) -> Walls:
    """``cells``/``near`` None: a HashGrid-only view (their fields stay null arrays); ``v`` None:
    walls at rest (read only by passes built for no-slip walls); ``normal``, ``u``, ``acc``,
    ``body``, ``coupling``: read only by passes built for colliders; ``active``, ``active_count``:
    read only by the walls' gathers (``kernels/boundary.py``), filled each sub-step by
    ``kernels/wall_activity.py``. The pair passes read ``x``, ``psi``, ``v``, ``normal`` and
    ``coupling`` by slot (``kernels.slot_loads``): each must be contiguous (a ValueError names the
    field otherwise)."""
    w = Walls()
    for name, arr in (("u", u), ("acc", acc), ("body", body), ("active", active), ("active_count", active_count)):
        if arr is not None:
            setattr(w, name, arr)
    w.x = unchecked_slot_array(x, "Walls.x", 4)
    w.psi = unchecked_slot_array(psi, "Walls.psi", 4)
    if normal is not None:  # the colliders' pair loops read these by slot too
        w.normal = unchecked_slot_array(normal, "Walls.normal", 16)
    if coupling is not None:
        w.coupling = unchecked_slot_array(coupling, "Walls.coupling", 4)
    w.grid = wp.uint64(grid)
    if cells is not None:
        w.cells = cells
    if near is not None:
        w.near = near
    if v is not None:
        w.v = unchecked_slot_array(v, "Walls.v", 4)
    return w


def make_eos(rho0: float, stiffness: float, gamma: float) -> EquationOfState:
    e = EquationOfState()
    e.rho0, e.stiffness, e.gamma = float(rho0), float(stiffness), float(gamma)
    return e


def make_fluid_constants(eos: EquationOfState, gravity_now, support: float, c0: float, nu: float = 0.0,
                         alpha: float = 0.0, delta: float = 0.0, inv_cs2: float = 0.0) -> FluidConstants:
    """``gravity_now``: a ``wp.array`` of one ``wp.vec3`` [m/s^2] (``Simulation.gravity_array``): the
    kernels read ``gravity_now[0]``, so a ramp written on the device needs no new bundle."""
    if not isinstance(gravity_now, wp.array) or gravity_now.dtype != wp.vec3 or gravity_now.shape != (1,):
        raise TypeError(f"gravity_now: expected a wp.array of one wp.vec3, got {gravity_now!r}")
    f = FluidConstants()
    f.eos, f.gravity_now, f.support, f.c0 = eos, gravity_now, float(support), float(c0)
    f.nu, f.alpha, f.delta, f.inv_cs2 = float(nu), float(alpha), float(delta), float(inv_cs2)
    return f
