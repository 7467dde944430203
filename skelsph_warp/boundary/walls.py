# SPDX-License-Identifier: Apache-2.0
"""Every boundary of a scene as one set of wall particles: the ``Walls`` bundle the pair passes take.

:class:`WallSet` concatenates the tank (:class:`~skelsph_warp.boundary.box.BoxBoundary`) and each
collider (:class:`~skelsph_warp.boundary.mesh.MeshBoundary`) into one list of wall particles
(body frame, normal into the fluid, body index), owns the device arrays (positions in cell
order, mass psi_b, Adami sums, p_b/rho_b^2, velocities, accelerations), the walls' cell list and
HashGrid, and the pose tables of moving colliders.

- **Static walls** (no collider moves) are sorted into cell order once, on the host.
- **Moving walls**: :meth:`WallSet.move` runs each sub-step before the pair passes: the poses at
  the device clock (``kernels.colliders.body_poses``), the moving colliders' wall particles placed
  rigidly and sorted by cell, merged into the static ones' order (sorted once:
  :meth:`~skelsph_warp.neighbors.CellList.build_after_kept`), then each sorted slot's position, normal, velocity
  v_w = V + omega x r and acceleration a_w = A + omega x (omega x r), and its mass carried over
  from the slot it had before. No host read: captured CUDA graphs replay it.

Body rows: collider k is body k (``Scene.colliders`` order), the tank is the last body.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..kernels import bundles
from ..kernels import cells as cells_kernels
from ..kernels import colliders as ck
from ..kernels import wall_activity as wa
from ..neighbors import CellList, NeighborGrid
from .box import BoxBoundary
from .mesh import MeshBoundary


def lattice_phase(scene) -> np.ndarray:
    """(3,) a point of the fluid's lattice [m] (world): the first fluid particle, else the domain's
    corner plus dx/2 (where :func:`skelsph_warp.scene.fill_box` starts)."""
    phase = np.zeros(3)
    if len(scene.positions):
        phase[: scene.dim] = scene.positions[0]
    elif scene.domain_lo is not None:
        phase[: scene.dim] = np.asarray(scene.domain_lo) + 0.5 * scene.dx
    return phase


class WallSet:
    """All wall particles of a scene on one device.

    Args:
        scene: the :class:`~skelsph_warp.scene.Scene` (its ``walls`` and ``colliders``).
        dx, h0: lattice spacing and reference smoothing length [m]; support: kappa.
        shell_h: the largest smoothing length a collider's shell must serve [m] (h_max).
        particle_mass: the rest mass a wall particle starts with [kg].
        origin: (3,) origin of the solver's frame [m].
        velocity_mode: ``"rest"`` or ``"no_slip"`` (``FluidParams.wall_velocity``).
        device: Warp device.
        thin_walls: the thin-wall side rule is on (``FluidParams.thin_walls``): thin parts of a
            collider get a layer per side (:class:`~skelsph_warp.boundary.mesh.MeshBoundary`).
        continuity: the solver integrates density (``FluidParams.density = "continuity"``): the
            sums scattered for the next sub-step get an array of their own (``sums_next``).
        row_subcells: the walls' cell list sorted by half-cells along the rows' axis (2) or not
            (1), as the fluid's (``FluidParams.row_subcells``; :class:`CellList`).

    Arrays a scene never reads are one-element placeholders (memory per particle, issue 30):
    ``sums_next`` without continuity, ``v`` for walls at rest in a tank alone, the collider rows
    without colliders; the static walls' cell list keeps only its ranges (:meth:`CellList.freeze`),
    and their HashGrid is built on first use (:meth:`hash_grid`: the HashGrid passes, plug-ins).
    """

    _all_bundle = None  # bundle_over_all's, made on first use

    def __init__(self, scene, dx: float, h0: float, support: float, shell_h: float, particle_mass: float,
                 origin: np.ndarray, velocity_mode: str, device, thin_walls: bool = False,
                 continuity: bool = False, row_subcells: int = 1):
        self.dim = scene.dim
        self.device = device
        self.dx = float(dx)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.shell_h = float(shell_h)
        self.box = BoxBoundary(scene, h0, support, self.origin)
        phase = lattice_phase(scene) - self.origin
        thickness = support * self.shell_h
        self.meshes = [MeshBoundary(c, k, dx, phase, thickness, self.dim, self.origin, device, thin_walls)
                       for k, c in enumerate(scene.colliders)]
        if self.box.kind == "box" and len(self.box):
            for m in self.meshes:  # the tank's own wall particles stand outside its fluid region
                if not m.moving:
                    m.keep_within(self.box.clamp_lo, self.box.clamp_hi, self.dim)
        self.box_body = len(self.meshes)
        self.has_colliders = bool(self.meshes)
        self.moving = any(m.moving for m in self.meshes)
        self.names = [m.collider.name for m in self.meshes]
        def part(m):
            return (m.positions, np.c_[m.normals, m.side_offsets], np.full(len(m), m.body, np.int32),
                    np.full(len(m), 1.0 if m.collider.slip == "no_slip" else 0.0, np.float32))

        # body order: static colliders, the tank, then the moving colliders (a range of their own,
        # the only wall particles whose near-cell flags change from one sub-step to the next)
        parts = [part(m) for m in self.meshes if not m.moving]
        parts.append((self.box.positions, np.c_[self.box.normals, np.zeros(len(self.box))],
                      np.full(len(self.box), self.box_body, np.int32), np.ones(len(self.box), np.float32)))
        parts += [part(m) for m in self.meshes if m.moving]
        self.first_moving = int(sum(len(q[0]) for q in parts) - sum(len(m) for m in self.meshes if m.moving))
        # the tank alone: exactly the positions (and order) of the solver before colliders
        x = np.concatenate([q[0] for q in parts]).astype(np.float32)
        normal = np.concatenate([q[1] for q in parts]).astype(np.float32)
        body = np.concatenate([q[2] for q in parts])
        coupling = np.concatenate([q[3] for q in parts]).astype(np.float32)
        nb = self.count = len(x)
        self.clamp_lo, self.clamp_hi = wp.vec3(*self.box.clamp_lo), wp.vec3(*self.box.clamp_hi)
        with wp.ScopedDevice(device):
            self.x = wp.array(x, dtype=wp.vec3)
            # wall particles sit on the fluid's lattice, several layers deep, so each stands for one
            # lattice cell: psi_b = rho0 dx^d (Akinci's psi = rho0 / sum_k W_bk is meant for a single
            # layer; on a multi-layer wall it doubles the outer layer's weight, measured +8% density)
            self.psi = wp.full(nb, particle_mass, dtype=float)
            self.sums = wp.zeros(nb, dtype=wp.vec2)  # Adami eq. 27 numerator, denominator
            self.pressure_terms = wp.zeros(max(nb, 1), dtype=float)  # p_b / rho_b^2 the cell force pass reads
            self.sums_next = wp.zeros(nb if continuity else 1, dtype=wp.vec2)  # continuity: filled for the next step
            # read only by the collider variants: a tank alone keeps one-element placeholders
            per_wall = nb if self.has_colliders else 0
            self.normal = wp.array(normal, dtype=wp.vec4) if per_wall else wp.zeros(1, dtype=wp.vec4)
            self.body = wp.array(body.astype(np.int32), dtype=wp.int32) if per_wall else wp.zeros(1, dtype=wp.int32)
            self.coupling = wp.array(coupling, dtype=float) if per_wall else wp.zeros(1, dtype=float)
            self.u = wp.zeros(max(per_wall, 1), dtype=wp.vec3)  # the walls' own velocity [m/s]
            self.acc = wp.zeros(max(per_wall, 1), dtype=wp.vec3)  # their acceleration [m/s^2]
            # the velocity the viscous terms see: the no-slip ghost's, the walls' own (colliders), or
            # none at all (a tank at rest: no pass reads it)
            if velocity_mode == "no_slip":
                self.v = wp.zeros(max(nb, 1), dtype=wp.vec3)
            else:
                self.v = self.u if self.has_colliders else wp.zeros(1, dtype=wp.vec3)
            self.grid = NeighborGrid(h0, dim=self.dim, device=device)
            self._grid_built = False
            self.cells = CellList(h0, dim=self.dim, capacity=nb, device=device, row_subcells=row_subcells)
            self.near = wp.zeros_like(self.cells.cell_start)  # cells with a wall particle in reach
            # the wall particles with fluid within reach, found each sub-step (find_active)
            self.active = wp.zeros(max(nb, 1), dtype=wp.int32)
            self.active_count = wp.zeros(1, dtype=wp.int32)
            self._stamp = wp.zeros(1, dtype=wp.int32)
            self._reached = wp.zeros_like(self.cells.cell_start)  # cells stamped by fluid within reach
            self._setup_bodies(x, normal, body, coupling, particle_mass)
        if not self.moving:
            self._bin_static()
        self.bundle = bundles.make_walls(self.x, self.psi, self.grid.id, self.cells.bundle, self.near, self.v,
                                         normal=self.normal, u=self.u, acc=self.acc, body=self.body,
                                         coupling=self.coupling, active=self.active, active_count=self.active_count)

    # -- construction -----------------------------------------------------------------------------
    def _setup_bodies(self, x, normal, body, coupling, particle_mass):
        count = len(self.meshes) + 1
        starts, counts, cubic = np.zeros(count, np.int32), np.zeros(count, np.int32), np.zeros(count, np.int32)
        times, trans, rates, rots, turns = [], [], [], [], []
        for m in self.meshes:
            if not m.moving:
                continue
            tab = m.collider.motion.device_tables()
            starts[m.body], counts[m.body], cubic[m.body] = len(times), len(tab["times"]), tab["cubic"]
            times += list(tab["times"])
            trans += list(tab["translations"] + m.offset)
            rates += list(tab["tangents"])
            rots += list(tab["rotations"])
            turns += list(tab["turns"])
        if not times:
            times, trans, rates, rots, turns = [0.0], [np.zeros(3)], [np.zeros(3)], [np.eye(3)], [np.zeros(3)]
        keys = ck.BodyKeys()
        keys.start, keys.count, keys.cubic = (wp.array(a, dtype=wp.int32) for a in (starts, counts, cubic))
        keys.time = wp.array(np.array(times, np.float64), dtype=wp.float64)
        keys.translation = wp.array(np.array(trans, np.float32), dtype=wp.vec3)
        keys.rate = wp.array(np.array(rates, np.float32), dtype=wp.vec3)
        keys.rotation = wp.array(np.array(rots, np.float32), dtype=wp.mat33)
        keys.turn = wp.array(np.array(turns, np.float32), dtype=wp.vec3)
        self.keys = keys
        self.body_count = count
        self.poses = self._make_poses(count)  # at the start of the sub-step (the wall particles')
        self.poses_end = self._make_poses(count) if self.moving else self.poses  # after it (the safety net's)
        clock = wp.zeros(1, dtype=wp.float64)
        wp.launch(ck.body_poses, count, inputs=[self.keys, clock], outputs=[self.poses], device=self.device)
        if self.moving:
            wp.launch(ck.body_poses, count, inputs=[self.keys, clock], outputs=[self.poses_end], device=self.device)
            nb = len(x)
            self.x_body = wp.array(x, dtype=wp.vec3)
            self.normal_body = wp.array(normal, dtype=wp.vec4)
            self.body_of = wp.array(body.astype(np.int32), dtype=wp.int32)
            self.psi_body = wp.full(nb, particle_mass, dtype=float)
            self.coupling_body = wp.array(coupling, dtype=float)
            self.x_placed = wp.zeros(nb, dtype=wp.vec3)
            self._sorted_once = False
            self._placed_static = False
        if self.meshes:
            mc = ck.MeshColliders()
            mc.mesh = wp.array(np.array([m.mesh.id for m in self.meshes], np.uint64), dtype=wp.uint64)
            mc.body = wp.array(np.array([m.body for m in self.meshes], np.int32), dtype=wp.int32)
            mc.mode = wp.array(np.array([m.mode for m in self.meshes], np.int32), dtype=wp.int32)
            mc.lo = wp.array(np.array([m.bounds[0] for m in self.meshes]), dtype=wp.vec3)
            mc.hi = wp.array(np.array([m.bounds[1] for m in self.meshes]), dtype=wp.vec3)
            mc.friction = wp.array(np.array([m.collider.friction for m in self.meshes], np.float32), dtype=float)
            mc.count = len(self.meshes)
            self.colliders = mc
        self.force = wp.zeros(count, dtype=wp.vec3)
        self.torque = wp.zeros(count, dtype=wp.vec3)

    @staticmethod
    def _make_poses(count: int) -> ck.BodyPoses:
        p = ck.BodyPoses()
        p.rotation = wp.zeros(count, dtype=wp.mat33)
        p.translation, p.velocity, p.spin, p.acceleration = (wp.zeros(count, dtype=wp.vec3) for _ in range(4))
        return p

    def _bin_static(self):
        """Store the (static) wall particles in cell order and range their cells; the cell list
        is then frozen (its ranges kept, its sort buffers freed)."""
        nb = self.count
        if nb == 0:
            return
        self.cells.build(self.x, nb)
        order = self.cells.order.numpy()[:nb]
        if np.any(order != np.arange(nb)):
            self.x.assign(self.x.numpy()[order])  # wall particles carry no identity
            if self.has_colliders:
                self.normal.assign(self.normal.numpy()[order])
                self.body.assign(self.body.numpy()[order])
                self.coupling.assign(self.coupling.numpy()[order])
            self.cells.build(self.x, nb)
        self.cells.freeze()

    def hash_grid(self) -> NeighborGrid:
        """The walls' ``wp.HashGrid`` (the HashGrid passes, plug-ins through ``Simulation.walls``),
        built over the positions on first use and named in :attr:`bundle` from then on; moving
        walls rebuild it in :meth:`move` where asked."""
        if not self._grid_built:
            if self.count:
                self.grid.build(self.x)
            self._grid_built = True
            self.bundle.grid = self.grid.id
            if self._all_bundle is not None:
                self._all_bundle.grid = self.grid.id
        return self.grid

    def mark_near(self, reach: int):
        """Flag the cells within ``reach`` cells of a wall particle (fluid elsewhere skips wall work).
        Moving walls: the static particles' flags once (``near_static``), copied each sub-step
        before the moving particles add theirs (:meth:`move`)."""
        self.near.zero_()
        self._reach = reach
        if not self.count:
            return
        if self.moving:
            static = self.x_placed[: self.first_moving]  # placed by move(), which calls this
            if self.first_moving:
                wp.launch(cells_kernels.mark_wall_cells, self.first_moving,
                          inputs=[static, self.cells.inv_cell, self.cells.dims, reach, reach if self.dim == 3 else 0],
                          outputs=[self.near], device=self.device)
            self.near_static = wp.clone(self.near)
            self._mark_moving(reach)
            return
        wp.launch(cells_kernels.mark_wall_cells, self.count,
                  inputs=[self.x, self.cells.inv_cell, self.cells.dims, reach, reach if self.dim == 3 else 0],
                  outputs=[self.near],
                  device=self.device)

    def _mark_moving(self, reach: int):
        count = self.count - self.first_moving
        if count:
            wp.launch(cells_kernels.mark_wall_cells, count,
                      inputs=[self.x_placed[self.first_moving:], self.cells.inv_cell, self.cells.dims, reach,
                              reach if self.dim == 3 else 0],
                      outputs=[self.near], device=self.device)

    # -- per sub-step ---------------------------------------------------------------------------
    def move(self, clock: wp.array, reach: int, rebuild_grid: bool = False):
        """Moving walls: poses at the device clock, wall particles placed, re-sorted by cell, their
        velocities and accelerations set, the near-cell flags renewed (no host sync)."""
        nb = self.count
        wp.launch(ck.body_poses, self.body_count, inputs=[self.keys, clock], outputs=[self.poses], device=self.device)
        if self._sorted_once:  # each slot's mass back to its particle before the slots change
            wp.launch(ck.save_wall_mass, nb, inputs=[self.cells.order, self.psi], outputs=[self.psi_body], device=self.device)
        # the static colliders' and the tank's particles (the first first_moving) are placed and
        # sorted once; each sub-step places and sorts the moving ones and merges them in
        first = 0 if not self._placed_static else self.first_moving
        if nb > first:
            wp.launch(ck.place_wall_particles, nb - first,
                      inputs=[self.x_body[first:], self.body_of[first:], self.poses], outputs=[self.x_placed[first:]],
                      device=self.device)
        self._placed_static = True
        self.cells.build_after_kept(self.x_placed, nb, self.first_moving)
        wp.launch(ck.gather_moving_walls, nb,
                  inputs=[self.cells.order, self.x_placed, self.normal_body, self.body_of, self.psi_body,
                          self.coupling_body, self.poses],
                  outputs=[self.x, self.normal, self.u, self.acc, self.body, self.psi, self.coupling], device=self.device)
        self._sorted_once = True
        if getattr(self, "near_static", None) is None or reach != self._reach:
            self.mark_near(reach)
        else:  # the static particles' flags, then the moving ones' at their new places
            wp.copy(self.near, self.near_static)
            self._mark_moving(reach)
        if rebuild_grid:
            self.grid.build(self.x)
            if not self._grid_built:
                self._grid_built = True
                self.bundle.grid = self.grid.id

    def find_active(self, xh: wp.array, cells: bundles.CellGrid, n: int):
        """This sub-step's wall particles with fluid within reach into ``active`` /
        ``active_count`` (the bundle's), from the fluid's cell sort (``xh`` its first ``n``
        sorted slots, ``cells`` its table); three launches, no host read
        (``kernels/wall_activity.py``: why the others need no gather). After :meth:`move`."""
        wp.launch(wa.begin_wall_activity, 1, outputs=[self._stamp, self.active_count], device=self.device)
        if n:
            wp.launch(wa.mark_fluid_reach, n, inputs=[xh, cells, self.near, cells.reach if self.dim == 3 else 0,
                                                      self._stamp], outputs=[self._reached], device=self.device)
        if self.count:
            wp.launch(wa.compact_active_walls, self.count,
                      inputs=[self.x, self.count, cells, self._stamp, self._reached],
                      outputs=[self.active_count, self.active], device=self.device)

    def serve_every_wall(self) -> None:
        """List every wall particle as active, once, instead of :meth:`find_active` each sub-step
        (``FluidParams.active_wall_list`` off): the gathers then serve them all."""
        self.active.assign(wp.array(np.arange(max(self.count, 1), dtype=np.int32), dtype=wp.int32,
                                    device=self.device))
        self.active_count.fill_(self.count)

    def bundle_over_all(self) -> bundles.Walls:
        """The walls' bundle with every wall particle listed as active: the gathers run over all
        of them, as without :meth:`find_active` (benchmarks and tests compare the two)."""
        if self._all_bundle is None:
            every = wp.array(np.arange(max(self.count, 1), dtype=np.int32), dtype=wp.int32, device=self.device)
            count = wp.array([self.count], dtype=wp.int32, device=self.device)
            self._all_bundle = bundles.make_walls(self.x, self.psi, self.grid.id, self.cells.bundle, self.near, self.v,
                                                  normal=self.normal, u=self.u, acc=self.acc, body=self.body,
                                                  coupling=self.coupling, active=every, active_count=count)
        return self._all_bundle

    def active_count_now(self) -> int:
        """How many wall particles the last :meth:`find_active` kept (a host sync; benchmarks)."""
        return int(self.active_count.numpy()[0])

    def end_poses(self, clock: wp.array):
        """Moving colliders: the poses at the clock after the sub-step (the safety net's)."""
        if self.moving:
            wp.launch(ck.body_poses, self.body_count, inputs=[self.keys, clock], outputs=[self.poses_end], device=self.device)

    # -- host side --------------------------------------------------------------------------------
    def masses_by_particle(self) -> np.ndarray:
        """Moving walls: each wall particle's mass psi_b [kg] in body order (host copy)."""
        if self._sorted_once:
            wp.launch(ck.save_wall_mass, self.count, inputs=[self.cells.order, self.psi], outputs=[self.psi_body],
                      device=self.device)
        return self.psi_body.numpy().copy()

    def restore_masses(self, psi_body: np.ndarray):
        """Moving walls: put back :meth:`masses_by_particle`; the next :meth:`move` sorts them in."""
        if psi_body.shape != (self.count,):
            raise ValueError(f"wall_psi_body: expected shape ({self.count},), got {psi_body.shape}")
        self.psi_body.assign(psi_body.astype(np.float32))
        self._sorted_once = False

    def inside_colliders(self, points_local: np.ndarray, margin: float = 0.0, t: float = 0.0) -> np.ndarray:
        """(N,) bool: points (solver frame) in some collider's solid at time ``t`` [s] (default the
        start; emitters ask at the frame's time) or within ``margin`` [m] of its surface (the box
        refuses fluid within dx/4 of its faces likewise)."""
        out = np.zeros(len(points_local), dtype=bool)
        for m in self.meshes:
            out |= m.inside(points_local, margin, t)
        return out
