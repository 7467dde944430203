# SPDX-License-Identifier: Apache-2.0
"""The Python API: build a run from a scene, step it on a device, take frames, write USD.

    import skelsph_warp

    run = skelsph_warp.build("dam_break_2d", device="cpu", output={"frames": 3})
    for frame in run.frames(3, fps=24):      # numpy dicts, one host copy per array
        print(frame["frame"], frame["time"], frame["positions"].shape)
    run.write_usd("out/dam.usdc", 24)        # 24 more frames, written as they finish

A scene is a :class:`~skelsph_warp.config.SceneConfig`: a built-in name (``skelsph scenes``),
a TOML/JSON file, or a dict of the same tables. :func:`build` assembles it
(:func:`skelsph_warp.assembly.assemble_scene`: the builder's description, the ``[fluid]`` and
``[control]`` tables merged over the builder's own choices, the control force and the adaptive
kernel-length update) and returns a :class:`Run`, which keeps the frame loop and the USD export
of that shot. The simulation's Warp arrays stay on the device; a frame copies each live array
to the host once (:meth:`Run.snapshot`).

Frames are numbered from 0: frame k is the state at t = k / fps [s] and is written at time code
``output.start_frame`` + k (default 0; the stage's timeCodesPerSecond is fps). Frame 0 is the initial state (after the optional
``run.settle``).
"""

from __future__ import annotations

import functools
import os
import time as _time
from operator import attrgetter
from pathlib import Path

import numpy as np

from . import _validate
from ._warp_output import compile_count, quiet_warp
from .assembly import DEFAULT_FPS, DEFAULT_FRAMES, frames_for_end_time, resolve_device  # noqa: F401 (public here too)
from .config import SceneConfig, load_scene
from .fields import DEFAULT_FIELDS, FIELDS

__all__ = ["build", "resume", "Run", "resolve_device", "frames_for_end_time", "FRAME_KEYS", "CompressibilityWarning", "EmissionWarning",
           "MACH_LIMIT"]

#: weakly-compressible SPH holds while |v| <= MACH_LIMIT * c0 (density errors ~ (|v|/c0)^2, 11% here)
MACH_LIMIT = 1.0 / 3.0


class CompressibilityWarning(UserWarning):
    """The flow got faster than c0/3: density errors of weakly-compressible SPH are no longer small."""


class EmissionWarning(UserWarning):
    """An emitter could not place what was due: beyond a wall, in a collider or on fluid already there."""


#: keys of every frame dict (plus ``skeleton_nodes`` where the skeleton moves, and the
#: ``output.fields`` a scene asks for): skelsph_warp.fields lists them
FRAME_KEYS = ("frame", "time") + DEFAULT_FIELDS
#: the fields UsdCacheWriter.write_frame takes by position (every other written field by keyword)
_WRITE_FRAME_ARGS = ("positions", "velocities", "ids", "density", "pressure", "smoothing_length", "mass", "skeletal")


def build(config="default", device=None, preview: int | None = None, **tables) -> "Run":
    """Build a :class:`Run` from a scene.

    Args:
        config: a built-in scene name, a ``.toml`` / ``.json`` file, a dict of scene tables or a
            :class:`~skelsph_warp.config.SceneConfig`.
        device: Warp device (``"cpu"``, ``"cuda:0"``, ``"auto"``); default the scene's
            ``run.device`` (``auto``).
        preview: a coarsening factor (2, 3 or 4): a quick preview of the same shot at
            ``preview`` times the particle spacing, each particle standing for ``preview^d``
            (thesis section 6.2, :mod:`skelsph_warp.preview`); None: the final run.
        **tables: keys to set in the scene's tables before building, e.g.
            ``fluid={"viscosity": "laminar"}``, ``scene={"dx": 0.02}``, ``output={"fps": 30}``.

    Raises:
        FileNotFoundError: no such scene file or built-in.
        SceneFileError: the scene does not validate, or its builder rejects an argument (the
            message names the file and the key).
        ValueError: an unavailable device.
    """
    config = load_scene(config)
    if tables:
        config = config.replace(**tables)
    return Run(config, device=device, preview=preview)


def resume(path, config=None, device=None, frames: int | None = None, **tables) -> "Run":
    """A :class:`Run` that continues the stopped run whose cache is ``path``.

    The run is built again from the scene stored beside the cache (or from ``config``, which
    must be that scene: only ``output.frames`` / ``output.end_time`` / ``output.path`` and
    ``run.device`` may differ) and its state is put back at the last frame whose state was
    saved (:mod:`skelsph_warp.resume_state`). ``run.write_usd()`` then appends the remaining frames
    up to the shot's total: ``frames`` (frames 0..frames-1), else ``output={"end_time": s}``,
    else the stopped run's. Nothing on disk changes until the first new frame is written::

        run = skelsph_warp.resume("out/shot.usdc", frames=1000)
        run.write_usd()

    Raises:
        ResumeError: no cache, a missing or partial frames folder, no or a damaged state file,
            another skelsph_warp version, another scene or dimension (the message names it).
    """
    from . import resume_state as rs
    from .config import scene_from_dict
    from .usd import ResumeError, UsdCacheWriter

    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1):
        raise ValueError(f"frames: expected the shot's frame count, an integer >= 1, got {frames!r}")
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path: expected the cache's file path (str or os.PathLike), got {type(path).__name__}")
    path = Path(os.fspath(path)).absolute()
    where = f"resume: {path}"
    if not path.is_file():
        raise ResumeError(f"{where}: no such cache")
    header, arrays = rs.load_state(path)
    rs.check_inputs(header, where)  # before the run is built from them
    stored = scene_from_dict(header["scene"], where=f"{where} (its stored scene)")
    if config is None:
        config = stored
    else:
        config = load_scene(config)
        differs = rs.scene_difference(header["scene"], config)
        if differs:
            raise ResumeError(f"{where}: the cache was made by another scene ({header['name']!r}); {differs}")
    if frames is not None:
        tables.setdefault("output", {}).update(frames=frames, end_time=None)
    if tables:
        config = config.replace(**tables)
        differs = rs.scene_difference(header["scene"], config)
        if differs:
            raise ResumeError(f"{where}: only {rs.FREE_KEYS_TEXT} may change; {differs}")
    if config.get("output", "frames") is None and config.get("output", "end_time") is None:
        config = config.replace(output={"frames": int(header["frames_total"])})
    run = Run(config, device=device, settle=False, preview=header.get("preview"))
    if run.sim.dim != header["dim"]:
        raise ResumeError(f"{where}: the cache is {header['dim']}D; scene {run.name!r} is {run.sim.dim}D")
    # the cache itself: every clip there, same stage settings (raises before anything is written)
    UsdCacheWriter(path, fps=header["fps"], dim=run.sim.dim, up_axis=config.get("output", "up_axis"),
                   meters_per_unit=config.get("output", "meters_per_unit"), source_up_axis=run.source_up_axis,
                   resume=True)
    with quiet_warp():
        rs.restore(run, header, arrays, rs.state_path(path))
    run.frame = int(header["frame"])
    run._frame_taken = True
    run._fps_locked = float(header["fps"])
    run.total_substeps = int(header["total_substeps"])
    run._resumed_from = path
    return run


class Run:
    """One simulation of a scene on one device, and its frames.

    Build it with :func:`build` (``Run(config, device, settle=False)`` skips the scene's
    ``run.settle`` phase, e.g. to check a scene quickly). The shot is assembled by
    :func:`skelsph_warp.assembly.assemble_scene`; a Run adds the frame loop, snapshots and the
    USD export. Attributes:
        config: the validated :class:`~skelsph_warp.config.SceneConfig`.
        name: the scene's label.
        shot: the :class:`~skelsph_warp.assembly.AssembledShot` (simulation, plug-ins, emitters);
            the attributes up to ``frames_default`` are its, read-only.
        device: the Warp device name it runs on.
        sim: the :class:`~skelsph_warp.solver.Simulation` (its ``state`` arrays live on the device).
        scene: the initial :class:`~skelsph_warp.scene.Scene`.
        params: the :class:`~skelsph_warp.solver.FluidParams` in use.
        skeleton: the control skeleton (static or key-framed), or None.
        control: the :class:`~skelsph_warp.control.SkeletalControl` force term, or None.
        smoothing: the :class:`~skelsph_warp.adaptive.AdaptiveSmoothing` update, or None.
        plugins: name -> every plug-in of the shot (``control``, ``adaptive`` and the scene's
            registered plug-ins, :mod:`skelsph_warp.plugins`).
        surface: the :class:`~skelsph_warp.surface.SurfaceReconstructor` of ``[output] surface``,
            or None.
        emitters: emitters fed before each frame's sub-steps.
        guide_mesh: the mesh shown with the skeleton (a trimesh), or None.
        preview: the coarsening factor of a preview run, or None.
        builder_result: what the scene's builder returned (the coarse scene's for a preview).
        fps, frames_default: the scene's frame rate and frame count (frames 0..frames_default-1).
        frame: index of the frame the state is at (0 after building).
        last_substeps: sub-steps taken by the latest frame; last_frame_seconds its wall time.
        max_speed: the largest |v| any sub-step has ended with so far [m/s].
        warnings: one line per problem seen while running (each also issued once as a Python
            warning), e.g. :class:`CompressibilityWarning` when max_speed passes c0/3.
    """

    # the assembled shot's, read-only (described above)
    device = property(attrgetter("shot.device"))
    sim = property(attrgetter("shot.sim"))
    scene = property(attrgetter("shot.scene"))
    params = property(attrgetter("shot.params"))
    skeleton = property(attrgetter("shot.skeleton"))
    control = property(attrgetter("shot.control"))
    smoothing = property(attrgetter("shot.smoothing"))
    plugins = property(attrgetter("shot.plugins"))
    surface = property(attrgetter("shot.surface"))
    emitters = property(attrgetter("shot.emitters"))
    sinks = property(attrgetter("shot.sinks"))
    guide_mesh = property(attrgetter("shot.guide_mesh"))
    preview = property(attrgetter("shot.preview"))
    builder_result = property(attrgetter("shot.built"))
    fps = property(attrgetter("shot.fps"))
    frames_default = property(attrgetter("shot.frames"))

    def __init__(self, config: SceneConfig, device=None, *, settle: bool = True, preview: int | None = None):
        from .assembly import assemble_scene

        with quiet_warp():
            self.shot = assemble_scene(config, device, settle=settle, preview=preview)
        self.config = config
        self.name = config.name
        self.frame = 0
        self._frame_taken = False
        self._fps_locked = None
        self.last_substeps = 0
        self.last_frame_seconds = 0.0
        self.last_frame_compiled = False
        self.total_substeps = 0
        self.max_speed = 0.0
        self.warnings: list[str] = []
        self._emission_warned: set[int] = set()  # emitters already warned about (EmissionWarning)
        self._resumed_from = None  # the cache this run continues (see resume())
        self.output_fields = tuple(config.get("output", "fields"))  # the optional fields asked for
        self.start_frame = int(config.get("output", "start_frame"))
        self._birth = np.zeros(0, np.float64)  # by particle id: when it joined [s] (NaN: not seen yet)
        self._joined_since = float(self.sim.time)  # start of the latest frame interval [s]
        control = self.shot.control
        if control is not None and control.gains_bounded(self.sim):  # said once, with the gains applied
            k_a, k_v = control.effective_gains(self.sim)
            self.warnings.append(
                f"control.stiffness {control.stiffness:.3g} /s^2 (damping {control.damping:.3g} /s) pulls faster than "
                f"the fluid passes a push on (c0 / (kappa h0) = {control.gain_limit(self.sim):.3g} /s): applied k_a = "
                f"{k_a:.3g} /s^2, k_v = {k_v:.3g} /s; raise fluid.sound_speed for a stiffer control")

    def surface_mesh(self, frame: dict):
        """The liquid surface (:class:`~skelsph_warp.surface.SurfaceMesh`) of a frame dict, with
        the ``[output]`` surface settings; None where ``output.surface`` is off."""
        if self.surface is None:
            return None
        with quiet_warp():  # its kernels load here, and Warp prints module loads on stdout
            return self.surface.reconstruct(frame["positions"], frame["velocities"], frame["mass"], frame["density"],
                                            frame["smoothing_length"])

    # -- stepping and frames ----------------------------------------------------------------
    def _use_fps(self, fps) -> float:
        fps = self.fps if fps is None else _validate.positive("fps", fps)
        if self._fps_locked is not None and fps != self._fps_locked:
            raise ValueError(f"fps: this run's frames are at {self._fps_locked:g} fps; got {fps:g} "
                             "(build a new run for another rate)")
        return fps

    def advance_frame(self, fps: float | None = None) -> int:
        """Step the simulation by one frame interval 1/fps [s] (emitters first); returns the
        number of sub-steps. ``last_frame_compiled`` says whether Warp compiled a kernel during
        it (then ``last_frame_seconds`` is no measure of the step's cost)."""
        with quiet_warp():
            return self._advance_frame(fps)

    def _advance_frame(self, fps):
        fps = self._use_fps(fps)
        compiled_before = compile_count()

        start = _time.perf_counter()
        self._fps_locked = fps
        self._joined_since = float(self.sim.time)  # emitters feed the frame's particles now
        steps = self.shot.advance_frame(1.0 / fps)  # emitters, sub-steps, key-framed contours
        self.frame += 1
        self._frame_taken = False
        self.last_substeps = steps
        self.total_substeps += steps
        self._check_regime()
        self._check_emission()
        self.last_frame_seconds = _time.perf_counter() - start
        self.last_frame_compiled = compile_count() > compiled_before
        return steps

    def _check_emission(self) -> None:
        """Warn once per emitter (:class:`EmissionWarning`, also kept in :attr:`warnings`) when it
        first drops particles it could not place (``particles_blocked``)."""
        import warnings

        warned = self._emission_warned
        for i, e in enumerate(self.emitters):
            blocked = int(getattr(e, "particles_blocked", 0))
            if blocked == 0 or i in warned:
                continue
            warned.add(i)
            text = (f"emitter {i} dropped {blocked} particle(s) by t = {self.sim.time:.3g} s (frame {self.frame}): "
                    "they were due beyond a wall, in a collider or on fluid already there, so the emitter chokes "
                    "(run.stats()['emitter_blocked'] counts them); give it room: move it off the wall, lower its "
                    "speed or rate")
            self.warnings.append(text)
            warnings.warn(text, EmissionWarning, stacklevel=3)

    def _check_regime(self) -> None:
        """Warn once (:class:`CompressibilityWarning`, also kept in :attr:`warnings`) when the
        fastest particle passes c0/3: the weakly-compressible model assumes |v| << c0."""
        import warnings

        self.max_speed = max(self.max_speed, self.sim.stats()["max_speed"])
        c0 = float(self.sim.c0)
        if self.max_speed <= MACH_LIMIT * c0 or any("c0/3" in w for w in self.warnings):
            return
        fixes = [f"raise fluid.sound_speed (now {c0:.3g} m/s; about 10x the top speed, {10.0 * self.max_speed:.3g} "
                 "m/s) or the scene's speed scale"]
        if self.control is not None:
            fixes.append(f"lower control.stiffness (now {self.control.stiffness:.3g} /s^2) or set "
                         "control.max_acceleration")
        text = (f"max |v| = {self.max_speed:.3g} m/s passed c0/3 = {MACH_LIMIT * c0:.3g} m/s by t = "
                f"{self.sim.time:.3g} s (frame {self.frame}): the flow left the weakly-compressible regime "
                f"(density errors grow as (|v|/c0)^2); {'; or '.join(fixes)}")
        self.warnings.append(text)
        warnings.warn(text, CompressibilityWarning, stacklevel=3)

    def snapshot(self) -> dict:
        """The current state as a frame dict of numpy arrays (one device-to-host copy each).

        Keys: ``frame`` (index), ``time`` [s], ``positions`` (N, dim) [m], ``velocities``
        (N, dim) [m/s], ``ids`` (N,) int32, ``density`` [kg/m^d], ``pressure`` [Pa],
        ``smoothing_length`` [m], ``mass`` [kg] (N,) float32, ``skeletal`` (N,) int32 flags;
        ``skeleton_nodes`` (K, 3) [m] where the skeleton is key-framed; and the optional fields
        the scene's ``output.fields`` names (``accelerations`` (N, dim) [m/s^2], ``age`` [s],
        ``vorticity`` [1/s], ``diffuse`` int32 codes). The keys follow
        :data:`skelsph_warp.fields.FIELDS`.
        ``skeleton_nodes`` (K, 3) [m] where the skeleton is key-framed; ``sunk`` (int, the
        particles the sinks removed at the end of the frame) where the shot has sinks.
        """
        sim, s, n = self.sim, self.sim.state, self.sim.n
        on_cpu = sim.device.is_cpu

        def host(arr, width=None):
            if n == 0:
                return np.zeros((0, width) if width else 0, dtype=np.float32 if arr.dtype != np.int32 else np.int32)
            a = arr[:n].numpy()
            return a.copy() if on_cpu else a  # the CPU array is a view of live memory

        frame = {"frame": self.frame, "time": float(sim.time)}
        for field in FIELDS:
            if not (field.default_on or field.name in self.output_fields) or field.state_array is None:
                continue
            values = host(getattr(s, field.state_array), field.width if field.width > 1 else None)
            if field.kind == "point" and np.any(sim.origin):  # the solver's frame -> world
                values = sim.to_world(values).astype(np.float32)
            frame[field.name] = values[:, : sim.dim] if field.width == 3 else values
        if self.output_fields:
            from .diagnostics import computed_fields

            with quiet_warp():
                frame.update(computed_fields(self, frame))
        if self.skeleton is not None and not getattr(self.skeleton, "is_static", True):
            frame["skeleton_nodes"] = self.skeleton.positions(sim.time)
        if self.sinks:
            frame["sunk"] = int(sum(k.removed_last for k in self.sinks))
        if self.scene.colliders:
            frame["colliders"] = self.collider_state(sim.time)
        return frame

    def particle_ages(self, ids, time: float) -> np.ndarray:
        """(N,) float32 age [s] of the particles ``ids`` at ``time``: the time since each joined
        the fluid. The initial fluid joined at the first snapshot's time; an emitted particle at
        the start of the frame interval whose emitters released it (emitters run once per frame,
        so a particle is up to one layer interval older than this says)."""
        ids = np.asarray(ids, dtype=np.int64)
        if ids.size and ids.max() >= len(self._birth):
            grown = np.full(max(int(ids.max()) + 1, 2 * len(self._birth)), np.nan)
            grown[: len(self._birth)] = self._birth
            self._birth = grown
        born = self._birth[ids]
        new = np.isnan(born)
        if new.any():
            self._birth[ids[new]] = self._joined_since
            born = self._birth[ids]
        return (float(time) - born).astype(np.float32)

    def collider_state(self, t: float | None = None) -> dict:
        """Each collider's pose and load: ``{name: {"transform": (4, 4) mesh frame -> world at
        ``t`` [s] (default now; column vectors, [m]), "force": (3,) [N], "torque": (3,) [N m]}}``,
        the loads the fluid exerted in the latest sub-step (:meth:`Simulation.collider_loads`;
        torque about the collider's pose origin)."""
        t = float(self.sim.time) if t is None else float(t)
        with quiet_warp():  # the loads kernel may load its module here
            loads = self.sim.collider_loads() if self.scene.colliders else {}
        out = {}
        for c in self.scene.colliders:
            r, T = c.pose(t)
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = r, T
            force, torque = loads.get(c.name, (np.zeros(3), np.zeros(3)))
            out[c.name] = {"transform": pose @ c.placement_matrix(), "force": np.asarray(force, dtype=np.float64),
                           "torque": np.asarray(torque, dtype=np.float64)}
        return out

    def frames(self, n: int | None = None, fps: float | None = None, progress=None):
        """Yield ``n`` frames (default the scene's ``output.frames``) at ``fps`` (default the
        scene's): the current state first if no frame has been taken from it, then one frame
        interval later each. A later call continues the same run (same fps).

        ``progress(info)``, if given, is called after each frame with a dict: ``frame``,
        ``index`` (0-based, this call), ``total``, ``time`` [s], ``particles``, ``substeps``
        (of this frame), ``substeps_per_second``, ``elapsed`` [s], ``frame_seconds`` (wall time
        of this frame's step) and ``timed`` (it took sub-steps and Warp compiled nothing during
        it, so its time measures the step: what an ETA should use).
        """
        n = self.frames_default if n is None else n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n: expected a frame count >= 0, got {n!r}")
        return self._frames(int(n), self._use_fps(fps), progress)

    def _frames(self, n: int, fps: float, progress):
        start = _time.perf_counter()
        for index in range(n):
            if self._frame_taken:
                self.advance_frame(fps)
            else:
                self.last_substeps, self.last_frame_seconds, self.last_frame_compiled = 0, 0.0, False
            frame = self.snapshot()
            self._frame_taken = True
            self._fps_locked = fps
            if progress is not None:
                progress(self._progress_info(index, n, start))
            yield frame

    def _progress_info(self, index: int, total: int, start: float) -> dict:
        sec = self.last_frame_seconds
        return {
            "frame": self.frame,
            "index": index,
            "total": total,
            "time": float(self.sim.time),
            "particles": int(self.sim.n),
            "substeps": int(self.last_substeps),
            "substeps_per_second": self.last_substeps / sec if sec > 0 else 0.0,
            "elapsed": _time.perf_counter() - start,
            "frame_seconds": sec,
            "timed": self.last_substeps > 0 and not self.last_frame_compiled,
        }

    def stats(self) -> dict:
        """The solver's time-step statistics (see :meth:`Simulation.stats`), with
        ``emitted`` / ``emitter_blocked`` (particles placed / not placed: beyond a wall or on
        fluid already there) where the shot has emitters and ``sunk_last`` / ``sunk_total``
        (particles the sinks removed in the latest frame / so far) where it has sinks."""
        d = self.sim.stats()
        if self.emitters:
            d["emitted"] = int(sum(e.particles_emitted for e in self.emitters))
            d["emitter_blocked"] = int(sum(getattr(e, "particles_blocked", 0) for e in self.emitters))
        if self.sinks:
            d["sunk_last"] = int(sum(k.removed_last for k in self.sinks))
            d["sunk_total"] = int(sum(k.removed_total for k in self.sinks))
        return d

    # -- USD ---------------------------------------------------------------------------------
    def default_output(self) -> Path:
        """The scene's ``output.path``, or ``out/<name>.usdc``."""
        return Path(self.config.get("output", "path") or os.path.join("out", f"{self.name}.usdc"))

    @functools.cached_property
    def input_fingerprints(self) -> dict:
        """{path: sha256} of the run's input files (scene file, meshes, stage), hashed once per run:
        what a resume compares before it continues a cache."""
        from .resume_state import fingerprint, input_files

        return {str(p): fingerprint(p) for p in input_files(self.config)}

    def write_usd(self, path=None, frames=None, fps: float | None = None, *, overwrite: bool = False,
                  progress=None, up_axis: str | None = None, meters_per_unit: float | None = None,
                  frames_per_chunk: int | None = None, keep_state: bool | None = None) -> dict:
        """Write frames to a streaming USD cache (:class:`~skelsph_warp.usd.UsdCacheWriter`).

        Args:
            path: the cache's root ``.usdc`` (default :meth:`default_output`).
            frames: a frame count to run now (default the scene's ``output.frames``), or an
                iterable of frame dicts already taken (e.g. ``list(run.frames(5))``).
            fps: frames per second (default the scene's); the stage's time code of a frame
                is ``output.start_frame`` + its ``frame`` index.
            overwrite: replace an existing cache (else it is an error, before any stepping).
            progress: called after each frame is on disk (see :meth:`frames`).
            up_axis, meters_per_unit, frames_per_chunk: default the scene's ``[output]``.
                ``up_axis = "Z"`` rotates the (y-up) data so the shot stands upright on a
                Z-up stage (see :class:`~skelsph_warp.usd.UsdCacheWriter`).
            keep_state: save the state after each frame beside the cache
                (``OUT.frames/resume.npz``, :mod:`skelsph_warp.resume_state`) so a stopped run can
                continue (:func:`resume`); default the scene's ``output.resume``. Only when this
                run steps its own frames.

        A run made by :func:`resume` continues its cache: ``path`` must be that cache (or
        None), ``frames`` is the shot's total frame count (default the stopped run's), and
        the frames after the restored one are appended.

        With ``[output] surface = true`` each frame also gets its liquid surface mesh
        (``/World/Surface``, :meth:`surface_mesh`), written in the same commit as the particles.

        The skeleton is written where the scene has one: its edges, its nodes as the critical
        points (every node carries a skeletal particle, the thesis' critical points) and the
        guide mesh;
        a key-framed skeleton is animated, and so is the guide mesh's transform (see
        :meth:`guide_mesh_transform`). Stopping (Ctrl-C, an exception) keeps every finished frame on disk.

        A 3D scene's tank walls are written as the mesh ``/World/Tank`` and each collider as
        ``/World/Colliders/<name>`` (its mesh once; a moving collider's ``xformOp:transform``
        per frame, the pose at the frame time) with the fluid's force and torque on it per frame
        (``skelsph:force`` [N], ``skelsph:torque`` [N m], float3).

        Returns:
            ``{"path", "frames", "first", "last", "particles", "seconds", "max_speed",
            "sound_speed", "warnings"}``: ``max_speed`` is the largest |v| of the run so far
            [m/s], ``sound_speed`` c0 [m/s], ``warnings`` what :attr:`warnings` holds (e.g.
            the flow passing c0/3, see :class:`CompressibilityWarning`); with colliders also
            ``"colliders"``: per name the frames' ``time``, ``force``, ``torque`` and their
            ``peak_force`` / ``peak_torque``, and ``removed_inside`` (see :meth:`_collider_report`).
        """
        from .usd import UsdCacheWriter

        cfg = self.config
        # this method's own parameters are checked (and named) here, before anything is stepped
        if isinstance(frames, bool) or isinstance(frames, (float, np.floating)) or (
                isinstance(frames, (int, np.integer)) and frames < 0):
            raise ValueError(f"frames: expected a frame count >= 0 or an iterable of frame dicts, got {frames!r}")
        if frames is not None and not isinstance(frames, (int, np.integer)) and not hasattr(frames, "__iter__"):
            raise ValueError(f"frames: expected a frame count >= 0 or an iterable of frame dicts, got "
                             f"{type(frames).__name__}")
        if path is not None and not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"path: expected a file path (str or os.PathLike), got {type(path).__name__}")
        if meters_per_unit is not None:
            meters_per_unit = _validate.positive("meters_per_unit", meters_per_unit)
        if frames_per_chunk is not None:
            frames_per_chunk = _validate.integer("frames_per_chunk", frames_per_chunk, 1)
        if keep_state is not None:
            keep_state = _validate.boolean("keep_state", keep_state)
        own = frames is None or isinstance(frames, (int, np.integer))
        resuming = self._resumed_from is not None
        shot_total = None
        if resuming:
            if not own:
                raise ValueError("frames: a resumed run steps its own frames; give a frame count (the shot's total)")
            if path is not None and Path(os.fspath(path)).absolute() != self._resumed_from:
                raise ValueError(f"path: this run continues {self._resumed_from}; got {path}")
            path = self._resumed_from
            shot_total = self.frames_default if frames is None else frames
            if isinstance(shot_total, bool) or shot_total < 1:
                raise ValueError(f"frames: expected the shot's frame count >= 1, got {shot_total!r}")
            frames = max(0, int(shot_total) - 1 - self.frame)
        if own:
            total = self.frames_default if frames is None else frames
            fps = self._use_fps(fps)
            source = self.frames(total, fps)  # checks n before anything is written
            if shot_total is None:
                shot_total = self.frame + int(total) + (1 if self._frame_taken else 0) if isinstance(
                    total, (int, np.integer)) and not isinstance(total, bool) else None
        else:
            total = len(frames) if hasattr(frames, "__len__") else None
            fps = _validate.positive("fps", fps) if fps is not None else (self._fps_locked or self.fps)
            source = iter(frames)
        path = Path(os.fspath(path)) if path is not None else self.default_output()
        keep_state = cfg.get("output", "resume") if keep_state is None else bool(keep_state)
        stage_up, stage_unit = self._stage_axes()
        if cfg.get("output", "layer"):
            self._check_layer_axes(up_axis, meters_per_unit)  # before anything is written
        writer = UsdCacheWriter(
            path, fps=fps, dim=self.sim.dim, overwrite=overwrite,
            up_axis=up_axis or cfg.output.get("up_axis") or stage_up or cfg.get("output", "up_axis"),
            meters_per_unit=(meters_per_unit if meters_per_unit is not None
                             else cfg.output.get("meters_per_unit") or stage_unit
                             or cfg.get("output", "meters_per_unit")),
            frames_per_chunk=(frames_per_chunk if frames_per_chunk is not None
                              else cfg.get("output", "frames_per_chunk")),
            source_up_axis=self.source_up_axis, resume=resuming,
        )
        start = _time.perf_counter()
        written, first, last, particles = 0, None, None, 0
        on_disk = writer.last_time if resuming else None  # a kill between a frame and its state
        if cfg.get("output", "layer"):
            self._write_layer(writer.path, fps, shot_total or (self.frame + (total or 0) + 1))
        loads = {c.name: {"time": [], "force": [], "torque": []} for c in self.scene.colliders}
        with writer:
            if not resuming:
                self._write_static_skeleton(writer)
                self._write_static_boundaries(writer)
            for index, frame in enumerate(source):
                missing = [k for k in FRAME_KEYS if k not in frame]
                if missing:
                    raise ValueError(f"frames: frame {index} lacks {', '.join(missing)}")
                code = self.start_frame + frame["frame"]
                if on_disk is not None and code <= on_disk:
                    continue  # already in the cache (its state file was one frame behind)
                self._write_moving_skeleton(writer, frame, code)
                self._write_collider_frame(writer, frame, code, loads)
                missing = [k for k in self.output_fields if k not in frame]
                if missing:
                    raise ValueError(f"frames: frame {index} lacks the output.fields {', '.join(missing)}")
                by_keyword = {f.name: frame[f.name] for f in FIELDS if f.attribute and f.name not in _WRITE_FRAME_ARGS
                              and (f.default_on or f.name in self.output_fields)}
                writer.write_frame(code, *(frame[k] for k in _WRITE_FRAME_ARGS), surface=self.surface_mesh(frame),
                                   **by_keyword)
                if own and keep_state:
                    from .resume_state import save_state

                    save_state(self, writer.path, max(shot_total or 0, frame["frame"] + 1))
                written += 1
                first = frame["frame"] if first is None else first
                last, particles = frame["frame"], len(frame["ids"])
                if progress is not None:
                    info = self._progress_info(index, total if total is not None else index + 1, start)
                    info.update(frame=frame["frame"], time=float(frame["time"]), particles=particles)
                    progress(info)
        result = {"path": str(path), "frames": written, "first": first, "last": last, "particles": particles,
                  "seconds": _time.perf_counter() - start, "max_speed": self.max_speed,
                  "sound_speed": float(self.sim.c0), "warnings": list(self.warnings)}
        if self.scene.colliders:
            result["colliders"] = self._collider_report(loads)
        return result

    def _collider_report(self, loads: dict) -> dict:
        """Per collider: its load series of the frames written (``time`` [s], ``force`` [N],
        ``torque`` [N m], one row per frame) and their peaks (largest |force| [N], |torque|
        [N m]); ``removed_inside`` is the fluid the solver removed at the start because it began
        inside a collider (all colliders together)."""
        out = {}
        for name, series in loads.items():
            f = np.asarray(series["force"], dtype=np.float64).reshape(-1, 3)
            q = np.asarray(series["torque"], dtype=np.float64).reshape(-1, 3)
            out[name] = {"time": list(series["time"]), "force": f.tolist(), "torque": q.tolist(),
                         "peak_force": float(np.linalg.norm(f, axis=1).max()) if len(f) else 0.0,
                         "peak_torque": float(np.linalg.norm(q, axis=1).max()) if len(q) else 0.0}
        out["removed_inside"] = int(getattr(self.sim, "removed_inside_colliders", 0) or 0)
        return out

    def _write_static_boundaries(self, writer) -> None:
        """The tank's walls (``/World/Tank``) and each collider's mesh in its own frame
        (``/World/Colliders/<name>``; a static collider's transform too). 3D scenes only."""
        from .usd import box_walls_mesh

        scene = self.scene
        if scene.dim != 3:
            return
        if scene.walls != "none":
            writer.write_tank(*box_walls_mesh(scene.domain_lo, scene.domain_hi, scene.walls))
        for c in scene.colliders:
            writer.write_collider(c.name, vertices=c.vertices, faces=c.faces)
            if not c.moving:
                writer.write_collider(c.name, transform=c.placement_matrix())

    def _write_collider_frame(self, writer, frame: dict, code, loads: dict) -> None:
        """A frame's collider samples (3D caches): a moving collider's pose at the frame time, every
        collider's force and torque; the loads also go into the run's report (2D too)."""
        state = frame.get("colliders")
        if not state:
            return
        moving = {c.name for c in self.scene.colliders if c.moving}
        for name, s in state.items():
            if self.scene.dim == 3:  # a 2D cache has no collider prims; the report keeps the loads
                kw = {"transform": s["transform"]} if name in moving else {}
                writer.write_collider(name, force=s["force"], torque=s["torque"], time=code, **kw)
            if name in loads:
                loads[name]["time"].append(float(frame["time"]))
                loads[name]["force"].append(np.asarray(s["force"], dtype=np.float64).tolist())
                loads[name]["torque"].append(np.asarray(s["torque"], dtype=np.float64).tolist())

    @property
    def source_up_axis(self) -> str:
        """The up axis of the solver's data: "Z" where gravity points along -z more than along
        -y, else "Y" (every built-in scene)."""
        g = tuple(self.params.gravity) + (0.0,) * 3
        return "Z" if abs(g[2]) > abs(g[1]) else "Y"

    def _display_width(self) -> float:
        return float(self.scene.dx)

    def _stage_axes(self):
        """(upAxis, metersPerUnit) of the scene's layout stage, or (None, None) without one:
        the cache is written in them (unless ``[output]`` gives its own), so it lines up when
        sublayered into the stage."""
        if self.config.stage is None:
            return None, None
        from .stage import ShotStage

        st = ShotStage(self.config.stage)
        return st.up_axis, st.meters_per_unit

    def _check_layer_axes(self, up_axis=None, meters_per_unit=None) -> None:
        """``output.layer``: the cache must be written in the stage's up axis and units."""
        up, unit = self._stage_axes()
        given = {k: self.config.output[k] for k in ("up_axis", "meters_per_unit") if k in self.config.output}
        given.update({k: v for k, v in (("up_axis", up_axis), ("meters_per_unit", meters_per_unit)) if v})
        for key, value in given.items():
            want = {"up_axis": up, "meters_per_unit": unit}[key]
            if value != want:
                raise ValueError(f"{self.config._where()}: output.{key}: {value!r} differs from the stage's ({want!r}); "
                                 "a cache sublayered into the stage (output.layer) is written in the stage's units "
                                 "and up axis (leave it out)")

    def _write_layer(self, cache, fps: float, frames: int) -> None:
        """``output.layer``: ``OUT.layer.usda``, the layout with this cache sublayered over it
        (:func:`skelsph_warp.stage.write_shot_layer`)."""
        from .stage import write_shot_layer
        from .usd import COLLIDERS_PATH, FLUID_PATH, SKELETON_PATH, SURFACE_PATH, TANK_PATH

        boundaries = self.scene.dim == 3  # the tank and colliders (_write_static_boundaries)
        prims = [FLUID_PATH] + ([SKELETON_PATH] if self.skeleton is not None else []) + \
            ([SURFACE_PATH] if self.surface is not None else []) + \
            ([TANK_PATH] if boundaries and self.scene.walls != "none" else []) + \
            ([COLLIDERS_PATH] if boundaries and self.scene.colliders else [])
        write_shot_layer(cache, self.config.stage, fps, frames, prims=prims)

    def _write_static_skeleton(self, writer) -> None:
        skel = self.skeleton
        mesh = self.guide_mesh
        if skel is None and mesh is None:
            return
        moving = skel is not None and not getattr(skel, "is_static", True)
        kwargs = {}
        if mesh is not None:
            kwargs.update(mesh_vertices=np.asarray(mesh.vertices), mesh_faces=np.asarray(mesh.faces))
        if skel is not None and not moving:
            kwargs.update(nodes=skel.nodes, edges=skel.edges, critical_points=skel.nodes, width=self._display_width())
        if kwargs:
            writer.write_skeleton(**kwargs)

    def _write_moving_skeleton(self, writer, frame: dict, code) -> None:
        skel = self.skeleton
        if skel is None or getattr(skel, "is_static", True):
            return
        nodes = frame.get("skeleton_nodes")
        if nodes is None:
            nodes = skel.positions(frame["time"])
        kwargs = {"nodes": nodes, "edges": skel.edges, "critical_points": nodes, "width": self._display_width()}
        if self.guide_mesh is not None:
            kwargs["mesh_transform"] = self.guide_mesh_transform(frame["time"], nodes)
        writer.write_skeleton(**kwargs, time=code)

    def guide_mesh_transform(self, t: float, nodes=None) -> np.ndarray:
        """4x4 pose (column vectors, [m]) of the guide mesh at time ``t`` [s] for a key-framed
        skeleton: the key-frame poses interpolated where the scene gives the object at each
        key (``targets``), else the rigid motion that best fits the skeleton's nodes
        (:meth:`skelsph_warp.assembly.AssembledShot.guide_mesh_transform`)."""
        return self.shot.guide_mesh_transform(t, nodes)

    def __repr__(self):
        return (f"Run({self.name!r}, builder={self.config.builder!r}, device={self.device!r}, dim={self.sim.dim}, "
                f"particles={self.sim.n}, frame={self.frame})")
