# SPDX-License-Identifier: Apache-2.0
"""Particles from shapes: filling a closed mesh (object guiding) and nozzle emitters (path-lines).

Object guiding (seed section 4.3) starts with the fluid *formed as the object*: the mesh is
filled with particles on a lattice of spacing dx, inside points kept by Warp's winding-number
test on a ``wp.Mesh`` (CPU or CUDA; see ``skelsph_warp.kernels.sampling``). Path-line guiding
starts from an :class:`Emitter`, a disc or square nozzle that releases layers of particles.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from . import _validate
from .kernels import sampling as sk
from .skeleton import load_mesh, open_edge_count

LATTICES = ("cubic", "hexagonal")
NOZZLE_SHAPES = ("disc", "square")
MAX_FILL_CANDIDATES = 50_000_000  # lattice points tested at once before we refuse


class MeshInsideTest:
    """A closed mesh on a Warp device that answers "is this point inside?" by winding number.

    Args:
        mesh: anything :func:`skelsph_warp.skeleton.load_mesh` takes.
        require_watertight: refuse meshes with open edges (the inside of an open surface is
            not defined; the winding number would still guess, but object guiding should not).
        device: Warp device.
    """

    def __init__(self, mesh, require_watertight: bool = True, device=None):
        self.mesh = load_mesh(mesh)
        if require_watertight:
            open_edges = open_edge_count(self.mesh)
            if open_edges:
                raise ValueError(
                    f"mesh: not watertight ({open_edges} open or non-manifold edges); filling an object "
                    "needs a closed surface - close the holes first (in a modeller; trimesh.repair.fill_holes needs networkx)"
                )
        m = self.mesh
        if m.is_watertight and m.volume < 0.0:  # inside-out: flip so the winding number is +1 inside
            m = m.copy()
            m.invert()
        self.device = wp.get_device(device)
        self._points = wp.array(m.vertices.astype(np.float32), dtype=wp.vec3, device=self.device)
        self._indices = wp.array(m.faces.astype(np.int32).ravel(), dtype=wp.int32, device=self.device)
        self.wp_mesh = wp.Mesh(points=self._points, indices=self._indices, support_winding_number=True)

    def classify(self, x) -> tuple[wp.array, wp.array]:
        """Device arrays ``(inside int32, surface_distance float)`` for positions ``x``
        (a ``wp.array(dtype=wp.vec3)`` on this device, or anything convertible)."""
        if not isinstance(x, wp.array):
            x = wp.array(np.asarray(x, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=self.device)
        n = x.shape[0]
        inside = wp.zeros(n, dtype=wp.int32, device=self.device)
        dist = wp.zeros(n, dtype=float, device=self.device)
        if n:
            # no distance bound: every point gets its closest surface point and a sign
            wp.launch(sk.classify_points_against_mesh, n,
                      inputs=[self.wp_mesh.id, x, 1.0e30], outputs=[inside, dist], device=self.device)
        return inside, dist

    def contains(self, points) -> np.ndarray:
        """(N,) bool: which of the (N, 3) ``points`` lie inside the mesh."""
        pts = _validate.points("points", points, 3)
        inside, _ = self.classify(pts)
        return inside.numpy().astype(bool)


def lattice_points(lo, hi, spacing: float, lattice: str = "cubic", dim: int = 3) -> np.ndarray:
    """Lattice points of ``spacing`` filling the box [lo, hi], centred in it (float32, (N, 3)).

    ``hexagonal``: 2D triangular / 3D face-centred-cubic-like staggering of alternate rows, a
    denser packing with the same nearest-neighbour distance.
    """
    dim = _validate.dimension(dim)
    spacing = _validate.positive("spacing", spacing)
    _validate.choice("lattice", lattice, LATTICES)
    lo = np.asarray(lo, dtype=np.float64)[:dim]
    hi = np.asarray(hi, dtype=np.float64)[:dim]
    if lattice == "cubic":
        step = np.full(dim, spacing)
    else:
        step = np.array([spacing, spacing * math.sqrt(3.0) / 2.0, spacing * math.sqrt(2.0 / 3.0)])[:dim]
    counts = np.floor((hi - lo) / step).astype(np.int64) + 1
    if np.prod(counts.astype(np.float64)) > MAX_FILL_CANDIDATES:
        raise ValueError(f"spacing: {spacing} gives {int(np.prod(counts.astype(np.float64)))} lattice points "
                         f"in the bounding box (limit {MAX_FILL_CANDIDATES}); use a larger spacing")
    start = lo + 0.5 * ((hi - lo) - (counts - 1) * step)
    axes = [start[d] + step[d] * np.arange(counts[d]) for d in range(dim)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    if lattice == "hexagonal":
        idx = np.stack(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij"), axis=-1).reshape(-1, dim)
        grid[:, 0] += 0.5 * spacing * (idx[:, 1] % 2)
        if dim == 3:
            grid[:, 0] += 0.5 * spacing * (idx[:, 2] % 2)
            grid[:, 1] += step[1] / 3.0 * (idx[:, 2] % 2)
    out = np.zeros((len(grid), 3), dtype=np.float32)
    out[:, :dim] = grid
    return out


def fill_mesh(mesh, spacing: float, margin: float = 0.0, lattice: str = "cubic", device=None) -> np.ndarray:
    """Particles filling a closed mesh: lattice points inside it, at least ``margin`` from the
    surface [m]. Returns (N, 3) float32 positions.

    Raises:
        ValueError: open (non-watertight) mesh, bad spacing/margin, or a mesh too thin to hold a
            single lattice point at this spacing.
    """
    spacing = _validate.positive("spacing", spacing)
    margin = _validate.positive("margin", margin, allow_zero=True)
    test = MeshInsideTest(mesh, require_watertight=True, device=device)
    lo, hi = test.mesh.bounds
    extent = np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)
    if extent.min() < spacing:  # a lattice point or two at most: nothing of the shape to simulate
        axis = "xyz"[int(np.argmin(extent))]
        raise ValueError(f"mesh: the mesh is {' x '.join(f'{e:.4g}' for e in extent)} m, thinner along {axis} "
                         f"({extent.min():.4g} m) than the particle spacing {spacing:g} m: it holds at most one "
                         f"particle across; use a spacing below {extent.min():.4g} m or a larger mesh")
    cand = lattice_points(lo, hi, spacing, lattice, 3)
    inside, dist = test.classify(cand)
    keep = inside.numpy().astype(bool) & (dist.numpy() >= margin)
    if not keep.any():
        raise ValueError(f"spacing: no lattice point of spacing {spacing} lies inside the mesh "
                         f"(extent {np.round(hi - lo, 6).tolist()}); use a smaller spacing")
    return cand[keep]


def fill_polygon(polygon, spacing: float, lattice: str = "cubic") -> np.ndarray:
    """2D particles filling a simple polygon ((n, 2) vertices) by the even-odd rule; (N, 3) float32, z = 0."""
    poly = _validate.points("polygon", polygon, 2).astype(np.float64)[:, :2]
    if len(poly) < 3:
        raise ValueError(f"polygon: needs at least 3 vertices, got {len(poly)}")
    area = 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)))
    if area == 0.0:
        raise ValueError("polygon: has zero area")
    cand = lattice_points(poly.min(axis=0), poly.max(axis=0), spacing, lattice, 2)
    px, py = cand[:, 0:1].astype(np.float64), cand[:, 1:2].astype(np.float64)
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    inside = (np.count_nonzero(crosses & (px < x_at), axis=1) % 2) == 1
    if not inside.any():
        raise ValueError(f"spacing: no lattice point of spacing {spacing} lies inside the polygon")
    return cand[inside]


class Emitter:
    """A nozzle that releases fluid particles along ``direction`` (path-line guiding, section 4.3).

    Particles leave the nozzle plane in layers: a disc (radius ``radius``) or square (half-width
    ``radius``) patch of the lattice of spacing ``spacing`` perpendicular to ``direction`` (in 2D
    a segment of half-length ``radius``). A layer emitted at time t_e sits at
    ``position + direction * speed * (t - t_e)`` when handed over, so streams are evenly spaced
    whatever the solver's step.

    Args:
        position: nozzle centre [m], (2,) or (3,).
        direction: emission direction (normalised here).
        speed: exit speed [m/s] > 0.
        spacing: particle spacing [m] (match the scene's dx).
        radius: nozzle radius or half-width [m], >= 0 (0: a single particle per layer).
        shape: ``"disc"`` or ``"square"``.
        rate: particles per second; default the continuous stream ``speed * area / spacing^dim``
            (one layer per ``spacing / speed``). A rate above that would overlap layers and is
            refused.
        dim: 2 or 3.
        start, stop: emission window [s].
        max_particles: stop after this many particles (None: no limit).
        nozzle_length: the particles from half this distance [m] behind the exit plane to
            this distance past it (and within the nozzle radius plus half a spacing of its
            axis) are held at the exit velocity
            (:meth:`Simulation.add_inflow`, registered on the first :meth:`emit_into`); default
            two spacings. Without it the stream's back spreads into the nozzle and the next
            layer lands on top of it. 0: not held. Cut to end two spacings before a wall ahead
            (:meth:`held_length`).
        clearance: a particle is placed only at least this many spacings from every particle
            already there, and at least half a spacing inside every wall face of the fluid
            domain (:func:`skelsph_warp.emitters.clear_of`); what cannot be placed is dropped
            and counted in ``particles_blocked``. A stream aimed at a wall close by otherwise
            gets the layers due in a frame beyond the wall or on the pool it has made.
    """

    def __init__(self, position, direction, speed: float, spacing: float, radius: float,
                 shape: str = "disc", rate: float | None = None, dim: int = 3, start: float = 0.0,
                 stop: float = math.inf, max_particles: int | None = None, nozzle_length: float | None = None,
                 clearance: float = 0.75):
        self.dim = _validate.dimension(dim)
        self.position = _validate.points("position", np.reshape(position, (1, -1)), self.dim)[0].astype(np.float64)
        d = _validate.points("direction", np.reshape(direction, (1, -1)), self.dim)[0].astype(np.float64)
        if np.linalg.norm(d) == 0.0:
            raise ValueError("direction: must be non-zero")
        self.direction = d / np.linalg.norm(d)
        self.speed = _validate.positive("speed", speed)
        self.spacing = _validate.positive("spacing", spacing)
        self.radius = _validate.positive("radius", radius, allow_zero=True)
        self.shape = _validate.choice("shape", shape, NOZZLE_SHAPES)
        self.start = float(start)
        self.stop = float(stop)
        if not math.isfinite(self.start) or not self.stop > self.start:
            raise ValueError(f"stop: must be after start ({start!r}), got {stop!r}")
        if max_particles is not None and (isinstance(max_particles, bool) or int(max_particles) != max_particles
                                          or max_particles < 0):
            raise ValueError(f"max_particles: expected an integer >= 0 or None, got {max_particles!r}")
        self.max_particles = None if max_particles is None else int(max_particles)
        self.nozzle_length = (2.0 * self.spacing if nozzle_length is None
                              else _validate.positive("nozzle_length", nozzle_length, allow_zero=True))
        self.clearance = _validate.in_range("clearance", clearance, 1e-6, 1.0)
        self.pattern = self._nozzle_pattern()
        continuous = self.speed / self.spacing  # layers per second without gaps or overlap
        if rate is None:
            self.layer_interval = 1.0 / continuous
        else:
            rate = _validate.positive("rate", rate)
            max_rate = continuous * len(self.pattern)
            if rate > max_rate * (1.0 + 1e-9):
                raise ValueError(f"rate: {rate} particles/s would overlap the layers; this nozzle emits at most "
                                 f"{max_rate:.6g} particles/s at speed {self.speed} (raise speed or radius)")
            self.layer_interval = len(self.pattern) / rate
        self.reset()

    def reset(self) -> None:
        """Back to nothing emitted (a fresh shot)."""
        self.layers_emitted = 0
        self.particles_emitted = 0
        self.particles_blocked = 0

    @property
    def rate(self) -> float:
        """Particles per second."""
        return len(self.pattern) / self.layer_interval

    def _nozzle_pattern(self) -> np.ndarray:
        d = self.direction
        if self.dim == 2:
            basis = [np.array([-d[1], d[0], 0.0])]
        else:
            helper = np.eye(3)[np.argmin(np.abs(d))]
            u = np.cross(d, helper)
            u /= np.linalg.norm(u)
            basis = [u, np.cross(d, u)]
        m = int(math.floor(self.radius / self.spacing + 1e-9))
        points = float(2 * m + 1) ** len(basis)
        if points > MAX_FILL_CANDIDATES:  # refused before the lattice is built (it would take minutes)
            raise ValueError(f"spacing: a nozzle of radius {self.radius} m at spacing {self.spacing} m is a lattice of "
                             f"{points:.3g} points a layer (limit {MAX_FILL_CANDIDATES}); use a larger spacing")
        ticks = self.spacing * np.arange(-m, m + 1)
        coords = np.stack(np.meshgrid(*([ticks] * len(basis)), indexing="ij"), axis=-1).reshape(-1, len(basis))
        if self.shape == "disc":
            coords = coords[np.linalg.norm(coords, axis=1) <= self.radius * (1.0 + 1e-9)]
        return sum(coords[:, k:k + 1] * basis[k][None, :] for k in range(len(basis)))

    def emit(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """New particles ``(x (M, 3) float32, v (M, 3) float32)`` for the layers due by time ``t`` [s]."""
        t = float(t)
        last = min(t, math.nextafter(self.stop, -math.inf))
        due = int(math.floor((last - self.start) / self.layer_interval + 1e-9)) + 1 if last >= self.start else 0
        new = max(0, due - self.layers_emitted)
        if self.max_particles is not None:
            new = min(new, (self.max_particles - self.particles_emitted) // len(self.pattern))
        if new <= 0:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)
        layer = self.layers_emitted + np.arange(new)
        age = t - (self.start + layer * self.layer_interval)
        offset = (self.speed * age)[:, None, None] * self.direction[None, None, :]
        x = (self.position[None, None, :] + self.pattern[None, :, :] + offset).reshape(-1, 3)
        v = np.broadcast_to(self.speed * self.direction, x.shape)
        self.layers_emitted += new
        self.particles_emitted += len(x)
        return x.astype(np.float32), np.ascontiguousarray(v, dtype=np.float32)

    def resume_state(self) -> dict:
        """The emission counters (what :meth:`emit` continues from)."""
        return {"layers_emitted": int(self.layers_emitted), "particles_emitted": int(self.particles_emitted),
                "particles_blocked": int(self.particles_blocked)}

    def restore_state(self, d: dict) -> None:
        """Put back what :meth:`resume_state` returned."""
        self.layers_emitted, self.particles_emitted = int(d["layers_emitted"]), int(d["particles_emitted"])
        self.particles_blocked = int(d.get("particles_blocked", 0))

    def held_length(self, sim) -> float:
        """The nozzle's held length [m] in ``sim``: ``nozzle_length``, cut to end two spacings
        before the first wall face ahead of the exit. Particles held at the exit speed against a
        wall (the pool there) are driven into it whatever its pressure: the pool then blows
        sideways at several times the exit speed."""
        lo, hi = (np.asarray(b, dtype=np.float64) for b in sim.scene.fluid_region())
        d, p = self.direction[: len(lo)], self.position[: len(lo)]
        with np.errstate(divide="ignore", invalid="ignore"):
            ahead = np.where(d > 0, (hi - p) / d, np.where(d < 0, (lo - p) / d, np.inf))
        room = float(np.min(ahead))
        return float(min(self.nozzle_length, max(room - 2.0 * self.spacing, 0.0)))

    def emit_into(self, sim) -> int:
        """Append the particles due by ``sim.time`` through ``sim.add_particles``; returns how
        many. The first call on ``sim`` also registers the nozzle (see ``nozzle_length``)."""
        if self.nozzle_length > 0.0 and hasattr(sim, "add_inflow") and not sim.has_inflow(self):
            length = self.held_length(sim)
            if length > 0.0:
                sim.add_inflow(self.position, self.direction, self.speed, self.radius + 0.5 * self.spacing,
                               length, until=self.stop + length / self.speed, source=self)
        x, v = self.emit(sim.time)
        if len(x):
            from .emitters import _existing_near, clear_of, inside_fluid_region, outside_colliders

            x64 = x.astype(np.float64)
            radius = self.clearance * self.spacing
            ok = inside_fluid_region(sim, x64, self.spacing)
            ok[ok] &= outside_colliders(sim, x64[ok])
            if ok.any():
                existing = _existing_near(sim, x64.min(axis=0), x64.max(axis=0), radius)
                ok &= clear_of(existing, x64, radius)
            blocked = int(np.count_nonzero(~ok))
            if blocked:  # beyond a wall or on fluid already there: not placed, counted
                self.particles_blocked += blocked
                self.particles_emitted -= blocked
                x, v = x[ok], v[ok]
        if len(x):
            sim.add_particles(x, v)
        return len(x)
