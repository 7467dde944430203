# SPDX-License-Identifier: Apache-2.0
"""The density schemes: each one way to get this sub-step's density, pressure and pair forces,
a named unit the :class:`~skelsph_warp.solver.Simulation` holds (``sim.density_scheme``) and
runs between the smoothing update and the force terms.

- :class:`SummationHashGrid`: summation density (eq. 2.4, symmetrised W of eq. 2.23) fused with
  the EOS (eqs. 2.15 / 2.16), then the pair accelerations (eqs. 2.14, 2.17), both gathering on
  the ``wp.HashGrid`` (``neighbor_search = "hashgrid"``);
- :class:`SummationCells`: the same on the cell-sorted particles (``kernels/cells.py``), with
  the walls' Adami sums gathered by the walls or scattered by the density pass, and the no-slip
  walls' mirrored velocities (the default);
- :class:`Continuity`: one pair pass with the accelerations and d rho/dt of eq. (2.18)
  (delta-SPH diffusion), pressure from the integrated density, a Shepard re-initialisation every
  ``density_reinit_every`` sub-steps chosen on the device (``density = "continuity"``).

A scheme's kernels are the ones the Simulation specialised for the scene (``_specialise``);
``kernels`` names them for benchmarks that time one pass (``Simulation.pass_kernels``). A scheme
is part of the solver: ``run(sim)`` reads the simulation's sorted arrays and wall bundle.
"""

from __future__ import annotations

from types import MappingProxyType

import warp as wp

from ..kernels import bundles
from ..kernels import cells as ck
from ..kernels import integrate as ik


class SummationHashGrid:
    """Summation density and pair forces gathered on the HashGrid (two launches)."""

    name = "summation"

    def __init__(self, density_pressure, acceleration):
        self.kernels = MappingProxyType({"density_pressure": density_pressure, "acceleration": acceleration})

    def run(self, sim) -> None:
        s, n = sim.state, sim.n
        fluid = sim._fluid
        particles = bundles.make_grid_particles(sim.grid.id, s.x, s.h, s.mass, sim.grid.query_radius)
        wp.launch(self.kernels["density_pressure"], n, inputs=[particles, sim._walls, fluid],
                  outputs=[s.rho, s.p, sim.wall_sum])
        wp.launch(self.kernels["acceleration"], n, inputs=[particles, s.v, s.rho, s.p, sim._walls, sim.wall_sum, fluid],
                  outputs=[s.a, sim._limits])


def launch_pair_pass(kernel, n: int, lanes: int, inputs, outputs) -> None:
    """One pair pass over ``n`` particles: ``kernel``, or each kernel of a ``(plain, marked)``
    pair in turn (far marks: the particles that meet only lengths h0 in a launch of the fixed-h
    kernel, the rest in one of the adapted kernel; ``kernels.cells.cell_subset_func``,
    ``Simulation.split_plain_cells``). ``lanes`` > 1 gives each particle a block of that many
    lanes (``wp.launch_tiled``; the pass built with ``lanes=True``, ``kernels.traversal``; fixed h
    only, so never with such a pair)."""
    for each in kernel if isinstance(kernel, tuple) else (kernel,):
        if lanes > 1:
            wp.launch_tiled(each, dim=n, block_dim=lanes, inputs=inputs, outputs=outputs)
        else:
            wp.launch(each, n, inputs=inputs, outputs=outputs)


class SummationCells:
    """Summation density and pair forces on the cell-sorted particles: the gather, the density
    pass, the walls' pressure terms, the no-slip wall velocities, the force pass. ``lanes``: lanes
    per particle of the density pass, the walls' gather and the force pass (``FluidParams.pair_lanes``;
    those kernels built with ``lanes=True`` where it exceeds 1)."""

    name = "summation"

    def __init__(self, density_pressure, acceleration, wall_pressure_sums=None, wall_pressure_terms=None,
                 wall_velocity=None, eddy=None, lanes: int = 1, density_pressure_summed=None):
        self.lanes = int(lanes)
        strain, eddy_viscosity = eddy if eddy is not None else (None, None)
        # density_pressure_summed: the density kernels for a gather without the update's density at
        # h0 (Simulation.h0_density_now False), where density_pressure's plain kernel reads it
        self._summed = density_pressure_summed
        self.kernels = MappingProxyType({"density_pressure": density_pressure, "acceleration": acceleration,
                                         "wall_pressure_sums": wall_pressure_sums,
                                         "wall_pressure_terms": wall_pressure_terms, "wall_velocity": wall_velocity,
                                         "strain_rate": strain, "eddy_viscosity": eddy_viscosity})
        #: ``laminar_sps``: nu_t [m^2/s] of the last sub-step per cell-sorted particle (None: not run yet)
        self.eddy_viscosity_sorted = None

    def run(self, sim) -> None:
        s, n, k = sim.state, sim.n, self.kernels
        fluid = sim._fluid
        nb = sim.wall_x.shape[0]
        cells = sim._gather_sorted()
        lanes = self.lanes
        density = k["density_pressure"] if self._summed is None or sim.h0_density_now else self._summed
        launch_pair_pass(density, n, lanes, inputs=[sim._sorted, cells, sim._walls, fluid],
                         outputs=[sim._vr, sim._pm, s.rho, s.p, sim.wall_sum])
        if k["wall_pressure_sums"] is not None:  # the walls gather their Adami sums (no atomics)
            launch_pair_pass(k["wall_pressure_sums"], nb, lanes,
                             inputs=[sim._walls, sim._sorted, cells, sim._vr, sim._pm, fluid],
                             outputs=[sim.wall_sum, sim.wall_pr])
        elif k["wall_pressure_terms"] is not None:  # the density pass scattered them
            wp.launch(k["wall_pressure_terms"], nb, inputs=[sim.wall_sum, sim._eos], outputs=[sim.wall_pr])
        wall_velocities(sim, k["wall_velocity"], cells)
        launch_pair_pass(k["acceleration"], n, lanes,
                         inputs=[sim._sorted, sim._vr, sim._pm, cells, sim._walls, sim.wall_pr, fluid],
                         outputs=[s.a, sim._limits])
        if k["strain_rate"] is not None:
            self._eddy_viscosity(sim, cells)

    def _eddy_viscosity(self, sim, cells) -> None:
        """``laminar_sps``: nu_t per sorted particle, then its viscous acceleration added to ``a``
        (``kernels/turbulence.py``). The viscous time-step limit keeps the laminar nu only: with
        |S| <~ c0 / h, 0.125 h^2 / nu_t stays hundreds of times above the CFL step."""
        n, k = sim.n, self.kernels
        if self.eddy_viscosity_sorted is None or self.eddy_viscosity_sorted.shape[0] < n:
            self.eddy_viscosity_sorted = wp.zeros(max(n, 1), dtype=float, device=sim.device)
        nu_t = self.eddy_viscosity_sorted
        wp.launch(k["strain_rate"], n, inputs=[sim._sorted, sim._vr, sim._pm, cells, sim._walls, sim._fluid,
                                               sim.params.smagorinsky_constant * sim.dx], outputs=[nu_t])
        wp.launch(k["eddy_viscosity"], n, inputs=[sim._sorted, sim._vr, sim._pm, cells, sim._walls, sim._fluid, nu_t],
                  outputs=[sim.state.a, sim._limits])


class Continuity:
    """One pair pass: accelerations and d rho/dt (eq. 2.18), pressure from the integrated rho.

    Every ``density_reinit_every``-th sub-step (and the first) a Shepard pass resets rho first;
    the choice is made on the device (``wp.capture_if``), so captured graphs keep it. With
    ``density_reinit_every = 0`` the first sub-step's pass only (the simulation's host flag
    ``_continuity_started``, set before any capture)."""

    name = "continuity"

    def __init__(self, continuity, shepard, wall_velocity=None):
        self.kernels = MappingProxyType({"continuity": continuity, "shepard": shepard, "wall_velocity": wall_velocity})

    def run(self, sim) -> None:
        s, p, n, c, k = sim.state, sim.params, sim.n, sim.cells, self.kernels
        fluid = sim._fluid
        cells = sim._gather_sorted()

        def reinitialise():
            wp.launch(k["shepard"], n, inputs=[sim._sorted, sim._vr, cells, sim._walls, fluid], outputs=[s.rho])
            wp.launch(ck.gather_velocity_density, n, inputs=[c.order, s.v, s.rho], outputs=[sim._vr])

        if p.density_reinit_every > 0:
            wp.launch(ik.reinit_flag, 1, inputs=[sim._reinit_counter, p.density_reinit_every],
                      outputs=[sim._reinit_flag])
            wp.capture_if(sim._reinit_flag, on_true=reinitialise)
        elif not sim._continuity_started:
            reinitialise()
            sim._continuity_started = True
        wall_velocities(sim, k["wall_velocity"], cells)
        # wall_sum_next is moved into wall_sum (and zeroed) by the wall-mass pass (_boundary_terms)
        wp.launch(k["continuity"], n, inputs=[sim._sorted, sim._vr, cells, sim._walls, sim.wall_sum, fluid],
                  outputs=[s.a, sim._drho, s.p, sim._limits, sim._wall_sum_next])


def wall_velocities(sim, kernel, cells: bundles.CellGrid) -> None:
    """No-slip walls: each wall particle's mirrored fluid velocity (``kernels/boundary.py``)
    into ``wall_v`` (the array the walls bundle's ``v`` names), from the cell list just built;
    the force pass reads it. Nothing where ``kernel`` is None (walls at rest)."""
    if kernel is not None and sim.n:
        wp.launch(kernel, sim.wall_x.shape[0], inputs=[sim._walls, sim._sorted, cells, sim.state.v],
                  outputs=[sim.wall_v])
