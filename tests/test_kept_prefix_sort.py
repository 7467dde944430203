# SPDX-License-Identifier: Apache-2.0
"""CellList.build_after_kept: the static wall particles sorted once and the moving ones merged in
each build give the table a full stable sort of all points gives (moving colliders, issue 30)."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp.neighbors import CellList


def _table(cells: CellList, n: int) -> dict:
    return {"order": cells.order.numpy()[:n].copy(), "keys": cells.keys.numpy()[:n].copy(),
            "start": cells.cell_start.numpy().copy(), "end": cells.cell_end.numpy().copy(),
            "split": cells.cell_split.numpy().copy()}


@pytest.mark.parametrize("row_subcells", [1, 2])
def test_merged_build_equals_a_full_sort(device, row_subcells):
    """Kept points on a lattice (many share a cell with moving points), moving points displaced
    between builds so cells empty and fill: order, keys and every cell range equal build's."""
    rng = np.random.default_rng(row_subcells)
    h, kappa, kept, moved = 0.01, 2.0, 600, 250
    n = kept + moved
    side = 12 * kappa * h
    x = np.zeros((n, 3), np.float32)
    x[:kept] = rng.uniform(0.0, side, size=(kept, 3))
    full = CellList(h, dim=3, capacity=n, support=kappa, row_subcells=row_subcells, device=device)
    merged = CellList(h, dim=3, capacity=n, support=kappa, row_subcells=row_subcells, device=device)
    for step in range(4):
        x[kept:] = rng.uniform(0.0, side, size=(moved, 3)) + 0.05 * step  # some cells left empty
        xa = wp.array(x, dtype=wp.vec3, device=device)
        full.build(xa, n)
        merged.build_after_kept(xa, n, kept)
        a, b = _table(full, n), _table(merged, n)
        assert np.array_equal(a["order"], b["order"]), f"step {step}: order"
        assert np.array_equal(a["keys"], b["keys"])
        assert np.array_equal(a["start"], b["start"]) and np.array_equal(a["end"], b["end"])
        if row_subcells == 2:
            filled = a["end"] > a["start"]
            assert np.array_equal(a["split"][filled], b["split"][filled])
    # within a cell the kept points come first, moving ones after (the stable sort's order)
    shared = np.flatnonzero([np.any(b["order"][s:e] < kept) and np.any(b["order"][s:e] >= kept)
                             for s, e in zip(b["start"], b["end"]) if e > s])
    assert len(shared) > 0


def test_merged_build_refuses_another_prefix(device):
    cells = CellList(0.01, dim=3, capacity=10, device=device)
    x = wp.array(np.random.default_rng(0).uniform(0, 0.1, (10, 3)).astype(np.float32), dtype=wp.vec3, device=device)
    with pytest.raises(ValueError, match="kept"):
        cells.build_after_kept(x, 10, 11)
    cells.build_after_kept(x, 10, 6)
    with pytest.raises(ValueError, match="kept"):
        cells.build_after_kept(x, 10, 5)
