# SPDX-License-Identifier: Apache-2.0
"""Two 3D controlled scenes, ready to run: a stream following a path-line, and an object that
moves by key-frames (seed section 4.1's two kinds of user input); the object is a torus or a
concave C (the thesis' open problem, Fig. 6-1).

Each builder returns a :class:`ControlledExample`, a scene description (data: the scene, the
fluid parameters, the skeleton, the control settings, emitters and timing) that
:mod:`skelsph_warp.assembly` turns into a simulation, as it does for a scene file naming the
builder (``skelsph_warp.build("default")``). ``example.simulation(device)`` assembles a
:class:`~skelsph_warp.solver.Simulation` with the control force added, and
``example.run(sim)`` advances it frame by frame, feeding the emitters between frames::

    ex = path_following_scene(dx=0.04)          # small: sized for a CPU run
    sim = ex.simulation("cpu")
    ex.run(sim, frames=30, on_frame=lambda sim, f: print(f, sim.n))

``dx`` sets the resolution, not the shot (nozzle, path and object are in metres): 0.04 is a
small CPU run (870 particles in the stream, 640 in the object); 0.01 (53k / 40k) and 0.005
(430k / 316k) are sizes for CUDA. Run times and how well each scene follows its guide are in
benchmarks/NOTES.md (``benchmarks/example_scenes.py``).
Axes: y is up, as in the solver.

Limitation: emitters release particles between frames (the solver steps a frame without host
syncs); each layer is placed where it would be at the frame time, so streams stay evenly
spaced, but new particles do not interact during the frame they are born in.
"""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass

import numpy as np
import trimesh
import trimesh.transformations as tf

from . import _validate
from .assembly import ShotDescription
from .sampling import Emitter, fill_mesh
from .scene import Scene
from .skeleton import (KeyframedSkeleton, block_letter_mesh, bunny_like_mesh, c_shape_mesh, load_mesh,
                       path_line_skeleton, tube_mesh)
from .skeleton.contours import DEFAULT_MEDIAL_SPACING
from .solver import FluidParams


@dataclass
class ControlledExample(ShotDescription):
    """A controlled example scene: a :class:`~skelsph_warp.assembly.ShotDescription` with a
    skeleton, sized by ``dx``; by default 2 s at 24 frames per second.

    It is data: :func:`skelsph_warp.assembly.assemble` (``ex.build(device)``) and
    :func:`skelsph_warp.build` of the scene file naming its builder assemble it the same way.
    See :class:`~skelsph_warp.assembly.ShotDescription` for the attributes and for ``build``,
    ``simulation``, ``advance_frame`` and ``run``.
    """

    duration: float = 2.0
    frame_dt: float = 1.0 / 24.0


def _spiral_path(n: int = 200) -> np.ndarray:
    """A descending helical arc in the unit box (y up): 1.25 turns of radius 0.3 about the
    box's vertical axis, from y = 0.8 down to y = 0.2 (curvature radius ~0.3 m)."""
    a = np.linspace(0.0, 1.25 * np.pi, n)
    return np.stack([0.5 - 0.3 * np.cos(a), 0.8 - 0.6 * a / a[-1], 0.5 + 0.3 * np.sin(a)], axis=1)


#: the default scene's stream radius [m]: the shot's size, whatever dx
DEFAULT_NOZZLE_RADIUS = 0.12
#: the longest shot a builder's ``duration`` may ask for [s] (a float64 clock still resolves
#: 1e-10 s steps there) and the fastest nozzle [m/s] (c0 = 10 x 2 speed stays within 1e5 m/s)
MAX_DURATION = 1.0e6
MAX_NOZZLE_SPEED = 5.0e3


def _disc_room(centre, normal, lo, hi) -> float:
    """The largest radius of a disc at ``centre`` perpendicular to the unit ``normal`` that stays
    in the box ``[lo, hi]`` (+-inf for open sides) [m]: along axis k it reaches
    r sqrt(1 - normal_k^2)."""
    room = math.inf
    for k in range(len(lo)):
        spread = math.sqrt(max(1.0 - float(normal[k]) ** 2, 0.0))
        if spread > 1e-9:
            room = min(room, (centre[k] - lo[k]) / spread, (hi[k] - centre[k]) / spread)
    return max(room, 0.0)


def path_following_scene(dx: float = 0.04, path=None, nozzle_radius: float | None = None, speed: float = 1.0,
                         duration: float = 2.0, nodes: int | None = None,
                         gravity_reduction: float = 1.0, path_prim: str | None = None,
                         stage: str | None = None) -> ControlledExample:
    """A stream from a nozzle that follows a 3D path-line and gathers at its end.

    The share of the fluid kept near the path, controlled and not, is measured by
    ``benchmarks/example_scenes.py`` (benchmarks/NOTES.md; runs before the metre-sized nozzle
    used a radius of 4 dx).

    Path guiding (section 4.3): particles come from an :class:`Emitter` at the path's start,
    aimed along it; each step the particle nearest each node becomes its skeletal particle.
    The tube radius is the nozzle radius; gravity is cancelled near the nodes
    (``gravity_reduction``) so the stream can follow the path against it, and an open box
    (unit cube) catches what falls off.

    Args:
        dx: particle spacing [m], the resolution: the stream has 870 particles at 0.04, 53k at
            0.01, 430k at 0.005 (default nozzle and duration).
        path: (n, 3) polyline in the unit box; default a descending helical arc.
        nozzle_radius: stream and tube radius [m]; default :data:`DEFAULT_NOZZLE_RADIUS`, shrunk
            to the room the walls leave around the path's start (at least dx/2). In metres, not
            in units of dx, so dx changes the resolution and not the shot; a stream only a few
            particles across (0.12 m at dx = 0.04 is 3) reads as spray rather than a jet. A
            nozzle given here that does not fit is refused.
        speed: exit and flow speed [m/s].
        duration: emission and suggested run time [s].
        nodes: K, skeleton nodes along the path; default one per tube radius of path length
            (at least 16), so that neighbouring control regions (radius two tube radii)
            overlap and no stretch of the stream between nodes goes uncontrolled.
        gravity_reduction: fraction of gravity cancelled near nodes.
        path_prim: the path-line as a ``UsdGeom.BasisCurves`` prim of ``stage`` (its one
            curve's points, in metres and y up: :meth:`~skelsph_warp.stage.ShotStage.curve`)
            instead of ``path``.
        stage: the layout USD stage (a scene file's top-level ``stage`` key).
    """
    dx = _validate.length("dx", dx)
    speed = _validate.positive("speed", speed, hi=MAX_NOZZLE_SPEED)
    if path_prim is not None:
        if path is not None:
            raise ValueError("path_prim: give either path or path_prim, not both")
        with _stage_errors("path_prim"):
            path = _stage(stage, "path_prim").curve(path_prim)
    duration = _validate.positive("duration", duration, hi=MAX_DURATION)
    gravity_reduction = _validate.in_range("gravity_reduction", gravity_reduction, 0.0, 1.0)
    pts = _spiral_path() if path is None else _validate.points("path", path, 3).astype(np.float64)
    r = DEFAULT_NOZZLE_RADIUS if nozzle_radius is None else _validate.length("nozzle_radius", nozzle_radius)
    scene = Scene(dim=3, dx=dx, positions=np.zeros((0, 3)), domain_lo=np.zeros(3), domain_hi=np.ones(3),
                  walls="open_box", expected_max_speed=max(2.0 * speed, math.sqrt(2.0 * 9.81 * 0.8)),
                  name="path_following")
    region = scene.fluid_region()
    domain = f"the walled domain {_validate.box_text(*region)} (an open box)"
    _validate.inside_domain("path" if path_prim is None else "path_prim", pts, *region,
                            domain=domain)  # a control the fluid cannot reach
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))

    def skeleton(radius):
        k = max(16, int(math.ceil(length / radius)) + 1) if nodes is None else nodes
        with _validate.renamed(points="path"):
            return path_line_skeleton(pts, nodes=k, radius=radius)

    skel = skeleton(r)
    if nozzle_radius is None:  # the default nozzle shrinks to the room the walls leave at the start
        room = _disc_room(skel.nodes[0], skel.tangents[0], *region)
        if room < r:
            r = max(room, 0.5 * dx)
            skel = skeleton(r)
    if r < dx:  # a nozzle narrower than the spacing emits one particle per layer: no stream to follow
        raise ValueError(f"{'nozzle_radius' if nozzle_radius is not None else 'dx'}: the nozzle's radius "
                         f"{r:.4g} m is below the particle spacing dx = {dx:g} m (at most one particle across "
                         f"the stream); use dx below {r:.4g} m" + (" or a wider nozzle" if nozzle_radius is not None
                                                                   else ""))
    with _validate.renamed(spacing="dx"):  # (its lattice is refused when too fine: the scene's dx)
        emitter = Emitter(skel.nodes[0], skel.tangents[0], speed=speed, spacing=dx, radius=r, dim=3,
                          stop=0.6 * duration)
    # a nozzle particle less than a quarter spacing beyond a wall is put back by the clamp on its
    # first step; farther, the nozzle lies in the wall
    _validate.inside_domain("nozzle_radius" if nozzle_radius is not None else "path",
                            skel.nodes[0] + emitter.pattern, *region, what="nozzle particle", tol=0.25 * dx,
                            domain=f"{domain}: the nozzle of radius {r:g} m at the path's start does not fit")
    capacity = int(emitter.rate * emitter.stop) + 2 * len(emitter.pattern)
    params = FluidParams(gravity=(0.0, -9.81, 0.0), initial_pressure="zero")
    # a stiff tube (k_a >= 400/s^2, k_v = 2 sqrt(k_a)): the stream turns at 1 m/s on a 0.3 m
    # radius. A thinner tube pulls harder, k_a = 80 m/s^2 / r: a stream a few particles across
    # sheds surface particles faster than 400/s^2 brings them back (benchmarks/NOTES.md)
    stiffness = max(400.0, 80.0 / r)
    volume = emitter.rate * emitter.stop * dx**3  # what the stream brings to the path's end
    control = {"mode": "path", "flow_speed": speed, "stiffness": stiffness, "gravity_reduction": gravity_reduction,
               "sink_volume": volume}
    return ControlledExample("path_following", scene, params, skel, control, [emitter], duration,
                             1.0 / 24.0, capacity, tube_mesh(pts, r, sections=16), path=pts)


#: built-in key-framed objects (``keyframed_object_scene(shape=...)``): the torus and the C that
#: the control was measured on, and two it was not tuned on (a scan-like body with ears, a block
#: letter A with a hole)
OBJECT_SHAPES = ("torus", "c", "bunny", "letter_a")
#: scene names of the built-in objects
OBJECT_SCENE_NAMES = {"torus": "keyframed_object", "c": "keyframed_c", "bunny": "keyframed_bunny",
                      "letter_a": "keyframed_letter_a"}


def keyframed_object_scene(dx: float = 0.03, mesh=None, levels: int = 8, duration: float = 3.0,
                           interpolation: str = "catmull-rom", builder: str = "height",
                           turn: float = 0.0, gravity_reduction: float = 1.0,
                           follow_rotation: bool = True, minor_points: bool = True,
                           shape: str = "torus",
                           minor_spacing: float | None = DEFAULT_MEDIAL_SPACING, guide_prim: str | None = None,
                           stage: str | None = None, travel: float = 1.0) -> ControlledExample:
    """Fluid formed as an object that travels and turns through key-frames (object guiding).

    The mesh (default: a torus of radius 0.25 m, tube 0.09 m, standing in the x-y plane; with
    ``shape="c"`` a C standing on the x-z plane, see ``shape``) is filled with particles, its
    Reeb graph gives the nodes (height along y: a loop of nodes around the ring, a chain in the
    C's hollow), the particle nearest each node becomes its skeletal particle once, and
    four key-frame poses (4x4 transforms) move the nodes: up and across the box while turning
    by ``turn`` about the vertical, then down. Gravity is cancelled near nodes; a closed box
    2 m x 1.5 m x 1 m holds the fluid.

    Args:
        dx: particle spacing [m] (0.04: 640 particles, 0.01: 40k, 0.005: 316k).
        mesh: a closed mesh (anything :func:`~skelsph_warp.skeleton.load_mesh` takes); it is
            centred at (0.5, 0.5, 0.5) at rest.
        levels: K levels of the Reeb graph.
        builder: ``"height"`` (along y) or ``"extended"`` (distance from the centroid; note
            that a shape symmetric about its centroid, like the torus, puts every extended
            node at the centre, so its rotation is not seen).
        duration: time of the last key-frame [s].
        interpolation: ``"linear"`` or ``"catmull-rom"``.
        turn: rotation about the vertical over the motion [rad]; the share of the fluid
            kept inside the turning object, with and without ``follow_rotation``, is in
            benchmarks/NOTES.md (``benchmarks/example_scenes.py``).
        gravity_reduction: fraction of gravity cancelled near nodes.
        follow_rotation: the control regions turn with the key-frames' rotation (see
            :class:`~skelsph_warp.control.SkeletalControl`); False: they only translate.
        minor_points: add the minor control points of the level contours as control nodes
            (default on: with the control's default reach from the contours they are what keeps
            a concave or thin part with its key-frames, docs/adaptive_kernels.md)
            (:meth:`~skelsph_warp.skeleton.Skeleton.with_minor_nodes`; the torus gets 8, on the
            tube's centre line in the two bands whose centroid lies in the hole and in the two
            bean-shaped bands above and below them; the C gets 40 with 8 levels, five per level:
            the back, each arm's end and each arm's middle, in the middle of the wall).
        minor_spacing: with ``minor_points``, also minor points along the medial line between
            the critical points, at most about this many local widths apart [dimensionless;
            default ``DEFAULT_MEDIAL_SPACING``; None or 0: the critical points only, the C's 24]
            (:meth:`~skelsph_warp.skeleton.Skeleton.with_minor_nodes` ``spacing``).
        guide_prim: an animated prim of ``stage`` gives the object and its key-frames instead
            of the built-in motion: a rigid ``Mesh`` (or an ``Xform`` moving ``mesh``), each
            authored xform sample a transform key-frame
            (:meth:`~skelsph_warp.stage.ShotStage.xform_samples`); a deforming ``Mesh`` (points
            sampled over time), each point sample a mesh key-frame
            (:meth:`~skelsph_warp.stage.ShotStage.point_samples`). The object stays where the
            stage puts it (not centred); ``duration`` becomes the last sample's time when later.
        stage: the layout USD stage (a scene file's top-level ``stage`` key).
        shape: the built-in object when ``mesh`` is not given: ``"torus"`` (default) or ``"c"``,
            :func:`~skelsph_warp.skeleton.c_shape_mesh` with its defaults (radii 0.25 / 0.13 m,
            0.36 m tall, open by 90 degrees towards +x; 640 / 549 particles at dx 0.04 for torus
            / C). Every level contour of the C is concave, so its height Reeb graph is a chain of
            nodes in the C's hollow, off the material (the thesis' Fig. 6-1, section 6.2 (a)):
            the scene that measures tracking of a concave shape with and without ``minor_points``
            (docs/adaptive_kernels.md). The scene is named ``keyframed_c``. ``"bunny"``
            (:func:`~skelsph_warp.skeleton.bunny_like_mesh`, scene ``keyframed_bunny``) and
            ``"letter_a"`` (:func:`~skelsph_warp.skeleton.block_letter_mesh`, scene
            ``keyframed_letter_a``): shapes the control's defaults were not tuned on.
        travel: the key-frames' sideways (x) travel in units of the default's 1 m (> 0); the box
            grows along x to hold it (``travel=2, duration=1``: 2 m in 1 s, the fast-moving case).
    """
    dx = _validate.length("dx", dx)
    _validate.choice("shape", shape, OBJECT_SHAPES)
    if mesh is not None and shape != "torus":
        raise ValueError(f"shape: {shape!r} is a built-in object; give either mesh or shape, not both")
    duration = _validate.positive("duration", duration, hi=MAX_DURATION)
    gravity_reduction = _validate.in_range("gravity_reduction", gravity_reduction, 0.0, 1.0)
    turn = _validate.in_range("turn", turn, -1.0e6, 1.0e6)
    travel = _validate.positive("travel", travel, hi=1.0e3)
    if guide_prim is not None:
        with _stage_errors("guide_prim"):
            return _staged_object(_stage(stage, "guide_prim"), guide_prim, mesh, dx, levels, duration, interpolation,
                                  builder, gravity_reduction, follow_rotation, minor_points, minor_spacing)
    if mesh is None and shape == "c":
        base = c_shape_mesh()
    elif mesh is None and shape == "bunny":
        base = bunny_like_mesh()
    elif mesh is None and shape == "letter_a":
        base = block_letter_mesh("A")
    elif mesh is None:
        base = trimesh.creation.torus(0.25, 0.09, major_sections=48, minor_sections=24)  # ring in the x-y plane
    else:
        base = load_mesh(mesh).copy()
    base.apply_translation(np.array([0.5, 0.5, 0.5]) - base.bounds.mean(axis=0))
    centre = base.bounds.mean(axis=0)

    def pose(shift, angle):
        about = tf.rotation_matrix(angle, [0, 1, 0], point=centre)
        return tf.concatenate_matrices(tf.translation_matrix(shift), about)

    times = duration * np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
    poses = [pose([0, 0, 0], 0.0), pose([0.4 * travel, 0.3, 0.0], 0.5 * turn), pose([0.9 * travel, 0.3, 0.0], turn),
             pose([1.0 * travel, 0.0, 0.0], turn)]
    domain_lo, domain_hi = np.zeros(3), np.array([1.0 + travel, 1.5, 1.0])
    targets = [(float(t), base.copy().apply_transform(m)) for t, m in zip(times, poses)]
    for k, (t, m) in enumerate(targets):  # the object, where the key-frames put it, must fit the box
        gap = _validate.distance_outside(m.vertices, domain_lo, domain_hi)
        if gap.max() > 1e-9:  # its particles would start in the wall
            size = " x ".join(f"{e:.3g}" for e in base.extents)
            what = f"{mesh!r}" if isinstance(mesh, (str, os.PathLike)) else "the mesh"
            raise ValueError(
                f"mesh: {what} is {size} m; centred at (0.5, 0.5, 0.5) and moved by key-frame {k} (t = {t:g} s) "
                f"it reaches {gap.max():.3g} m outside the walled domain {_validate.box_text(domain_lo, domain_hi)}; "
                "scale it down: the object must fit the box at every key-frame")
    # a built-in shape too small for dx is dx's fault; a mesh the user gave is named as the mesh
    with _validate.renamed(spacing="dx", **({} if mesh is not None else {"mesh": "dx"})):
        pts = fill_mesh(base, dx)
    keys = KeyframedSkeleton(list(zip(times, poses)), interpolation=interpolation, base=base,
                             builder=builder, levels=levels, up_axis="y", minor_points=minor_points,
                             minor_spacing=minor_spacing)
    name = OBJECT_SCENE_NAMES[shape] if mesh is None else "keyframed_object"
    scene = Scene(dim=3, dx=dx, positions=pts, domain_lo=domain_lo, domain_hi=domain_hi, walls="box",
                  expected_max_speed=2.0, name=name)
    params = FluidParams(gravity=(0.0, -9.81, 0.0), initial_pressure="zero")
    control = {"mode": "object", "gravity_reduction": gravity_reduction, "follow_rotation": follow_rotation}

    return ControlledExample(name, scene, params, keys, control, [], duration + 0.5, 1.0 / 24.0,
                             len(pts), base, targets)


@contextlib.contextmanager
def _stage_errors(key: str):
    """A stage's error (it names the file and the prim) reported against the scene key ``key``."""
    from .stage import StageError

    try:
        yield
    except StageError as err:
        raise ValueError(f"{key}: {err}") from None


def _stage(stage, key: str):
    """The :class:`~skelsph_warp.stage.ShotStage` a ``*_prim`` argument reads."""
    if stage is None:
        raise ValueError(f"{key}: needs a stage (a scene file's top-level stage = \"layout.usda\")")
    from .stage import ShotStage

    return stage if isinstance(stage, ShotStage) else ShotStage(stage)


#: the walled box of the key-framed object scenes [m]
OBJECT_DOMAIN = (np.zeros(3), np.array([2.0, 1.5, 1.0]))


def _staged_object(st, prim: str, mesh, dx, levels, duration, interpolation, builder, gravity_reduction,
                   follow_rotation, minor_points, minor_spacing) -> ControlledExample:
    """keyframed_object_scene with the object and its key-frames from a stage prim."""
    kind = st.type_name(prim)
    deforming = kind == "Mesh" and st.is_deforming(prim)
    if deforming:
        if mesh is not None:
            raise ValueError(f"mesh: {prim} is a deforming Mesh: its own points are the object (leave mesh out)")
        times, points = st.point_samples(prim)
        _, faces = st.local_mesh(prim)
        items = [trimesh.Trimesh(vertices=p, faces=faces, process=False) for p in points]
        base = items[0]
        keys = [(float(t), m) for t, m in zip(times, items)]
        targets = [(float(t), m.copy()) for t, m in keys]
    else:
        times, mats = st.xform_samples(prim)
        if kind == "Mesh":
            if mesh is not None:
                raise ValueError(f"mesh: {prim} is a Mesh: it is the object (leave mesh out)")
            v, f = st.mesh(prim, time=float(times[0]))
            base = trimesh.Trimesh(vertices=v, faces=f, process=False)
        else:
            if mesh is None:
                raise ValueError(f"mesh: guide_prim {prim} is a {kind}: give the mesh it moves (mesh = \"file.obj\", "
                                 "in the prim's own frame) or point guide_prim at a Mesh")
            base = load_mesh(mesh).copy()
            base.apply_transform(mats[0])
        first = np.linalg.inv(mats[0])
        poses = [m @ first for m in mats]  # the object at t0 (base) moved to each sample
        keys = [(float(t), p) for t, p in zip(times, poses)]
        targets = [(float(t), base.copy().apply_transform(p)) for t, p in keys]
    domain_lo, domain_hi = OBJECT_DOMAIN
    for k, (t, m) in enumerate(targets):
        gap = _validate.distance_outside(m.vertices, domain_lo, domain_hi)
        if gap.max() > 1e-9:
            raise ValueError(f"guide_prim: {prim} at t = {t:g} s (sample {k}) reaches {gap.max():.3g} m outside the "
                             f"walled domain {_validate.box_text(domain_lo, domain_hi)} [m, y up]")
    with _validate.renamed(spacing="dx"):
        pts = fill_mesh(base, dx)
    if len(keys) == 1:  # a static prim: the object holds still
        keys.append((keys[0][0] + duration, keys[0][1]))
    skel = KeyframedSkeleton(keys, interpolation=interpolation, base=None if deforming else base, builder=builder,
                             levels=levels, up_axis="y", minor_points=minor_points, minor_spacing=minor_spacing)
    scene = Scene(dim=3, dx=dx, positions=pts, domain_lo=domain_lo, domain_hi=domain_hi, walls="box",
                  expected_max_speed=2.0, name="keyframed_object")
    params = FluidParams(gravity=(0.0, -9.81, 0.0), initial_pressure="zero")
    control = {"mode": "object", "gravity_reduction": gravity_reduction, "follow_rotation": follow_rotation}
    end = max(duration, float(times[-1]))
    return ControlledExample("keyframed_object", scene, params, skel, control, [], end + 0.5, 1.0 / 24.0,
                             len(pts), base, targets)


#: built-in vertex animations of :func:`deforming_object_scene` (``motion=...``)
DEFORMATIONS = ("bend", "stretch")


def _vertex_keys(keyframes) -> tuple[np.ndarray, np.ndarray]:
    """``(times (n,), vertices (n, V, 3))`` from an .npz file (arrays ``times`` and ``vertices``)."""
    path = os.fspath(keyframes)
    if not os.path.isfile(path):
        raise ValueError(f"keyframes: no such file {path!r} (an .npz with arrays 'times' and 'vertices')")
    try:
        with np.load(path) as data:
            missing = [k for k in ("times", "vertices") if k not in data.files]
            if missing:
                raise ValueError(f"keyframes: {path!r} lacks the array(s) {', '.join(missing)} (it has "
                                 f"{', '.join(data.files) or 'none'})")
            times, verts = np.asarray(data["times"], dtype=np.float64), np.asarray(data["vertices"], np.float64)
    except (OSError, EOFError) as err:
        raise ValueError(f"keyframes: {path!r} is not a readable .npz file ({err})") from None
    if times.ndim != 1 or verts.ndim != 3 or verts.shape[0] != len(times) or verts.shape[2] != 3:
        raise ValueError(f"keyframes: {path!r}: expected times (n,) and vertices (n, V, 3), got {times.shape} and "
                         f"{verts.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(verts))):
        raise ValueError(f"keyframes: {path!r} holds non-finite times or vertices")
    return times, verts


def deforming_object_scene(dx: float = 0.03, mesh=None, keyframes=None, motion: str = "bend",
                           amount: float = 1.0, duration: float = 2.0, levels: int = 8,
                           interpolation: str = "catmull-rom", minor_points: bool = True,
                           minor_spacing: float | None = DEFAULT_MEDIAL_SPACING,
                           gravity_reduction: float = 1.0, correspondence: str = "vertices") -> ControlledExample:
    """Fluid formed as a mesh that deforms through vertex-animated key-frames (object guiding of a
    deforming shape: a Reeb graph and level contours per key, nodes and minor control points in
    correspondence across keys, :class:`~skelsph_warp.skeleton.KeyframedSkeleton` with mesh keys).

    The guide is one mesh and its vertex positions at each key (constant topology):

    - ``mesh`` and ``keyframes`` given: ``mesh`` (any file :func:`~skelsph_warp.skeleton.load_mesh`
      reads) gives the faces, ``keyframes`` an .npz with ``times`` (n,) [s] and ``vertices``
      (n, V, 3) [m], V the mesh's vertex count (scene-file keys ``mesh`` and ``keyframes``,
      paths relative to the scene file); the fluid fills the first key's shape, which must lie
      in the box (0, 0, 0)-(1.5, 1.5, 1) [m] at every key;
    - neither: the built-in C column (:func:`~skelsph_warp.skeleton.c_column_mesh`, 0.5 m tall,
      centred at (0.6, 0.5, 0.5)) animated by ``motion``: ``"bend"`` bends it towards +x by
      ``amount`` rad (default 1 rad, 57 degrees) at the last key, ``"stretch"`` stretches it
      along y to ``1 + 0.5 amount`` times its height at constant volume; three keys at 0,
      duration / 2 and duration.

    Args:
        dx: particle spacing [m] (0.03: ~840 particles for the column; 0.02: ~2.8k).
        levels: levels of each key's height Reeb graph (along y).
        minor_points: minor control points of each key's level contours as nodes, matched to the
            first key's (:func:`~skelsph_warp.skeleton.keyframes.matched_minor_nodes`).
        interpolation, minor_spacing, gravity_reduction: as :func:`keyframed_object_scene`.
        correspondence: ``"vertices"`` (default): the first key's skeleton carried on the mesh's
            vertices (:func:`~skelsph_warp.skeleton.keyframes.carried_skeletons`), nodes staying
            with their material; ``"levels"``: each key's own Reeb graph, nodes matched level by
            level (the thesis' key-frame matching), which a bend tilts through the material.
            Measured against each other in docs/adaptive_kernels.md ("Deforming key-frames":
            on the bend 0.93 / 0.91 of the fluid inside the key mesh against 0.80 / 0.66).

    The control takes its defaults: the reach from each key's contours (interpolated between
    keys), the rule's contour scale, the key-frames' motion fed forward.
    """
    dx = _validate.length("dx", dx)
    duration = _validate.positive("duration", duration, hi=MAX_DURATION)
    gravity_reduction = _validate.in_range("gravity_reduction", gravity_reduction, 0.0, 1.0)
    from .skeleton import bend_vertices, c_column_mesh, stretch_vertices

    if (mesh is None) != (keyframes is None):
        raise ValueError("keyframes: give both mesh and keyframes (an .npz of per-key vertices), or neither for the "
                         "built-in column")
    if mesh is None:
        _validate.choice("motion", motion, DEFORMATIONS)
        amount = _validate.in_range("amount", amount, -3.0, 3.0)
        base = c_column_mesh()
        base.apply_translation(np.array([0.6, 0.5, 0.5]) - base.bounds.mean(axis=0))
        times = duration * np.array([0.0, 0.5, 1.0])
        if motion == "bend":
            shapes = [bend_vertices(base.vertices - [0.6, 0.5, 0.5], f * amount) + [0.6, 0.5, 0.5] for f in (0.0, 0.5, 1.0)]
        else:
            shapes = [stretch_vertices(base.vertices, 1.0 + 0.5 * f * amount) for f in (0.0, 0.5, 1.0)]
        faces = np.asarray(base.faces)
        name = f"deforming_{motion}"
    else:
        base = load_mesh(mesh)
        times, shapes = _vertex_keys(keyframes)
        if shapes.shape[1] != len(base.vertices):
            raise ValueError(f"keyframes: {shapes.shape[1]} vertices per key, the mesh {mesh!r} has "
                             f"{len(base.vertices)} (a vertex animation keeps the mesh's topology)")
        faces = np.asarray(base.faces)
        name = "deforming_object"
    domain_lo, domain_hi = np.zeros(3), np.array([1.5, 1.5, 1.0])
    targets = []
    for k, (t, v) in enumerate(zip(times, shapes)):
        m = trimesh.Trimesh(np.asarray(v, dtype=np.float64), faces, process=False)
        gap = _validate.distance_outside(m.vertices, domain_lo, domain_hi)
        if gap.max() > 1e-9:
            raise ValueError(f"keyframes: key {k} (t = {float(t):g} s) reaches {gap.max():.3g} m outside the walled "
                             f"domain {_validate.box_text(domain_lo, domain_hi)}")
        targets.append((float(t), m))
    with _validate.renamed(spacing="dx"):
        pts = fill_mesh(targets[0][1], dx)
    keys = KeyframedSkeleton(targets, interpolation=interpolation, levels=levels, up_axis="y",
                             minor_points=minor_points, minor_spacing=minor_spacing, correspondence=correspondence)
    scene = Scene(dim=3, dx=dx, positions=pts, domain_lo=domain_lo, domain_hi=domain_hi, walls="box",
                  expected_max_speed=2.0, name=name)
    params = FluidParams(gravity=(0.0, -9.81, 0.0), initial_pressure="zero")
    control = {"mode": "object", "gravity_reduction": gravity_reduction}
    return ControlledExample(name, scene, params, keys, control, [], float(times[-1]) + 0.5, 1.0 / 24.0,
                             len(pts), targets[0][1], targets)
