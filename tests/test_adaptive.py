# SPDX-License-Identifier: Apache-2.0
"""Adaptive kernel lengths: AKDE (eqs. 2.19-2.23) and the thesis' skeletal weights (4.2-4.6)."""

import math

import numpy as np
import pytest

from skelsph_warp import adaptive as ad

SIGMA = {2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}


def cubic_w(r, h, dim):
    """Float64 cubic spline W(r, h), the reference of kernels/smoothing.py."""
    q = r / h
    f = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return SIGMA[dim] / h**dim * f


def reference_akde(x, m, h0, k, alpha, h_lo, h_hi, dim):
    """Float64 numpy eqs. (2.19)-(2.23) by brute force: (h, lambda, rho)."""
    r = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    pilot = (m[None, :] * cubic_w(r, h0, dim)).sum(1)  # eq. (2.19)
    log_g = np.log(pilot).mean()  # eq. (2.21)
    lam = k * np.exp(-alpha * (np.log(pilot) - log_g))  # eq. (2.20)
    h = np.clip(lam * h0, h_lo, h_hi)
    w_ij = 0.5 * (cubic_w(r, h[:, None], dim) + cubic_w(r, h[None, :], dim))  # eq. (2.23)
    rho = (m[None, :] * w_ij).sum(1)
    return h, lam, rho


def lattice(n, dim, dx):
    axes = [np.arange(n) * dx] * dim
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)


@pytest.mark.parametrize("neighbor_search", ["scatter", "gather"])
@pytest.mark.parametrize("dim", [2, 3])
def test_akde_lengths_match_numpy_reference(device, dim, neighbor_search):
    rng = np.random.default_rng(7 + dim)
    n = 400
    # two clouds of different spread, so lambda varies over a decade
    x = np.concatenate([rng.normal(0.0, 0.15, (n // 2, dim)), rng.normal(0.8, 0.5, (n // 2, dim))])
    m = rng.uniform(0.5, 1.5, n) / n
    h0, k, alpha = 0.12, 1.3, 0.5
    # wide bounds: lambda itself is compared; narrow bounds: the clamp and its counters
    for lo_ratio, hi_ratio in ((0.01, 100.0), (0.8, 2.0)):
        h, rho, report = ad.akde_smoothing_lengths(
            x, m, h0, k=k, alpha=alpha, h_min_ratio=lo_ratio, h_max_ratio=hi_ratio, dim=dim,
            neighbor_search=neighbor_search, device=device,
        )
        h_ref, lam_ref, rho_ref = reference_akde(x, m, h0, k, alpha, lo_ratio * h0, hi_ratio * h0, dim)
        free = (lam_ref * h0 > lo_ratio * h0) & (lam_ref * h0 < hi_ratio * h0)
        np.testing.assert_allclose(h[free] / h0, lam_ref[free], rtol=1e-5)
        np.testing.assert_allclose(h, h_ref, rtol=1e-5)
        np.testing.assert_allclose(rho, rho_ref, rtol=1e-5)
        assert report.clamped_at_min == int((lam_ref * h0 < lo_ratio * h0).sum())
        assert report.clamped_at_max == int((lam_ref * h0 > hi_ratio * h0).sum())
        assert report.adapted == n
        assert report.h_min == pytest.approx(h_ref.min(), rel=1e-5)
        assert report.h_max == pytest.approx(h_ref.max(), rel=1e-5)
        assert report.h_mean == pytest.approx(h_ref.mean(), rel=1e-5)
    assert lam_ref.max() / lam_ref.min() > 5.0
    assert report.clamped_at_min > 0 and report.clamped_at_max > 0


KAPPA = 2.0  # support of the cubic spline, in units of h


def ring(radius, count, a0=0.0, a1=2.0 * np.pi):
    t = np.linspace(a0, a1, count, endpoint=False)
    return np.stack([radius * np.cos(t), radius * np.sin(t)], 1)


def contour_shape(name, h0):
    """Level contours around the origin [m]: 2D outlines and sections of 3D solids (z = 0)."""
    t = np.linspace(0.0, 2.0 * np.pi, 96, endpoint=False)
    flat = lambda p: np.concatenate([p, np.zeros((len(p), 1))], 1)  # noqa: E731
    if name == "round":
        return ring(3.0 * h0, 96)
    if name == "ellipse":  # the 3 h0 x 0.5 h0 (bare map: 1.88 <-> 1.80 h0)
        return np.stack([3.0 * h0 * np.cos(t), 0.5 * h0 * np.sin(t)], 1)
    if name == "concave":  # a five-pointed star outline
        return 3.0 * h0 * (1.0 + 0.4 * np.cos(5.0 * t))[:, None] * np.stack([np.cos(t), np.sin(t)], 1)
    if name == "C":  # outer arc 2 h0, inner arc 0.6 h0, open on one side
        return np.concatenate([ring(2.0 * h0, 64, 0.3, 2 * np.pi - 0.3), ring(0.6 * h0, 32, 0.3, 2 * np.pi - 0.3)])
    if name == "sphere":  # section of a sphere of radius 3 h0, one h0 off its centre
        return flat(ring(math.sqrt(8.0) * h0, 64))
    if name == "ellipsoid":  # equatorial section of a 3 h0 x 1 h0 x 1 h0 ellipsoid
        return flat(np.stack([3.0 * h0 * np.cos(t), h0 * np.sin(t)], 1))
    if name == "torus":  # section through a flat torus: the annulus' two rims, 1 h0 and 3.5 h0
        return np.concatenate([flat(ring(h0, 48)), flat(ring(3.5 * h0, 96))])
    raise KeyError(name)


def stated_fixed_point(d, big_h):
    """The docstring's fixed point (w_d = 1): H* = mean d on one side, else the midpoint of the
    outer and inner means; returns the right-hand side at H."""
    out, inside = d[d > big_h], d[d < big_h]
    if len(out) == 0 or len(inside) == 0:
        return d.mean()
    return 0.5 * (out.mean() + inside.mean())


@pytest.mark.parametrize("shape,dim", [("round", 2), ("ellipse", 2), ("concave", 2), ("C", 2),
                                       ("sphere", 3), ("ellipsoid", 3), ("torus", 3)])
def test_skeletal_update_settles_on_its_fixed_point(device, shape, dim):
    dx = 0.02
    h0 = 1.2 * dx
    n = 25 if dim == 2 else 13
    x = lattice(n, dim, dx)
    x = x - x[int(np.argmin(np.linalg.norm(x - x.mean(0), axis=1)))]  # a lattice particle at the origin
    centre = int(np.argmin(np.linalg.norm(x, axis=1)))
    contour = contour_shape(shape, h0)
    d = np.linalg.norm(contour, axis=1)
    for h_start in (0.5 * h0, 3.0 * h0):  # from below and from above
        # alpha = 0: w_d = 1, so the limit is the contour's own fixed point
        h, _, report, seen = ad.skeletal_smoothing_lengths(
            x, 1.0, h_start, h0, [centre], [contour], alpha=0.0, h_min_ratio=0.05, h_max_ratio=20.0, steps=10,
            dim=dim, history=True, device=device)
        path = seen[:, centre].astype(np.float64)
        assert abs(path[-1] - path[-2]) <= 0.01 * path[-1], (shape, h_start, path / h0)
        big_h = KAPPA * path[-1]
        assert big_h == pytest.approx(stated_fixed_point(d, big_h), rel=0.01), (shape, h_start, path / h0)
        assert report.clamped_at_min == 0 and report.clamped_at_max == 0
        if shape == "round":
            assert KAPPA * path[-1] == pytest.approx(3.0 * h0, rel=0.01)  # kappa h = R
    if shape in ("C", "torus"):
        # the thesis' bare map (beta = 1) does not settle here (the C cycles 0.50 <-> 0.53 h0): the
        # reason for the relaxation
        for h_start in (0.5 * h0, 3.0 * h0):
            _, _, _, seen = ad.skeletal_smoothing_lengths(
                x, 1.0, h_start, h0, [centre], [contour], alpha=0.0, h_min_ratio=0.05, h_max_ratio=20.0, steps=10,
                dim=dim, relaxation=1.0, history=True, device=device)
            path = seen[:, centre]
            assert abs(path[-1] - path[-2]) > 0.02 * path[-1], (shape, h_start, path / h0)


def reference_skeletal_step(x, m, h_start, h0, centre, contour, k, alpha, beta, reading, circumference, dim,
                            band=None):
    """Float64 numpy of one relaxed skeletal step, eqs. (4.2)-(4.6), for the particle ``centre``;
    ``band``: only contour points with |r_i| <= band H count, none of them: h unchanged."""
    r = np.linalg.norm(x - x[centre], axis=1)
    pilot = (m[None, :] * cubic_w(np.linalg.norm(x[:, None] - x[None], axis=-1), h0, dim)).sum(1)  # eq. (4.3)
    near = (r < KAPPA * h_start) & (np.arange(len(x)) != centre)
    rho_s = pilot[near].mean() if near.any() else pilot[centre]  # eq. (4.5)
    w_d = k * (pilot[centre] / rho_s) ** (-alpha)  # eq. (4.4)
    big_h = circumference * h_start
    dist = np.linalg.norm(contour - x[centre], axis=1) - big_h  # r_i of eq. (4.2)
    if band is not None:
        dist = dist[np.abs(dist) <= band * big_h]
        if dist.size == 0:
            return h_start, w_d
    offset = (dist[dist > 0].mean() if np.any(dist > 0) else 0.0) + (dist[dist < 0].mean() if np.any(dist < 0) else 0.0)
    if reading == "product":
        h_new = (1.0 + offset / big_h) * w_d * h_start
    else:
        h_new = (offset / big_h + w_d) * h_start
    return h_start + beta * (h_new - h_start), w_d


@pytest.mark.parametrize("reading", ["product", "sum"])
@pytest.mark.parametrize("contour_reference", ["support", "h"])
def test_skeletal_step_matches_float64_reference(device, reading, contour_reference):
    rng = np.random.default_rng(11)
    dim, h0 = 2, 0.05
    # a dense core and a sparse skirt, so w_d != 1 at the chosen particles
    x = np.concatenate([rng.normal(0.0, 0.04, (150, dim)), rng.normal(0.0, 0.2, (60, dim))])
    m = rng.uniform(0.5, 1.5, len(x)) * 1e-3
    picks = [int(np.argmin(np.linalg.norm(x, axis=1))), 160, 190]
    t = np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False)
    contours = [x[p] + np.stack([0.15 * np.cos(t), 0.06 * np.sin(t)], 1) for p in picks]
    h_start = np.full(len(x), h0)
    h_start[picks] = [0.8 * h0, 1.3 * h0, 1.0 * h0]
    k, alpha, beta = 1.1, 0.5, 0.7
    h, _, report = ad.skeletal_smoothing_lengths(
        x, m, h_start, h0, picks, contours, k=k, alpha=alpha, h_min_ratio=0.01, h_max_ratio=100.0, dim=dim,
        relaxation=beta, reading=reading, contour_reference=contour_reference, device=device)
    c = KAPPA if contour_reference == "support" else 1.0
    w_ds = []
    for p, contour in zip(picks, contours):
        ref, w_d = reference_skeletal_step(x, m, h_start[p], h0, p, contour, k, alpha, beta, reading, c, dim)
        assert h[p] == pytest.approx(ref, rel=2e-5), (p, reading, contour_reference)
        w_ds.append(w_d)
    assert max(abs(w - 1.0) for w in w_ds) > 0.1  # the readings differ here: the test can tell them apart
    assert report.adapted == len(picks)


def test_contour_band_adapts_only_near_the_edge(device):
    """Item 7b: with ``contour_band`` only contour points near the circumference count; a node
    with none keeps its length; a band holding every point reproduces plain skeletal mode."""
    rng = np.random.default_rng(5)
    dim, h0 = 2, 0.05
    x = np.concatenate([rng.normal(0.0, 0.04, (150, dim)), rng.normal(0.0, 0.2, (60, dim))])
    m = rng.uniform(0.5, 1.5, len(x)) * 1e-3
    picks = [int(np.argmin(np.linalg.norm(x, axis=1))), 160, 190]
    t = np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False)
    h_start = np.full(len(x), h0)
    h_start[picks] = [1.0 * h0, 1.0 * h0, 1.0 * h0]
    big_h = KAPPA * h0
    # node 0: an ellipse crossing the circumference (some points in the band of 0.3 H, some out);
    # node 1: a ring far outside (3 H: no point in the band); node 2: a ring just outside (1.1 H)
    contours = [x[picks[0]] + np.stack([2.0 * big_h * np.cos(t), 0.6 * big_h * np.sin(t)], 1),
                x[picks[1]] + 3.0 * big_h * np.stack([np.cos(t), np.sin(t)], 1),
                x[picks[2]] + 1.1 * big_h * np.stack([np.cos(t), np.sin(t)], 1)]
    args = dict(k=1.0, alpha=0.5, h_min_ratio=0.01, h_max_ratio=100.0, dim=dim, relaxation=0.7, device=device)
    band = 0.3
    h, _, report = ad.skeletal_smoothing_lengths(x, m, h_start, h0, picks, contours, contour_band=band, **args)
    for p, contour in zip(picks, contours):
        ref, _ = reference_skeletal_step(x, m, h_start[p], h0, p, contour, 1.0, 0.5, 0.7, "product", KAPPA, dim,
                                         band=band)
        assert h[p] == pytest.approx(ref, rel=2e-5), p
    assert h[picks[1]] == h0  # outside the band: kept
    assert abs(h[picks[0]] - h0) > 0.05 * h0 and abs(h[picks[2]] - h0) > 0.01 * h0  # inside: adapted
    assert report.adapted == 2
    # a band wide enough for every point: plain skeletal mode, to float rounding
    h_wide, _, wide = ad.skeletal_smoothing_lengths(x, m, h_start, h0, picks, contours, contour_band=10.0, **args)
    h_plain, _, _ = ad.skeletal_smoothing_lengths(x, m, h_start, h0, picks, contours, **args)
    np.testing.assert_allclose(h_wide[picks], h_plain[picks], rtol=1e-6)
    assert wide.adapted == 3
    with pytest.raises(ValueError, match="contour_band"):
        ad.AdaptiveSmoothing("skeletal", contour_band=0.0)
    with pytest.raises(ValueError, match="contour_band"):
        ad.AdaptiveSmoothing("all", contour_band=0.5)


def test_keyframe_bounds_cap_node_lengths(device):
    """Item 7c: per-node bounds from each key's contour size (extent / kappa, interpolated)."""
    h0 = 0.05
    key0 = [ring(0.2, 32), ring(0.08, 32)]
    key1 = [ring(0.4, 32), ring(0.08, 32) + 1.0]
    np.testing.assert_allclose(ad.keyframe_length_bounds([0.0, 1.0], [key0, key1], 0.25, KAPPA),
                               [(0.75 * 0.2 + 0.25 * 0.4) / KAPPA, 0.08 / KAPPA], rtol=1e-6)
    np.testing.assert_allclose(ad.keyframe_length_bounds([0.0, 1.0], [key0, key1], 3.0, KAPPA), [0.2, 0.04], rtol=1e-6)
    with pytest.raises(ValueError, match="key_times"):
        ad.keyframe_length_bounds([1.0, 0.0], [key0, key1], 0.5, KAPPA)
    with pytest.raises(ValueError, match="node 1"):
        ad.AdaptiveSmoothing("skeletal", node_h_max=[0.1, -1.0])
    # two skeletal particles whose contours (radius 6 h0) pull h up to 3 h0; node 1 capped at 1.5 h0
    x = lattice(15, 2, 0.04)
    picks = [int(np.argmin(np.linalg.norm(x - x.mean(0), axis=1))), 0]
    contours = [x[p] + ring(6.0 * h0, 48) for p in picks]
    args = dict(alpha=0.0, h_min_ratio=0.5, h_max_ratio=10.0, steps=10, dim=2, device=device)
    free, _, _ = ad.skeletal_smoothing_lengths(x, 1.0, h0, h0, picks, contours, **args)
    capped, _, report = ad.skeletal_smoothing_lengths(x, 1.0, h0, h0, picks, contours,
                                                      node_h_max=[20.0 * h0, 1.5 * h0], **args)
    assert free[picks[1]] == pytest.approx(3.0 * h0, rel=0.02)
    assert capped[picks[1]] == pytest.approx(1.5 * h0, rel=1e-6)
    assert capped[picks[0]] == pytest.approx(free[picks[0]], rel=1e-6)
    assert report.clamped_at_max == 1
    # bounds that move with the keys are copied into the same device array (graph-safe)
    up = ad.AdaptiveSmoothing("skeletal", alpha=0.0, h_min_ratio=0.5, h_max_ratio=10.0, contours=contours,
                              skeletal_particles=picks, node_h_max=[20.0 * h0, 1.5 * h0])
    pd = ad.ParticleDensity(x, 1.0, h0, dim=2, device=device)
    pd.set_smoothing_update(up)
    pd.step()
    bounds_array, epoch = up._node_h_max_dev, up.graph_epoch
    up.set_node_bounds([20.0 * h0, 1.2 * h0])
    assert up.graph_safe
    pd.step()
    assert up._node_h_max_dev is bounds_array and up.graph_epoch == epoch
    assert pd.smoothing_length()[picks[1]] == pytest.approx(1.2 * h0, rel=1e-6)


def test_sparse_sets_stay_finite_and_bounded(device):
    rng = np.random.default_rng(3)
    cluster = rng.normal(0.0, 0.05, (60, 3))
    cases = {
        "one": np.zeros((1, 3)),
        "two": np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]),
        "three": np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [5.0, 5.0, 5.0]]),
        "lone_far": np.concatenate([cluster, [[40.0, -3.0, 7.0]]]),
        "coincident": np.concatenate([np.zeros((5, 3)), cluster]),
    }
    h0, lo, hi = 0.04, 0.5, 3.0
    for name, x in cases.items():
        n = len(x)
        for mode, extra in (("all", {}), ("sparse", {"sparse_neighbors": 4, "sparse_density_fraction": 0.5})):
            h, rho, report = ad.akde_smoothing_lengths(x, 1.0 / n, h0, h_min_ratio=lo, h_max_ratio=hi, mode=mode,
                                                       device=device, **extra)
            assert np.all(np.isfinite(h)) and np.all(np.isfinite(rho)), (name, mode)
            assert np.all(h >= np.float32(lo * h0)) and np.all(h <= np.float32(hi * h0)), (name, mode)
            assert np.all(rho > 0), (name, mode)
            assert report.clamped_at_min + report.clamped_at_max <= report.adapted <= n
        skeletal = [0, n - 1] if n > 1 else [0]
        contours = [0.1 * np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])] * len(skeletal)
        h, rho, report = ad.skeletal_smoothing_lengths(x, 1.0 / n, h0, h0, skeletal, contours, h_min_ratio=lo,
                                                       h_max_ratio=hi, steps=3, device=device)
        assert np.all(np.isfinite(h)) and np.all(rho > 0), name
        assert np.all(h >= np.float32(lo * h0)) and np.all(h <= np.float32(hi * h0)), name
    # the lone particle gets the widest kernel, and where that passes the bound the report says so
    h, _, report = ad.akde_smoothing_lengths(cases["lone_far"], 1.0 / 61, h0, h_min_ratio=lo, h_max_ratio=hi, device=device)
    assert h[-1] == h.max() and h[-1] > 1.2 * h0 and report.clamped_at_max == 0
    h, _, report = ad.akde_smoothing_lengths(cases["lone_far"], 1.0 / 61, h0, h_min_ratio=lo, h_max_ratio=1.2, device=device)
    assert h[-1] == np.float32(1.2 * h0) and report.clamped_at_max >= 1


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="alpha"):
        ad.AdaptiveSmoothing("all", alpha=-0.1)
    with pytest.raises(ValueError, match="alpha"):
        ad.AdaptiveSmoothing("all", alpha=1.5)
    with pytest.raises(ValueError, match="k"):
        ad.AdaptiveSmoothing("all", k=0.0)
    with pytest.raises(ValueError, match="k"):
        ad.AdaptiveSmoothing("all", k=-1.0)
    with pytest.raises(ValueError, match="h_min_ratio"):
        ad.AdaptiveSmoothing("all", h_min_ratio=2.0, h_max_ratio=1.5)
    with pytest.raises(ValueError, match="mode"):
        ad.AdaptiveSmoothing("everywhere")
    with pytest.raises(ValueError, match="every"):
        ad.AdaptiveSmoothing("all", every=0)
    with pytest.raises(ValueError, match="sparse_neighbors"):
        ad.AdaptiveSmoothing("sparse", sparse_neighbors=None, sparse_density_fraction=None)
    with pytest.raises(ValueError, match=r"contours\[1\] \(node 1\): empty contour"):
        ad.AdaptiveSmoothing("skeletal", contours=[np.eye(3), np.zeros((0, 3))])
    with pytest.raises(ValueError, match=r"contours\[1\] \(node 1\): degenerate contour"):
        ad.AdaptiveSmoothing("skeletal", contours=[np.eye(3), np.ones((4, 3))])
    with pytest.raises(ValueError, match=r"contours\[2\] \(node 2\): non-finite"):
        pts = np.concatenate([np.eye(3), np.eye(3), np.eye(3)])
        pts[7, 1] = np.inf
        ad.AdaptiveSmoothing("skeletal", contours=(pts, np.array([0, 3, 6, 9])))
    for beta in (0.0, -0.5, 1.5, float("nan"), "half"):
        with pytest.raises(ValueError, match=r"relaxation: .*\(0, 1\]"):
            ad.AdaptiveSmoothing("skeletal", relaxation=beta)
    with pytest.raises(ValueError, match="reading"):
        ad.AdaptiveSmoothing("skeletal", reading="ratio")
    with pytest.raises(ValueError, match="contour_reference"):
        ad.AdaptiveSmoothing("skeletal", contour_reference="radius")
    with pytest.raises(ValueError, match="contours"):
        ad.AdaptiveSmoothing("all", contours=[np.ones((3, 3))])
    with pytest.raises(ValueError, match="contours"):
        ad.AdaptiveSmoothing("skeletal", contours=[np.array([[0.0, np.nan, 0.0]])])
    x = np.zeros((4, 3))
    x[:, 0] = np.arange(4) * 0.01
    with pytest.raises(ValueError, match="contours: 1 contours for 2 skeletal"):
        ad.skeletal_smoothing_lengths(x, 1.0, 0.01, 0.01, [0, 1], [np.eye(3)], device="cpu")
    with pytest.raises(ValueError, match="skeletal_particles"):
        ad.skeletal_smoothing_lengths(x, 1.0, 0.01, 0.01, [7], [np.eye(3)], device="cpu")
    with pytest.raises(ValueError, match="h0"):
        ad.akde_smoothing_lengths(x, 1.0, -0.01, device="cpu")


def test_uniform_lattice_keeps_h(device):
    from skelsph_warp.scene import Scene, fill_box
    from skelsph_warp.solver import FluidParams, Simulation

    # a closed box filled with fluid: with the walls every pilot density is rho0, so rho~ = g
    dx = 0.02
    x = fill_box([0.0, 0.0], [0.4, 0.4], dx)
    scene = Scene(dim=2, dx=dx, positions=x, domain_lo=[0.0, 0.0], domain_hi=[0.4, 0.4], walls="box")
    sim = Simulation(scene, FluidParams(gravity=(0.0, 0.0)), device=device)
    updater = ad.AdaptiveSmoothing("all", k=1.0, alpha=0.5)
    sim.set_smoothing_update(updater)
    sim.step()
    report = updater.report()
    h = sim.smoothing_length()
    np.testing.assert_allclose(h, sim.h0, rtol=0.01)
    assert report.adapted == len(x) and report.clamped_at_min == report.clamped_at_max == 0
    assert sim.h_max == pytest.approx(2.0 * sim.h0) and sim.h_min == pytest.approx(0.5 * sim.h0)


@pytest.mark.parametrize("mode", ["all", "skeletal"])
def test_momentum_conserved_with_adapted_h(device, mode):
    from skelsph_warp.scene import Scene, fill_box
    from skelsph_warp.solver import FluidParams, Simulation

    rng = np.random.default_rng(2)
    dx = 0.02
    x = fill_box([0, 0, 0], [0.12, 0.12, 0.12], dx, jitter=0.5)
    v = rng.normal(scale=0.5, size=x.shape)
    scene = Scene(dim=3, dx=dx, positions=x, velocities=v, walls="none", expected_max_speed=2.0)
    sim = Simulation(scene, FluidParams(gravity=(0, 0, 0)), device=device)
    if mode == "all":
        updater = ad.AdaptiveSmoothing("all", alpha=0.5)
    else:
        centre = np.array([[0.06, 0.06, 0.06]])
        t = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        ring = np.stack([0.05 * np.cos(t), 0.05 * np.sin(t), np.zeros_like(t)], 1)
        picks = [int(np.argmin(np.linalg.norm(x - centre, axis=1))), 0]
        updater = ad.AdaptiveSmoothing("skeletal", alpha=0.5, skeletal_particles=picks,
                                       contours=[ring + x[picks[0]], ring + x[picks[1]]])
    sim.set_smoothing_update(updater)
    m = sim.masses()
    p0 = (m[:, None] * sim.velocities()).sum(axis=0)
    scale = float((m * np.linalg.norm(sim.velocities(), axis=1)).sum())
    spread = 1.0
    for i in range(150):
        sim.step()
        if i % 50 == 0:
            h = sim.smoothing_length()
            spread = max(spread, float(h.max() / h.min()))
    p1 = (m[:, None] * sim.velocities()).sum(axis=0)
    assert np.all(np.isfinite(sim.positions()))
    assert spread > 1.3  # the lengths really varied during the run
    assert np.abs(p1 - p0).max() < 2e-6 * scale


def test_unassigned_skeletal_slot_is_skipped_until_captured(device):
    # path guiding hands the updater its device index array; -1 marks a node with no particle
    import warp as wp

    from skelsph_warp.scene import Scene
    from skelsph_warp.solver import FluidParams, Simulation

    dx = 0.02
    x = lattice(21, 2, dx) - 10 * dx
    sim = Simulation(Scene(dim=2, dx=dx, positions=x, walls="none", expected_max_speed=1.0),
                     FluidParams(gravity=(0, 0)), device=device)
    h0 = sim.h0
    centre, other = int(np.argmin(np.linalg.norm(x, axis=1))), 0
    t = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    ring = 4.0 * h0 * np.stack([np.cos(t), np.sin(t)], 1)
    index = wp.array([centre, -1], dtype=wp.int32, device=sim.device)
    updater = ad.AdaptiveSmoothing("skeletal", alpha=0.0, skeletal_particles=index, h_max_ratio=4.0,
                                   contours=[ring + x[centre], ring + x[other]], relaxation=1.0)
    sim.set_smoothing_update(updater)
    sim.step()
    h = sim.smoothing_length()
    assert updater.report().adapted == 1
    assert h[centre] == pytest.approx(2.0 * h0, rel=1e-4)  # kappa h = the ring's radius, one bare step (alpha = 0)
    assert np.all(np.delete(h, centre) == np.float32(h0))
    index.assign(np.array([centre, other], np.int32))  # the second node captures a particle
    sim.step()
    assert updater.report().adapted == 2
    assert sim.smoothing_length()[other] > 1.2 * h0
    with pytest.raises(ValueError, match=r"skeletal_particles: indices must lie in \[0, "):
        ad.AdaptiveSmoothing("skeletal", skeletal_particles=[centre, -1]).update(sim)


def test_time_step_follows_the_smallest_adapted_length(device):
    # the CFL/force/viscous limits use min_i h_i of the step, not the updater's lower bound
    from skelsph_warp.scene import Scene
    from skelsph_warp.solver import FluidParams, Simulation

    dx = 0.02
    x = lattice(15, 2, dx)
    scene = Scene(dim=2, dx=dx, positions=x, walls="none", expected_max_speed=1.0)
    fixed = Simulation(scene, FluidParams(gravity=(0, 0)), device=device)
    dt_fixed = fixed.step()
    skeletal = Simulation(scene, FluidParams(gravity=(0, 0)), device=device)
    t = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    ring = 4.0 * skeletal.h0 * np.stack([np.cos(t), np.sin(t)], 1) + x[112]
    skeletal.set_smoothing_update(ad.AdaptiveSmoothing("skeletal", alpha=0.0, skeletal_particles=[112],
                                                       contours=[ring], h_min_ratio=0.5))
    assert skeletal.step() == pytest.approx(dt_fixed, rel=1e-6)  # one grown length leaves dt alone
    shrunk = Simulation(scene, FluidParams(gravity=(0, 0)), device=device)
    shrunk.set_smoothing_update(ad.AdaptiveSmoothing("all", k=0.7, alpha=0.0, h_min_ratio=0.5))
    dt = shrunk.step()
    assert shrunk.smoothing_length().min() == pytest.approx(0.7 * shrunk.h0, rel=1e-6)
    assert dt == pytest.approx(0.7 * dt_fixed, rel=1e-5)


def test_lattice_estimator_matches_numpy_sum(device):
    """LatticeDensity's f(y) = sum_j m_j W(|y - x_j|, h_j) (eq. 2.4 at sample points, each
    sample its own h) equals the float64 brute-force sum on every node (float32: rtol 1e-5)."""
    import warp as wp

    rng = np.random.default_rng(7)
    x = rng.uniform(0.1, 0.9, (40, 2))
    h = rng.uniform(0.05, 0.15, 40)
    m = rng.uniform(0.5, 1.5, 40)
    lattice = ad.LatticeDensity([0.0, 0.0], 0.05, [21, 21], kernel="cubic", dim=2, device=device)
    x3 = np.zeros((40, 3))
    x3[:, :2] = x
    f = lattice.evaluate(wp.array(x3, dtype=wp.vec3, device=device), wp.array(h, dtype=float, device=device),
                         wp.array(m, dtype=float, device=device), 40).numpy()
    y = lattice.nodes()
    r = np.linalg.norm(y[:, None, :] - x[None, :, :], axis=-1)
    ref = (m[None, :] * cubic_w(r, h[None, :], 2)).sum(1)
    assert ref.max() > 10.0 and np.count_nonzero(ref) > 100
    np.testing.assert_allclose(f, ref, rtol=1e-5, atol=1e-5 * ref.max())


def test_concave_contour_minor_points():
    """Item 7a: critical points of the distance from the centroid along a C outline, and the
    minor control point of the C's back at the middle of its arm (local width 1.4)."""
    from skelsph_warp.skeleton import contour_critical_points, minor_control_points

    c_shape = np.concatenate([ring(2.0, 64, 0.3, 2 * np.pi - 0.3), ring(0.6, 32, 0.3, 2 * np.pi - 0.3)[::-1]])
    idx, kinds = contour_critical_points(c_shape)
    assert sorted(kinds.tolist()) == [-1, -1, 1, 1]  # two tips (maxima), the back of each arc (minima)
    back = idx[kinds < 0]
    assert np.all(c_shape[back, 0] < -0.5)
    points, widths = minor_control_points(c_shape)
    k = int(np.argmin(points[:, 0]))
    assert np.linalg.norm(points[k]) == pytest.approx(1.3, rel=0.02)  # the arm's middle, (2 + 0.6) / 2
    assert widths[k] == pytest.approx(1.4, rel=0.02)
    t = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    _, ek = contour_critical_points(np.stack([3.0 * np.cos(t), np.sin(t)], 1))
    assert sorted(ek.tolist()) == [-1, -1, 1, 1]  # an ellipse: two ends, two flanks
    assert contour_critical_points(ring(1.0, 32))[0].size == 0  # a circle about its centroid: no extremum
    with pytest.raises(ValueError, match="contour"):
        minor_control_points(np.zeros((5, 2)))


def test_fused_pilot_density_and_count_equal_the_two_passes(device):
    # mode sparse counts neighbours in the pilot gather (issue 15): the same density, bit for bit,
    # and the same count as kernels.neighbors.count_neighbors and a brute-force count
    import warp as wp

    from skelsph_warp.kernels import adaptive as ak
    from skelsph_warp.kernels import density as dk
    from skelsph_warp.kernels import neighbors as nk
    from skelsph_warp.kernels.bundles import Walls, make_grid_particles
    from skelsph_warp.neighbors import NeighborGrid

    rng = np.random.default_rng(5)
    h0 = 0.05
    lattice = np.stack(np.meshgrid(*[np.arange(7) * 0.04] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = np.concatenate([lattice + rng.normal(0.0, 0.004, lattice.shape), rng.uniform(-0.3, 0.6, (40, 3))])
    n = len(x)
    with wp.ScopedDevice(device):
        xd = wp.array(x.astype(np.float32), dtype=wp.vec3)
        h = wp.full(n, h0, dtype=float)
        m = wp.full(n, 0.1, dtype=float)
        grid = NeighborGrid(h0, dim=3)
        grid.build(xd)
        particles, no_walls = make_grid_particles(grid.id, xd, h, m, grid.query_radius), Walls()
        rho_ref, count_ref = wp.zeros(n, dtype=float), wp.zeros(n, dtype=wp.int32)
        wp.launch(dk.summation_density_kernel("cubic", 3, False), n, inputs=[particles, no_walls], outputs=[rho_ref])
        wp.launch(nk.count_neighbors, n, (grid.id, xd, h, 2.0, grid.query_radius, count_ref))
        rho, count = wp.zeros(n, dtype=float), wp.zeros(n, dtype=wp.int32)
        wp.launch(ak.pilot_density_count_kernel("cubic", 3, False), n, inputs=[particles, no_walls, 2.0],
                  outputs=[rho, count])
    np.testing.assert_array_equal(rho.numpy(), rho_ref.numpy())
    np.testing.assert_array_equal(count.numpy(), count_ref.numpy())
    xf = x.astype(np.float32).astype(np.float64)
    d = np.linalg.norm(xf[:, None] - xf[None], axis=-1)
    brute = (d < 2.0 * h0).sum(axis=1) - 1
    np.testing.assert_array_equal(count.numpy(), brute)
    assert brute.min() == 0 and brute.max() > 20  # lone particles and a full neighbourhood both tested


def reference_knn_akde(x, m, k, alpha, neighbors, h0, h_lo, h_hi, dim):
    """Float64 AKDE with the kNN pilot rho~_i = K m_i / (V_d r_K,i^d), eq. (2.20): (h, rho)."""
    r = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    r_k = np.sort(r, axis=1)[:, neighbors]  # column 0 is the particle itself
    ball = math.pi if dim == 2 else 4.0 / 3.0 * math.pi
    pilot = neighbors * m / (ball * r_k**dim)
    log_g = np.log(pilot).mean()  # eq. (2.21)
    h = np.clip(k * np.exp(-alpha * (np.log(pilot) - log_g)) * h0, h_lo, h_hi)
    w_ij = 0.5 * (cubic_w(r, h[:, None], dim) + cubic_w(r, h[None, :], dim))  # eq. (2.23)
    return h, (m[None, :] * w_ij).sum(1)


@pytest.mark.parametrize("dim", [2, 3])
def test_knn_pilot_matches_numpy_reference(device, dim):
    rng = np.random.default_rng(11 + dim)
    # a dense core and a sparse halo: the halo's K-th neighbours lie beyond kappa*h0, so the
    # search radius has to grow
    x = np.concatenate([rng.normal(0.0, 0.1, (240, dim)), rng.normal(0.0, 2.0, (60, dim))])
    m = rng.uniform(0.5, 1.5, len(x)) / len(x)
    h0, k, alpha, neighbors = 0.03, 1.2, 0.5, 8
    h, rho, report = ad.akde_smoothing_lengths(x, m, h0, k=k, alpha=alpha, h_min_ratio=0.05, h_max_ratio=400.0,
                                               dim=dim, pilot="knn", pilot_neighbors=neighbors, device=device)
    h_ref, rho_ref = reference_knn_akde(x, m, k, alpha, neighbors, h0, 0.05 * h0, 400.0 * h0, dim)
    assert np.all(h_ref < 400.0 * h0) and h_ref.max() > 2.0 * 2.0 * h0  # free, and beyond the first radius
    np.testing.assert_allclose(h, h_ref, rtol=2e-5)
    np.testing.assert_allclose(rho, rho_ref, rtol=2e-5)
    assert report.adapted == len(x) and report.clamped_at_max == 0


def test_knn_pilot_in_a_solver_and_in_sparse_mode(device):
    from skelsph_warp.scene import Scene, fill_box
    from skelsph_warp.solver import FluidParams, Simulation

    dx = 0.02
    x = fill_box([0.0, 0.0], [0.2, 0.2], dx, jitter=0.3)
    x = np.concatenate([x, [[0.1, 0.5], [0.3, 0.6]]])  # two drops far above the block
    scene = Scene(dim=2, dx=dx, positions=x, domain_lo=[0.0, 0.0], domain_hi=[0.4, 0.8], walls="none")
    sim = Simulation(scene, FluidParams(gravity=(0.0, 0.0)), device=device)
    updater = ad.AdaptiveSmoothing("sparse", pilot="knn", pilot_neighbors=8, sparse_density_fraction=0.1)
    assert not updater.uses_sim_cells
    sim.set_smoothing_update(updater)
    sim.step()
    h = sim.smoothing_length()
    report = updater.report()
    # the drops are the sparse ones: adapted and clamped at the bound; the block keeps h0
    assert report.adapted == 2 and report.clamped_at_max == 2
    np.testing.assert_allclose(h[-2:], 2.0 * sim.h0, rtol=1e-6)
    np.testing.assert_allclose(h[:-2], sim.h0, rtol=1e-6)
    assert np.all(np.isfinite(sim.density()))


def test_knn_pilot_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="pilot"):
        ad.AdaptiveSmoothing("all", pilot="nearest")
    for bad in (0, 65, 2.5, True):
        with pytest.raises(ValueError, match="pilot_neighbors"):
            ad.AdaptiveSmoothing("all", pilot="knn", pilot_neighbors=bad)
    with pytest.raises(ValueError, match="pilot: 'knn'"):
        ad.AdaptiveSmoothing("skeletal", pilot="knn")
    with pytest.raises(ValueError, match="sparse_neighbors"):
        ad.AdaptiveSmoothing("sparse", pilot="knn", sparse_neighbors=4)


def test_skeletal_pilot_runs_over_the_needed_slots(device):
    """Mode skeletal on the solver's cells: the masked pilot runs over the list of the needed particles'
    sorted slots (``kernels.adaptive.list_needed_slots``). The list holds as many slots as particles are
    needed, each once, and the pilot density of every needed particle is the unmasked pilot's (the
    same sums; their order within a cell may follow another sort of the same positions)."""
    import warp as wp

    from skelsph_warp.kernels import adaptive as ak
    from skelsph_warp.scene import dam_break
    from skelsph_warp.solver import FluidParams, Simulation

    sim = Simulation(dam_break(a=0.1, dx=0.1 / 10, dim=3, jitter=0.3), FluidParams(), device=device)
    x = sim.positions()
    picks = [3, len(x) // 2, len(x) - 5]
    t = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    contours = [x[i] + 2.0 * sim.h0 * np.stack([np.cos(t), np.zeros_like(t), np.sin(t)], 1) for i in picks]
    upd = ad.AdaptiveSmoothing(mode="skeletal", skeletal_particles=picks, contours=contours, h_max_ratio=2.0)
    sim.set_smoothing_update(upd)
    for _ in range(2):
        sim.step()
    x_update = sim.state.x.numpy().copy()  # where the next sub-step's update (marks, list, pilot) runs
    h_update = upd._slot_h.numpy().copy()  # the skeletal lengths its marks reach with
    sim.step()
    n = sim.n
    need = upd._need.numpy()[:n]
    # the marks (a share of each row a thread): the particles within kappa h_s of a skeletal particle
    d = np.linalg.norm(x_update[:n, None, :].astype(np.float64) - x_update[picks][None].astype(np.float64), axis=-1)
    radius = sim.support * h_update[: len(picks)].astype(np.float64)
    inside = (d < radius[None]).any(axis=1)
    edge = (np.abs(d - radius[None]) < 1e-5 * radius[None]).any(axis=1)
    assert np.array_equal((need != 0)[~edge], inside[~edge]) and inside.sum() > 3 * len(picks)
    count = int(upd._needed_count.numpy()[0])
    listed = upd._needed.numpy()[:count]
    assert 0 < count < n and count == need.sum() and len(np.unique(listed)) == count
    sim.state.x.assign(x_update)
    view = sim.sort_cells()  # the positions of the last update: its pilot's sums, maybe in another order
    full = wp.zeros(sim.state.x.shape[0], dtype=float, device=device)
    none = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(ak.pilot_density_cells_kernel(sim.kernel, 3, bool(view.has_walls), False, False, False, view.fast_math,
                                            int(view.row_subcells), bool(view.compact_pairs)), n,
              inputs=[view.particles, view.cells, view.walls, sim.h0, float(sim.support), none, none],
              outputs=[full, none, wp.zeros(1, dtype=wp.float64, device=device)], device=device)
    ids = np.flatnonzero(need)
    np.testing.assert_allclose(upd._rho_pilot.numpy()[ids], full.numpy()[ids], rtol=1e-6)
