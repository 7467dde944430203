# SPDX-License-Identifier: Apache-2.0
"""Host side of the variable-h neighbour search (see ``skelsph_warp.kernels.neighbors``)."""

from __future__ import annotations

import numpy as np
import warp as wp

from . import _validate
from .kernels import bundles
from .kernels import cells as ck
from .kernels import neighbors as nk
from .kernels.smoothing import SUPPORT


class NeighborGrid:
    """A ``wp.HashGrid`` sized for smoothing lengths up to ``h_max``.

    A pair (i, j) is a neighbour when ``r_ij < support * max(h_i, h_j)``. Queries use the
    radius ``support * h_max``, so ``h_max`` must bound every h in the set; the kernels
    then filter candidates by the pair rule. The cell size equals the query radius (the
    fastest choice measured; benchmarks/NOTES.md). The hash table grows with the point count
    (about 8 slots per point, at most 128^3 / 512^2): aliased cells only add candidates, and a
    table far larger than the set costs its clearing at every build.

    Args:
        h_max: Upper bound of the smoothing lengths [m].
        dim: 2 or 3 (2D uses a flat grid).
        support: kappa, support radius in units of h.
        device: Warp device (``None``: the current default device).
    """

    def __init__(self, h_max: float, dim: int = 3, support: float = SUPPORT, device=None):
        self.dim = _validate.dimension(dim)
        self.support = _validate.positive("support", support)
        self.device = wp.get_device(device)
        self.h_max = _validate.positive("h_max", h_max)
        self.side = 0
        self.grid = None
        self._fit_table(1)
        self.count = 0

    def _fit_table(self, n: int):
        """(Re)create the hash table when ``n`` points want a larger one (it never shrinks)."""
        root = n ** (1.0 / self.dim)
        lo, hi = (16, 128) if self.dim == 3 else (32, 512)
        side = min(hi, max(lo, 2 * (1 << max(0, int(np.ceil(root)) - 1).bit_length())))
        if side > self.side:
            self.side = side
            res = (side, side, side) if self.dim == 3 else (side, side, 1)
            self.grid = wp.HashGrid(*res, device=self.device)

    @property
    def query_radius(self) -> float:
        """Radius every gather must query: ``support * h_max`` [m]."""
        return self.support * self.h_max

    @property
    def id(self):
        return self.grid.id

    def set_h_max(self, h_max: float):
        self.h_max = _validate.positive("h_max", h_max)

    def build(self, x: wp.array):
        """Rebuild the grid over positions ``x`` (``wp.array(dtype=wp.vec3)``)."""
        self.count = x.shape[0]
        if self.count:
            self._fit_table(self.count)
            self.grid.build(x, self.query_radius)

    def neighbor_counts(self, x: wp.array, h: wp.array) -> wp.array:
        """Neighbours j != i of each particle under the pair rule (device int32 array)."""
        n = x.shape[0]
        count = wp.zeros(n, dtype=wp.int32, device=self.device)
        if n:
            self.build(x)
            wp.launch(nk.count_neighbors, n, inputs=[self.id, x, h, self.support, self.query_radius],
                                             outputs=[count], device=self.device)
        return count

    def pairs(self, x: wp.array, h: wp.array) -> tuple[np.ndarray, np.ndarray]:
        """All neighbour pairs (i, j), i != j, both orders, as numpy int32 arrays.

        A diagnostic and test helper (it allocates and copies to the host); the solver's
        kernels gather neighbours on the fly instead of storing lists.
        """
        n = x.shape[0]
        if n == 0:
            empty = np.zeros(0, dtype=np.int32)
            return empty, empty
        count = self.neighbor_counts(x, h)
        offset = wp.zeros(n, dtype=wp.int32, device=self.device)
        wp.utils.array_scan(count, offset, inclusive=False)
        total = int(count.numpy().sum())
        pair_i = wp.zeros(total, dtype=wp.int32, device=self.device)
        pair_j = wp.zeros(total, dtype=wp.int32, device=self.device)
        wp.launch(
            nk.write_neighbor_pairs,
            n,
            inputs=[self.id, x, h, self.support, self.query_radius, offset], outputs=[pair_i, pair_j],
            device=self.device,
        )
        return pair_i.numpy(), pair_j.numpy()


class CellList:
    """Particles binned and sorted by cell each build (``skelsph_warp.kernels.cells``).

    Cells are ``support * cell_h`` wide, ``cell_h`` the reference smoothing length h0; pair
    kernels visit ``reach`` cells each way, reach = ceil(h_max / h0) (1 for fixed h), and
    with adapted h skip cells out of reach using each cell's largest h. ``order[k]`` is the
    particle index of sorted slot k.

    Args:
        cell_h: Reference smoothing length h0 [m].
        dim: 2 or 3.
        capacity: Particles the buffers hold (grown on demand).
        support: kappa.
        device: Warp device.
        row_subcells: 1 or 2. With 2 each cell is sorted by its halves along the rows' axis (z in
            3D, y in 2D), lower half first, and ``split`` (``bundle.split``) holds the first slot
            of each cell's upper half, which the fixed-h rows of ``row_visit_func(dim, 2)`` trim
            by; the cells, their ranges and every other table stay those of full cells (one
            int32 per table slot more: 8 MiB in 3D).
    """

    def __init__(self, cell_h: float, dim: int = 3, capacity: int = 0, support: float = SUPPORT, device=None,
                 row_subcells: int = 1):
        self.dim = _validate.dimension(dim)
        self.row_subcells = _validate.integer_choice("row_subcells", row_subcells, (1, 2))
        self.key_shift = self.row_subcells - 1  # the sort key's half-cell bit
        self.fast_axis = 2 if self.dim == 3 else 1  # the rows' axis
        self.support = _validate.positive("support", support)
        self.device = wp.get_device(device)
        self.cell = self.support * _validate.positive("cell_h", cell_h)
        self.dims = wp.vec3i(128, 128, 128) if self.dim == 3 else wp.vec3i(1024, 1024, 1)
        cells = int(self.dims[0]) * int(self.dims[1]) * int(self.dims[2])
        self.cell_start = wp.zeros(cells, dtype=wp.int32, device=self.device)
        self.cell_end = wp.zeros(cells, dtype=wp.int32, device=self.device)
        self.cell_h_max = wp.zeros(cells, dtype=float, device=self.device)
        self.cell_split = wp.zeros(cells if self.key_shift else 1, dtype=wp.int32, device=self.device)
        self.cell_far = wp.zeros(1, dtype=wp.int32, device=self.device)  # sized by enable_far_marks()
        # the slots of the marked (not CELL_PLAIN) cells, listed by list_marked() (far marks only)
        self.marked = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.marked_count = wp.zeros(1, dtype=wp.int32, device=self.device)
        # the largest h present this sub-step [m], written by the solver's length pass
        # (kernels.integrate.length_extremes_reduce); the adapted-h rows trim by it
        self.h_top = wp.full(1, float(cell_h), dtype=float, device=self.device)  # h0 until lengths adapt
        self._far_marks = False
        self._kept = None  # build_after_kept: the points sorted once, and their sorted keys and order
        self.reach = 1
        self._bundle = None
        self.capacity = 0
        self.count = 0
        self._reserve(max(int(capacity), 1))

    @property
    def bundle(self) -> bundles.CellGrid:
        """The table as the pair kernels read it (:class:`~skelsph_warp.kernels.bundles.CellGrid`),
        rebuilt after a buffer is reallocated or the reach changes."""
        if self._bundle is None:
            self._bundle = bundles.make_cell_grid(self.cell_start, self.cell_end, self.order, self.cell_h_max,
                                                  self.cell_far, self.cell, self.dims, self.reach, self.h_top,
                                                  self.cell_split, self.marked, self.marked_count)
        return self._bundle

    def set_reach(self, reach: int):
        """Cells each way the pair passes visit: ceil(h_max / h0), 1 for fixed h."""
        reach = int(reach)
        if reach < 1:
            raise ValueError(f"reach: expected an integer >= 1, got {reach}")
        if reach != self.reach:
            self.reach = reach
            self._bundle = None

    def enable_far_marks(self):
        """Allocate the per-cell far flags adapted-h traversals use (``kernels.cells.mark_far_cells``)."""
        if not self._far_marks:
            self._clear()
            self.cell_far = wp.zeros(self.cell_start.shape[0], dtype=wp.int32, device=self.device)
            self.marked = wp.zeros(max(self.capacity, 1), dtype=wp.int32, device=self.device)
            self._far_marks = True
            self._bundle = None

    def list_marked(self, n: int):
        """The sorted slots of this build's first ``n`` particles in cells the far marks leave marked
        (not ``CELL_PLAIN``) into ``marked`` / ``marked_count`` (``kernels.cells.list_marked_slots``;
        after the marks, no host read). With far marks only."""
        self.marked_count.zero_()
        if n:
            wp.launch(ck.list_marked_slots, n, inputs=[self.keys, self.key_shift, self.bundle],
                      outputs=[self.marked_count, self.marked], device=self.device)

    def _clear(self):
        if self.count:
            wp.launch(ck.clear_cells, self.count, inputs=[self.keys, self.key_shift],
                                                  outputs=[self.cell_start, self.cell_end, self.cell_h_max],
                      device=self.device)
            if self._far_marks:
                wp.launch(ck.clear_far_marks, self.count,
                          inputs=[self.keys, self.key_shift], outputs=[self.cell_far], device=self.device)
            self.count = 0

    def _reserve(self, capacity: int):
        if capacity <= self.capacity:
            return
        self._clear()  # the old keys are needed to clear the table
        self.capacity = capacity
        self.keys = wp.zeros(2 * capacity, dtype=wp.int32, device=self.device)  # radix sort needs 2x
        self.order = wp.zeros(2 * capacity, dtype=wp.int32, device=self.device)
        if self._far_marks:
            self.marked = wp.zeros(capacity, dtype=wp.int32, device=self.device)
        self._bundle = None

    @property
    def inv_cell(self) -> float:
        return 1.0 / self.cell

    def freeze(self):
        """Keep the table as the last :meth:`build` left it and free what only a build uses: the
        sort buffers (keys, order: 16 B a point) and the cells' largest h (a table read only by the
        adapted fluid rows). For a set binned once (static wall particles, already stored in cell
        order); :meth:`build` refuses afterwards, since it clears the old cells through the keys."""
        one = lambda dtype: wp.zeros(1, dtype=dtype, device=self.device)  # noqa: E731
        self.keys, self.order, self.cell_h_max = one(wp.int32), one(wp.int32), one(float)
        self.capacity = 0
        self._frozen = True
        self._bundle = None

    def build_after_kept(self, x: wp.array, n: int, kept: int):
        """:meth:`build` for a set whose first ``kept`` points never move (static walls before the
        moving colliders' wall particles): their keys are sorted once, at the first call, and
        each later call keys and sorts only the ``n - kept`` others and merges the two runs
        (``kernels.cells.merge_sorted_runs``). The same ``order`` and ranges as :meth:`build`
        (a stable sort of all points), for a sort of the moving points alone.

        Raises:
            ValueError: ``kept`` outside [0, n], or not the ``kept`` of the first call.
        """
        if not 0 <= kept <= n:
            raise ValueError(f"kept: expected 0 <= kept <= n = {n}, got {kept}")
        if getattr(self, "_frozen", False):
            raise RuntimeError("CellList.build_after_kept: this cell list was frozen (its sort buffers are freed)")
        if self._kept is None:
            self.build(x, kept)  # the kept points alone, sorted once
            self._kept = kept
            self._kept_keys = wp.clone(self.keys[:kept])
            self._kept_order = wp.clone(self.order[:kept])
            moved = max(n - kept, 1)
            self._moved_keys = wp.zeros(2 * moved, dtype=wp.int32, device=self.device)
            self._moved_order = wp.zeros(2 * moved, dtype=wp.int32, device=self.device)
        elif kept != self._kept or n - kept > self._moved_keys.shape[0] // 2:
            raise ValueError(f"kept: this cell list keeps {self._kept} points and sorts up to "
                             f"{self._moved_keys.shape[0] // 2} others; got kept {kept}, n {n}")
        self._reserve(n)
        self._clear()  # the previous build's cells, through its keys
        moved = n - kept
        if moved:
            wp.launch(ck.key_points, moved, inputs=[x, self.inv_cell, self.dims, self.key_shift, self.fast_axis, kept],
                      outputs=[self._moved_keys, self._moved_order], device=self.device)
            wp.utils.radix_sort_pairs(self._moved_keys, self._moved_order, moved)
        self.count = n
        if n == 0:
            return
        wp.launch(ck.merge_sorted_runs, n, inputs=[self._kept_keys, self._kept_order, kept, self._moved_keys,
                                                   self._moved_order, moved],
                  outputs=[self.keys, self.order], device=self.device)
        wp.launch(ck.find_cell_ranges, n, inputs=[self.keys, n, self.key_shift],
                  outputs=[self.cell_start, self.cell_end, self.cell_split], device=self.device)

    def build(self, x: wp.array, n: int):
        """Bin, sort and range the first ``n`` positions of ``x`` (``cell_h_max`` is left to the gather)."""
        if getattr(self, "_frozen", False):
            raise RuntimeError("CellList.build: this cell list was frozen (its sort buffers are freed)")
        self._reserve(n)
        if n == 0:
            self._clear()
            return
        old, self.count = self.count, n
        # the previous build's cells emptied and the new keys written in one launch
        wp.launch(ck.rebin_cells, max(n, old),
                  inputs=[x, self.inv_cell, self.dims, n, old, int(self._far_marks), self.key_shift, self.fast_axis],
                  outputs=[self.keys, self.order, self.cell_start, self.cell_end, self.cell_h_max, self.cell_far],
                  device=self.device)
        wp.utils.radix_sort_pairs(self.keys, self.order, n)
        wp.launch(ck.find_cell_ranges, n, inputs=[self.keys, n, self.key_shift],
                  outputs=[self.cell_start, self.cell_end, self.cell_split], device=self.device)
