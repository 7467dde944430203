# SPDX-License-Identifier: Apache-2.0
"""One estimate of a run's memory, made before anything large is allocated.

:func:`check_run_memory` (called by :func:`skelsph_warp.assembly.assemble` and, with the
surface grid, by ``assemble_scene``) adds up

* the fluid: the solver's arrays for its whole capacity (emitters included: a stream's
  capacity is every particle it will ever release) and a frame's host copies;
* the wall particles of the scene's tank (``walls``), and the host copies
  :func:`skelsph_warp.scene.wall_particles` makes of their shell (it fills the padded box one
  plane of lattice points at a time, so the box itself is never held);
* the liquid surface's grid (``output.surface``), at most its ``grid_budget``;

and refuses a run that needs more than the machine has, naming ``dx`` with the estimate and
the machine's memory (host RAM; on CUDA also the GPU's memory for the device arrays).

The per-item sizes are measured, not derived (``benchmarks/memory_per_particle.py``: resident
memory growth on the CPU, Warp 1.20, summation density; benchmarks/NOTES.md): 120 B of solver
arrays per particle of capacity, 123 B per wall particle (its arrays, cells and host copies); a frame's host
copies add about 120 B a particle (the snapshot and the USD samples, 2 x 60 B of float32). The estimate is a floor, not a bound:
key-framed skeletons, plug-in buffers and Python's own heap come on top.
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["MemoryEstimate", "estimate_run_memory", "check_run_memory", "physical_memory",
           "SOLVER_BYTES_PER_PARTICLE", "HOST_BYTES_PER_PARTICLE", "BYTES_PER_WALL_PARTICLE",
           "BYTES_PER_SURFACE_NODE"]

SOLVER_BYTES_PER_PARTICLE = 120  # state, cell-sorted copies, grids [B per particle of capacity], measured
HOST_BYTES_PER_PARTICLE = 120  # a frame's snapshot and USD samples [B per particle]
BYTES_PER_WALL_PARTICLE = 123  # wall arrays, their cells and host copies [B], measured
#: device bytes per liquid-surface grid node while a grid is meshed: field and momentum (16),
#: marching cubes' vertex pass (three int32 per edge triple, 36), and 12 for the block's mesh (a
#: surface through a fraction of its cells; a froth with a vertex on most edges would need more).
#: ``surface.SurfaceReconstructor`` sizes its blocks by this figure, so the estimate and the grid agree.
BYTES_PER_SURFACE_NODE = 64
SHELL_BYTES_PER_COORDINATE = 16  # wall_particles: float64 rows kept plane by plane, and their concatenation


def physical_memory() -> int:
    """Bytes of physical memory, 0 where the platform does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return 0


class MemoryEstimate(dict):
    """Part name -> bytes (``fluid``, ``host copies``, ``walls``, ``wall lattice``, ``surface grid``);
    :attr:`device` is what lives on the run's device, :attr:`total` everything."""

    @property
    def total(self) -> int:
        return int(sum(self.values()))

    @property
    def device(self) -> int:
        return int(sum(v for k, v in self.items() if k not in ("host copies", "wall lattice")))

    def text(self) -> str:
        parts = ", ".join(f"{k} {_gib(v)}" for k, v in self.items() if v >= 2**20)
        return f"about {_gib(self.total)} ({parts})"


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def _wall_counts(scene, smoothing_ratio: float, support: float) -> tuple[float, float]:
    """(wall particles, lattice points wall_particles fills) of the scene's tank, as floats."""
    if scene.walls == "none" or scene.domain_lo is None or scene.domain_hi is None:
        return 0.0, 0.0
    dx = float(scene.dx)
    layers = math.ceil(support * smoothing_ratio)
    lo, hi = np.asarray(scene.domain_lo, np.float64), np.asarray(scene.domain_hi, np.float64)
    inner = np.maximum((hi - lo) / dx, 0.0)
    outer = inner + 2 * layers
    if scene.walls != "box":
        outer[1] = inner[1] + layers  # no lid
    lattice = float(np.prod(np.floor(outer + 1e-6)))
    fluid_cells = float(np.prod(inner))
    walls = lattice - fluid_cells
    if scene.walls == "floor":
        walls = float(np.prod(np.delete(outer, 1))) * layers
    return max(walls, 0.0), lattice


def estimate_run_memory(scene, smoothing_ratio: float, capacity: int | None, surface_nodes: int = 0,
                        support: float = 2.0) -> MemoryEstimate:
    """The run's memory by part (see the module docstring); ``capacity`` None: the scene's particles."""
    cap = float(len(scene.positions) if capacity is None else max(capacity, len(scene.positions)))
    walls, _ = _wall_counts(scene, smoothing_ratio, support)
    return MemoryEstimate({
        "fluid": int(cap * SOLVER_BYTES_PER_PARTICLE),
        "host copies": int(cap * HOST_BYTES_PER_PARTICLE),
        "walls": int(walls * BYTES_PER_WALL_PARTICLE),
        "wall lattice": int(walls * scene.dim * SHELL_BYTES_PER_COORDINATE),
        "surface grid": int(surface_nodes * BYTES_PER_SURFACE_NODE),
    })


def check_run_memory(scene, smoothing_ratio: float, capacity: int | None, surface_nodes: int = 0, device=None,
                     available: int | None = None, device_memory: int | None = None) -> MemoryEstimate:
    """:func:`estimate_run_memory`, refused (ValueError naming ``dx``) where it exceeds the
    machine's memory (``available``, default :func:`physical_memory`) or, on a CUDA ``device``,
    the GPU's (``device_memory``, default its total memory)."""
    from .scene import MAX_PARTICLES

    estimate = estimate_run_memory(scene, smoothing_ratio, capacity, surface_nodes)
    dx = float(scene.dx)
    cap = len(scene.positions) if capacity is None else max(capacity, len(scene.positions))
    if cap > MAX_PARTICLES:
        raise ValueError(f"dx: {dx:g} m makes a run of {cap:.3g} particles (emitters included), more than the "
                         f"{MAX_PARTICLES:,} a simulation holds (int32 ids); use a larger dx")
    have = physical_memory() if available is None else int(available)
    if have and estimate.total > have:
        raise ValueError(f"dx: {dx:g} m needs {estimate.text()} for {cap:,} particles (emitters included), more "
                         f"than this machine's {_gib(have)} of memory; use a larger dx")
    if device_memory is None and device is not None:
        import warp as wp

        dev = wp.get_device(device)
        device_memory = int(dev.total_memory) if dev.is_cuda else None
    if device_memory and estimate.device > device_memory:
        raise ValueError(f"dx: {dx:g} m needs {_gib(estimate.device)} on the GPU ({estimate.text()}), more than "
                         f"its {_gib(device_memory)}; use a larger dx")
    return estimate
