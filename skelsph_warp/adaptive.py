# SPDX-License-Identifier: Apache-2.0
"""Adaptive kernel lengths: AKDE (seed section 2.5) and the thesis' skeletal weights (4.4).

:class:`AdaptiveSmoothing` is the solver's smoothing-length hook. Each (``every``-th) step it
writes new lengths into ``sim.state.h[0:n]``; the solver then recomputes the density with them
and the symmetrised kernel of eqs. (2.22)-(2.23). Modes, a scene choice:

- ``"none"``: fixed h; ``update`` launches nothing.
- ``"all"``: AKDE on every particle, h_i = clamp(lambda_i h0), lambda_i = k (rho~_i/g)^(-alpha)
  with the pilot density rho~ at h0 (eqs. 2.19-2.21); stateless (every step starts from h0).
  ``pilot="knn"`` takes rho~ from the distance to the K-th nearest neighbour instead.
- ``"sparse"``: the same AKDE length, only for particles with fewer than ``sparse_neighbors``
  neighbours within kappa*h0 and/or a pilot density below ``sparse_density_fraction * g``;
  the rest keep h0.
- ``"skeletal"``: the thesis (Table 4-3): each skeletal particle's length follows eq. (4.6)
  from its previous length, with the density weight w_d = k (rho~_i/rho~_s)^(-alpha)
  (eqs. 4.4-4.5) and the contour weight w_r of eq. (4.2), relaxed (below); all other particles
  keep h0.

The skeletal update, and where it departs from the thesis. Let H = c h be the radius of the
kernel's circumference (``contour_reference="support"``, the default: c = kappa, the support,
because the thesis' h is the kernel's *influence radius*; ``"h"``: c = 1, the circle of radius h
that earlier versions used), d_m the distances from the skeletal particle to its contour points,
r_m = d_m - H (eq. 4.2) and o = mean(r | r > 0) + mean(r | r < 0) (an empty side adds 0). The
PDF text lost the +, - and = of eqs. (4.2)/(4.6); two readings fit and both are offered:

- ``reading="product"`` (A): w_r = 1 + o/H, h_new = w_r w_d h;
- ``reading="sum"`` (B, the literal glyphs: three "1"s and a parenthesis): w_r = o/H,
  h_new = (w_r + w_d) h.

They agree where w_d = 1. Applied as written (h <- h_new) either is, in H, the map
H -> mean(d | d > H) + mean(d | d < H) - H wherever the contour has points on both sides of the
circumference: slope -1, so it cycles for ever on elongated, concave and C-shaped contours
(docs/adaptive_kernels.md). The thesis names concave contours its open problem (Fig. 6-1). Here the length moves part way,
h <- h + beta (h_new - h) with beta = ``relaxation`` in (0, 1] (beta = 1 is the thesis' bare map).
The relaxation leaves the fixed points unchanged:

- with w_d = 1 (alpha = 0, or a uniform neighbourhood): kappa h* = R on a round contour of
  radius R (and on any contour whose points all lie on one side: H* = mean d); with points on
  both sides, H* = (mean(d | d > H*) + mean(d | d < H*)) / 2, the midpoint of the outer and the
  inner mean distance;
- in general, w_r(H*) w_d = 1 (A) or w_r(H*) + w_d = 1 (B), then clamped to the bounds.

On a contour with points on both sides the relaxed map has slope 1 - 2 beta (w_d = 1): beta = 1/2
lands on the fixed point in one step of a two-level contour, and the half-step map
H -> (mean(d|d>H) + mean(d|d<H))/2 is non-decreasing and piecewise constant, so it settles in a
few steps; where all points lie on one side (a round contour) the slope is 1 - beta, so beta = 1/2
only halves the distance to R each step. The default beta = 0.6 is the compromise that
``benchmarks/thesis_experiments.py`` measured over round, elongated, concave and C-shaped
contours and 3D sections (fewest updates to settle in the worst case; numbers in
docs/adaptive_kernels.md and benchmarks/NOTES.md).

The thesis' future work (section 6.2), as options of mode ``skeletal``: ``contour_band``
adapts a node only from the contour points near its kernel's circumference (the distance
criterion), ``node_h_max`` bounds each node's length (e.g. :func:`keyframe_length_bounds` from
the key-frames' contour sizes); ``skeleton.minor_control_points`` gives concave contours' minor
points. What each measured: docs/adaptive_kernels.md.

Every adapted length is clamped to ``[h_min_ratio h0, h_max_ratio h0]``; :meth:`report` tells
how many hit a bound and the min/mean/max of h, lazily (reading it back is a host sync).

Without a solver: :class:`ParticleDensity` holds a particle set and implements
:class:`~skelsph_warp.contracts.ParticleView` (what a smoothing update reads), and
:func:`akde_smoothing_lengths` / :func:`skeletal_smoothing_lengths` are one-call wrappers
returning numpy arrays. :class:`LatticeDensity` evaluates the sample-point
estimator f(y) = sum_j m_j W(|y - x_j|, h_j) on a regular lattice (density-estimation
benchmarks, visualisation).

Neighbour search with varying h: the pilot density (all lengths h0) is a gather of radius
kappa*h0, whatever h_max is: under a solver on cell passes over the solver's own cell sort
(``sim.sorted_view``, the fixed-h rows: ``uses_sim_cells``; mode ``skeletal``'s eq. (4.5)
neighbourhoods on own-radius rows of the same sort), else on the updater's own grid of that cell
size (:class:`ParticleDensity`, HashGrid solvers). For the density with
the adapted lengths, ``ParticleDensity(neighbor_search="scatter")`` (default) uses a grid of
cell kappa*h0 and the exact own-radius scatter of ``kernels.adaptive.scatter_density_kernel``;
``"gather"`` queries the worst-case radius kappa*h_max everywhere, as the solver's pair kernels
do. ``benchmarks/density_estimation.py`` measures both, and the solver's step against h_max.

Limitations: the geometric mean g is taken over all live particles (also in mode
``sparse``); skeletal particles without a contour use w_r = 1; contours are static until
:meth:`AdaptiveSmoothing.set_contours` (or :meth:`AdaptiveSmoothing.sync_contours`) is called
again. CUDA graphs: :attr:`AdaptiveSmoothing.graph_safe` is True with ``every = 1`` once the
first update has sized its buffers and uploaded the skeletal particles and contours (contours
of the same sizes are later copied into the same arrays, so captured graphs stay valid; a
reallocation bumps :attr:`AdaptiveSmoothing.graph_epoch`); with ``every > 1`` the step count is
kept on the host and sub-steps launch one by one. Under graph replay :meth:`report` counts only
the updates the host ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import _validate
from .contracts import ParticleView, SmoothingUpdate, SmoothingUpdateBase, WallView, check_plugin
from .kernels import adaptive as ak
from .kernels import bundles
from .kernels import density as dk
from .kernels.smoothing import KERNEL_NAMES, SUPPORT
from .kernels.traversal import own_radius_rows
from .neighbors import NeighborGrid

MODES = ("none", "all", "skeletal", "sparse")
READINGS = ak.READINGS  # eqs. (4.2)/(4.6): "product" (A) or "sum" (B)
CONTOUR_REFERENCES = ("support", "h")  # r_i measured from the circle of radius kappa*h or h
DEFAULT_RELAXATION = 0.6  # fewest updates to settle in the worst case (docs/adaptive_kernels.md)
DEFAULT_READING = "product"
DEFAULT_CONTOUR_REFERENCE = "support"
# lower bound of adapted h in units of h0, per mode (see AdaptiveSmoothing's h_min_ratio)
#: the widest factor between an adapted length and h0 (h_min_ratio >= 1/1000, h_max_ratio and k <= 1000;
#: density estimation with the kNN pilot frees halo lengths to a few hundred h0)
MAX_LENGTH_RATIO = 1000.0
DEFAULT_H_MIN_RATIO = {"none": 0.5, "all": 0.5, "sparse": 0.5, "skeletal": 1.0}
NEIGHBOR_SEARCHES = ("scatter", "gather")
# AKDE's pilot density: eq. (2.19) at h0 (the thesis), or the K-nearest-neighbour density
PILOTS = ("density", "knn")
DEFAULT_PILOT = "density"
DEFAULT_PILOT_NEIGHBORS = 16


def _point_columns(value, dim):
    """The dimension to validate a point set with: ``dim``, or (None) its own 2 or 3 columns."""
    if dim is not None:
        return dim
    shape = np.shape(value.numpy() if isinstance(value, wp.array) else value)
    return 2 if len(shape) == 2 and shape[1] == 2 else 3


def _contour_csr(contours, dim: int | None, origin=None) -> tuple[np.ndarray, np.ndarray]:
    """Contours as (points (M, 3) float32, offsets (S + 1,) int32); every contour non-empty.

    ``dim`` None (construction, before the scene is known) accepts 2 or 3 columns. ``origin``
    ((3,) [m], optional): points relative to it (a solver's local frame), shifted in float64.

    Accepts a sequence of (M_s, dim) point sets, a ``(points, offsets)`` pair, or an object
    with ``contour_csr()`` (a :class:`skelsph_warp.skeleton.Skeleton`).
    """
    if hasattr(contours, "contour_csr"):
        contours = contours.contour_csr()
    if (
        isinstance(contours, tuple)
        and len(contours) == 2
        and np.asarray(contours[1]).ndim == 1
        and np.asarray(contours[1]).dtype.kind in "iu"
    ):
        offsets = np.asarray(contours[1], dtype=np.int64)
        raw = np.asarray(contours[0].numpy() if isinstance(contours[0], wp.array) else contours[0])
        if raw.dtype.kind in "fiu" and raw.ndim == 2 and not np.all(np.isfinite(raw)):
            row = int(np.argwhere(~np.isfinite(raw))[0][0])
            node = int(np.searchsorted(offsets, row, side="right") - 1)
            raise ValueError(f"contours[{node}] (node {node}): non-finite coordinate (NaN or inf) at point row {row}")
        points = _validate.points("contours", raw, _point_columns(raw, dim), np.float64)
        if offsets.size < 2 or offsets[0] != 0 or offsets[-1] != len(points) or np.any(np.diff(offsets) < 0):
            raise ValueError(f"contours: offsets must rise from 0 to {len(points)}, got {offsets.tolist()}")
        parts = [points[offsets[s] : offsets[s + 1]] for s in range(offsets.size - 1)]
    else:
        try:
            parts = [_validate.points(f"contours[{s}] (node {s})", c, _point_columns(c, dim), np.float64)
                     for s, c in enumerate(contours)]
        except TypeError:
            raise ValueError(f"contours: expected a sequence of (M, {dim}) point sets, got {type(contours).__name__}") from None
    if not parts:
        raise ValueError("contours: no contour given (pass None to switch the contour weight off)")
    for s, p in enumerate(parts):
        if len(p) == 0:
            raise ValueError(f"contours[{s}] (node {s}): empty contour; every skeletal particle needs at least one point")
        if np.all(p == p[0]):
            raise ValueError(f"contours[{s}] (node {s}): degenerate contour, all {len(p)} point(s) coincide at "
                             f"{p[0].tolist()}; a level contour needs an extent for the contour weight w_r (eq. 4.2)")
    offsets = np.zeros(len(parts) + 1, dtype=np.int32)
    offsets[1:] = np.cumsum([len(p) for p in parts])
    points = np.concatenate(parts, axis=0)
    if origin is not None and np.any(origin):
        points = points - np.asarray(origin, dtype=np.float64).reshape(1, 3)
    return points.astype(np.float32), offsets


class AdaptationReport:
    """What one adaptation step did; read lazily (the first attribute access syncs the device).

    Attributes:
        mode: the updater's mode.
        step: index of the update call this report belongs to (0-based).
        adapted_step: index of the last call that adapted lengths (``every`` > 1 skips some).
        n: live particles.
        h_bounds: (h_min, h_max) the lengths were clamped to [m].
        adapted: particles whose length was adapted at ``adapted_step``.
        clamped_at_min / clamped_at_max: adapted particles that hit h_min / h_max.
        h_min / h_mean / h_max: statistics of h over the n live particles [m].

    A report must be read before the next update; reading it later raises RuntimeError
    (the device buffers behind it have moved on).
    """

    _FIELDS = ("adapted", "clamped_at_min", "clamped_at_max", "h_min", "h_mean", "h_max")

    def __init__(self, owner, step, adapted_step, mode, n, h_bounds, h, counters, adapted_default):
        self._owner, self.step, self.adapted_step, self.mode, self.n = owner, step, adapted_step, mode, n
        self.h_bounds = h_bounds
        self._h, self._counters, self._adapted_default = h, counters, adapted_default
        self._values = None

    def _materialise(self):
        if self._values is None:
            if self._owner is not None and self._owner._calls - 1 != self.step:
                raise RuntimeError(
                    f"report of update {self.step} read after update {self._owner._calls - 1}; read it before the next step"
                )
            v = {"adapted": 0, "clamped_at_min": 0, "clamped_at_max": 0}
            if self._counters is not None:
                c = self._counters.numpy()
                v["clamped_at_min"] = int(c[ak.CLAMPED_AT_MIN])
                v["clamped_at_max"] = int(c[ak.CLAMPED_AT_MAX])
                v["adapted"] = int(c[ak.ADAPTED]) if self._adapted_default is None else self._adapted_default
            if self.n and self._h is not None:
                h = self._h.numpy()[: self.n].astype(np.float64)
                v.update(h_min=float(h.min()), h_mean=float(h.mean()), h_max=float(h.max()))
            else:
                v.update(h_min=math.nan, h_mean=math.nan, h_max=math.nan)
            self._values = v
        return self._values

    def __getattr__(self, name):
        if name in AdaptationReport._FIELDS:
            return self._materialise()[name]
        raise AttributeError(name)

    def as_dict(self) -> dict:
        d = {"mode": self.mode, "step": self.step, "adapted_step": self.adapted_step, "n": self.n,
             "h_bounds": list(self.h_bounds)}
        d.update(self._materialise())
        return d

    def __repr__(self):
        return f"AdaptationReport({self.as_dict() if self._values is not None else f'step={self.step}, unread'})"


class AdaptiveSmoothing(SmoothingUpdateBase):
    """Per-step smoothing-length update (the solver's ``set_smoothing_update`` hook).

    Args:
        mode: ``"none"``, ``"all"``, ``"skeletal"`` or ``"sparse"`` (see the module docs).
        k: Scaling factor k > 0 of lambda (eq. 2.20) and of w_d (eq. 4.4).
        alpha: Sensitivity 0 <= alpha <= 1 (alpha = 1/2 is Abramson's choice).
        h_min_ratio: Lower bound of every adapted length, in units of h0; None (default):
            ``DEFAULT_H_MIN_RATIO[mode]``, 0.5 for AKDE and 1.0 for mode ``skeletal``, where a
            length shrinks when its contour lies inside kappa*h0 (the thesis' small region,
            Fig. 5-6 (e)). Shrunk skeletal lengths cost tracking: the symmetrised kernel's self term
            1/2 m W(0, h_i) grows as (h0/h_i)^d and the skeletal particle, the centre of its
            control region, drifts off its fluid (measured in docs/adaptive_kernels.md). Pass a
            ratio < 1 for the thesis' shrinking.
        h_max_ratio: Upper bound of every adapted length, in units of h0 (it also sizes the
            solver's neighbour grid, so a large ratio makes every pair pass dearer).
        every: Adapt every ``every``-th step; the lengths stay in between.
        sparse_neighbors: Mode ``sparse``: adapt particles with fewer neighbours than this
            within kappa*h0 (None: no count test).
        sparse_density_fraction: Mode ``sparse``: adapt particles whose pilot density is below
            this fraction of the geometric mean g (None: no density test).
        pilot: Modes ``all`` / ``sparse``: the pilot density rho~ of eq. (2.20).
            ``"density"`` (default): eq. (2.19), the kernel sum with every h = h0 (the thesis).
            ``"knn"``: rho~_i = K m_i / (V_d r_K,i^d), r_K,i the distance to the K-th nearest
            other particle (K = ``pilot_neighbors``): the pilot's scale follows the local
            spacing, so a thin filament or a sparse halo is not judged at the one length h0.
            On core + filament + halo mixtures and the bimodal test it gives a lower overall and
            halo L1 than eq. (2.19) (docs/adaptive_kernels.md, "AKDE on mixtures"). Compiled as
            its own kernel (K compile-time); it ignores wall particles (a particle at a wall
            looks sparser than with eq. 2.19) and runs on the updater's own grid, not the
            solver's cell sort; it cannot be combined with ``sparse_neighbors``.
        pilot_neighbors: K of ``pilot="knn"``, an integer in [1, 64] (default 16).
        contours: Mode ``skeletal``: one level contour per skeletal particle (a sequence of
            (M, dim) point sets [m], a CSR ``(points, offsets)`` pair, or a Skeleton); None
            switches the contour weight off (w_r = 1).
        relaxation: Mode ``skeletal``: beta in (0, 1] of h <- h + beta (h_new - h) (1: the
            thesis' bare eq. 4.6, which cycles off round contours; see the module docs).
        reading: Mode ``skeletal``: ``"product"`` (A, h_new = w_r w_d h) or ``"sum"`` (B,
            h_new = (w_r + w_d) h) reading of eqs. (4.2)/(4.6).
        contour_reference: Mode ``skeletal``: ``"support"`` measures the contour distances r_i
            from the kernel's circumference at kappa*h (the thesis' influence radius),
            ``"h"`` from the circle of radius h.
        contour_band: Mode ``skeletal``: None (default) adapts every skeletal particle each
            update. A number b > 0 applies the thesis' distance criterion (future work, section
            6.2): only contour points within b * H of the kernel's circumference (|r_i| <= b H,
            H the circumference radius) enter eq. (4.2), and a particle with no point in that
            band keeps its length (not counted as ``adapted``). Compiled as its own kernel variant.
        node_h_max: Mode ``skeletal``: optional per-node upper bounds on h [m], one per contour,
            e.g. from the key-frames' contour sizes (:func:`keyframe_length_bounds`); each node's
            length is clamped to [h_min, max(h_min, min(h_max, node_h_max[s]))] and hits count in
            ``clamped_at_max``. Replace them with :meth:`set_node_bounds`.
        skeletal_particles: Mode ``skeletal``: particle indices, one per contour (a sequence or
            a device ``wp.array(dtype=int32)`` that control code may rewrite in place, as path
            guiding does every step; there -1 marks a node holding no particle yet, and that
            slot keeps its length until one is captured, and two nodes may hold one particle (the
            lower slot's length is the particle's); indices are checked once, at the first
            update). None: the particles flagged in ``sim.state.skeletal`` at the first update,
            in index order.
        far_marks: whether the solver flags the cells that lengths other than h0 reach and keeps
            the particles of unflagged cells on the fixed-h traversal (``kernels.cells.mark_far_cells``;
            exact either way). None (default): on in modes ``skeletal`` and ``sparse``, where few
            lengths adapt; False: every particle on the wide adapted traversal (where most lengths
            grow). True in mode ``all`` is slower: every length differs from h0 a little, so every
            cell is marked and the marks are pure cost (1M particles on an H100: 6.71 against
            5.39 ms a step, ``benchmarks/NOTES.md``).
    """

    def __init__(
        self,
        mode: str = "none",
        k: float = 1.0,
        alpha: float = 0.5,
        h_min_ratio: float | None = None,
        h_max_ratio: float = 2.0,
        every: int = 1,
        sparse_neighbors: int | None = None,
        sparse_density_fraction: float | None = 0.5,
        contours=None,
        skeletal_particles=None,
        relaxation: float = DEFAULT_RELAXATION,
        reading: str = DEFAULT_READING,
        contour_reference: str = DEFAULT_CONTOUR_REFERENCE,
        contour_band: float | None = None,
        node_h_max=None,
        pilot: str = DEFAULT_PILOT,
        pilot_neighbors: int = DEFAULT_PILOT_NEIGHBORS,
        far_marks: bool | None = None,
    ):
        self.mode = _validate.choice("mode", mode, MODES)
        self.far_marks = None if far_marks is None else _validate.boolean("far_marks", far_marks)
        self.pilot = _validate.choice("pilot", pilot, PILOTS)
        if isinstance(pilot_neighbors, bool) or not isinstance(pilot_neighbors, (int, np.integer)) \
                or not 1 <= pilot_neighbors <= 64:
            raise ValueError(f"pilot_neighbors: must be an integer in [1, 64], got {pilot_neighbors!r}")
        self.pilot_neighbors = int(pilot_neighbors)
        if self.pilot == "knn" and self.mode not in ("all", "sparse"):
            raise ValueError(f"pilot: 'knn' is an AKDE pilot (modes 'all', 'sparse'), not for mode {self.mode!r}")
        if self.pilot == "knn" and sparse_neighbors is not None:
            raise ValueError("pilot, sparse_neighbors: the 'knn' pilot does not count neighbours; select by "
                             "sparse_density_fraction instead")
        if self.mode != "skeletal" and (contour_band is not None or node_h_max is not None):
            given = ", ".join(n for n, v in (("contour_band", contour_band), ("node_h_max", node_h_max)) if v is not None)
            raise ValueError(f"{given}: only used by mode 'skeletal', not {self.mode!r}")
        self.contour_band = None if contour_band is None else _validate.positive("contour_band", contour_band,
                                                                                 hi=MAX_LENGTH_RATIO)
        self._node_h_max = None
        self._node_h_max_dirty = False
        if node_h_max is not None:
            self.set_node_bounds(node_h_max)
        try:
            self.relaxation = float(relaxation)
        except (TypeError, ValueError):
            raise ValueError(f"relaxation: expected a number in (0, 1], got {relaxation!r}") from None
        if not 0.0 < self.relaxation <= 1.0:
            raise ValueError(f"relaxation: must lie in (0, 1] (1: the thesis' bare eq. 4.6), got {relaxation!r}")
        self.reading = _validate.choice("reading", reading, READINGS)
        self.contour_reference = _validate.choice("contour_reference", contour_reference, CONTOUR_REFERENCES)
        self.k = _validate.positive("k", k, hi=MAX_LENGTH_RATIO)
        self.alpha = _validate.in_range("alpha", alpha, 0.0, 1.0)
        if h_min_ratio is None:
            h_min_ratio = DEFAULT_H_MIN_RATIO[self.mode]
        # beyond 1/100..100 h0 a cell table of kappa h0 cells cannot hold the adapted lengths'
        # reach (100^3 cells a particle) nor float32 kernel sums the short ones
        self.h_min_ratio = _validate.positive("h_min_ratio", h_min_ratio, lo=1.0 / MAX_LENGTH_RATIO)
        self.h_max_ratio = _validate.positive("h_max_ratio", h_max_ratio, hi=MAX_LENGTH_RATIO)
        if self.h_min_ratio > self.h_max_ratio:
            raise ValueError(f"h_min_ratio: {h_min_ratio} exceeds h_max_ratio {h_max_ratio}")
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1 \
                or every > _validate.INT32_MAX:
            raise ValueError(f"every: must be an integer in [1, 2^31 - 1], got {every!r}")
        self.every = int(every)
        if sparse_neighbors is not None:
            if isinstance(sparse_neighbors, bool) or not isinstance(sparse_neighbors, (int, np.integer)) \
                    or sparse_neighbors < 1 or sparse_neighbors > _validate.INT32_MAX:
                raise ValueError(f"sparse_neighbors: must be an integer in [1, 2^31 - 1] or None, "
                                 f"got {sparse_neighbors!r}")
            sparse_neighbors = int(sparse_neighbors)
        if sparse_density_fraction is not None:
            sparse_density_fraction = _validate.positive("sparse_density_fraction", sparse_density_fraction,
                                                         hi=MAX_LENGTH_RATIO)
        if self.mode == "sparse" and sparse_neighbors is None and sparse_density_fraction is None:
            raise ValueError("sparse_neighbors, sparse_density_fraction: mode 'sparse' needs at least one of them")
        self.sparse_neighbors = sparse_neighbors
        self._counts_neighbors = self.mode == "sparse" and sparse_neighbors is not None
        self.sparse_density_fraction = sparse_density_fraction
        if self.mode != "skeletal" and (contours is not None or skeletal_particles is not None):
            raise ValueError(f"contours, skeletal_particles: only used by mode 'skeletal', not {self.mode!r}")
        self._contours_in = contours
        self._contours_dirty = contours is not None
        self._skeletal_in = skeletal_particles
        self._calls = 0
        self.graph_epoch = 0  # bumped when an array captured launches refer to is replaced
        self._dim = None
        self._origin = None  # the solver frame's origin [m], known from the first update
        self._adapted_step = -1
        self._device = None
        self._capacity = 0
        self._pilot_h0 = None
        self._skeletal_index = None
        self._row_density = self._row_count = None  # eq. (4.5)'s per-row sums (_reserve_row_sums)
        self._pilot_grid = None
        self._last = None
        self._control = None
        if contours is not None:
            _contour_csr(contours, None)  # reject empty contours now, not at the first step
        if self.mode in ("all", "sparse"):
            by_count = self.mode == "sparse" and sparse_neighbors is not None
            by_density = self.mode == "sparse" and sparse_density_fraction is not None
            self._akde_kernel = ak.akde_length_kernel(by_count, by_density)

    @classmethod
    def for_control(cls, control, mode: str = "skeletal", **options) -> "AdaptiveSmoothing":
        """An updater for a controlled scene; mode ``skeletal`` adapts the control's skeletal
        particles (its device index array, which path guiding rewrites every step) against its
        nodes' level contours. ``control`` must be bound (added to its simulation). Call
        :meth:`sync_contours` after each frame so key-framed contours follow their nodes."""
        if mode != "skeletal":
            return cls(mode, **options)
        if control is None:
            raise ValueError("control: mode 'skeletal' adapts a control's skeletal particles; an uncontrolled run has none")
        if control.sim is None:
            raise ValueError("control: add the control to its simulation before adapting its skeletal particles")
        updater = cls("skeletal", skeletal_particles=control.skeletal_index,
                      contours=control.level_contours(control.sim.time), **options)
        updater._control = control
        return updater

    def sync_contours(self, t: float):
        """Move the contours to time ``t`` [s] where they come from a key-framed control (else nothing)."""
        control = self._control
        if control is not None and control.contours_move:
            self.set_contours(control.level_contours(t))

    def on_frame(self, t: float) -> None:
        """After each output frame (``contracts.SmoothingUpdate.on_frame``): :meth:`sync_contours`."""
        self.sync_contours(t)

    @property
    def grows_few_lengths(self) -> bool:
        """True where only some lengths adapt (modes ``skeletal``, ``sparse``, or as ``far_marks``
        says): the solver then flags the cells the grown ones reach and keeps the rest on the
        3^d-cell traversal."""
        if self.far_marks is not None:
            return self.mode != "none" and self.far_marks
        return self.mode in ("skeletal", "sparse")

    # -- the solver hook (contracts.SmoothingUpdate) --------------------------------------
    # the pilot density runs on the solver's cell sort or on the updater's own kappa*h0 grid:
    # the solver need not build its grid
    uses_sim_grid = False
    # contours (world points) are uploaded relative to sim.origin (float64 shift): far from
    # (0, 0, 0) the contour weight compares them with state.x in the solver's frame
    local_frame = True

    @property
    def uses_sim_cells(self) -> bool:
        """Every adapting mode gathers through the solver's cell sort
        (:attr:`~skelsph_warp.contracts.ParticleView.sorted_view`) where it has one: the pilot
        density on the fixed-h rows at h0, and in mode ``skeletal`` the skeletal particles'
        neighbourhoods (eq. 4.5, radius kappa*h up to the bound) on own-radius rows; no grid of
        their own. Elsewhere (:class:`ParticleDensity`, HashGrid solvers), and with
        ``pilot="knn"`` (a search of growing radius), the updater builds one."""
        return self.mode != "none" and self.pilot == "density"

    @property
    def gives_h0_density(self) -> bool:
        """True in modes ``all`` and ``sparse`` with the density pilot on the solver's cells, every
        step (``every = 1``): each update leaves rho~ at h0 with walls (eq. 2.19) in
        :meth:`h0_density`, the fixed-h density of this sub-step's positions, which the solver
        takes for the particles whose cells see only lengths h0 (``contracts``)."""
        return self.mode in ("all", "sparse") and self.pilot == "density" and self.every == 1

    def h0_density(self) -> wp.array:
        """rho~_i [kg/m^d] at h0 of the latest update, in particle order (:attr:`gives_h0_density`)."""
        return self._rho_pilot

    @property
    def graph_safe(self) -> bool:
        """Whether :meth:`update` is device launches only on arrays that stay put (CUDA graphs):
        ``every = 1`` (the adapt-or-not choice is counted on the host) and the buffers, skeletal
        particles and contours uploaded by an earlier update."""
        if self.mode == "none":
            return True
        if self.every != 1 or self._device is None or self._contours_dirty or self._node_h_max_dirty:
            return False
        return self.mode != "skeletal" or self._skeletal_index is not None

    def h_bounds(self, sim: ParticleView) -> tuple[float, float]:
        """(lowest, highest) h any particle can have [m]: sizes the grid and the time step."""
        h0 = float(sim.h0)
        if self.mode == "none":
            return h0, h0
        return min(self.h_min_ratio, 1.0) * h0, max(self.h_max_ratio, 1.0) * h0

    def set_contours(self, contours):
        """Replace the skeletal particles' contours (uploaded at the next update)."""
        if self.mode != "skeletal":
            raise ValueError(f"contours: only used by mode 'skeletal', not {self.mode!r}")
        if contours is not None:
            _contour_csr(contours, None)
        self._contours_in = contours
        if contours is not None and self._device is not None and self._skeletal_index is not None \
                and getattr(self, "_contour_points", None) is not None:
            points, offsets = _contour_csr(contours, None if self._dim is None else self._dim, self._origin)
            if points.shape[0] == self._contour_points.shape[0] and offsets.size == self._contour_start.shape[0]:
                # same sizes: copy into the arrays captured graphs read (a key-framed control's
                # contours move every frame)
                self._contour_points.assign(points)
                self._contour_start.assign(offsets)
                return
        self._contours_dirty = True

    def set_node_bounds(self, node_h_max):
        """Replace the per-node upper bounds on h [m] (one per skeletal node; None: none)."""
        if self.mode != "skeletal":
            raise ValueError(f"node_h_max: only used by mode 'skeletal', not {self.mode!r}")
        if node_h_max is None:
            self._node_h_max = None
            self._node_h_max_dirty = True
            return
        b = np.asarray(node_h_max.numpy() if isinstance(node_h_max, wp.array) else node_h_max, dtype=np.float64)
        if b.ndim != 1 or b.size == 0:
            raise ValueError(f"node_h_max: expected a 1-D sequence of lengths [m], one per skeletal node, got shape {b.shape}")
        bad = np.flatnonzero(~np.isfinite(b) | (b <= 0.0))
        if bad.size:
            raise ValueError(f"node_h_max[{int(bad[0])}] (node {int(bad[0])}): must be a finite length > 0, got {b[bad[0]]!r}")
        same = (self._node_h_max is not None and not self._node_h_max_dirty and getattr(self, "_device", None) is not None
                and getattr(self, "_node_h_max_dev", None) is not None and self._node_h_max_dev.shape[0] == b.size)
        self._node_h_max = b.astype(np.float32)
        if same:  # copy into the array captured graphs read (bounds move every frame with the keys)
            self._node_h_max_dev.assign(self._node_h_max)
            return
        self._node_h_max_dirty = True

    def update(self, sim: ParticleView):
        """Write adapted lengths into ``sim.state.h[0:sim.n]`` (device launches only, no sync)."""
        step = self._calls
        self._calls += 1
        n = int(sim.n)
        h0 = float(sim.h0)
        lo, hi = self.h_min_ratio * h0, self.h_max_ratio * h0
        counters = None
        if self.mode != "none" and n > 0 and step % self.every == 0:
            self._prepare(sim, n, h0)
            counters = self._counters
            counters.zero_()
            s = sim.state
            grid, view = self._pilot_density(sim, n, h0)
            if self.mode == "skeletal":
                s.h[:n].fill_(h0)
                if self._n_skeletal:
                    circumference = float(sim.support) if self.contour_reference == "support" else 1.0
                    banded = self.contour_band is not None
                    # eq. (4.5)'s neighbours: rows over the solver's cell sort, or the updater's grid
                    on_cells = int(sim.dim) if view is not None else 0
                    where = ((0, view.particles, view.cells) if view is not None
                             else (grid.id, bundles.SortedParticles(), bundles.CellGrid()))
                    rows = own_radius_rows(int(sim.dim), view.cells.reach) if view is not None else 0
                    self._reserve_row_sums(self._n_skeletal * rows)
                    if view is not None:  # eq. (4.5)'s sums row by row, one thread per (skeletal particle, row)
                        sk = ak.skeletal_supports(view.particles, view.cells, s.x, self._skeletal_index, self._slot_h,
                                                  sim.support)
                        wp.launch(ak.skeletal_neighbor_rows_kernel(int(sim.dim)), (self._n_skeletal, rows),
                                  inputs=[sk, self._rho_pilot, rows],
                                  outputs=[self._row_density, self._row_count], device=self._device)
                    wp.launch(
                        ak.skeletal_length_kernel(self.reading, banded, self._node_h_max is not None, on_cells),
                        self._n_skeletal,
                        inputs=[*where, s.x, self._rho_pilot, sim.support, self._skeletal_index, self._contour_start,
                                self._contour_points, self.k, self.alpha, circumference, self.relaxation,
                                self.contour_band if banded else 0.0, self._node_h_max_dev, lo, hi, rows,
                                self._row_density, self._row_count],
                        outputs=[self._slot_h, s.h, counters],
                        device=self._device,
                    )
            else:
                if view is None:  # (the cell pilot wrote log rho~ itself)
                    wp.launch(ak.store_log_density, n, inputs=[self._rho_pilot],
                                                       outputs=[self._log_rho], device=self._device)
                wp.utils.array_sum(self._log_rho, out=self._log_sum, value_count=n)  # eq. (2.21), on device
                log_fraction = math.log(self.sparse_density_fraction) if self.sparse_density_fraction else 0.0
                wp.launch(
                    self._akde_kernel,
                    n,
                    inputs=[self._rho_pilot, self._log_sum, n, self._neighbor_count, self.sparse_neighbors or 0,
                            log_fraction, h0, self.k, self.alpha, lo, hi],
                    outputs=[s.h, counters],
                    device=self._device,
                )
            self._adapted_step = step
        elif self._adapted_step >= 0:
            counters = self._counters
        adapted_default = {"all": n, "none": 0}.get(self.mode)
        self._last = (sim.state.h, n, counters, adapted_default, (lo, hi))

    def resume_state(self) -> dict:
        """What carries from one update to the next (host copies): the update count (for
        ``every``), the last adapted step and the skeletal slots' previous lengths."""
        slot_h = getattr(self, "_slot_h", None) if self._skeletal_index is not None else None
        return {"calls": self._calls, "adapted_step": self._adapted_step,
                "slot_h": np.zeros(0, np.float32) if slot_h is None else slot_h.numpy().copy()}

    def restore_state(self, d: dict) -> None:
        """Put back what :meth:`resume_state` returned (before the next update)."""
        self._calls, self._adapted_step = int(d["calls"]), int(d["adapted_step"])
        slot_h = np.asarray(d["slot_h"], dtype=np.float32)
        self._restored_slot_h = slot_h if slot_h.size else None

    def report(self) -> AdaptationReport:
        """The lazy report of the latest update (read it before the next step)."""
        if self._last is None:
            return AdaptationReport(None, -1, -1, self.mode, 0, (math.nan, math.nan), None, None, 0)
        h, n, counters, adapted_default, bounds = self._last
        return AdaptationReport(self, self._calls - 1, self._adapted_step, self.mode, n, bounds, h, counters, adapted_default)

    def _pilot_density(self, sim, n: int, h0: float) -> NeighborGrid:
        """rho~_i with every h = h0, eq. (2.19)/(4.3), walls included where the solver has them.

        All pilot lengths are h0, so a gather of radius kappa*h0 on the updater's own grid of
        that cell size is exact; the solver's grid is sized for kappa*h_max, (h_max/h0)^d times
        the candidates. Mode ``skeletal`` needs rho~ only at the skeletal particles and within
        their supports (eq. 4.5), so only those are computed; ``pilot="knn"`` writes the
        K-nearest-neighbour density instead, on the updater's grid; mode ``sparse`` with
        ``sparse_neighbors`` counts each particle's neighbours in the same gather
        (``kernels.adaptive.pilot_density_count_kernel``). Returns ``(grid, view)``: the
        updater's grid built on the current positions and None, or None and the solver's cell
        sort (``sim.sorted_view``) where it gathered through that (the fixed-h rows at h0 of
        ``kernels.adaptive.pilot_density_cells_kernel``, which also writes log rho~ and the
        counts; mode ``skeletal`` marks its neighbourhoods on own-radius rows first).
        """
        s = sim.state
        view = sim.sorted_view if self.uses_sim_cells else None
        if view is not None:  # the solver's cell sort: fixed-h rows at h0, no grid of our own
            skeletal = self.mode == "skeletal"
            dim = int(sim.dim)
            if skeletal:  # rho~ only where eq. (4.5) reads it: the skeletal particles' supports
                self._need.zero_()
                if self._n_skeletal:
                    rows = own_radius_rows(dim, view.cells.reach)  # threads per (skeletal particle, row): MARK_PARTS
                    sk = ak.skeletal_supports(view.particles, view.cells, s.x, self._skeletal_index, self._slot_h,
                                              sim.support)
                    wp.launch(ak.mark_skeletal_neighborhoods_cells_kernel(dim),
                              (self._n_skeletal, rows, ak.MARK_PARTS),
                              inputs=[sk],
                              outputs=[self._need], device=self._device)
                # the needed particles' sorted slots, side by side, for the masked pilot
                self._needed_count.zero_()
                wp.launch(ak.list_needed_slots, n, inputs=[view.particles, view.cells, self._need],
                          outputs=[self._needed_count, self._needed], device=self._device)
            wp.launch(ak.pilot_density_cells_kernel(sim.kernel, dim, bool(view.has_walls), self._counts_neighbors,
                                                    not skeletal, skeletal, view.fast_math,
                                                    int(view.row_subcells),
                                                    bool(view.compact_pairs)), n,
                      inputs=[view.particles, view.cells, view.walls, h0, float(sim.support),
                              self._needed if skeletal else self._no_int,
                              self._needed_count if skeletal else self._no_int],
                      outputs=[self._rho_pilot, self._neighbor_count if not skeletal else self._no_int,
                               self._log_rho if not skeletal else self._no_f64], device=self._device)
            return None, view
        if self._pilot_grid is None or self._pilot_grid.h_max != h0 or self._pilot_grid.device != self._device:
            self._pilot_grid = NeighborGrid(h0, dim=int(sim.dim), support=float(sim.support), device=self._device)
        grid = self._pilot_grid
        grid.build(s.x[:n])
        if self.pilot == "knn":
            wp.launch(ak.knn_pilot_density_kernel(int(sim.dim), self.pilot_neighbors), n,
                      inputs=[grid.id, s.x, s.mass, float(sim.support) * h0], outputs=[self._rho_pilot],
                      device=self._device)
            return grid, None
        wall_view = sim.walls
        walls = wall_view is not None
        # the solver's wall particles (Akinci psi_b), queried at kappa*h0; none: an empty bundle
        wall_bundle = bundles.make_walls(wall_view.x, wall_view.psi, wall_view.grid_id) if walls else bundles.Walls()
        particles = bundles.make_grid_particles(grid.id, s.x, self._h_pilot, s.mass, grid.query_radius)
        if self._counts_neighbors:  # mode sparse by count: rho~ and the count in one gather
            wp.launch(ak.pilot_density_count_kernel(sim.kernel, int(sim.dim), walls), n,
                      inputs=[particles, wall_bundle, float(sim.support)],
                      outputs=[self._rho_pilot, self._neighbor_count], device=self._device)
        elif self.mode == "skeletal":
            self._need.zero_()
            if self._n_skeletal:
                wp.launch(ak.mark_skeletal_neighborhoods, self._n_skeletal,
                          inputs=[grid.id, s.x, self._skeletal_index, self._slot_h, sim.support], outputs=[self._need],
                          device=self._device)
            wp.launch(dk.summation_density_kernel(sim.kernel, int(sim.dim), walls, masked=True), n,
                      inputs=[particles, wall_bundle, self._need], outputs=[self._rho_pilot], device=self._device)
        else:
            wp.launch(dk.summation_density_kernel(sim.kernel, int(sim.dim), walls), n,
                      inputs=[particles, wall_bundle], outputs=[self._rho_pilot], device=self._device)
        return grid, None

    # -- device buffers ----------------------------------------------------------------------
    def _prepare(self, sim, n: int, h0: float):
        device = wp.get_device(sim.device)
        self._dim = int(sim.dim)
        origin = np.asarray(sim.origin, dtype=np.float64).ravel()
        if self._origin is not None and not np.array_equal(origin, self._origin):
            self._contours_dirty = self._contours_dirty or self._contours_in is not None
        self._origin = np.zeros(3)
        self._origin[: origin.size] = origin[:3]
        if self._device != device:
            self.graph_epoch += 1
            self._device = device
            self._capacity = 0
            self._skeletal_index = None
            self._contours_dirty = self._contours_in is not None or self.mode == "skeletal"
            self._counters = wp.zeros(ak.COUNTER_SIZE, dtype=wp.int32, device=device)
            self._log_sum = wp.zeros(1, dtype=wp.float64, device=device)
            # stand-ins for a kernel's arrays a mode does not use (never read or written)
            self._no_int = wp.zeros(1, dtype=wp.int32, device=device)
            self._no_f64 = wp.zeros(1, dtype=wp.float64, device=device)
        if self._capacity < n or self._pilot_h0 != h0:
            cap = max(n, sim.state.x.shape[0])
            self._capacity = cap
            self.graph_epoch += 1
            self._pilot_h0 = h0
            self._h_pilot = wp.full(cap, h0, dtype=float, device=device)
            self._rho_pilot = wp.zeros(cap, dtype=float, device=device)
            if self.mode == "skeletal":
                self._need = wp.zeros(cap, dtype=wp.int32, device=device)
                self._needed = wp.zeros(cap, dtype=wp.int32, device=device)  # their sorted slots (list_needed_slots)
                self._needed_count = wp.zeros(1, dtype=wp.int32, device=device)
            if self.mode in ("all", "sparse"):
                self._log_rho = wp.zeros(cap, dtype=wp.float64, device=device)
                count_len = cap if self.sparse_neighbors is not None else 1
                self._neighbor_count = wp.zeros(count_len, dtype=wp.int32, device=device)
        if self.mode == "skeletal":
            self._prepare_skeletal(sim, n, device)

    def _reserve_row_sums(self, size: int):
        """Room for eq. (4.5)'s per-row sums (one float, one count per skeletal particle and row)."""
        have = self._row_density
        if have is None or have.shape[0] < size or have.device != self._device:
            size = max(size, 1)
            self._row_density = wp.zeros(size, dtype=float, device=self._device)
            self._row_count = wp.zeros(size, dtype=wp.int32, device=self._device)
            self.graph_epoch += 1

    def _prepare_skeletal(self, sim, n: int, device):
        fresh = self._skeletal_index is None
        if fresh:
            src = self._skeletal_in
            if src is None:
                flags = sim.state.skeletal.numpy()[:n]  # bind-time read, once
                idx = np.flatnonzero(flags).astype(np.int32)
            elif isinstance(src, wp.array):
                idx = None
                if src.dtype != wp.int32 or src.ndim != 1:
                    raise ValueError("skeletal_particles: a device array must be 1-D int32")
                self._skeletal_index = src if src.device == device else wp.clone(src, device=device)
                check = self._skeletal_index.numpy()  # bind-time read, once
            else:
                idx = np.asarray(src)
                if idx.dtype.kind not in "iu" or idx.ndim != 1:
                    raise ValueError(f"skeletal_particles: expected a 1-D integer sequence, got {idx.dtype}, shape {idx.shape}")
                idx = idx.astype(np.int32)
            if idx is not None:
                check = idx
                self._skeletal_index = wp.array(idx, dtype=wp.int32, device=device)
            lowest = -1 if isinstance(src, wp.array) else 0  # control rewrites a device array; -1: no particle yet
            if check.size and (check.min() < lowest or check.max() >= n):
                raise ValueError(f"skeletal_particles: indices must lie in [{lowest}, {n}), got {check.min()}..{check.max()}")
            held = check[check >= 0]
            restored = getattr(self, "_restored_slot_h", None)  # restore_state: the stopped run's lengths
            if idx is not None and np.unique(held).size != held.size:  # a control's device array may repeat
                raise ValueError("skeletal_particles: repeated particle index")
            self._n_skeletal = int(check.size)
            # the slots start from the particles' current lengths (the thesis' "previous step"), h0 where none is held
            start = np.full(check.size, sim.h0, np.float32)
            start[check >= 0] = sim.state.h.numpy()[held]
            if restored is not None and restored.size == start.size:
                start = restored
            self._restored_slot_h = None
            self._slot_h = wp.array(start, dtype=float, device=device)
            self._contours_dirty = True
            self.graph_epoch += 1
        if self._contours_dirty:
            if self._contours_in is None:
                points = np.zeros((1, 3), np.float32)
                offsets = np.zeros(self._n_skeletal + 1, np.int32)
            else:
                points, offsets = _contour_csr(self._contours_in, int(sim.dim), self._origin)
                if offsets.size - 1 != self._n_skeletal:
                    raise ValueError(
                        f"contours: {offsets.size - 1} contours for {self._n_skeletal} skeletal particles; give one each"
                    )
            self._contour_points = wp.array(points, dtype=wp.vec3, device=device)
            self._contour_start = wp.array(offsets, dtype=wp.int32, device=device)
            self._contours_dirty = False
            self.graph_epoch += 1
        if fresh or self._node_h_max_dirty:
            if self._node_h_max is None:
                self._node_h_max_dev = wp.zeros(1, dtype=float, device=device)
            else:
                if self._node_h_max.size != self._n_skeletal:
                    raise ValueError(f"node_h_max: {self._node_h_max.size} bounds for {self._n_skeletal} skeletal nodes; "
                                     "give one each")
                self._node_h_max_dev = wp.array(self._node_h_max, dtype=float, device=device)
            self._node_h_max_dirty = False
            self.graph_epoch += 1


# ------------------------------------------------------------------------------------------
# without a solver
# ------------------------------------------------------------------------------------------


@dataclass
class ParticleState:
    """Device arrays of a :class:`ParticleDensity` (the solver's names)."""

    x: wp.array  # positions [m]
    h: wp.array  # smoothing lengths [m]
    mass: wp.array  # [kg]
    rho: wp.array  # density [kg/m^d]
    skeletal: wp.array  # 1 for skeletal particles (int32)


class ParticleDensity:
    """A particle set for density estimation alone; it implements
    :class:`~skelsph_warp.contracts.ParticleView`, so a smoothing update runs on it as on a
    :class:`~skelsph_warp.solver.Simulation`.

    ``step()`` builds the neighbour grid, lets the smoothing update (if any) write h, and
    recomputes rho with the symmetrised kernel, eqs. (2.22)-(2.23) — the solver's order.

    Args:
        positions: (N, dim) positions [m].
        mass: Mass per particle, scalar or (N,) [kg].
        h0: Reference smoothing length [m] (pilot density, initial h).
        dim: 2 or 3.
        kernel: ``"cubic"`` or ``"wendland"``.
        neighbor_search: ``"scatter"`` (grid cell kappa*h0, own-radius queries, mirror half by
            atomics: exact, float order varies) or ``"gather"`` (query radius kappa*h_max for
            every particle, as the solver).
        skeletal: Optional (N,) 0/1 flags of skeletal particles.
        device: Warp device.
    """

    def __init__(self, positions, mass, h0: float, dim: int = 3, kernel: str = "cubic",
                 neighbor_search: str = "scatter", skeletal=None, device=None):
        self.dim = _validate.dimension(dim)
        self.kernel = _validate.choice("kernel", kernel, KERNEL_NAMES)
        self.neighbor_search = _validate.choice("neighbor_search", neighbor_search, NEIGHBOR_SEARCHES)
        self.h0 = _validate.positive("h0", h0)
        x = _validate.points("positions", positions, self.dim)
        self.n = len(x)
        m = _validate.per_particle("mass", mass, self.n)
        flags = np.zeros(self.n, np.int32) if skeletal is None else np.asarray(skeletal).astype(np.int32).reshape(-1)
        if flags.shape != (self.n,):
            raise ValueError(f"skeletal: expected shape ({self.n},), got {flags.shape}")
        self.device = wp.get_device(device)
        self.support = SUPPORT
        self.origin = np.zeros(3)  # positions are kept as given (contracts.ParticleView.origin)
        self.h_min = self.h_max = self.h0
        cap = max(self.n, 1)
        with wp.ScopedDevice(self.device):
            self.state = ParticleState(
                wp.array(x if self.n else np.zeros((1, 3), np.float32), dtype=wp.vec3),
                wp.full(cap, self.h0, dtype=float),
                wp.array(m if self.n else np.ones(1, np.float32), dtype=float),
                wp.zeros(cap, dtype=float),
                wp.array(flags if self.n else np.zeros(1, np.int32), dtype=wp.int32),
            )
            self.grid = NeighborGrid(self.h0, dim=self.dim, device=self.device)
        self._smoothing_update = None
        self._gather = dk.summation_density_kernel(self.kernel, self.dim)
        self._scatter = ak.scatter_density_kernel(self.kernel, self.dim) if self.neighbor_search == "scatter" else None

    # -- contracts.ParticleView (device, dim, kernel, support, h0, n, state are attributes) ----
    @property
    def grid_id(self) -> wp.uint64:
        """Id of the grid built on the positions at each :meth:`step`."""
        return self.grid.id

    walls: WallView | None = None  # a bare particle set has no wall particles
    sorted_view = None  # no cell sort: smoothing updates gather on their own grids

    def set_smoothing_update(self, updater):
        """As ``Simulation.set_smoothing_update``: ``updater.h_bounds(self)`` sizes the gather grid."""
        if updater is not None:
            check_plugin("updater", updater, SmoothingUpdate)
        if updater is None:
            self.h_min = self.h_max = self.h0
        else:
            self.h_min, self.h_max = (float(v) for v in updater.h_bounds(self))
        self._smoothing_update = updater
        if self.neighbor_search == "gather":
            self.grid.set_h_max(self.h_max)

    def set_h_max(self, h_max: float):
        """Bound of every h for the gather search [m] (e.g. a measured max instead of the bound)."""
        self.h_max = _validate.positive("h_max", h_max)
        if self.neighbor_search == "gather":
            self.grid.set_h_max(self.h_max)

    def compute_density(self, h: wp.array | None = None, out: wp.array | None = None):
        """rho = sum_j m_j W_ij with lengths ``h`` (default ``state.h``) into ``out`` (default ``state.rho``)."""
        s = self.state
        h = s.h if h is None else h
        out = s.rho if out is None else out
        if not self.n:
            return
        if self._scatter is not None:
            out.zero_()
            wp.launch(self._scatter, self.n, inputs=[self.grid.id, s.x, h, s.mass], outputs=[out], device=self.device)
        else:
            particles = bundles.make_grid_particles(self.grid.id, s.x, h, s.mass, self.grid.query_radius)
            wp.launch(self._gather, self.n, inputs=[particles, bundles.Walls()], outputs=[out], device=self.device)

    def step(self):
        """Grid -> smoothing update -> density (device launches only)."""
        if not self.n:
            return
        self.grid.build(self.state.x)
        if self._smoothing_update is not None:
            self._smoothing_update.update(self)
        self.compute_density()

    def smoothing_length(self) -> np.ndarray:
        return self.state.h.numpy()[: self.n].copy()

    def density(self) -> np.ndarray:
        return self.state.rho.numpy()[: self.n].copy()


def akde_smoothing_lengths(positions, mass, h0: float, k: float = 1.0, alpha: float = 0.5,
                           h_min_ratio: float = 0.5, h_max_ratio: float = 2.0, kernel: str = "cubic", dim: int = 3,
                           mode: str = "all", sparse_neighbors: int | None = None,
                           sparse_density_fraction: float | None = 0.5, neighbor_search: str = "scatter",
                           pilot: str = DEFAULT_PILOT, pilot_neighbors: int = DEFAULT_PILOT_NEIGHBORS, device=None):
    """AKDE lengths and the density recomputed with them (eqs. 2.19-2.23), without a solver.

    ``pilot`` / ``pilot_neighbors``: the pilot density, as :class:`AdaptiveSmoothing`'s.

    Returns:
        ``(h, rho, report)``: (N,) float32 lengths [m], (N,) float32 density [kg/m^dim] and a
        read :class:`AdaptationReport`.
    """
    if mode not in ("all", "sparse"):
        raise ValueError(f"mode: akde_smoothing_lengths takes 'all' or 'sparse', got {mode!r}")
    updater = AdaptiveSmoothing(mode, k, alpha, h_min_ratio, h_max_ratio, 1, sparse_neighbors, sparse_density_fraction,
                                pilot=pilot, pilot_neighbors=pilot_neighbors)
    pd = ParticleDensity(positions, mass, h0, dim, kernel, neighbor_search, device=device)
    pd.set_smoothing_update(updater)
    pd.step()
    report = updater.report()
    report.as_dict()
    return pd.smoothing_length(), pd.density(), report


def skeletal_smoothing_lengths(positions, mass, h, h0: float, skeletal_particles, contours=None, k: float = 1.0,
                               alpha: float = 0.5, h_min_ratio: float | None = None, h_max_ratio: float = 2.0,
                               steps: int = 1,
                               kernel: str = "cubic", dim: int = 3, neighbor_search: str = "scatter",
                               relaxation: float = DEFAULT_RELAXATION, reading: str = DEFAULT_READING,
                               contour_reference: str = DEFAULT_CONTOUR_REFERENCE, history: bool = False,
                               contour_band: float | None = None, node_h_max=None, device=None):
    """The thesis' rule, eq. (4.6) relaxed (see the module docs), applied ``steps`` times, without a solver.

    ``h`` gives the skeletal particles' starting lengths (scalar or (N,)); every other particle
    has h0. Particles do not move between the steps. ``history=True`` appends a (steps, N)
    float32 array of h after every step to the returned tuple (one host read per step).

    Returns:
        ``(h, rho, report)`` as :func:`akde_smoothing_lengths`.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps: must be an integer >= 1, got {steps!r}")
    updater = AdaptiveSmoothing("skeletal", k, alpha, h_min_ratio, h_max_ratio, 1, contours=contours,
                                skeletal_particles=skeletal_particles, relaxation=relaxation, reading=reading,
                                contour_reference=contour_reference, contour_band=contour_band,
                                node_h_max=node_h_max)
    pd = ParticleDensity(positions, mass, h0, dim, kernel, neighbor_search, device=device)
    if pd.n:
        pd.state.h.assign(_validate.per_particle("h", h, pd.n))
    pd.set_smoothing_update(updater)
    seen = []
    for _ in range(int(steps)):
        pd.step()
        if history:
            seen.append(pd.smoothing_length())
    report = updater.report()
    report.as_dict()
    if history:
        return pd.smoothing_length(), pd.density(), report, np.array(seen)
    return pd.smoothing_length(), pd.density(), report


def contour_extent(contour) -> float:
    """Largest distance [m] of a contour's points from their centroid (the contour's radius)."""
    p = np.asarray(contour, dtype=np.float64)
    return float(np.linalg.norm(p - p.mean(axis=0), axis=1).max())


def keyframe_length_bounds(key_times, key_contours, t: float, support: float) -> np.ndarray:
    """Per-node upper bounds on h [m] at time ``t`` [s] from key-framed contours (item 7c).

    At each key the bound of node s is extent_s / kappa (``support``): the kernel's support then
    never reaches past that key's level contour. Between keys the bound is interpolated linearly
    in time; before the first / after the last key it is held. ``key_contours[k][s]`` is node s's
    contour (an (M, dim) point set [m]) at ``key_times[k]``. Pass the result to
    ``AdaptiveSmoothing(node_h_max=...)`` or :meth:`AdaptiveSmoothing.set_node_bounds`.

    Limitation: the extent of a concave contour (a C) is its outer radius, not its local width.
    """
    times = np.asarray(key_times, dtype=np.float64).reshape(-1)
    if times.size == 0 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise ValueError(f"key_times: expected finite, strictly rising times [s], got {list(times)}")
    if len(key_contours) != times.size:
        raise ValueError(f"key_contours: {len(key_contours)} keys for {times.size} key_times; give one each")
    kappa = _validate.positive("support", support)
    table = []
    for k, contours in enumerate(key_contours):
        points, offsets = _contour_csr(contours, None)
        if table and offsets.size - 1 != len(table[0]):
            raise ValueError(f"key_contours[{k}]: {offsets.size - 1} contours, key 0 has {len(table[0])}")
        table.append([contour_extent(points[offsets[s]:offsets[s + 1]]) / kappa for s in range(offsets.size - 1)])
    table = np.asarray(table)
    return np.array([np.interp(float(t), times, table[:, s]) for s in range(table.shape[1])])


class LatticeDensity:
    """The sample-point estimator f(y) = sum_j m_j W(|y - x_j|, h_j) on a regular lattice.

    Each particle keeps its own length h_j (sample-point, not balloon: the length belongs to the
    sample, not to the evaluation point). Nodes at ``origin + spacing * (a, b, c)``.

    Args:
        origin: Lattice corner, (dim,) [m].
        spacing: Node spacing [m].
        shape: Nodes per axis, (dim,) ints.
        kernel, dim, device: as :class:`ParticleDensity`.
    """

    def __init__(self, origin, spacing: float, shape, kernel: str = "cubic", dim: int = 3, device=None):
        self.dim = _validate.dimension(dim)
        self.kernel = _validate.choice("kernel", kernel, KERNEL_NAMES)
        self.spacing = _validate.positive("spacing", spacing)
        o = np.asarray(origin, dtype=np.float64).reshape(-1)
        if o.shape != (self.dim,) or not np.all(np.isfinite(o)):
            raise ValueError(f"origin: expected {self.dim} finite numbers, got {origin!r}")
        sh = tuple(int(s) for s in np.asarray(shape).reshape(-1))
        if len(sh) != self.dim or min(sh) < 1:
            raise ValueError(f"shape: expected {self.dim} positive node counts, got {shape!r}")
        self.shape = sh
        self._shape3 = sh + (1,) * (3 - self.dim)
        self.origin = wp.vec3(*(list(o) + [0.0] * (3 - self.dim)))
        self.device = wp.get_device(device)
        self.values = wp.zeros(int(np.prod(sh)), dtype=float, device=self.device)
        self._kernel = ak.lattice_density_kernel(self.kernel, self.dim)

    def nodes(self) -> np.ndarray:
        """(prod(shape), dim) node positions [m], in the order of :meth:`evaluate`'s output."""
        axes = [float(self.origin[d]) + self.spacing * np.arange(self.shape[d]) for d in range(self.dim)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dim)

    def evaluate(self, x: wp.array, h: wp.array, mass: wp.array, n: int) -> wp.array:
        """Fill and return ``values`` (device) from the first ``n`` particles (device launches only)."""
        self.values.zero_()
        if n:
            wp.launch(self._kernel, n, inputs=[x, h, mass, self.origin, self.spacing, *self._shape3],
                      outputs=[self.values], device=self.device)
        return self.values
