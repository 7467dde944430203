# SPDX-License-Identifier: Apache-2.0
"""Variable-h neighbour search against a brute-force numpy search, pair for pair."""

import zlib

import numpy as np
import pytest

from skelsph_warp.density import neighbor_pairs
from skelsph_warp.kernels.smoothing import SUPPORT


def brute_force_pairs(x, h):
    """Pairs i != j with r < kappa*max(h_i, h_j), and pairs too close to the cutoff to call."""
    x = x.astype(np.float64)
    r = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    cutoff = SUPPORT * np.maximum(h[:, None], h[None, :]).astype(np.float64)
    np.fill_diagonal(r, np.inf)
    sure = r < cutoff * (1 - 1e-5)
    ambiguous = np.abs(r - cutoff) <= 1e-5 * cutoff
    return set(zip(*np.nonzero(sure))), set(zip(*np.nonzero(ambiguous)))


def sample(kind, n, dim, rng):
    if kind == "uniform":
        x = rng.uniform(-1.0, 1.0, size=(n, dim))
    else:  # clustered: a few tight clumps plus a sparse background
        centres = rng.uniform(-1.0, 1.0, size=(4, dim))
        x = centres[rng.integers(0, 4, n)] + rng.normal(scale=0.03, size=(n, dim))
        x[: n // 10] = rng.uniform(-1.0, 1.0, size=(n // 10, dim))
    return x


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["uniform", "clustered"])
@pytest.mark.parametrize("h_ratio", [1.0, 8.0])
@pytest.mark.parametrize("offset", [0.0, -3.0, 1e4])
def test_matches_brute_force(device, dim, kind, h_ratio, offset):
    rng = np.random.default_rng(zlib.crc32(repr((dim, kind, h_ratio, offset)).encode()))  # not hash(): salted per run
    n = 400
    x = (sample(kind, n, dim, rng) + offset).astype(np.float32)
    h_small = 0.12 if dim == 3 else 0.06  # ~10-20 neighbours at h_ratio 1
    h = (h_small * np.exp(rng.uniform(0.0, np.log(h_ratio), n))).astype(np.float32)
    if h_ratio > 1:
        h[0], h[1] = h_small, h_small * h_ratio  # the extremes of the range are present
    pi, pj = neighbor_pairs(x, h, dim=dim, device=device)
    found = set(zip(pi.tolist(), pj.tolist()))
    assert len(found) == len(pi), "a pair was reported twice"
    sure, ambiguous = brute_force_pairs(x[:, :dim], h)
    assert len(sure) > n, "the test set should have many pairs"
    assert sure - found == set(), f"missed {len(sure - found)} pairs"
    assert found - sure - ambiguous == set(), f"{len(found - sure - ambiguous)} spurious pairs"


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("n", [0, 1, 2])
def test_tiny_sets(device, dim, n):
    x = np.array([[0.0] * dim, [0.05] + [0.0] * (dim - 1)])[:n]
    pi, pj = neighbor_pairs(x, 0.1, dim=dim, device=device)
    expected = {(0, 1), (1, 0)} if n == 2 else set()
    assert set(zip(pi.tolist(), pj.tolist())) == expected


def test_coincident_particles(device):
    x = np.zeros((3, 3))
    pi, pj = neighbor_pairs(x, 0.1, dim=3, device=device)
    assert len(pi) == 6


def test_one_large_h_reaches_small_neighbours(device):
    # j's large h makes (i, j) a pair even though r > 2 h_i
    x = np.array([[0.0, 0.0], [0.5, 0.0]])
    h = np.array([0.01, 0.3])
    pi, _ = neighbor_pairs(x, h, dim=2, device=device)
    assert len(pi) == 2


@pytest.mark.parametrize(
    "x,h,dim,match",
    [
        (np.zeros((3, 3)), np.array([0.1, 0.0, 0.1]), 3, "h: must be > 0"),
        (np.zeros((3, 3)), np.array([0.1, -1.0, 0.1]), 3, "h: must be > 0"),
        (np.array([[0.0, np.nan, 0.0]]), 0.1, 3, "positions: non-finite"),
        (np.zeros((3, 3)), np.array([0.1, 0.1]), 3, r"h: expected a scalar or shape \(3,\)"),
        (np.zeros((3, 4)), 0.1, 3, r"positions: expected shape \(N, 3\)"),
        (np.array([["a", "b", "c"]]), 0.1, 3, "positions: expected a numeric array"),
        (np.zeros((3, 3)), 0.1, 4, "dim: must be 2 or 3"),
        (np.ones((3, 3)), 0.1, 2, "z = 0"),
    ],
)
def test_bad_input(x, h, dim, match):
    with pytest.raises(ValueError, match=match):
        neighbor_pairs(x, h, dim=dim, device="cpu")


@pytest.mark.parametrize("dim", [2, 3])
def test_grid_table_grows_with_the_set(device, dim):
    # the hash table is sized from the point count; a grid reused for a larger set (emitters)
    # gets a larger table, and both sets give the brute-force pairs (aliasing stays exact)
    import warp as wp

    from skelsph_warp.neighbors import NeighborGrid

    rng = np.random.default_rng(7)
    grid = NeighborGrid(0.05, dim=dim, device=device)
    sides = []
    for n in (30, 3000):
        x = np.zeros((n, 3), np.float32)
        x[:, :dim] = rng.uniform(0.0, 1.0, size=(n, dim))
        h = np.full(n, 0.05 if n == 30 else 0.02, np.float32)
        pi, pj = grid.pairs(wp.array(x, dtype=wp.vec3, device=device), wp.array(h, dtype=float, device=device))
        sides.append(grid.side)
        sure, ambiguous = brute_force_pairs(x[:, :dim], h)
        found = set(zip(pi.tolist(), pj.tolist()))
        assert sure <= found and found - sure <= ambiguous
    assert sides[0] < sides[1]  # 16 -> 32 (3D), 32 -> 128 (2D)
