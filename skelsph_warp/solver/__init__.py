# SPDX-License-Identifier: Apache-2.0
"""Weakly-compressible SPH solver (seed thesis ch. II, eqs. 2.4 and 2.13-2.18), one idea per
module in the manner of Newton's model / state / solver split:

- :mod:`.model` - :class:`FluidParams` (physics and numerics, validated at construction), its
  limits, and the model the solver derives from it (lattice sum, gradient moment, frame origin);
- :mod:`.state` - :class:`State`, the device arrays (positions, velocities, density, pressure, h, ...);
- :mod:`.simulation` - :class:`Simulation` (owns both plus the neighbour grids, the boundary
  room, inflows, the clock, and steps them) and :class:`SimulationView`, the read-only view its
  plug-ins are handed.

Every name is importable from ``skelsph_warp.solver``.
"""

from .model import (DEFAULT_ROW_SUBCELLS, DEFAULT_SMOOTHING_RATIO, DENSITY_MODES, FLUID_LIMITS, FRAME_PRECISION,
                    MAX_FRAME_DT, MAX_SETTLE, NEIGHBOR_SEARCHES, PAIR_LANE_COUNTS, WALL_SUMS, WALL_VELOCITIES,
                    DerivedModel, FluidParams, derive_model, lattice_density_factor, lattice_gradient_moment,
                    scene_origin)
from .simulation import Simulation, SimulationView
from .state import State
from ..eos import EOS_NAMES

__all__ = ["DEFAULT_ROW_SUBCELLS", "DEFAULT_SMOOTHING_RATIO", "DENSITY_MODES", "EOS_NAMES", "FLUID_LIMITS",
           "FRAME_PRECISION", "MAX_FRAME_DT", "MAX_SETTLE", "NEIGHBOR_SEARCHES", "PAIR_LANE_COUNTS", "WALL_SUMS",
           "WALL_VELOCITIES", "DerivedModel", "FluidParams", "Simulation", "SimulationView", "State", "derive_model",
           "lattice_density_factor", "lattice_gradient_moment", "scene_origin"]
