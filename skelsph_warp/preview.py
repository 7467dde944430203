# SPDX-License-Identifier: Apache-2.0
"""Preview runs: the shot at a coarser particle spacing (after the thesis' section 6.2).

Section 6.2: "particles which are in the same influence radius can be grouped together in
order to let users roughly preview the results before work on the final animation". A preview
here is that grouping decided once when the run is built, as a coarser sampling of the same
shot (``skelsph_warp.assembly``, ``_preview``):

* the scene's builder runs again at ``dx' = factor * dx``, so the fluid that exists at the
  start (a filled object, a dam, a tank) is laid out by the same rule as the final run's, on
  the lattice of spacing dx' (for a box: cell-centred from the walls, half a spacing off each
  face); each coarse particle stands for the ``factor^d`` fine ones of its cell and gets the
  solver's mass for dx', ``rho0 dx'^d`` over the kernel's lattice sum, so the coarse fluid
  starts at the rest density like the final one does;
* what emitters release later comes at the spacing dx', each particle also of the mass of the
  ``factor^d`` full-resolution particles it stands for; the coarse nozzle's disc of points
  covers a different area than the fine one, so its layers are slowed to give the final run's
  mass flow [kg/s] (where the coarse disc covers less, it cannot be sped up without
  overlapping layers, and the preview's stream is lighter);
* the simulation runs at dx' (h, the neighbour grid and the time step follow), with the same
  shot geometry (in metres), control, fluid parameters and frames.

Why a re-sampling rather than merging the fine particles into groups at their centre of mass:
where a walled axis holds a number of fine layers that ``factor`` does not divide (15 layers
across a box at factor 2), merging leaves a partial group by the wall, lighter and half a fine
spacing off the face, inside the coarse wall layers' reach; the preview's first sub-steps threw
particles at up to c0 there. The coarse lattice instead keeps every particle half a coarse
spacing off the walls.

The cost falls by about ``factor^(d+1)`` (``factor^d`` fewer particles, ``factor`` times longer
sub-steps). What it keeps and what it loses is measured by ``benchmarks/preview.py`` (centroid
path and share on the path against the final run; results in ``docs/shot.md``).
Limitations: the coarse lattice holds only the whole coarse cells that fit the region the
builder fills, so the starting fluid can be up to one coarse layer less per face than the
final's (less mass, a lower fill level; a box 0.15 m deep at dx 0.02 holds 7 layers, 0.14 m,
at dx 0.04 three, 0.12 m); fluid thinner than dx' everywhere is refused; the coarse particles
are not split during the run (the thesis' dynamic split of groups in regions that need detail
is not built); detail smaller than dx' (thin sheets, drops) is lost by design.
"""

from __future__ import annotations

__all__ = ["PREVIEW_FACTORS"]

#: coarsening factors a preview accepts (dx' / dx)
PREVIEW_FACTORS = (2, 3, 4)
