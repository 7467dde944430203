# SPDX-License-Identifier: Apache-2.0
"""A liquid surface from the particles: a triangle mesh per frame for a renderer.

Method: each particle spreads its volume m/rho with its own smoothing length h (scaled by
``smoothing``) onto a regular grid of spacing ``cube_size``, giving the colour field
phi(x) = sum_j (m_j/rho_j) W(|x - x_j|, s h_j), the SPH interpolant of seed eq. (2.3) with
A = 1 (1 in the bulk, 0 outside); Warp's marching cubes extracts the level phi = ``iso``.
Vertex normals are -grad phi, vertex velocities the Shepard-normalised interpolant of the
particle velocities (for motion blur). The grid covers the particles' bounds plus the splat
reach, so every mesh is closed (the field is 0 on the grid's border) and wound outward.

Why Warp and not splashsurf (pysplashsurf, the SPH field's reconstruction library): splashsurf
takes one particle radius and one smoothing length for all particles, so it cannot follow the
adapted h that this library exists for, and it runs on the CPU only; the Warp path runs where
the simulation runs (CPU and CUDA) on the arrays it already has. The measurements behind the
choice are in ``benchmarks/NOTES.md`` (``benchmarks/surface_timing.py``).

Limitations: the grid is dense over the particles' bounding box, so memory grows with the
volume the particles span, not with their surface; a frame whose box would need more than
``max_nodes`` grid nodes is meshed with a coarser cube (a warning says so, and
:attr:`SurfaceMesh.cube_size` records the size used). 3D only: a 2D scene has no surface to
mesh (its free surface is a curve).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import _validate

__all__ = ["SurfaceMesh", "SurfaceReconstructor", "DEFAULT_CUBE_FRACTION", "DEFAULT_ISO",
           "DEFAULT_SMOOTHING", "DEFAULT_MAX_NODES"]

DEFAULT_CUBE_FRACTION = 0.5  #: default cube size in units of the scene's particle spacing dx
DEFAULT_ISO = 0.5  #: default iso level of the colour field (half-way between liquid and air)
DEFAULT_SMOOTHING = 1.0  #: default splat length in units of each particle's own h
DEFAULT_MAX_NODES = 2**26  #: grid nodes per frame before the cube is coarsened (64 Mi: 1 GiB)


@dataclass(frozen=True)
class SurfaceMesh:
    """One frame's liquid surface.

    Attributes:
        points: (V, 3) float32 vertex positions [m].
        faces: (F, 3) int32 vertex indices, counter-clockwise seen from outside.
        normals: (V, 3) float32 unit outward normals.
        velocities: (V, 3) float32 [m/s], interpolated from the particles.
        cube_size: the grid spacing used [m] (larger than asked where ``max_nodes`` forced it).
    """

    points: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    velocities: np.ndarray
    cube_size: float

    @classmethod
    def empty(cls, cube_size: float) -> "SurfaceMesh":
        z = np.zeros((0, 3), np.float32)
        return cls(z, np.zeros((0, 3), np.int32), z, z, float(cube_size))


class SurfaceReconstructor:
    """Builds :class:`SurfaceMesh` frames from particles (see the module docstring).

    Args:
        dx: the scene's particle spacing [m]; sets the default cube size.
        h: the scene's reference smoothing length h0 [m]; bounds the cube size (a cube wider
            than the splat radius kappa s h0 would let particles fall between grid nodes).
        cube_size: grid spacing [m]; default ``DEFAULT_CUBE_FRACTION * dx``.
        iso: the colour-field level of the surface, in (0, 1); lower fattens the liquid.
        smoothing: the splat length in units of each particle's own h, > 0; larger gives a
            smoother, blobbier surface.
        kernel: "cubic" or "wendland", the smoothing kernel of the splat.
        domain_lo, domain_hi: the scene's domain corners [m], or None; a cube larger than the
            domain's smallest side is rejected.
        max_nodes: the most grid nodes one frame may use before the cube is coarsened.
        dim: the scene's dimension; 2 is rejected (no surface to mesh in 2D).
        device: Warp device the grid lives on (default: Warp's current device).

    Raises:
        ValueError: a bad argument, named in the message (``cube_size: ...``).
    """

    def __init__(self, dx, h, *, cube_size=None, iso=DEFAULT_ISO, smoothing=DEFAULT_SMOOTHING,
                 kernel: str = "cubic", domain_lo=None, domain_hi=None, max_nodes=DEFAULT_MAX_NODES,
                 dim: int = 3, device=None):
        from .kernels.smoothing import KERNEL_NAMES, SUPPORT

        if _validate.dimension(dim) != 3:
            raise ValueError("dim: a liquid surface needs a 3D scene; this one is 2D (its free surface "
                             "is a curve: render the particles instead)")
        self.dx = _validate.positive("dx", dx)
        self.h = _validate.positive("h", h)
        self.iso = float(iso) if isinstance(iso, (int, float)) and not isinstance(iso, bool) else iso
        if not isinstance(self.iso, float) or not 0.0 < self.iso < 1.0:
            raise ValueError(f"iso: expected a colour-field level strictly between 0 and 1, got {iso!r}")
        self.smoothing = _validate.positive("smoothing", smoothing)
        self.kernel = _validate.choice("kernel", kernel, KERNEL_NAMES)
        self.support = float(SUPPORT)
        if cube_size is None:
            cube_size = DEFAULT_CUBE_FRACTION * self.dx
        self.cube_size = _validate.positive("cube_size", cube_size)
        reach = self.support * self.smoothing * self.h
        if self.cube_size > reach:
            raise ValueError(f"cube_size: {self.cube_size:g} m is wider than the splat radius kappa*smoothing*h = "
                             f"{reach:g} m, so particles would fall between grid nodes; use at most {reach:g} m "
                             f"(the default is {DEFAULT_CUBE_FRACTION:g} dx = {DEFAULT_CUBE_FRACTION * self.dx:g} m)")
        if (domain_lo is None) != (domain_hi is None):
            raise ValueError("domain_lo: give domain_lo and domain_hi together")
        if domain_lo is not None:
            side = float(np.min(np.asarray(domain_hi, np.float64) - np.asarray(domain_lo, np.float64)))
            if self.cube_size > side:
                raise ValueError(f"cube_size: {self.cube_size:g} m is larger than the domain "
                                 f"(smallest side {side:g} m); use a fraction of dx = {self.dx:g} m")
        if isinstance(max_nodes, bool) or not isinstance(max_nodes, (int, np.integer)) or max_nodes < 8:
            raise ValueError(f"max_nodes: expected an integer >= 8, got {max_nodes!r}")
        self.max_nodes = int(max_nodes)
        self.device = wp.get_device(device)
        self._warned = False

    def __repr__(self):
        return (f"SurfaceReconstructor(cube_size={self.cube_size:g}, iso={self.iso:g}, smoothing={self.smoothing:g}, "
                f"kernel={self.kernel!r}, device={str(self.device)!r})")

    def grid_for(self, positions: np.ndarray, reach: float) -> tuple[np.ndarray, float, tuple[int, int, int]]:
        """``(origin [m], cube [m], (nx, ny, nz))`` of the grid covering ``positions`` (N, 3)
        and ``reach`` [m] around them, plus two empty cubes, the origin on multiples of the cube
        (so the grid does not slide between frames)."""
        cube = self.cube_size
        lo = positions.min(axis=0).astype(np.float64) - reach
        hi = positions.max(axis=0).astype(np.float64) + reach
        while True:
            origin = (np.floor(lo / cube) - 2.0) * cube
            shape = tuple(int(k) for k in np.ceil((hi - origin) / cube) + 3)
            nodes = math.prod(shape)
            if nodes <= self.max_nodes:
                break
            cube *= max(1.01, (nodes / self.max_nodes) ** (1.0 / 3.0))
        if cube != self.cube_size and not self._warned:
            warnings.warn(f"surface: the particles span {hi - lo} m, more than max_nodes = {self.max_nodes} grid "
                          f"nodes at cube_size = {self.cube_size:g} m; meshing with cube_size = {cube:g} m "
                          "(said once per run)", RuntimeWarning, stacklevel=3)
            self._warned = True
        return origin, cube, shape

    def reconstruct(self, positions, velocities, mass, density, smoothing_length) -> SurfaceMesh:
        """The surface of one frame.

        Args:
            positions: (N, 3) [m]; velocities: (N, 3) [m/s]; mass: scalar or (N,) [kg];
            density: (N,) [kg/m^3]; smoothing_length: (N,) [m], each particle's own h.
            numpy or Warp arrays.
        """
        from .kernels.surface import splat_kernel, surface_vertex_attributes

        x = _validate.points("positions", positions, 3)
        n = len(x)
        v = _validate.points("velocities", velocities, 3)
        if len(v) != n:
            raise ValueError(f"velocities: expected {n} rows, got {len(v)}")
        rho = _validate.per_particle("density", density, n)
        h = _validate.per_particle("smoothing_length", smoothing_length, n)
        m = _validate.per_particle("mass", mass, n)
        if n == 0:
            return SurfaceMesh.empty(self.cube_size)
        reach = self.support * self.smoothing * float(h.max())
        origin, cube, shape = self.grid_for(x, reach)
        device = self.device
        field = wp.zeros(shape, dtype=float, device=device)
        momentum = wp.zeros(shape, dtype=wp.vec3, device=device)
        wp.launch(splat_kernel(self.kernel), dim=n, device=device, inputs=[
            wp.array(x, dtype=wp.vec3, device=device), wp.array(v, dtype=wp.vec3, device=device),
            wp.array(m / rho, dtype=float, device=device), wp.array(h, dtype=float, device=device),
            self.smoothing, wp.vec3(*origin), float(cube), field, momentum])
        upper = origin + (np.asarray(shape) - 1) * cube
        verts, indices = _marching_cubes(field, -self.iso, origin, upper)
        nv = verts.shape[0]
        if nv == 0 or indices.shape[0] == 0:
            return SurfaceMesh.empty(cube)
        normals = wp.empty(nv, dtype=wp.vec3, device=device)
        vel = wp.empty(nv, dtype=wp.vec3, device=device)
        wp.launch(surface_vertex_attributes, dim=nv, device=device,
                  inputs=[verts, field, momentum, wp.vec3(*origin), float(cube), normals, vel])
        return SurfaceMesh(
            points=verts.numpy().astype(np.float32, copy=False),
            faces=indices.numpy().astype(np.int32, copy=False).reshape(-1, 3),
            normals=normals.numpy(),
            velocities=vel.numpy(),
            cube_size=float(cube),
        )


def _marching_cubes(field, threshold: float, lower, upper):
    """Warp's marching cubes (pure Warp since 1.9, so CPU and CUDA): ``(verts, indices)``."""
    lower, upper = wp.vec3(*map(float, lower)), wp.vec3(*map(float, upper))
    try:  # Warp >= 1.18
        from warp.geometry import IsoSurfaceMarchingCubes
    except ImportError:  # Warp 1.12 - 1.17
        return wp.MarchingCubes.extract_surface_marching_cubes(field, threshold, lower, upper)
    return IsoSurfaceMarchingCubes.extract(field, threshold, lower=lower, upper=upper)
