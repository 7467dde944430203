# SPDX-License-Identifier: Apache-2.0
"""Streaming USD caches of a fluid run: particles and skeleton prims a DCC loads as they are.

Stage layout (``/World`` is the default prim)::

    /World                     Xform
    /World/Fluid               Points   points, velocities [units/s], widths, ids,
                                        primvars density [kg/m^d], pressure [Pa],
                                        smoothing_length [units] (float32, vertex),
                                        skeletal (int32, vertex), extent
    /World/Skeleton            Xform    purpose = guide (a control rig, not render geometry)
    /World/Skeleton/Edges      BasisCurves  type = linear, one 2-vertex curve per Reeb-graph edge
    /World/Skeleton/CriticalPoints  Points
    /World/Skeleton/GuideMesh  Mesh     subdivisionScheme = none, optional xformOp:transform
    /World/Surface             Mesh     the liquid surface, where one is written (see
                                        skelsph_warp.surface): points, faceVertexCounts,
                                        faceVertexIndices, normals (vertex), velocities
                                        [units/s], extent; subdivisionScheme = none;
                                        topology changes every frame

Inputs are SI: lengths [m] are divided by ``meters_per_unit`` on the way out, so points,
velocities, widths and smoothing lengths are in stage units; density and pressure stay SI.
``widths`` holds each particle's own diameter, the edge of its volume (m/rho)^(1/d), so a DCC
draws a continuous fluid. Only float32 / int32 primvars are written (``ids`` is int64 because
UsdGeom defines it so; it is a schema attribute, not a primvar).

Streaming design (why value clips). Time samples do not merge across sublayers: the strongest
layer holding any sample of an attribute hides every weaker one, so per-chunk sublayers would
show one chunk only. Value clips are USD's mechanism for splitting one attribute's samples
over many files, and DCCs (usdview, Houdini, Omniverse) read them natively. The cache is::

    OUT.usdc                  root: metadata, prim and attribute declarations, the clip list
    OUT.frames/manifest.usdc  the time-varying attributes the clips provide
    OUT.frames/static.usdc    static skeleton / guide mesh (sublayer of the root), if any
    OUT.frames/chunk_00000.usdc  frames_per_chunk frames each (value clips)
    OUT.frames/frame_000123.usdc a finished frame of the chunk still being filled

Every file is written to a temporary name in the same folder and moved into place with
``os.replace`` (atomic on POSIX and Windows), and the root is rewritten after each frame, so at
any instant the files on disk form a complete cache of every frame whose ``write_frame`` has
returned: a SIGKILL loses at most the frame being written, never a finished one. A frame is
written once as its own small clip; when the chunk is full it is saved once as a chunk, the
root is switched to it and the per-frame files are deleted. Each frame therefore costs two
writes of its data and one rewrite of the small root (no O(frames) re-saving), and memory is
bounded by one chunk (``frames_per_chunk`` frames, and at most ``chunk_bytes`` of payload).
``close()`` (or leaving the ``with`` block, also on KeyboardInterrupt) saves the partial chunk.
Limitations: files are not fsync'ed, so a power loss (as opposed to a killed process) may
still lose the frames in the OS write cache. A stage opened while the run goes on sees the
frames of that moment; reopen it for newer ones (a stage held open across a chunk's closing may
miss the per-frame files that closing deletes).

``pxr`` (usd-core) is imported lazily: importing skelsph_warp works without it.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import threading
from pathlib import Path

import numpy as np

from . import _validate

__all__ = [
    "UsdCacheWriter",
    "ResumeError",
    "read_frames",
    "frame_times",
    "cache_info",
    "FLUID_PATH",
    "SKELETON_PATH",
    "ROOT_SUFFIXES",
    "frames_dir",
    "SURFACE_PATH",
]

FLUID_PATH = "/World/Fluid"
SKELETON_PATH = "/World/Skeleton"
EDGES_PATH = SKELETON_PATH + "/Edges"
CRITICAL_PATH = SKELETON_PATH + "/CriticalPoints"
MESH_PATH = SKELETON_PATH + "/GuideMesh"
SURFACE_PATH = "/World/Surface"

ROOT_SUFFIXES = (".usd", ".usda", ".usdc")  # what a cache's root file may end in
_OWN_FILE = re.compile(
    r"^(chunk_\d+\.usdc|frame_\d+\.usdc|manifest\.usdc|static\.usdc|resume\.npz|\.tmp-.*\.(usdc|npz))$"
)
_FLUID_PRIMVARS = ("density", "pressure", "smoothing_length")

#: rotation (column vectors) taking data whose up axis is the key's first letter to a stage
#: whose up axis is the second: Y-up -> Z-up turns +90 degrees about x, (x, y, z) -> (x, -z, y)
_UP_ROTATIONS = {
    ("Y", "Z"): np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    ("Z", "Y"): np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}


class ResumeError(ValueError):
    """A cache that cannot be continued (missing or partial frames folder, other settings)."""


def _pxr():
    """The pxr modules, or an ImportError that says how to get them."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError as err:
        raise ImportError(
            "USD output needs usd-core (the `pxr` module): pip install usd-core"
        ) from err
    return Gf, Sdf, Usd, UsdGeom, Vt


def frames_dir(path: Path) -> Path:
    """The folder of a cache's per-frame and chunk layers, beside its root: ``shot.usdc`` ->
    ``shot.frames``."""
    return path.with_name(path.name.rsplit(".", 1)[0] + ".frames")


def _foreign_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if not _OWN_FILE.match(p.name))


def _export_atomic(layer, target: Path, tmp_dir: Path | None = None) -> None:
    """Save ``layer`` to ``target`` through a temporary file (in ``tmp_dir``, default the
    target's folder; same file system) and an atomic rename."""
    tmp = (tmp_dir or target.parent) / f".tmp-{os.getpid()}-{target.stem}{target.suffix}"
    if not layer.Export(str(tmp)):
        raise OSError(f"{target}: USD could not write {tmp}")
    os.replace(tmp, target)


def _extent(points: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """Axis-aligned bounds of spheres at ``points`` [units]; USD's empty range when no points."""
    if len(points) == 0:
        big = np.finfo(np.float32).max
        return np.array([[big, big, big], [-big, -big, -big]], dtype=np.float32)
    r = np.asarray(radius, dtype=np.float32)
    r = r[:, None] if r.ndim == 1 else r
    return np.stack([(points - r).min(axis=0), (points + r).max(axis=0)]).astype(np.float32)


class _Sample:
    """One attribute value to author: prim path, attribute name, Sdf type name, numpy value."""

    __slots__ = ("prim", "name", "type", "value", "nbytes", "_vt")

    def __init__(self, prim: str, name: str, type_name: str, value):
        self.prim, self.name, self.type, self.value = prim, name, type_name, value
        self.nbytes = int(getattr(value, "nbytes", 64))
        self._vt = None

    @property
    def vt(self):
        """The value as a Vt/Gf object, converted once (Vt arrays share their buffer, so the
        chunk and the per-frame layer hold one copy)."""
        if self._vt is None:
            self._vt = _to_vt(self.type, self.value)
        return self._vt

    @property
    def key(self) -> str:
        return f"{self.prim}.{self.name}"


def _to_vt(type_name: str, value):
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    if type_name in ("point3f[]", "vector3f[]", "normal3f[]", "float3[]"):
        return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(value, dtype=np.float32).reshape(-1, 3))
    if type_name == "float[]":
        return Vt.FloatArray.FromNumpy(np.ascontiguousarray(value, dtype=np.float32))
    if type_name == "int[]":
        return Vt.IntArray.FromNumpy(np.ascontiguousarray(value, dtype=np.int32))
    if type_name == "int64[]":
        return Vt.Int64Array.FromNumpy(np.ascontiguousarray(value, dtype=np.int64))
    if type_name == "matrix4d":
        return Gf.Matrix4d(np.asarray(value, dtype=np.float64).tolist())
    raise AssertionError(type_name)


def _attribute_spec(layer, prim_path: str, name: str, type_name: str):
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    path = Sdf.Path(prim_path).AppendProperty(name)
    spec = layer.GetAttributeAtPath(path)
    if spec is None:
        prim = layer.GetPrimAtPath(prim_path) or Sdf.CreatePrimInLayer(layer, prim_path)
        spec = Sdf.AttributeSpec(prim, name, Sdf.ValueTypeNames.Find(type_name))
    return spec


def _author(layer, samples: list[_Sample], time: float | None) -> None:
    """Write ``samples`` into ``layer`` as defaults (``time`` None) or time samples."""
    for s in samples:
        spec = _attribute_spec(layer, s.prim, s.name, s.type)
        if time is None:
            spec.default = s.vt
        else:
            layer.SetTimeSample(spec.path, float(time), s.vt)


class UsdCacheWriter:
    """Write a fluid run to a streaming USD cache, frame by frame (see the module docstring).

    Args:
        path: output root layer, ``.usdc`` (or ``.usda`` / ``.usd``); frame data goes to the
            folder ``<stem>.frames`` next to it.
        fps: frames per second; the stage's ``framesPerSecond`` = ``timeCodesPerSecond``, so
            the time code of a frame is its frame number.
        dim: 2 or 3. 2D data ((N, 2), or (N, 3) with z = 0) is written as 3D points in z = 0,
            and widths are the side of each particle's area.
        up_axis: "Y" or "Z", the stage ``upAxis``. Where it differs from ``source_up_axis`` the
            data are rotated so the shot stands upright in the stage: Y-up data on a Z-up stage
            turn +90 degrees about x, (x, y, z) -> (x, -z, y) (points, velocities, skeleton,
            guide mesh and its transform), as a Z-up DCC (Blender, 3ds Max, Unreal) expects.
        source_up_axis: "Y" or "Z", the up axis of the data passed in (the solver's is y).
        meters_per_unit: stage ``metersPerUnit``; lengths [m] are divided by it.
        overwrite: replace an existing cache at ``path``. Without it an existing file or
            frames folder is an error. The old cache is removed only when the first valid
            data arrives, so a bad argument never costs what is on disk.
        frames_per_chunk: frames per chunk file (1 = one file per frame).
        chunk_bytes: a chunk is also closed once its payload reaches this size [bytes],
            which bounds memory for large particle counts.
        resume: continue the cache at ``path`` instead of starting one: its frames stay, new
            frames must come after its last one, and the settings above must match the
            stage's (fps, dim, up axis, metersPerUnit). Nothing on disk is changed before the
            first new frame; a missing or partial frames folder is a :class:`ResumeError`.

    Raises:
        ValueError: a bad argument (named in the message).
        FileExistsError: the output exists and ``overwrite`` is False.
        ImportError: usd-core is not installed.
    """

    def __init__(
        self,
        path,
        *,
        fps: float = 24.0,
        dim: int = 3,
        up_axis: str = "Y",
        meters_per_unit: float = 1.0,
        overwrite: bool = False,
        frames_per_chunk: int = 24,
        chunk_bytes: int = 256 * 2**20,
        source_up_axis: str = "Y",
        resume: bool = False,
    ):
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        self.path = Path(os.fspath(path)).absolute()
        if self.path.suffix.lower() not in ROOT_SUFFIXES:
            raise ValueError(f"path: {self.path} must end in one of {', '.join(ROOT_SUFFIXES)}")
        if self.path.is_dir():
            raise ValueError(f"path: {self.path} is a directory")
        self.fps = _validate.positive("fps", fps)
        self.dim = _validate.dimension(dim)
        self.up_axis = _validate.choice("up_axis", up_axis, ("Y", "Z"))
        self.source_up_axis = _validate.choice("source_up_axis", source_up_axis, ("Y", "Z"))
        self._rotation = _UP_ROTATIONS.get((self.source_up_axis, self.up_axis))
        self.meters_per_unit = _validate.positive("meters_per_unit", meters_per_unit)
        if not isinstance(overwrite, bool):
            raise ValueError(f"overwrite: expected True or False, got {overwrite!r}")
        self.frames_per_chunk = self._count("frames_per_chunk", frames_per_chunk)
        self.chunk_bytes = self._count("chunk_bytes", chunk_bytes)
        self.overwrite = overwrite
        self.frames_dir = frames_dir(self.path)
        self.resume = bool(resume)
        if self.resume and overwrite:
            raise ValueError("overwrite: a resumed cache keeps its frames; give resume or overwrite, not both")
        if not self.resume:
            self._check_output()

        self._units = 1.0 / self.meters_per_unit
        self._started = False
        self._closed = False
        self._done_clips: list[tuple[str, float, float]] = []  # saved chunks: (file, first, last)
        self._chunk = Sdf.Layer.CreateAnonymous(".usdc")
        self._chunk_frames: list[tuple[float, str | None]] = []  # (time, per-frame file)
        self._chunk_payload = 0
        self._clip_seq = 0  # numbers the per-frame files
        self._first_time: float | None = None
        self._last_time: float | None = None
        self._last_frame_time: float | None = None
        self._pending_skeleton: tuple[float, list[_Sample]] | None = None
        self._animated: set[str] = set()  # "prim.attr" keys written as time samples
        self._static: set[str] = set()  # ... and as defaults
        self._static_layer = None
        self._root = self._build_root()
        self._manifest = Sdf.Layer.CreateAnonymous(".usdc")
        self._manifest_keys: set[str] = set()
        if self.resume:
            self._open_existing()

    # -- construction helpers -------------------------------------------------------------

    @staticmethod
    def _count(name: str, value) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        return int(value)

    def _check_output(self) -> None:
        existing = [p for p in (self.path, self.frames_dir) if p.exists()]
        if existing and not self.overwrite:
            raise FileExistsError(
                f"{existing[0]}: already exists; pass overwrite=True (CLI: --force) to replace it"
            )
        if self.frames_dir.exists():
            if not self.frames_dir.is_dir():
                raise ValueError(f"path: {self.frames_dir} exists and is not a cache folder")
            foreign = _foreign_files(self.frames_dir)
            if foreign:
                raise ValueError(
                    f"path: {self.frames_dir} holds files this writer did not make "
                    f"({', '.join(foreign[:3])}); refusing to overwrite it"
                )

    def _open_existing(self) -> None:
        """Resume: read the cache's root, clips, manifest and static layer back (nothing is
        written here). Every clip the root names becomes a finished clip; new frames start a
        new chunk after them."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        where = f"resume: {self.path}"
        if not self.path.is_file():
            raise ResumeError(f"{where}: no such cache")
        if not self.frames_dir.is_dir():
            raise ResumeError(f"{where}: its frames folder {self.frames_dir} is missing (a cache is the root "
                              "file and that folder together)")
        root = Sdf.Layer.OpenAsAnonymous(str(self.path))
        if root is None:
            raise ResumeError(f"{where}: not a readable USD layer")
        pseudo = root.pseudoRoot
        found = {
            "fps": float(root.framesPerSecond),
            "dim": int(root.customLayerData.get("skelsph_warp:dim", 3)),
            "up_axis": str(pseudo.GetInfo("upAxis")),
            "meters_per_unit": float(pseudo.GetInfo("metersPerUnit")),
        }
        wanted = {"fps": self.fps, "dim": self.dim, "up_axis": self.up_axis, "meters_per_unit": self.meters_per_unit}
        for key, value in wanted.items():
            if found[key] != value:
                raise ResumeError(f"{where}: the cache has {key} = {found[key]!r}; this run writes {value!r}")
        world = root.GetPrimAtPath("/World")
        clips = (world.GetInfo("clips") if world else {}) or {}
        clips = clips.get("default", {})
        assets = [a.path for a in clips.get("assetPaths", [])]
        if not assets:
            raise ResumeError(f"{where}: the cache holds no finished frame")
        prefix = self._rel("")
        done, times, seq = [], set(), -1
        for asset in assets:
            if not asset.startswith(prefix):
                raise ResumeError(f"{where}: clip {asset} is not in {self.frames_dir.name}/ (not a skelsph cache?)")
            name = asset[len(prefix):]
            file = self.frames_dir / name
            if not file.is_file():
                raise ResumeError(f"{where}: the frames folder is partial: {file} is missing")
            layer = Sdf.Layer.OpenAsAnonymous(str(file))
            samples = sorted(layer.ListAllTimeSamples()) if layer is not None else []
            if not samples:
                raise ResumeError(f"{where}: the frames folder is partial: {file} holds no frame")
            done.append((name, float(samples[0]), float(samples[-1])))
            times.update(float(t) for t in samples)
            m = re.match(r"frame_(\d+)\.usdc$", name)
            if m:
                seq = max(seq, int(m.group(1)))
        def open_part(name):  # a layer the cache's root names: missing -> the folder is partial
            file = self.frames_dir / name
            layer = Sdf.Layer.OpenAsAnonymous(str(file)) if file.is_file() else None
            if layer is None:
                raise ResumeError(f"{where}: the frames folder is partial: {file} is missing")
            keys = set()
            layer.Traverse(layer.pseudoRoot.path,
                           lambda p: keys.add(f"{p.GetPrimPath()}.{p.name}") if p.IsPropertyPath() else None)
            return layer, keys

        manifest, keys = open_part("manifest.usdc")
        if self._rel("static.usdc") in list(root.subLayerPaths):
            self._static_layer, self._static = open_part("static.usdc")
        self._root, self._manifest, self._manifest_keys = root, manifest, keys
        self._animated = set(keys)
        self._done_clips = done
        self._clip_seq = seq + 1
        ordered = sorted(times)
        self._first_time, self._last_time = ordered[0], ordered[-1]
        self._last_frame_time = ordered[-1]

    @property
    def last_time(self) -> float | None:
        """Time code of the last frame on disk (a resumed cache's last frame at first), or None."""
        return self._last_frame_time

    def _build_root(self):
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        root = Sdf.Layer.CreateAnonymous(self.path.suffix.lower())
        pseudo = root.pseudoRoot
        pseudo.SetInfo("upAxis", self.up_axis)
        pseudo.SetInfo("metersPerUnit", self.meters_per_unit)
        root.framesPerSecond = self.fps
        root.timeCodesPerSecond = self.fps
        root.defaultPrim = "World"
        root.documentation = "skelsph_warp fluid cache"
        root.customLayerData = {"skelsph_warp:dim": self.dim}
        Sdf.PrimSpec(pseudo, "World", Sdf.SpecifierDef, "Xform")
        fluid = Sdf.PrimSpec(root.GetPrimAtPath("/World"), "Fluid", Sdf.SpecifierDef, "Points")
        for name, type_name in (
            ("points", "point3f[]"),
            ("velocities", "vector3f[]"),
            ("widths", "float[]"),
            ("ids", "int64[]"),
            ("extent", "float3[]"),
        ):
            Sdf.AttributeSpec(fluid, name, Sdf.ValueTypeNames.Find(type_name))
        fluid.attributes["widths"].SetInfo("interpolation", "vertex")
        for name in _FLUID_PRIMVARS + ("skeletal",):
            type_name = "int[]" if name == "skeletal" else "float[]"
            spec = Sdf.AttributeSpec(fluid, "primvars:" + name, Sdf.ValueTypeNames.Find(type_name))
            spec.SetInfo("interpolation", "vertex")
        return root

    def _declare_skeleton(self, samples: list[_Sample]) -> None:
        """Declare in the root the skeleton prims and attributes ``samples`` touch."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        root = self._root
        if not root.GetPrimAtPath(SKELETON_PATH):
            skel = Sdf.PrimSpec(root.GetPrimAtPath("/World"), "Skeleton", Sdf.SpecifierDef, "Xform")
            purpose = Sdf.AttributeSpec(
                skel, "purpose", Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform
            )
            purpose.default = "guide"
        for s in samples:
            prim = root.GetPrimAtPath(s.prim)
            if not prim:
                type_name = {EDGES_PATH: "BasisCurves", CRITICAL_PATH: "Points", MESH_PATH: "Mesh"}
                prim = Sdf.PrimSpec(
                    root.GetPrimAtPath(SKELETON_PATH),
                    s.prim.rsplit("/", 1)[1],
                    Sdf.SpecifierDef,
                    type_name[s.prim],
                )
                uniform = {
                    EDGES_PATH: {"type": "linear", "wrap": "nonperiodic"},
                    MESH_PATH: {"subdivisionScheme": "none"},
                }.get(s.prim, {})
                for name, value in uniform.items():
                    spec = Sdf.AttributeSpec(
                        prim, name, Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform
                    )
                    spec.default = value
            if s.name not in prim.attributes:
                spec = Sdf.AttributeSpec(prim, s.name, Sdf.ValueTypeNames.Find(s.type))
                if s.name == "widths":
                    spec.SetInfo("interpolation", "constant")
            if s.name == "xformOp:transform" and "xformOpOrder" not in prim.attributes:
                order = Sdf.AttributeSpec(
                    prim, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform
                )
                order.default = Vt.TokenArray(["xformOp:transform"])

    def _declare_surface(self) -> None:
        """Declare the liquid-surface Mesh prim and its attributes in the root (once)."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        if self._root.GetPrimAtPath(SURFACE_PATH):
            return
        mesh = Sdf.PrimSpec(self._root.GetPrimAtPath("/World"), "Surface", Sdf.SpecifierDef, "Mesh")
        scheme = Sdf.AttributeSpec(mesh, "subdivisionScheme", Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform)
        scheme.default = "none"
        for name, type_name in (
            ("points", "point3f[]"),
            ("faceVertexCounts", "int[]"),
            ("faceVertexIndices", "int[]"),
            ("normals", "normal3f[]"),
            ("velocities", "vector3f[]"),
            ("extent", "float3[]"),
        ):
            Sdf.AttributeSpec(mesh, name, Sdf.ValueTypeNames.Find(type_name))
        mesh.attributes["normals"].SetInfo("interpolation", "vertex")

    # -- public API -----------------------------------------------------------------------

    def __enter__(self) -> "UsdCacheWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and not self._started:
            self._closed = True  # nothing written: leave whatever is on disk untouched
            return
        self.close()

    def write_frame(
        self,
        frame,
        positions,
        velocities,
        ids,
        density,
        pressure,
        smoothing_length,
        mass,
        skeletal=None,
        surface=None,
    ) -> None:
        """Append the fluid state at time code ``frame`` (strictly increasing).

        Args:
            frame: time code (= frame number, as timeCodesPerSecond = fps).
            positions: (N, dim) or (N, 3) [m], finite. N may change between frames.
            velocities: same shape [m/s].
            ids: (N,) integers, the particles' stable identities (uniqueness is the caller's).
            density: (N,) [kg/m^d], > 0.
            pressure: (N,) [Pa], finite.
            smoothing_length: (N,) [m], > 0 (the adapted h).
            mass: scalar or (N,) [kg], > 0; sets widths = (mass/density)^(1/dim).
            skeletal: (N,) 0/1 flags (bool or int), or None for all 0.
            surface: the liquid surface of this frame, or None: an object with ``points``
                (V, 3) [m], ``faces`` (F, 3) vertex indices, ``normals`` (V, 3) and
                ``velocities`` (V, 3) [m/s] (a :class:`skelsph_warp.surface.SurfaceMesh`),
                written to ``/World/Surface`` in the same commit as the particles. 3D only.
                Give one with every frame once started (a frame without one shows the
                nearest frame's mesh).

        numpy or Warp arrays; Warp arrays are copied to the host here.
        Returns when the frame is on disk (a kill after this keeps it).
        """
        self._check_open()
        time = self._time("frame", frame)
        if self._last_time is not None and time <= self._last_time:
            raise ValueError(
                f"frame: time codes must increase; got {time!r} after {self._last_time!r}"
            )
        pending = self._pending_skeleton
        if pending is not None and pending[0] != time:
            raise ValueError(
                f"frame: a skeleton was written for time code {pending[0]!r}; the next "
                f"write_frame must use that time code, got {time!r}"
            )
        samples = self._fluid_samples(
            positions, velocities, ids, density, pressure, smoothing_length, mass, skeletal
        )
        if surface is not None:
            samples += self._surface_samples(surface)
        if pending is not None:
            samples += pending[1]
        self._start()
        if surface is not None:
            self._declare_surface()
        self._commit(time, samples, is_frame=True)

    def write_skeleton(
        self,
        nodes=None,
        edges=None,
        *,
        critical_points=None,
        mesh_vertices=None,
        mesh_faces=None,
        mesh_transform=None,
        width=None,
        time=None,
    ) -> None:
        """Write the skeleton: Reeb-graph edges, critical points and the guide mesh.

        Each attribute is either static (``time`` None, written once, may be rewritten) or
        animated (a sample per ``time``); mixing the two for one attribute is an error.
        An animated sample is written before the frame it belongs to: ``time`` must be later
        than the last frame, and the next ``write_frame`` must use the same time code (or the
        sample is saved on ``close()``).

        Args:
            nodes: (K, dim) or (K, 3) skeleton node positions [m].
            edges: (E, 2) node indices; each becomes one linear curve.
            critical_points: (C, dim) [m]; by default the nodes whose degree is not 2 (the
                Reeb graph's extrema and saddles).
            mesh_vertices: (V, dim) or (V, 3) guide-mesh vertices [m] (per frame when animated).
            mesh_faces: (F, k) vertex indices, k >= 3 (triangles from trimesh are (F, 3)).
            mesh_transform: (4, 4) affine matrix acting on column vectors (x' = M @ x, the
                numpy / trimesh convention, translation in M[:3, 3] [m]); written as the guide
                mesh's xformOp:transform (transposed to USD's row-vector convention).
            width: display width [m] for edges and critical points (constant), or None.
            time: time code, or None for static.
        """
        self._check_open()
        t = None if time is None else self._time("time", time)
        samples = self._skeleton_samples(
            nodes, edges, critical_points, mesh_vertices, mesh_faces, mesh_transform, width
        )
        if not samples:
            raise ValueError(
                "nodes: nothing to write; give nodes and edges, mesh_vertices or mesh_transform"
            )
        for s in samples:
            written_other_way = self._static if t is not None else self._animated
            if s.key in written_other_way:
                mode = "static" if t is not None else "animated"
                raise ValueError(
                    f"time: {s.key} was written {mode}; write each attribute either static "
                    "(time=None) or animated (a time code on every call)"
                )
        if t is not None:
            if self._last_frame_time is not None and t <= self._last_frame_time:
                raise ValueError(
                    f"time: an animated skeleton is written before its frame; got {t!r}, "
                    f"not after the last frame {self._last_frame_time!r}"
                )
            if self._pending_skeleton is not None and self._pending_skeleton[0] != t:
                raise ValueError(
                    f"time: a skeleton for time code {self._pending_skeleton[0]!r} still "
                    f"waits for its write_frame; got {t!r}"
                )
        self._start()
        self._declare_skeleton(samples)
        if t is None:
            self._write_static(samples)
        else:
            merged = {s.key: s for s in (self._pending_skeleton or (t, []))[1]}
            merged.update({s.key: s for s in samples})
            self._pending_skeleton = (t, list(merged.values()))
            self._animated.update(merged)

    def close(self) -> None:
        """Save the partial chunk (and any skeleton sample still waiting) and finish."""
        if self._closed:
            return
        self._start()
        if self._pending_skeleton is not None:
            t, samples = self._pending_skeleton
            self._commit(t, samples, is_frame=False)
        with _sigint_deferred():
            if self._chunk_frames:
                done = self._done_clips + [self._save_chunk(self._chunk_frames)]
                self._write_root(done, [])
                self._finish_chunk(done)
            else:
                self._write_root(self._done_clips, [])
            self._sweep()
            self._closed = True

    # -- validation -----------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: this UsdCacheWriter is closed")

    @staticmethod
    def _time(name: str, value) -> float:
        try:
            t = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a time code (number), got {value!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"{name}: must be finite, got {value!r}")
        return t

    def _lengths(self, name: str, value, rows: int | None = None) -> np.ndarray:
        a = _validate.points(name, value, self.dim)
        if rows is not None and len(a) != rows:
            raise ValueError(f"{name}: expected {rows} rows, got {len(a)}")
        if self._rotation is not None:
            a = (a.astype(np.float64) @ self._rotation.T).astype(np.float32)
        return a if self._units == 1.0 else (a * self._units).astype(np.float32)

    @staticmethod
    def _indices(name: str, value, columns: int | None, upper: int, min_columns: int = 1):
        a = np.asarray(value.numpy() if hasattr(value, "numpy") else value)
        if a.ndim == 1 and a.size == 0:
            a = a.reshape(0, columns or min_columns)
        if a.dtype.kind not in "iu":
            raise ValueError(f"{name}: expected integer indices, got dtype {a.dtype}")
        if a.ndim != 2 or (columns and a.shape[1] != columns) or a.shape[1] < min_columns:
            want = f"(M, {columns})" if columns else f"(M, k >= {min_columns})"
            raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
        if a.size and (a.min() < 0 or a.max() >= upper):
            raise ValueError(
                f"{name}: indices must lie in [0, {upper}), got [{a.min()}, {a.max()}]"
            )
        return a.astype(np.int32)

    def _fluid_samples(
        self, positions, velocities, ids, density, pressure, smoothing_length, mass, skeletal
    ) -> list[_Sample]:
        x = self._lengths("positions", positions)
        n = len(x)
        v = self._lengths("velocities", velocities, rows=n)
        ids_a = np.asarray(ids.numpy() if hasattr(ids, "numpy") else ids)
        if n == 0 and ids_a.size == 0:
            ids_a = ids_a.reshape(0).astype(np.int64)
        if ids_a.dtype.kind not in "iu" or ids_a.shape != (n,):
            raise ValueError(
                f"ids: expected ({n},) integers, got shape {ids_a.shape} {ids_a.dtype}"
            )
        rho = _validate.per_particle("density", density, n)
        p = _validate.per_particle("pressure", pressure, n, positive_only=False)
        h = _validate.per_particle("smoothing_length", smoothing_length, n)
        m = _validate.per_particle("mass", mass, n)
        if skeletal is None:
            flags = np.zeros(n, dtype=np.int32)
        else:
            flags = np.asarray(skeletal.numpy() if hasattr(skeletal, "numpy") else skeletal)
            if flags.dtype.kind not in "biu" or flags.shape != (n,):
                raise ValueError(
                    f"skeletal: expected ({n},) 0/1 flags, got shape {flags.shape} {flags.dtype}"
                )
            if flags.size and (flags.min() < 0 or flags.max() > 1):
                raise ValueError("skeletal: flags must be 0 or 1")
            flags = flags.astype(np.int32)
        widths = ((m.astype(np.float64) / rho) ** (1.0 / self.dim) * self._units).astype(np.float32)
        if self._units != 1.0:
            h = (h * self._units).astype(np.float32)
        f = FLUID_PATH
        return [
            _Sample(f, "points", "point3f[]", x),
            _Sample(f, "velocities", "vector3f[]", v),
            _Sample(f, "widths", "float[]", widths),
            _Sample(f, "ids", "int64[]", ids_a.astype(np.int64)),
            _Sample(f, "extent", "float3[]", _extent(x, 0.5 * widths)),
            _Sample(f, "primvars:density", "float[]", rho),
            _Sample(f, "primvars:pressure", "float[]", p),
            _Sample(f, "primvars:smoothing_length", "float[]", h),
            _Sample(f, "primvars:skeletal", "int[]", flags),
        ]

    def _surface_samples(self, surface) -> list[_Sample]:
        if self.dim != 3:
            raise ValueError("surface: a liquid surface mesh needs a 3D cache; this one is 2D")
        missing = [a for a in ("points", "faces", "normals", "velocities") if not hasattr(surface, a)]
        if missing:
            raise ValueError(f"surface: expected a SurfaceMesh (points, faces, normals, velocities); "
                             f"{type(surface).__name__} lacks {', '.join(missing)}")
        pts = self._lengths("surface.points", surface.points)
        nv = len(pts)
        vel = self._lengths("surface.velocities", surface.velocities, rows=nv)
        nrm = _validate.points("surface.normals", surface.normals, 3)
        if len(nrm) != nv:
            raise ValueError(f"surface.normals: expected {nv} rows, got {len(nrm)}")
        if self._rotation is not None:  # a Z-up stage: normals turn with the points
            nrm = (nrm.astype(np.float64) @ self._rotation.T).astype(np.float32)
        faces = self._indices("surface.faces", surface.faces, 3, nv)
        s = SURFACE_PATH
        return [
            _Sample(s, "points", "point3f[]", pts),
            _Sample(s, "faceVertexCounts", "int[]", np.full(len(faces), 3, np.int32)),
            _Sample(s, "faceVertexIndices", "int[]", faces.ravel()),
            _Sample(s, "normals", "normal3f[]", nrm),
            _Sample(s, "velocities", "vector3f[]", vel),
            _Sample(s, "extent", "float3[]", _extent(pts, 0.0)),
        ]

    def _skeleton_samples(
        self, nodes, edges, critical_points, mesh_vertices, mesh_faces, mesh_transform, width
    ) -> list[_Sample]:
        samples: list[_Sample] = []
        half = 0.0
        if width is not None:
            half = 0.5 * _validate.positive("width", width) * self._units
        if (nodes is None) != (edges is None):
            raise ValueError("nodes: nodes and edges go together; give both or neither")
        if nodes is not None:
            k = self._lengths("nodes", nodes)
            e = self._indices("edges", edges, 2, len(k))
            if np.any(e[:, 0] == e[:, 1]):
                raise ValueError(
                    f"edges: edge {int(np.argmax(e[:, 0] == e[:, 1]))} joins a node to itself"
                )
            if critical_points is None:
                degree = np.bincount(e.ravel(), minlength=len(k))
                crit = k[degree != 2]
            else:
                crit = self._lengths("critical_points", critical_points)
            segments = k[e].reshape(-1, 3)
            samples += [
                _Sample(EDGES_PATH, "points", "point3f[]", segments),
                _Sample(EDGES_PATH, "curveVertexCounts", "int[]", np.full(len(e), 2, np.int32)),
                _Sample(EDGES_PATH, "extent", "float3[]", _extent(segments, half)),
                _Sample(CRITICAL_PATH, "points", "point3f[]", crit),
                _Sample(CRITICAL_PATH, "extent", "float3[]", _extent(crit, 2.0 * half)),
            ]
            if width is not None:
                w = np.array([2.0 * half], np.float32)
                samples += [
                    _Sample(EDGES_PATH, "widths", "float[]", w),
                    _Sample(CRITICAL_PATH, "widths", "float[]", 2.0 * w),
                ]
        elif critical_points is not None:
            raise ValueError("critical_points: give them with nodes and edges")
        if mesh_vertices is not None:
            mv = self._lengths("mesh_vertices", mesh_vertices)
            samples += [
                _Sample(MESH_PATH, "points", "point3f[]", mv),
                _Sample(MESH_PATH, "extent", "float3[]", _extent(mv, 0.0)),
            ]
            if mesh_faces is not None:
                faces = self._indices("mesh_faces", mesh_faces, None, len(mv), min_columns=3)
                samples += [
                    _Sample(
                        MESH_PATH,
                        "faceVertexCounts",
                        "int[]",
                        np.full(len(faces), faces.shape[1], np.int32),
                    ),
                    _Sample(MESH_PATH, "faceVertexIndices", "int[]", faces.ravel()),
                ]
        elif mesh_faces is not None:
            raise ValueError("mesh_faces: give them with mesh_vertices")
        if mesh_transform is not None:
            mt = np.asarray(
                mesh_transform.numpy() if hasattr(mesh_transform, "numpy") else mesh_transform
            )
            if mt.dtype.kind not in "fiu" or mt.shape != (4, 4) or not np.all(np.isfinite(mt)):
                raise ValueError(f"mesh_transform: expected a finite (4, 4) matrix, got {mt.shape}")
            if not np.allclose(mt[3], (0.0, 0.0, 0.0, 1.0)):
                raise ValueError(
                    "mesh_transform: last row must be (0, 0, 0, 1) (column-vector convention, "
                    "translation in M[:3, 3])"
                )
            mt = mt.astype(np.float64)
            if self._rotation is not None:  # the rotated mesh vertices need the conjugate pose
                rot = np.eye(4)
                rot[:3, :3] = self._rotation
                mt = rot @ mt @ rot.T
            usd = mt.T.copy()
            usd[3, :3] *= self._units
            samples.append(_Sample(MESH_PATH, "xformOp:transform", "matrix4d", usd))
        return samples

    # -- disk -----------------------------------------------------------------------------

    def _start(self) -> None:
        """First valid data: clear an old cache (``overwrite``) and create the folders."""
        if self._started:
            return
        if self.resume:
            self._started = True
            return
        if self.overwrite:
            self._check_output()  # it may have changed since construction
            if self.path.exists():
                self.path.unlink()
            if self.frames_dir.exists():
                for f in self.frames_dir.iterdir():
                    f.unlink()
                self.frames_dir.rmdir()
        elif self.path.exists() or self.frames_dir.exists():
            self._check_output()  # someone else wrote it meanwhile: refuse
        self.frames_dir.mkdir(parents=True)
        self._started = True

    def _rel(self, name: str) -> str:
        return f"./{self.frames_dir.name}/{name}"

    def _commit(self, time: float, samples: list[_Sample], is_frame: bool) -> None:
        """Add one time's samples to the chunk and make them durable.

        The root rewrite is the commit point: before it, any exception (also a
        KeyboardInterrupt) removes the samples from the chunk again, so memory never holds a
        frame the disk does not; SIGINT is deferred until the bookkeeping after it is done.
        """
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        with _sigint_deferred():
            payload = sum(s.nbytes for s in samples)
            try:
                self._extend_manifest(samples)
                _author(self._chunk, samples, time)
                frames = self._chunk_frames + [(time, None)]
                full = len(frames) >= self.frames_per_chunk
                if full or self._chunk_payload + payload >= self.chunk_bytes:
                    done = self._done_clips + [self._save_chunk(frames)]
                    pending = []
                else:
                    frame_layer = Sdf.Layer.CreateAnonymous(".usdc")
                    _author(frame_layer, samples, time)
                    name = f"frame_{self._clip_seq:06d}.usdc"
                    _export_atomic(frame_layer, self.frames_dir / name)
                    done, pending = self._done_clips, self._chunk_frames + [(time, name)]
                self._write_root(done, pending)
            except BaseException:
                for s in samples:
                    path = Sdf.Path(s.prim).AppendProperty(s.name)
                    if self._chunk.GetAttributeAtPath(path) is not None:
                        self._chunk.EraseTimeSample(path, time)
                raise
            # committed: bookkeeping only from here on
            self._clip_seq += 1
            self._animated.update(s.key for s in samples)
            self._pending_skeleton = None
            if self._first_time is None:
                self._first_time = time
            self._last_time = time
            if is_frame:
                self._last_frame_time = time
            if pending:
                self._chunk_frames = pending
                self._chunk_payload += payload
            else:
                self._finish_chunk(done)

    def _extend_manifest(self, samples: list[_Sample]) -> None:
        new = [s for s in samples if s.key not in self._manifest_keys]
        if new:  # a manifest naming more attributes than the clips hold is harmless
            for s in new:
                _attribute_spec(self._manifest, s.prim, s.name, s.type)
            _export_atomic(self._manifest, self.frames_dir / "manifest.usdc")
            self._manifest_keys.update(s.key for s in new)

    def _save_chunk(self, frames: list[tuple[float, str | None]]) -> tuple[str, float, float]:
        name = f"chunk_{len(self._done_clips):05d}.usdc"
        _export_atomic(self._chunk, self.frames_dir / name)
        return name, frames[0][0], frames[-1][0]

    def _finish_chunk(self, done: list[tuple[str, float, float]]) -> None:
        """After the root names the new chunk: start an empty one, drop per-frame files."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        stale = [f for _, f in self._chunk_frames if f is not None]
        self._done_clips = done
        self._chunk = Sdf.Layer.CreateAnonymous(".usdc")
        self._chunk_frames = []
        self._chunk_payload = 0
        for f in stale:  # the root no longer names them
            (self.frames_dir / f).unlink(missing_ok=True)

    def _write_static(self, samples: list[_Sample]) -> None:
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        if self._static_layer is None:
            self._static_layer = Sdf.Layer.CreateAnonymous(".usdc")
        _author(self._static_layer, samples, None)
        _export_atomic(self._static_layer, self.frames_dir / "static.usdc")
        self._static.update(s.key for s in samples)
        rel = self._rel("static.usdc")
        if rel not in list(self._root.subLayerPaths):
            self._root.subLayerPaths.append(rel)
        self._write_root(self._done_clips, self._chunk_frames)

    def _write_root(self, done, pending) -> None:
        """Name the saved chunks and per-frame files as clips, set the time range, and
        replace the root atomically."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        clips = [(f, t0) for f, t0, _ in done] + list((f, t) for t, f in pending)
        world = self._root.GetPrimAtPath("/World")
        if clips:
            last = pending[-1][0] if pending else done[-1][2]
            starts = [t for _, t in clips]
            times = sorted(set(starts) | {last})
            world.SetInfo(
                "clips",
                {
                    "default": {
                        "assetPaths": Sdf.AssetPathArray([self._rel(f) for f, _ in clips]),
                        "primPath": "/World",
                        "active": Vt.Vec2dArray([(t, i) for i, t in enumerate(starts)]),
                        "times": Vt.Vec2dArray([(t, t) for t in times]),
                        "manifestAssetPath": Sdf.AssetPath(self._rel("manifest.usdc")),
                        "interpolateMissingClipValues": True,
                    }
                },
            )
            self._root.startTimeCode = starts[0]
            self._root.endTimeCode = last
        # the temporary root sits in the frames folder, where a kill leaves no litter
        # next to the user's file (relative asset paths are stored as written)
        _export_atomic(self._root, self.path, tmp_dir=self.frames_dir)

    def _sweep(self) -> None:
        """Delete files of this writer that the root does not name (left by an error)."""
        named = {f for f, _, _ in self._done_clips} | {"manifest.usdc", "static.usdc", "resume.npz"}
        for f in self.frames_dir.iterdir():
            if _OWN_FILE.match(f.name) and f.name not in named:
                f.unlink(missing_ok=True)


@contextlib.contextmanager
def _sigint_deferred():
    """Hold Ctrl-C (Python's default SIGINT handler only, main thread only) until the block
    ends, so a commit is never cut between its steps; a custom handler is left alone."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if received:
            raise KeyboardInterrupt


# -- reading ------------------------------------------------------------------------------


def _open(path):
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    p = Path(os.fspath(path))
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such USD cache")
    stage = Usd.Stage.Open(str(p))
    if stage is None:
        raise ValueError(f"path: {p} is not a readable USD stage")
    return stage


def cache_info(path) -> dict:
    """Stage metadata of a cache: up_axis, meters_per_unit, fps, time_codes_per_second,
    start, end (time codes), default_prim and dim."""
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    stage = _open(path)
    root = stage.GetRootLayer()
    return {
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "fps": float(stage.GetFramesPerSecond()),
        "time_codes_per_second": float(stage.GetTimeCodesPerSecond()),
        "start": float(stage.GetStartTimeCode()),
        "end": float(stage.GetEndTimeCode()),
        "default_prim": str(stage.GetDefaultPrim().GetPath()) if stage.GetDefaultPrim() else None,
        "dim": int(root.customLayerData.get("skelsph_warp:dim", 3)),
    }


def _get(prim, name, time, dtype):
    attr = prim.GetAttribute(name) if prim else None
    value = attr.Get(time) if attr else None
    return None if value is None else np.array(value, dtype=dtype)


def frame_times(path) -> list[float]:
    """The time codes at which the cache's fluid has samples, ascending."""
    stage = _open(path)  # keep the stage alive while its prims are used
    fluid = stage.GetPrimAtPath(FLUID_PATH)
    if not fluid:
        raise ValueError(f"path: {path} has no {FLUID_PATH} prim")
    return [float(t) for t in fluid.GetAttribute("points").GetTimeSamples()]


def read_frames(path, times=None) -> dict[float, dict[str, np.ndarray]]:
    """Read a cache back as numpy arrays, one dict per time code of the fluid.

    Args:
        path: the cache's root layer.
        times: time codes to read (default: every time the fluid has a sample).

    Returns:
        ``{time: frame}``, each ``frame`` holding (in stage units, as stored) ``points``
        (N, 3) float32, ``velocities`` (N, 3), ``widths`` (N,), ``ids`` (N,) int64,
        ``extent`` (2, 3), ``density``, ``pressure``, ``smoothing_length`` (N,) float32 and
        ``skeletal`` (N,) int32; where a skeleton exists also ``skeleton_segments`` (E, 2, 3),
        ``critical_points`` (C, 3), ``mesh_points`` (V, 3), ``mesh_face_vertex_counts``,
        ``mesh_face_vertex_indices`` and ``mesh_transform`` (4, 4, column-vector convention);
        where a liquid surface exists ``surface_points`` (V, 3), ``surface_faces`` (F, 3) int32,
        ``surface_normals`` (V, 3) and ``surface_velocities`` (V, 3).
    """
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    stage = _open(path)
    fluid = stage.GetPrimAtPath(FLUID_PATH)
    if not fluid:
        raise ValueError(f"path: {path} has no {FLUID_PATH} prim")
    if times is None:
        times = fluid.GetAttribute("points").GetTimeSamples()
    edges, crit, mesh = (stage.GetPrimAtPath(p) for p in (EDGES_PATH, CRITICAL_PATH, MESH_PATH))
    surface = stage.GetPrimAtPath(SURFACE_PATH)
    out: dict[float, dict[str, np.ndarray]] = {}
    for t in times:
        tc = Usd.TimeCode(float(t))
        frame = {
            "points": _get(fluid, "points", tc, np.float32).reshape(-1, 3),
            "velocities": _get(fluid, "velocities", tc, np.float32).reshape(-1, 3),
            "widths": _get(fluid, "widths", tc, np.float32),
            "ids": _get(fluid, "ids", tc, np.int64),
            "extent": _get(fluid, "extent", tc, np.float32),
        }
        for name in _FLUID_PRIMVARS:
            frame[name] = _get(fluid, "primvars:" + name, tc, np.float32)
        frame["skeletal"] = _get(fluid, "primvars:skeletal", tc, np.int32)
        segments = _get(edges, "points", tc, np.float32)
        if segments is not None:
            frame["skeleton_segments"] = segments.reshape(-1, 2, 3)
        critical = _get(crit, "points", tc, np.float32)
        if critical is not None:
            frame["critical_points"] = critical.reshape(-1, 3)
        if mesh:
            for key, name, dtype in (
                ("mesh_points", "points", np.float32),
                ("mesh_face_vertex_counts", "faceVertexCounts", np.int32),
                ("mesh_face_vertex_indices", "faceVertexIndices", np.int32),
            ):
                value = _get(mesh, name, tc, dtype)
                if value is not None:
                    frame[key] = value.reshape(-1, 3) if key == "mesh_points" else value
            matrix = _get(mesh, "xformOp:transform", tc, np.float64)
            if matrix is not None:
                frame["mesh_transform"] = matrix.T
        if surface:
            points = _get(surface, "points", tc, np.float32)
            if points is not None:
                frame["surface_points"] = points.reshape(-1, 3)
                frame["surface_faces"] = _get(surface, "faceVertexIndices", tc, np.int32).reshape(-1, 3)
                for key in ("normals", "velocities"):
                    value = _get(surface, key, tc, np.float32)
                    frame["surface_" + key] = value.reshape(-1, 3) if value is not None else None
        out[float(t)] = frame
    return out
