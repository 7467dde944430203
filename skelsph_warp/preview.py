# SPDX-License-Identifier: Apache-2.0
"""Preview runs: the thesis' merge of particles into groups of their summed mass (section 6.2).

Section 6.2: "particles which are in the same influence radius can be grouped together in
order to let users roughly preview the results before work on the final animation". A preview
here is the static form of that merge, decided once when the run is built:

* the fluid that exists at the start (a filled object, a dam) is binned into cubes of side
  ``factor * dx``, about the influence radius (kappa h = 2.4 dx for the cubic spline at the
  default h = 1.2 dx, so factor 2 merges the particles within one influence radius of each
  other); each group becomes one particle with the group's summed mass at its centre of mass,
  moving with its mean momentum (:func:`merge_groups`);
* what emitters release later comes at the spacing ``factor * dx``, so each emitted particle
  also carries the mass of the ``factor^d`` full-resolution particles it stands for; the
  coarse nozzle's disc of points covers a different area than the fine one, so its layers are
  slowed to give the final run's mass flow [kg/s] (where the coarse disc covers less, it
  cannot be sped up without overlapping layers, and the preview's stream is lighter);
* the simulation runs at ``dx' = factor * dx`` (h, the neighbour grid and the time step follow),
  with the same shot geometry (in metres), control, fluid parameters and frames.

The cost falls by about ``factor^(d+1)`` (``factor^d`` fewer particles, ``factor`` times longer
sub-steps). What it keeps and what it loses is measured by ``benchmarks/preview.py`` (centroid
path and share on the path against the final run; results in ``benchmarks/NOTES.md``).
Limitations: groups are not split back during the run (the thesis' dynamic split for regions
that need detail is not built); a group at the fluid's edge is lighter than an interior one,
so edges are a little less dense; detail smaller than ``factor * dx`` (thin sheets, drops) is
lost by design.
"""

from __future__ import annotations

import numpy as np

__all__ = ["merge_groups", "PREVIEW_FACTORS"]

#: merge factors a preview accepts (group side in units of dx)
PREVIEW_FACTORS = (2, 3, 4)


def merge_groups(positions, velocities, masses, cell: float):
    """Merge particles binned into cubes of side ``cell`` [m].

    Args:
        positions: (N, d) [m]; velocities: (N, d) [m/s]; masses: scalar or (N,) [kg].
        cell: the group size [m], > 0.

    Returns:
        ``(x, v, m, group)``: per group the centre of mass (G, d) [m], the mass-weighted mean
        velocity (G, d) [m/s] (momentum is kept), the summed mass (G,) [kg], and for each input
        particle the index of its group (N,). Groups are ordered by their cube (x fastest).
    """
    x = np.asarray(positions, dtype=np.float64)
    v = np.asarray(velocities, dtype=np.float64)
    if x.ndim != 2 or v.shape != x.shape:
        raise ValueError(f"velocities: expected shape {x.shape} to match positions, got {v.shape}")
    m = np.broadcast_to(np.asarray(masses, dtype=np.float64), (len(x),))
    if not cell > 0.0:
        raise ValueError(f"cell: must be > 0, got {cell!r}")
    if len(x) == 0:
        d = x.shape[1]
        return np.zeros((0, d)), np.zeros((0, d)), np.zeros(0), np.zeros(0, np.int64)
    # cubes from the lowest particle; the small shift keeps a lattice point that lands on a
    # cube face (k dx = cell up to rounding) in the cube above, so a lattice of spacing
    # cell / factor gives groups of exactly factor^d inside the fluid
    keys = np.floor((x - x.min(axis=0)) / cell + 1e-6).astype(np.int64)
    # order cubes with x fastest: sort key (z, y, x)
    _, group = np.unique(keys[:, ::-1], axis=0, return_inverse=True)
    group = group.reshape(-1)
    g = int(group.max()) + 1
    mass = np.bincount(group, weights=m, minlength=g)
    cx = np.stack([np.bincount(group, weights=m * x[:, k], minlength=g) for k in range(x.shape[1])], axis=1)
    cv = np.stack([np.bincount(group, weights=m * v[:, k], minlength=g) for k in range(x.shape[1])], axis=1)
    return cx / mass[:, None], cv / mass[:, None], mass, group
