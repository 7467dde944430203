# SPDX-License-Identifier: Apache-2.0
"""One assembly path: from a scene to a runnable simulation (an *assembled shot*).

Two steps, each in one place:

1. **Describe.** A scene builder (``skelsph_warp.builders``) returns data: a
   :class:`~skelsph_warp.scene.Scene` (plain fluid) or a :class:`ShotDescription` (the scene,
   fluid parameters, skeleton, control settings, emitters, timing, guide mesh; the example
   scenes' :class:`~skelsph_warp.examples.ControlledExample` is one). :meth:`ShotDescription.of`
   reads either as a description.
2. **Assemble.** :func:`assemble` turns a description into an :class:`AssembledShot` on a
   device: the :class:`~skelsph_warp.solver.Simulation`, its emitters primed, the
   :class:`~skelsph_warp.control.SkeletalControl` force term and the
   :class:`~skelsph_warp.adaptive.AdaptiveSmoothing` update, in that order.

:func:`assemble_scene` runs both from a scene file (a :class:`~skelsph_warp.config.SceneConfig`):
it reads the file's tables once, calls the builder (coarsened for a preview), merges
``[fluid]`` and ``[control]`` over the builder's choices, applies ``[adaptive]``, builds the
``[output]`` surface reconstructor and runs ``run.settle``; every error is a
:class:`~skelsph_warp.config.SceneFileError` that names the file and the key.

:class:`skelsph_warp.api.Run` (and through it the CLI, sweeps and resume) assembles with
:func:`assemble_scene` and keeps only the frame loop and the USD export; the examples'
``ex.build(device)`` is :func:`assemble` of the same description. A frame is
:func:`advance_frame` either way: emitters release their layers, the simulation advances one
frame interval, key-framed contours follow their nodes.

The solver, the plug-ins and trimesh are imported when a shot is assembled, not with this module
(``skelsph_warp.api`` imports it at the top).
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import dataclass, field
from operator import attrgetter
from typing import TYPE_CHECKING

import numpy as np

from . import _validate, motion
from ._warp_output import quiet_warp
from .config import SceneConfig, SceneFileError

if TYPE_CHECKING:  # annotations only: these load when a shot is assembled
    import trimesh

    from .adaptive import AdaptiveSmoothing
    from .control import SkeletalControl
    from .scene import Scene
    from .solver import FluidParams, Simulation
    from .surface import SurfaceReconstructor

__all__ = ["ShotDescription", "AssembledShot", "assemble", "assemble_scene", "advance_frame", "fluid_params",
           "resolve_device", "frames_for_end_time", "DEFAULT_FPS", "DEFAULT_FRAMES"]

#: frame rate and frame count of a scene whose builder gives no timing (a bare Scene)
DEFAULT_FPS = 24.0
DEFAULT_FRAMES = 48


def frames_for_end_time(end_time: float, fps: float) -> int:
    """Frames 0..k, k the first frame at or after ``end_time`` [s] (k = ceil(end_time * fps)):
    the frame count of a shot that lasts ``end_time`` seconds at ``fps``."""
    end_time = _validate.positive("end_time", end_time, allow_zero=True)
    return int(math.ceil(end_time * _validate.positive("fps", fps) - 1e-9)) + 1


def resolve_device(device=None) -> str:
    """A Warp device name from ``device``: ``None``/``"auto"`` -> ``cuda:0`` when a GPU is
    present, else ``cpu``; ``"cuda"`` -> ``cuda:0``; an unavailable device is a ValueError."""
    with quiet_warp():
        import warp as wp

        if device is None or device == "auto":
            return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
        if not isinstance(device, str):
            device = str(wp.get_device(device))
        if device == "cuda":
            device = "cuda:0"
        available = [d.alias for d in wp.get_devices()]
        if device not in available:
            raise ValueError(f"device: {device!r} is not available here (available: {', '.join(available)})")
        return device


# -- 1. describe -----------------------------------------------------------------------------


@dataclass
class ShotDescription:
    """What a scene builder describes: everything needed to assemble a shot, as data.

    Attributes:
        name: label for caches.
        scene: initial particles and walls (:class:`~skelsph_warp.scene.Scene`).
        params: the builder's :class:`~skelsph_warp.solver.FluidParams`, or None (the
            defaults; a scene file's ``[fluid]`` table is merged over either).
        skeleton: the :class:`~skelsph_warp.skeleton.Skeleton` /
            :class:`~skelsph_warp.skeleton.KeyframedSkeleton` the control follows, or None.
        control: keyword arguments of :class:`~skelsph_warp.control.SkeletalControl` (the
            builder's tuned choice; a scene file's ``[control]`` table is merged over it).
        emitters: :class:`~skelsph_warp.sampling.Emitter` s fed between frames.
        duration: suggested run length [s], or None (:data:`DEFAULT_FRAMES` frames).
        frame_dt: output frame interval [s], or None (1 / :data:`DEFAULT_FPS`).
        capacity: particle capacity to allocate (room for the emitters' output), or None.
        guide_mesh: the mesh to show with the skeleton (the path's tube, or the object at
            rest; a trimesh), or None.
        targets: key-framed objects: ``[(time, mesh)]``, the object at each key (for
            :func:`skelsph_warp.metrics.fraction_inside` and the guide mesh's pose).
        path: path guiding: the (n, 3) path-line (its tube radius is the skeleton's ``radius``;
            for :func:`skelsph_warp.metrics.fraction_near_path`), or None.
        sinks: :class:`~skelsph_warp.emitters.Sink` s applied at the end of each frame.

    The emitters carry state (layers released); :func:`assemble` resets them, so one
    description assembles any number of fresh shots.
    """

    name: str
    scene: Scene
    params: FluidParams | None
    skeleton: object
    control: dict
    emitters: list = field(default_factory=list)
    duration: float | None = None
    frame_dt: float | None = None
    capacity: int | None = None
    guide_mesh: trimesh.Trimesh | None = None
    targets: list = field(default_factory=list)
    path: np.ndarray | None = None
    sinks: list = field(default_factory=list)

    def __post_init__(self):
        from .scene import Scene
        from .solver import FluidParams

        if not isinstance(self.scene, Scene):
            raise ValueError(f"scene: expected a skelsph_warp.scene.Scene, got {type(self.scene).__name__}")
        if self.params is not None and not isinstance(self.params, FluidParams):
            raise ValueError(f"params: expected FluidParams or None, got {type(self.params).__name__}")
        if not isinstance(self.control, dict):
            raise ValueError(f"control: expected a dict of SkeletalControl arguments, got {type(self.control).__name__}")
        if self.control and self.skeleton is None:
            raise ValueError("control: control settings need a skeleton to follow (skeleton is None)")
        for key in ("duration", "frame_dt"):
            if getattr(self, key) is not None:
                setattr(self, key, _validate.positive(key, getattr(self, key)))
        if self.capacity is not None:
            # no int32 bound here: the run's memory check refuses a capacity past int32 ids naming scene.dx
            self.capacity = _validate.integer("capacity", self.capacity, 0, hi=2**62)

    @classmethod
    def of(cls, built) -> "ShotDescription":
        """``built`` as a description: a description as it is, a bare
        :class:`~skelsph_warp.scene.Scene` as one without skeleton, control or timing.

        Raises:
            TypeError: anything else.
        """
        from .scene import Scene

        if isinstance(built, ShotDescription):
            return built
        if isinstance(built, Scene):
            return cls(built.name, built, None, None, {})
        raise TypeError(f"expected a Scene or a ShotDescription, got {type(built).__name__}")

    @property
    def fps(self) -> float:
        """Frames per second of the description's timing (1 / frame_dt, else :data:`DEFAULT_FPS`)."""
        return 1.0 / self.frame_dt if self.frame_dt else DEFAULT_FPS

    @property
    def frames(self) -> int:
        """Suggested frame count, the initial state included: frames 0..ceil(duration * fps)."""
        return int(math.ceil(self.duration * self.fps - 1e-9)) + 1 if self.duration else DEFAULT_FRAMES

    # -- the examples' short path: a simulation and its control, stepped frame by frame ----
    def build(self, device=None, controlled: bool = True, adaptive: dict | None = None,
              control: dict | None = None):
        """A fresh simulation of this description on ``device`` and the control force added to
        it: ``(sim, control)`` of :func:`assemble` (``controlled=False``: the same scene
        uncontrolled, as a baseline; control is None).

        ``adaptive``: keyword arguments of :class:`~skelsph_warp.adaptive.AdaptiveSmoothing`
        (e.g. ``{"mode": "skeletal"}``, which adapts the skeletal particles against their
        nodes' contours); None keeps h fixed. The updater is ``sim.smoothing_update``.
        ``control``: keyword arguments of :class:`~skelsph_warp.control.SkeletalControl` over
        the description's own (:attr:`control`), e.g. ``{"reach": "contour"}``.
        """
        shot = assemble(self, device, controlled=controlled, adaptive=adaptive, control=control)
        return shot.sim, shot.control

    def simulation(self, device=None):
        """A fresh simulation of this description on ``device``, control force added."""
        return self.build(device)[0]

    def advance_frame(self, sim) -> int:
        """One output frame of ``sim`` (built from this description): :func:`advance_frame`
        with this description's emitters and ``frame_dt``; returns the sub-steps."""
        return advance_frame(sim, self.emitters, self.frame_dt or 1.0 / DEFAULT_FPS, self.sinks)

    def run(self, sim, frames: int | None = None, on_frame=None):
        """Advance ``sim`` ``frames`` frames (default: the whole duration), emitting between
        frames; ``on_frame(sim, frame)`` is called after each. Returns ``sim``."""
        if frames is None:
            frames = int(math.ceil(self.duration / (self.frame_dt or 1.0 / DEFAULT_FPS) - 1e-9)) \
                if self.duration else DEFAULT_FRAMES - 1
        for f in range(int(frames)):
            self.advance_frame(sim)
            if on_frame is not None:
                on_frame(sim, f)
        return sim


# -- 2. assemble -----------------------------------------------------------------------------


@dataclass
class AssembledShot:
    """A runnable shot: the simulation of a description with its plug-ins and emitters.

    Attributes:
        description: the :class:`ShotDescription` it was assembled from (for a preview, the
            coarse one).
        device: the Warp device name the simulation runs on.
        params: the :class:`~skelsph_warp.solver.FluidParams` in use (the builder's, merged
            with the scene file's ``[fluid]``).
        sim: the :class:`~skelsph_warp.solver.Simulation`.
        control: the :class:`~skelsph_warp.control.SkeletalControl` force term, or None.
        smoothing: the :class:`~skelsph_warp.adaptive.AdaptiveSmoothing` update, or None.
        surface: the :class:`~skelsph_warp.surface.SurfaceReconstructor` of ``[output] surface``,
            or None.
        fps, frames: the shot's frame rate and frame count (the scene file's ``[output]`` over
            the description's timing).
        preview: the coarsening factor of a preview run, or None.
        built: what the scene's builder returned (a Scene or a description).
        plugins: name -> plug-in set on the simulation, by its registered name
            (:mod:`skelsph_warp.plugins`: ``control``, ``adaptive`` and the scene's registered
            plug-ins' tables); what the resume state is saved under.

    ``name``, ``scene``, ``skeleton``, ``emitters``, ``guide_mesh``, ``targets`` and ``path``
    are the description's.
    """

    description: ShotDescription
    device: str
    params: FluidParams
    sim: Simulation
    control: SkeletalControl | None = None
    smoothing: AdaptiveSmoothing | None = None
    surface: SurfaceReconstructor | None = None
    fps: float = DEFAULT_FPS
    frames: int = DEFAULT_FRAMES
    preview: int | None = None
    built: object = None
    plugins: dict = field(default_factory=dict)

    # the description's (read-only)
    name = property(attrgetter("description.name"))
    scene = property(attrgetter("description.scene"))
    skeleton = property(attrgetter("description.skeleton"))
    emitters = property(attrgetter("description.emitters"))
    sinks = property(attrgetter("description.sinks"))
    guide_mesh = property(attrgetter("description.guide_mesh"))
    targets = property(attrgetter("description.targets"))
    path = property(attrgetter("description.path"))

    def advance_frame(self, frame_dt: float) -> int:
        """One output frame of ``frame_dt`` [s] (:func:`advance_frame`); returns the sub-steps."""
        return advance_frame(self.sim, self.emitters, frame_dt, self.sinks)

    @functools.cached_property
    def _guide_pose(self):
        skel, mesh = self.skeleton, self.guide_mesh
        targets = [(t, np.asarray(m.vertices, dtype=np.float64)) for t, m in self.targets]
        return motion.GuideMeshPose(mesh.vertices, skel.positions, skel.times[0], targets,
                                    getattr(skel, "interpolation", "linear"))

    def guide_mesh_transform(self, t: float, nodes=None) -> np.ndarray:
        """4x4 pose (column vectors, [m]) of the guide mesh at time ``t`` [s] for a key-framed
        skeleton (:class:`~skelsph_warp.motion.GuideMeshPose`): the key-frame poses interpolated
        where the description gives the object at each key (``targets``), else the rigid motion
        that best fits the skeleton's nodes (``nodes``: those at ``t``, where known)."""
        if self.guide_mesh is None or self.skeleton is None or getattr(self.skeleton, "is_static", True):
            raise ValueError("t: this shot has no guide mesh on a key-framed skeleton to pose")
        return self._guide_pose.at(t, nodes)


def advance_frame(sim, emitters, frame_dt: float, sinks=()) -> int:
    """One output frame: each emitter releases its layers, ``sim`` advances ``frame_dt`` [s]
    (sub-steps without host syncs), each sink removes the particles inside it (at the frame's
    end: fluid crossing into a sink during a frame is removed then), then an
    :class:`~skelsph_warp.adaptive.AdaptiveSmoothing` update moves its key-framed contours to the
    new time (every plug-in's ``on_frame``, :meth:`~skelsph_warp.solver.Simulation.end_frame`).
    Returns the sub-steps taken.

    Limitation: emitters release particles between frames only; each layer is placed where it
    would be at the frame time, but new particles do not interact during the frame they are born in.
    """
    for e in emitters:
        e.emit_into(sim)
    steps = sim.advance(frame_dt)
    for s in sinks:
        s.apply(sim)
    sim.end_frame()  # the plug-ins' on_frame: key-framed contours move with their nodes
    return steps


@contextlib.contextmanager
def _named(where: str | None, key: str = ""):
    """Inside a scene file's assembly (``where`` given), a ValueError becomes a
    SceneFileError naming the file and ``key`` (the table the failing object reads)."""
    if where is None:
        yield
        return
    try:
        yield
    except SceneFileError:
        raise
    except ValueError as err:
        raise SceneFileError(f"{where}: {key}{err}") from None


def assemble(description, device=None, *, params=None, control: dict | None = None, adaptive: dict | None = None,
             controlled: bool = True, where: str | None = None, surface_nodes: int = 0,
             plugins: dict | None = None) -> AssembledShot:
    """Assemble a description (or a bare Scene) on ``device``: the simulation, the emitters
    primed (their first layers in it), the control force, the smoothing update.

    Args:
        description: a :class:`ShotDescription` or a :class:`~skelsph_warp.scene.Scene`.
        device: Warp device (None: Warp's default).
        params: the :class:`~skelsph_warp.solver.FluidParams` to use (default the description's).
        control: keys of :class:`~skelsph_warp.control.SkeletalControl` set over the
            description's ``control``.
        adaptive: keyword arguments of :meth:`~skelsph_warp.adaptive.AdaptiveSmoothing.for_control`
            (``mode`` none, all, sparse or skeletal); None or mode none keeps h fixed.
        controlled: add the control force where the description has a skeleton (False: an
            uncontrolled baseline of the same scene).
        where: a scene file's name: errors become :class:`~skelsph_warp.config.SceneFileError`
            s naming it and the table (``fluid.``, ``control.``, ``adaptive.``); None: plain
            ValueErrors.
        surface_nodes: grid nodes of the liquid surface the run will mesh, for the memory
            estimate (:func:`skelsph_warp.memory.check_run_memory`, made before allocating: a
            run that needs more than the machine has is refused naming ``scene.dx``).
        plugins: name -> table of registered plug-ins (:mod:`skelsph_warp.plugins`) to build
            (``spec.build(table)``) and add after the control and the smoothing update.
    """
    import warp as wp

    from .solver import FluidParams, Simulation

    description = ShotDescription.of(description)
    params = params if params is not None else (description.params or FluidParams())
    capacity = description.capacity
    from .memory import check_run_memory

    with _named(where, "scene."):
        check_run_memory(description.scene, float(params.smoothing_ratio), capacity, surface_nodes, device=device)
    with wp.ScopedDevice(device):
        try:
            sim = Simulation(description.scene, params, device=device, capacity=capacity)
        except ValueError as err:  # a fluid parameter that does not suit the scene
            if where is None:
                raise
            table = "fluid." if str(err).split(":", 1)[0] in params.__dataclass_fields__ else ""
            raise SceneFileError(f"{where}: {table}{err}") from None
        with _named(where):
            for e in description.emitters:
                e.reset()
                e.emit_into(sim)
            for s in description.sinks:
                s.reset()
        term = None
        if controlled and description.skeleton is not None:
            from .control import SkeletalControl

            with _named(where, "control."):
                term = SkeletalControl(description.skeleton, **{**(description.control or {}), **(control or {})})
            with _named(where):
                sim.add_force(term)
        smoothing = None
        if adaptive and adaptive.get("mode", "none") != "none":
            from .adaptive import AdaptiveSmoothing

            with _named(where, "adaptive."):
                smoothing = AdaptiveSmoothing.for_control(term, **adaptive)
            try:
                sim.set_smoothing_update(smoothing)
            except ValueError as err:  # e.g. fluid.pair_lanes > 1, which needs fixed lengths
                if where is None:
                    raise
                table = "fluid." if str(err).split(":", 1)[0] in params.__dataclass_fields__ else ""
                raise SceneFileError(f"{where}: {table}{err}") from None
        built = {name: obj for name, obj in (("control", term), ("adaptive", smoothing)) if obj is not None}
        for name, table in (plugins or {}).items():
            from .plugins import KINDS
            from .plugins import get as plugin_spec

            spec = plugin_spec(name)
            with _named(where, f"{name}."):
                obj = spec.build(dict(table))
            if spec.kind == "smoothing" and sim.smoothing_update is not None:
                raise ValueError(f"{name}: a shot takes one smoothing update; {type(sim.smoothing_update).__name__} "
                                 "is set already (remove one of the tables)")
            with _named(where):
                getattr(sim, KINDS[spec.kind])(obj)
            built[name] = obj
    return AssembledShot(description, str(sim.device), params, sim, term, smoothing,
                         fps=description.fps, frames=description.frames, plugins=built)


# -- a scene file ----------------------------------------------------------------------------


def fluid_params(base, table: dict):
    """The :class:`~skelsph_warp.solver.FluidParams` of a scene: a ``[fluid]`` table's keys set
    over the builder's ``base`` params (None: over the defaults). Naming a new ``kernel``
    without a ``smoothing_ratio`` takes that kernel's default ratio where the builder kept its
    kernel's default. A bad key or value is a ValueError naming the field."""
    from .solver import DEFAULT_SMOOTHING_RATIO, FluidParams

    given = dict(table)
    if base is None:
        merged = given
    else:
        merged = {name: getattr(base, name) for name in FluidParams.__dataclass_fields__}
        if "kernel" in given and "smoothing_ratio" not in given and merged["smoothing_ratio"] == \
                DEFAULT_SMOOTHING_RATIO.get(merged["kernel"]):
            merged["smoothing_ratio"] = None  # follow the new kernel's default
        merged.update(given)
    return FluidParams(**merged)


def _preview(builder: str, scene_args: dict, fine: ShotDescription, factor, where: str, stage=None):
    """The scene built again at dx' = factor * dx (:mod:`skelsph_warp.preview`): its starting
    fluid on the builder's own lattice at dx', emitters slowed to the final run's mass flow;
    returns (coarse description, builder's coarse result)."""
    from .builders import builder_arguments, call_builder
    from .preview import PREVIEW_FACTORS

    if isinstance(factor, bool) or factor not in PREVIEW_FACTORS:
        raise SceneFileError(f"{where}: preview: expected a coarsening factor in {PREVIEW_FACTORS}, got {factor!r}")
    if "dx" not in builder_arguments(builder):
        raise SceneFileError(f"{where}: preview: scene builder {builder!r} has no dx to coarsen")
    scene = fine.scene
    dx = float(scene.dx) * factor
    try:
        built = call_builder(builder, {**scene_args, "dx": dx}, stage=stage)
    except ValueError as err:  # e.g. a fluid box thinner than dx'
        raise SceneFileError(f"{where}: preview {factor}: at dx' = {factor} x {float(scene.dx):g} = {dx:g} m, "
                             f"{err} (or a smaller preview factor)") from None
    coarse = ShotDescription.of(built)
    if len(scene.positions) and not len(coarse.scene.positions):
        raise SceneFileError(f"{where}: preview {factor}: the starting fluid holds no particle at dx' = {dx:g} m "
                             f"(thinner than {factor} dx everywhere); use a smaller factor")
    # emitters: the coarse nozzle's disc of factor*dx spacing covers a different area than
    # the fine one; slow its layers so the mass flow [kg/s] is the final run's where it can
    for fe, ce in zip(fine.emitters, coarse.emitters):
        wanted = fe.rate / factor ** scene.dim  # coarse particles weigh factor^d fine ones
        if 0.0 < wanted < ce.rate:
            ce.layer_interval = len(ce.pattern) / wanted
    return coarse, built


def _surface_nodes(output: dict, scene) -> int:
    """Grid nodes the ``[output] surface`` meshes at most per frame (0 without a surface)."""
    if not output["surface"] or scene.dim != 3 or scene.domain_lo is None or scene.domain_hi is None:
        return 0
    from .memory import BYTES_PER_SURFACE_NODE
    from .surface import DEFAULT_CUBE_FRACTION

    cube = output["surface_cube_size"] or DEFAULT_CUBE_FRACTION * scene.dx
    nodes = float(np.prod(np.asarray(scene.domain_hi, np.float64) - np.asarray(scene.domain_lo, np.float64)) / cube ** 3)
    # a grid larger than the budget is meshed block by block within it
    return int(min(nodes, output["surface_grid_budget"] // BYTES_PER_SURFACE_NODE))


def _add_emitters_and_sinks(config: SceneConfig, description: ShotDescription, device, where: str) -> None:
    """The scene file's ``[[emitter]]`` and ``[[sink]]`` tables, built for the description's
    scene and appended to its emitters and sinks (a copy of the lists: the builder's stay)."""
    if not (config.emitters or config.sinks):
        return
    from .emitters import make_emitter, make_sink

    stage = None
    if config.stage is not None:
        from .stage import ShotStage

        with _named(where, "stage: "):
            stage = ShotStage(config.stage)
    emitters, sinks = list(description.emitters), list(description.sinks)
    for i, table in enumerate(config.emitters):
        with _named(where, f"emitter[{i}]."):
            emitters.append(make_emitter(table, description.scene, stage, where=f"emitter[{i}]", device=device))
    for i, table in enumerate(config.sinks):
        with _named(where, f"sink[{i}]."):
            sinks.append(make_sink(table, description.scene, stage, where=f"sink[{i}]", device=device))
    description.emitters, description.sinks = emitters, sinks


def _surface(output: dict, sim, params, scene, device: str, where: str):
    """The :class:`~skelsph_warp.surface.SurfaceReconstructor` of ``[output] surface`` (the
    table's values, defaults filled in), or None."""
    if not output["surface"]:
        return None
    from .surface import SurfaceReconstructor

    if sim.dim != 3:
        raise SceneFileError(f"{where}: output.surface: a liquid surface needs a 3D scene; this one is 2D "
                             "(its free surface is a curve: render the particles, or leave surface off)")
    with _named(where, "output.surface_"):
        return SurfaceReconstructor(scene.dx, sim.h0, cube_size=output["surface_cube_size"], iso=output["surface_iso"],
                                    smoothing=output["surface_smoothing"], kernel=params.kernel,
                                    grid_budget=output["surface_grid_budget"],
                                    domain_lo=scene.domain_lo, domain_hi=scene.domain_hi, device=device)


def _timing(description: ShotDescription, output: dict, where: str) -> tuple[float, int]:
    """(fps, frames) of a shot: ``[output]`` fps, frames or end_time over the description's."""
    fps = output["fps"] or description.fps
    frames = description.frames
    end_time = output["end_time"]
    if end_time is not None:
        by_time = frames_for_end_time(end_time, fps)
        given = output["frames"]
        if given is not None and given != by_time:
            raise SceneFileError(f"{where}: output.end_time: {end_time:g} s at {fps:g} fps is {by_time} "
                                 f"frames (0-{by_time - 1}); output.frames = {given} disagrees (give one)")
        frames = by_time
    from .config import MAX_FRAMES

    if output["frames"] is None and frames is not None and frames > MAX_FRAMES:
        key = "output.end_time" if end_time is not None else (
            "scene.duration" if description.duration else "output.fps")
        raise SceneFileError(f"{where}: {key}: the shot would have {frames:,} frames at {fps:g} fps, more than the "
                             f"{MAX_FRAMES:,} a run writes; shorten it or give output.frames")
    return fps, output["frames"] or frames


def _add_colliders(description: ShotDescription, colliders: list, where: str) -> None:
    """The scene file's ``[[collider]]`` s added to the builder's scene (after its own), each
    checked to meet the walled domain."""
    import dataclasses

    from .collider_files import check_colliders_in_domain

    scene = description.scene
    if colliders:
        own = {c.name for c in scene.colliders}
        for i, c in enumerate(colliders):
            if c.name in own:
                raise SceneFileError(f"{where}: collider[{i}].name: {c.name!r} is also a collider of the scene "
                                     "builder's; choose another name")
        with _named(where):
            description.scene = scene = dataclasses.replace(scene, colliders=list(scene.colliders) + list(colliders))
    if scene.colliders:
        try:
            check_colliders_in_domain(scene, scene.colliders, where)
        except ValueError as err:
            raise SceneFileError(str(err)) from None


#: the [output] and [run] keys the assembly reads (the rest are the USD export's)
_OUTPUT_KEYS = ("fps", "frames", "end_time", "surface", "surface_cube_size", "surface_iso", "surface_smoothing",
                "surface_grid_budget")
_RUN_KEYS = ("device", "settle", "settle_damping")


def assemble_scene(config: SceneConfig, device=None, *, settle: bool = True, preview: int | None = None) -> AssembledShot:
    """Assemble a scene file: builder -> description -> :func:`assemble`, with the file's
    tables over the builder's choices.

    Args:
        config: a validated :class:`~skelsph_warp.config.SceneConfig` (see
            :func:`skelsph_warp.config.load_scene`).
        device: Warp device; default the scene's ``run.device``.
        settle: run the scene's ``run.settle`` phase (damped settling before frame 0).
        preview: a coarsening factor (2, 3 or 4) for a quick preview of the same shot at
            ``factor`` times the particle spacing (:mod:`skelsph_warp.preview`), or None.

    Raises:
        SceneFileError: a key the builder, the fluid model, the control, the smoothing update or
            the surface refuses (the message names the file and the key); an unavailable
            ``run.device``.
        ValueError: an unavailable ``device``.
    """
    from .builders import call_builder

    if not isinstance(config, SceneConfig):
        raise ValueError(f"config: expected a SceneConfig (see skelsph_warp.build), got {type(config).__name__}")
    where, builder = config._where(), config.builder
    output = {k: config.get("output", k) for k in _OUTPUT_KEYS}
    run = {k: config.get("run", k) for k in _RUN_KEYS}
    control, adaptive = dict(config.control), dict(config.adaptive)
    if device is not None:
        device = resolve_device(device)
    else:  # the scene's own run.device: its error names the file and the key
        try:
            device = resolve_device(run["device"])
        except ValueError as err:
            raise SceneFileError(f"{where}: run.{err}") from None

    with _named(where):  # call_builder names the scene key
        built = call_builder(builder, config.scene, stage=config.stage)
        try:
            description = ShotDescription.of(built)
        except TypeError:
            raise TypeError(f"builder {builder!r} returned {type(built).__name__}, not a Scene or a "
                            "ShotDescription") from None
        if preview is not None:
            description, built = _preview(builder, config.scene, description, preview, where, config.stage)
        _add_emitters_and_sinks(config, description, device, where)
    _add_colliders(description, config.collider_objects(), where)
    fps, frames = _timing(description, output, where)
    with _named(where, "fluid."):
        params = fluid_params(description.params, config.fluid)
    if control and description.skeleton is None:
        raise SceneFileError(f"{where}: control: scene builder {builder!r} has no skeleton to follow; "
                             "remove the [control] table")
    if adaptive.get("mode") == "skeletal" and description.skeleton is None:
        raise SceneFileError(f"{where}: adaptive.mode: 'skeletal' adapts the skeletal particles' lengths; "
                             f"scene builder {builder!r} has none (use 'all' or 'sparse')")

    import warp as wp

    shot = assemble(description, device, params=params, control=control, adaptive=adaptive, where=where, surface_nodes=_surface_nodes(output, description.scene), plugins=config.plugins)
    with wp.ScopedDevice(device), _named(where):
        shot.surface = _surface(output, shot.sim, params, description.scene, device, where)
        if settle and run["settle"] > 0.0:
            shot.sim.settle(run["settle"], damping=run["settle_damping"])
    shot.device, shot.fps, shot.frames, shot.built = device, fps, frames, built
    shot.preview = int(preview) if preview is not None else None
    return shot
