# SPDX-License-Identifier: Apache-2.0
"""Scene files: TOML or JSON descriptions of a run, validated on load.

A scene file has up to six tables and an array of collider tables; only ``[scene]`` (with its
``builder``) is required::

    name = "my_shot"                 # label (default: the file's stem)
    description = "..."
    stage = "layout.usda"            # USD stage the collider prims come from (relative to the file)

    [scene]                          # what to simulate: a builder and its arguments
    builder = "dam_break"            # see skelsph_warp.builders.BUILDERS
    a = 0.146                        # ... the builder's keyword arguments
    dim = 2

    [fluid]                          # skelsph_warp.solver.FluidParams fields
    [adaptive]                       # skelsph_warp.adaptive.AdaptiveSmoothing arguments
    [control]                        # skelsph_warp.control.SkeletalControl arguments
    [output]                         # path, frames, end_time, fps, up_axis, meters_per_unit,
                                     # frames_per_chunk, resume, surface, surface_cube_size,
                                     # surface_iso, surface_smoothing
    [run]                            # device, settle, settle_damping
    [[collider]]                     # one per collider: name, mesh or prim, placement, motion
                                     # (skelsph_warp.collider_files; docs/colliders.md)

Every key is checked when the file is loaded: an unknown key is an error that names it and
suggests the nearest allowed one (``fluid.viscosty`` -> did you mean ``viscosity``), and a value
of the wrong type, outside its range or not among its allowed values is an error naming the
key and the file. Values left out take the scene builder's choice (fluid and control settings
of the skeleton scenes) or the documented default. JSON files use the same tables as objects;
there ``null`` means "the default".
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .fields import OPTIONAL_FIELDS
from .fields import check_names as check_field_names

__all__ = [
    "SceneConfig",
    "SceneFileError",
    "Option",
    "section_options",
    "list_options",
    "load_scene",
    "scene_from_dict",
    "builtin_scenes",
    "builtin_scene_path",
]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

from .errors import SkelsphError  # noqa: E402

SCENE_SUFFIXES = (".toml", ".json")
SCENES_DIR = Path(__file__).with_name("scenes")


class SceneFileError(SkelsphError, ValueError):
    """A scene file (or dict) that does not validate; the message names the file and the key."""


@dataclass(frozen=True)
class Option:
    """One scene-file key: accepted ``kinds`` (``number``, ``integer``, ``bool``, ``string``,
    ``array``, ``any``), its default, allowed ``choices``, an inclusive range ``[lo, hi]``
    (``lo_open``: lo itself excluded), allowed array ``lengths``, whether ``null`` / leaving
    it out means "the builder's choice" (``nullable``), and a one-line description."""

    kinds: tuple
    default: object
    doc: str
    choices: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    lengths: tuple | None = None
    nullable: bool = False

    def check(self, value, key: str, where: str = "value"):
        """``value`` checked against this key's kinds, range, choices and lengths; returns it
        normalised (numbers as float, integers as int). Raises a :class:`SceneFileError`
        ``"<where>: <key>: ..."``."""
        return _check(where, key, value, self.kinds, self.nullable, self)


FROM_CODE = object()  # an Option's default taken from the constructor the table configures

#: bounds of the shot's timing keys: at most 1e7 frames (115 hours at 24 fps), an end time of
#: 1e6 s, 1e4 frames per second (times and frame counts stay exact in float64 and int32)
MAX_FRAMES = 10_000_000
MAX_END_TIME = 1.0e6
MAX_FPS = 1.0e4


def _num(default, doc, lo=None, hi=None, lo_open=False, nullable=False):
    return Option(("number",), default, doc, lo=lo, hi=hi, lo_open=lo_open, nullable=nullable)


#: the largest integer key (an int32 kernel argument or count)
MAX_INTEGER = 2**31 - 1


def _int(default, doc, lo=None, nullable=False, hi=MAX_INTEGER):
    return Option(("integer",), default, doc, lo=lo, hi=hi, nullable=nullable)


def _choice(default, doc, choices, nullable=False):
    return Option(("string",), default, doc, choices=tuple(choices), nullable=nullable)


def _section_options() -> dict[str, dict[str, Option]]:
    # the allowed values come from the modules that use them, so the two cannot drift apart
    from .adaptive import CONTOUR_REFERENCES, DEFAULT_H_MIN_RATIO, MODES, PILOTS, READINGS
    from .kernels.forces import VISCOSITY_MODELS
    from .kernels.smoothing import KERNEL_NAMES
    from .solver import (DENSITY_MODES, EOS_NAMES, FLUID_LIMITS, MAX_SETTLE, NEIGHBOR_SEARCHES, PAIR_LANE_COUNTS,
                         WALL_SUMS, WALL_VELOCITIES)
    from .solver.model import AUTO_PAIR_LANES, PAIR_LANES_BELOW
    from .surface import DEFAULT_CUBE_FRACTION, SurfaceReconstructor

    try:
        from .control import (CONTROL_MODES, DEFAULT_RADIUS, LOW_PASS_FILTERS, MIN_RADII, REACHES,
                              VELOCITY_TARGETS)
    except ImportError:  # pragma: no cover - control needs nothing optional today
        CONTROL_MODES, LOW_PASS_FILTERS = ("object", "path"), ("grid", "gather")
        DEFAULT_RADIUS, VELOCITY_TARGETS = 4.0, ("auto", "field", "coarse")
        MIN_RADII, REACHES = ("tube", "support"), ("h0", "contour")

    pos = dict(lo=0.0, lo_open=True)
    fluid = {
        "kernel": _choice(FROM_CODE, "smoothing kernel", KERNEL_NAMES),
        "smoothing_ratio": _num(FROM_CODE, "h0/dx (default 1.2 cubic, 1.5 wendland)", nullable=True, **pos),
        "rest_density": _num(FROM_CODE, "rho0 [kg/m^d]", **pos),
        "eos": _choice(FROM_CODE, "equation of state, eq. (2.16) tait or (2.15) linear", EOS_NAMES),
        "gamma": _num(FROM_CODE, "Tait exponent", **pos),
        "sound_speed": _num(FROM_CODE, "c0 [m/s] (default 10x the scene's expected top speed)", nullable=True, **pos),
        "linear_stiffness": _num(FROM_CODE, "k of the linear EOS [m^2/s^2] (default c0^2)", nullable=True, **pos),
        "viscosity": _choice(FROM_CODE, "viscosity model", VISCOSITY_MODELS),
        "kinematic_viscosity": _num(FROM_CODE, "nu [m^2/s] for laminar viscosity", lo=0.0),
        "artificial_viscosity": _num(FROM_CODE, "Monaghan alpha for artificial viscosity", lo=0.0),
        "smagorinsky_constant": _num(FROM_CODE, "C_s of the laminar_sps eddy viscosity (C_s dx)^2 |S|", lo=0.0, lo_open=True,
                                     hi=1.0),
        "gravity": Option(("array",), FROM_CODE, "gravity [m/s^2], y up (2 or 3 numbers)", lengths=(2, 3)),
        "clamp_negative_pressure": Option(("bool",), FROM_CODE, "clamp p >= 0 at the free surface"),
        "cfl": _num(FROM_CODE, "Courant factor of the time step", lo=1e-6, hi=1.0),
        "force_factor": _num(FROM_CODE, "force factor of the time step", lo=1e-6, hi=1.0),
        "viscous_factor": _num(FROM_CODE, "viscous factor of the time step", lo=1e-6, hi=1.0),
        "max_dt": _num(FROM_CODE, "cap on the sub-step [s]", nullable=True, **pos),
        "initial_pressure": _choice(FROM_CODE, "initial pressure of the fluid at rest", ("hydrostatic", "zero")),
        "gravity_ramp": _num(FROM_CODE, "gravity ramp-up time [s] (0: full g from t = 0)", lo=0.0),
        "neighbor_search": _choice(FROM_CODE, "pair-pass neighbour search", NEIGHBOR_SEARCHES),
        "density": _choice(FROM_CODE, "summation (eq. 2.4, own pass) or continuity (eq. 2.18, one pair pass "
                           "per step)", DENSITY_MODES),
        "density_diffusion": _num(FROM_CODE, "continuity: delta of the delta-SPH diffusion", lo=0.0),
        "density_reinit_every": _int(FROM_CODE, "continuity: Shepard re-initialisation every n sub-steps "
                                     "(0: first only)", lo=0),
        "calibrate_pressure_gradient": Option(("bool",), FROM_CODE, "divide the pressure force by the rest "
                                              "lattice's gradient moment M (exact hydrostatic pressure)"),
        "wall_velocity": _choice(FROM_CODE, "what the viscous term sees of a wall: rest, or no_slip (the fluid's "
                                 "velocity mirrored, Adami et al. 2012)", WALL_VELOCITIES),
        "wall_sums": _choice(FROM_CODE, "how the walls' pressure sums are made: auto (gather on CUDA, scatter on "
                             "the CPU), gather, scatter", WALL_SUMS),
        "pair_lanes": Option(("integer", "string"), FROM_CODE, "lanes per particle of the fixed-h summation pair "
                             f"passes: auto ({AUTO_PAIR_LANES} on CUDA below {PAIR_LANES_BELOW:,} particles, else 1) "
                             f"or one of {', '.join(map(str, PAIR_LANE_COUNTS))}",
                             choices=("auto",), lo=1, hi=max(PAIR_LANE_COUNTS)),
        "fast_math": Option(("bool",), FROM_CODE, "CUDA: approximate division, square root and pow in the cell "
                            "pair passes (the CPU ignores it)"),
        "row_subcells": _int(FROM_CODE, "fixed-h pair passes: rows trimmed by whole cells (1) or by half-cells "
                             "along the rows' axis (2: fewer candidates); null: 2 in 3D, 1 in 2D or on the "
                             "HashGrid", lo=1, hi=2, nullable=True),
        "thin_walls": Option(("bool",), FROM_CODE, "colliders: a wall particle sees only the fluid on its side of "
                             "the surface (no pressure through a wall thinner than the support)"),
        "collider_safety_net": Option(("bool",), FROM_CODE, "colliders: put a particle that crossed into a collider "
                                      "back on its surface after each sub-step (Coulomb friction)"),
        "active_wall_list": Option(("bool", "string"), FROM_CODE, "the walls' gathers over a per-sub-step list of the "
                                   "wall particles with fluid within reach instead of over all (same results); auto: "
                                   "where they run several lanes per wall particle", choices=("auto",)),
    }
    for key, (lo, hi) in FLUID_LIMITS.items():  # the same bounds FluidParams applies
        if fluid[key].kinds == ("number",):
            fluid[key] = dataclasses.replace(fluid[key], lo=lo, lo_open=lo == 0.0 and fluid[key].lo_open, hi=hi)
        elif fluid[key].kinds == ("integer",):
            fluid[key] = dataclasses.replace(fluid[key], lo=lo, hi=hi)
    adaptive = {
        "mode": _choice(FROM_CODE, "where kernel lengths adapt: none, all (AKDE), skeletal (thesis 4.4), sparse",
                        MODES),
        "k": _num(FROM_CODE, "scaling factor k of lambda (eq. 2.20) and w_d (eq. 4.4)", **pos),
        "alpha": _num(FROM_CODE, "sensitivity alpha (eq. 2.20)", lo=0.0, hi=1.0),
        "h_min_ratio": _num(FROM_CODE, "lower bound of adapted h, in units of h0 (default per mode: "
                            + ", ".join(f"{m} {v}" for m, v in DEFAULT_H_MIN_RATIO.items() if m != "none") + ")",
                            nullable=True, **pos),
        "h_max_ratio": _num(FROM_CODE, "upper bound of adapted h, in units of h0", **pos),
        "every": _int(FROM_CODE, "adapt every n-th sub-step", lo=1),
        "sparse_neighbors": _int(FROM_CODE, "mode sparse: adapt particles with fewer neighbours", lo=1, nullable=True),
        "sparse_density_fraction": _num(FROM_CODE, "mode sparse: adapt below this fraction of the mean density",
                                        nullable=True, **pos),
        "pilot": _choice(FROM_CODE, "modes all, sparse: AKDE pilot density, density (eq. 2.19 at h0) or knn "
                         "(from the distance to the K-th nearest neighbour)", PILOTS),
        "pilot_neighbors": _int(FROM_CODE, "pilot knn: K, 1 to 64", lo=1),
        "far_marks": Option(("bool",), FROM_CODE, "flag the cells lengths other than h0 reach and keep the rest on "
                            "the fixed-h traversal (default: on in modes skeletal and sparse)", nullable=True),
        "relaxation": _num(FROM_CODE, "mode skeletal: beta of h <- h + beta (h_new - h), in (0, 1]",
                           lo=0.0, lo_open=True, hi=1.0),
        "reading": _choice(FROM_CODE, "mode skeletal: eq. 4.6 read as product (w_r w_d h) or sum ((w_r + w_d) h)",
                           READINGS),
        "contour_reference": _choice(FROM_CODE, "mode skeletal: contour distances from the "
                                     "circle of radius kappa*h (support) or h", CONTOUR_REFERENCES),
        "contour_band": _num(FROM_CODE, "mode skeletal: adapt only from contour points within this fraction of "
                             "kappa*h of the circumference (thesis 6.2; default: all points)", nullable=True, **pos),
    }
    control = {
        "mode": _choice(FROM_CODE, "object or path guiding (default: the scene's)", CONTROL_MODES, nullable=True),
        "stiffness": _num(FROM_CODE, "k_a, attraction to the target [1/s^2]", lo=0.0),
        "damping": _num(FROM_CODE, "k_v, velocity term [1/s] (default 2 sqrt(k_a))", lo=0.0, nullable=True),
        "radius": _num(FROM_CODE, "reach h0: control radius in units of h0 (not the adapted h; default "
                       f"{DEFAULT_RADIUS:g})", nullable=True, **pos),
        "min_radius": Option(("number", "string"), FROM_CODE, "floor of the control radius [m], \"tube\" "
                             "(2x tube radius, default of reach h0) or \"support\" (kappa h0, default of reach "
                             "contour)", choices=MIN_RADII, lo=0.0, nullable=True),
        "reach": _choice(FROM_CODE, "control radius from h0 (radius), from each node's contour extent "
                         "(contour_scale) or auto (the contours where every node has one; the default)",
                         REACHES + ("auto",)),
        "contour_scale": Option(("number", "string"), FROM_CODE, "reach contour: control radius in units of the "
                                "contour extent, or \"auto\" (the rule on each node's extent and node spacing; "
                                "the default)", choices=("auto",), nullable=True, **pos),
        "velocity_target": _choice(FROM_CODE, "object guiding: the velocity term against the key-frames' velocity "
                                   "field with their acceleration fed forward (field) or the plain coarse velocity "
                                   "(coarse); auto: field for object guiding with the grid low pass",
                                   VELOCITY_TARGETS),
        "match_pull": Option(("bool",), FROM_CODE, "path guiding with the contour reach: raise k_a per node to the "
                             "default band's pull just past the tube"),
        "coarse_scale": _num(FROM_CODE, "coarse-velocity filter radius, in units of h0", **pos),
        "low_pass": _choice(FROM_CODE, "coarse velocity v~: grid (hashed node grid, O(1) a particle) or gather "
                            "(exact, over coarse_scale h0)", LOW_PASS_FILTERS),
        "flow_speed": _num(FROM_CODE, "path guiding: flow speed along the path [m/s]", lo=0.0),
        "capture_radius": _num(FROM_CODE, "path guiding: node capture distance [m]", nullable=True, **pos),
        "arrival_distance": _num(FROM_CODE, "path guiding: slow-down distance before a sink [m]", lo=0.0, nullable=True),
        "gravity_reduction": _num(FROM_CODE, "fraction of gravity cancelled near nodes", lo=0.0, hi=1.0),
        "sink_volume": _num(FROM_CODE, "path guiding: fluid volume the path's end gathers [m^3]", nullable=True, **pos),
        "follow_rotation": Option(("bool",), FROM_CODE, "object guiding: control regions turn with key-framed rotation"),
        "max_acceleration": _num(FROM_CODE, "cap on the control acceleration [m/s^2]", nullable=True, **pos),
        "flag_particles": Option(("bool",), FROM_CODE, "write the skeletal flag of the skeletal particles"),
    }
    output = {
        "path": Option(("string",), None, "USD cache to write (default out/<name>.usdc)", nullable=True),
        "frames": _int(None, "frames to write (default: the scene's duration, else 48)", lo=1, nullable=True,
                       hi=MAX_FRAMES),
        "end_time": _num(None, "time of the last frame [s]; frames = ceil(end_time * fps) + 1 (give this or frames)",
                         lo=0.0, hi=MAX_END_TIME, nullable=True),
        "fps": _num(None, "frames per second of time codes: frame k is at time code k, t = k / fps "
                    "(default: the scene's, else 24)", nullable=True, hi=MAX_FPS, **pos),
        "up_axis": _choice(FROM_CODE, "stage upAxis; Z rotates the y-up data +90 deg about x so the shot stands "
                           "upright", ("Y", "Z")),
        "resume": Option(("bool",), True, "keep the state after each frame beside the cache (OUT.frames/resume.npz) "
                         "so skelsph run --resume can continue a stopped run"),
        "meters_per_unit": _num(FROM_CODE, "stage metersPerUnit; lengths are divided by it", hi=1.0e6, **pos),
        "frames_per_chunk": _int(FROM_CODE, "frames per value-clip file", lo=1, hi=MAX_FRAMES),
        "surface": Option(("bool",), False, "write a liquid surface mesh per frame (3D; CLI --surface)"),
        "fields": Option(("any",), [], "optional per-particle fields to write, from "
                         f"{', '.join(OPTIONAL_FIELDS)} (skelsph_warp.fields)"),
        "start_frame": _int(0, "time code of frame 0 (e.g. 1001): frame k is written at start_frame + k", lo=0),
        "layer": Option(("bool",), False, "also write OUT.layer.usda: the scene's stage with the cache sublayered "
                        "over it (needs a top-level stage; CLI --layer)"),
    }
    # the liquid surface (skelsph_warp.surface.SurfaceReconstructor), a /World/Surface mesh per frame
    surface = {
        "surface_cube_size": _num(FROM_CODE, f"surface grid spacing [m] (default {DEFAULT_CUBE_FRACTION:g} dx)",
                                  nullable=True, **pos),
        "surface_iso": _num(FROM_CODE, "colour-field level of the surface, in (0, 1)", lo=0.0, hi=1.0, lo_open=True),
        "surface_smoothing": _num(FROM_CODE, "surface splat length in units of each particle's h", **pos),
        "surface_grid_budget": _int(FROM_CODE, "device memory a frame's surface grid may use [B]; a larger grid "
                                    "is meshed block by block", lo=1, hi=2**62),
    }
    run = {
        "device": Option(("string",), "auto", "Warp device: auto (cuda:0 if present), cpu, cuda, cuda:N"),
        "settle": _num(0.0, "damped settling time before frame 0 [s] (resting bodies)", lo=0.0, hi=MAX_SETTLE),
        "settle_damping": _num(FROM_CODE, "velocity damping per sub-step while settling", lo=0.0, hi=1.0),
    }
    from .adaptive import AdaptiveSmoothing
    from .control import SkeletalControl
    from .plugins import user_plugins
    from .solver import FluidParams, Simulation
    from .usd import UsdCacheWriter

    # the documented defaults are the constructors' own (the objects each table configures)
    tables = {
        "fluid": _defaults_from_code(fluid, FluidParams),
        "adaptive": _defaults_from_code(adaptive, AdaptiveSmoothing),
        "control": _defaults_from_code(control, SkeletalControl),
        "output": {**_defaults_from_code(output, UsdCacheWriter),
                   **_defaults_from_code(surface, SurfaceReconstructor, {k: k[len("surface_"):] for k in surface})},
        "run": _defaults_from_code(run, Simulation.settle, {"settle_damping": "damping"}),
    }
    tables.update({name: _plugin_options(spec) for name, spec in user_plugins().items()})
    return tables


def _plugin_options(spec) -> dict[str, Option]:
    """A registered plug-in's table (skelsph_warp.plugins): its class's keyword arguments, any
    value (its constructor checks them), its own defaults."""
    return {key: Option(("any",), default, f"{spec.cls.__qualname__}({key}=...)", nullable=default is None)
            for key, default in spec.defaults().items()}


def top_level() -> tuple[str, ...]:
    """The top-level keys a scene file may have: :data:`TOP_LEVEL` and the tables of the
    plug-ins registered in :mod:`skelsph_warp.plugins`."""
    from .plugins import user_plugins

    return TOP_LEVEL + tuple(user_plugins())


def code_defaults(target) -> dict:
    """Parameter name -> default of a dataclass's fields or a callable's signature (tuples as
    lists, the scene-file form); parameters without a default are left out."""
    if dataclasses.is_dataclass(target):
        out = {}
        for f in dataclasses.fields(target):
            if f.default is not dataclasses.MISSING:
                out[f.name] = f.default
            elif f.default_factory is not dataclasses.MISSING:
                out[f.name] = f.default_factory()
    else:
        out = {name: p.default for name, p in inspect.signature(target).parameters.items()
               if p.default is not inspect.Parameter.empty}
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def _defaults_from_code(options: dict, target, renamed: dict | None = None) -> dict:
    """``options`` with every ``FROM_CODE`` default replaced by ``target``'s own default."""
    defaults = code_defaults(target)
    out = {}
    for key, opt in options.items():
        if opt.default is FROM_CODE:
            name = (renamed or {}).get(key, key)
            if name not in defaults:  # pragma: no cover - a table key the code lacks is a bug here
                raise RuntimeError(f"{key}: documented as the default of {target.__qualname__}.{name}, which has none")
            opt = dataclasses.replace(opt, default=defaults[name])
        out[key] = opt
    return out


@functools.lru_cache(maxsize=None)
def section_options() -> dict[str, dict[str, Option]]:
    """Section name -> key -> :class:`Option` for every table except ``[scene]`` (whose keys
    are the chosen builder's arguments, :func:`skelsph_warp.builders.builder_arguments`).
    The defaults are read from the constructors each table configures (``FluidParams``,
    ``AdaptiveSmoothing``, ``SkeletalControl``, ``UsdCacheWriter``, ``Simulation.settle``), so
    the documented and the used default cannot differ. Built on first use: it imports the
    solver (and Warp) for the allowed values."""
    return _section_options()


TOP_LEVEL = ("name", "description", "stage", "scene", "fluid", "adaptive", "control", "output", "run", "collider",
             "emitter", "sink")
#: the tables SceneConfig holds as fields (a registered plug-in's table is in SceneConfig.plugins)
_SECTIONS = ("fluid", "adaptive", "control", "output", "run")

def list_options() -> dict[str, dict[str, Option]]:
    """Keys of the ``[[emitter]]`` and ``[[sink]]`` tables (skelsph_warp.emitters)."""
    from .emitters import DEFAULT_CLEARANCE, EMITTER_KINDS, SINK_KINDS

    vec = dict(lengths=(2, 3))
    shape = {
        "mesh": Option(("string",), None, "mesh file (a path relative to the scene file)", nullable=True),
        "prim": Option(("string",), None, "a Mesh prim of the stage (e.g. /World/Spout)", nullable=True),
        "lo": Option(("array",), None, "box: lower corner [m]", nullable=True, **vec),
        "hi": Option(("array",), None, "box: upper corner [m]", nullable=True, **vec),
        "start": _num(0.0, "from this time [s]"),
        "end": _num(None, "until this time [s] (default: the whole shot)", nullable=True),
    }
    emitter = {
        "kind": _choice("nozzle", "nozzle, box, mesh_volume or mesh_surface", EMITTER_KINDS),
        "position": Option(("array",), None, "nozzle: centre of its exit disc [m]", nullable=True, **vec),
        "direction": Option(("array",), None, "nozzle: axis (default: along velocity)", nullable=True, **vec),
        "radius": _num(0.0, "nozzle: disc radius [m]", lo=0.0),
        "rate_volume": _num(None, "fluid volume per second [m^3/s] (give this or rate_particles)", nullable=True,
                            lo=0.0, lo_open=True),
        "rate_particles": _num(None, "particles per second [1/s]", nullable=True, lo=0.0, lo_open=True),
        "velocity": Option(("array",), None, "velocity of the emitted particles [m/s] (nozzle: its exit "
                           "velocity)", nullable=True, **vec),
        "clearance": _num(DEFAULT_CLEARANCE, "least distance to fluid already there, in units of dx", lo=1e-6,
                          hi=1.0),
        **shape,
    }
    sink = {"kind": _choice("box", "box or mesh", SINK_KINDS), **shape}
    return {"emitter": emitter, "sink": sink}


def _check_list(where: str, name: str, value, source) -> list:
    """The ``[[name]]`` tables: each validated against :func:`list_options`, files resolved."""
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise SceneFileError(f"{where}: {name}: expected tables ([[{name}]]), got {_type_name(value)}")
    options = list_options()[name]
    out = []
    for i, table in enumerate(value):
        key = f"{name}[{i}]"
        checked = check_table(where, key, table, options, {"mesh": lambda path: _resolved(path, source)})
        kind = checked.get("kind", options["kind"].default)
        need = {"nozzle": ("position",), "box": ("lo", "hi")}.get(kind, ())
        for k in need:
            if k not in checked:
                raise SceneFileError(f"{where}: {key}.{k}: a {kind} {name} needs it")
        if kind.startswith("mesh") and ("mesh" in checked) == ("prim" in checked):
            raise SceneFileError(f"{where}: {key}: a {kind} {name} needs one of mesh = \"file\" or prim = \"/World/...\"")
        if name == "emitter" and ("rate_volume" in checked) == ("rate_particles" in checked) and kind != "nozzle":
            raise SceneFileError(f"{where}: {key}.rate_volume: give exactly one of rate_volume [m^3/s] or "
                                 "rate_particles [1/s]")
        if "end" in checked and checked["end"] <= checked.get("start", 0.0):
            raise SceneFileError(f"{where}: {key}.end: must be after start ({checked.get('start', 0.0):g} s), "
                                 f"got {checked['end']:g}")
        out.append(checked)
    return out


@dataclass
class SceneConfig:
    """A validated scene description. Sections hold only the keys that were given;
    :meth:`get` falls back to the documented default.

    Attributes:
        name: label of the run (caches, progress).
        description: free text.
        builder: name of the scene builder (a key of ``skelsph_warp.builders.BUILDERS``).
        scene: the builder's keyword arguments.
        fluid, adaptive, control, output, run: the other tables (see :func:`section_options`).
        source: the file it came from, or None.
    """

    name: str
    builder: str
    scene: dict = field(default_factory=dict)
    fluid: dict = field(default_factory=dict)
    adaptive: dict = field(default_factory=dict)
    control: dict = field(default_factory=dict)
    output: dict = field(default_factory=dict)
    run: dict = field(default_factory=dict)
    description: str = ""
    source: Path | None = None
    origin: str | None = None  # how messages name it, when not just the file
    stage: str | None = None  # the scene's USD stage file (absolute path), or None
    colliders: list = field(default_factory=list)  # the checked [[collider]] tables
    emitters: list = field(default_factory=list)  # the checked [[emitter]] tables
    sinks: list = field(default_factory=list)  # the checked [[sink]] tables
    plugins: dict = field(default_factory=dict)  # name -> the checked table of a registered plug-in

    def get(self, section: str, key: str):
        """The value of ``section.key``: as given, else the documented default."""
        values = getattr(self, section) if section in _SECTIONS else self.plugins.get(section, {})
        if key in values:
            return values[key]
        return section_options()[section][key].default

    def to_dict(self) -> dict:
        """The description as a plain dict (what :func:`scene_from_dict` reads back)."""
        d = {"name": self.name}
        if self.description:
            d["description"] = self.description
        if self.stage is not None:
            d["stage"] = self.stage
        d["scene"] = {"builder": self.builder, **self.scene}
        for s in _SECTIONS:
            if getattr(self, s):
                d[s] = dict(getattr(self, s))
        if self.colliders:
            d["collider"] = [_plain(c) for c in self.colliders]
        if self.emitters:
            d["emitter"] = [dict(t) for t in self.emitters]
        if self.sinks:
            d["sink"] = [dict(t) for t in self.sinks]
        for name, table in self.plugins.items():
            d[name] = dict(table)
        return d

    def replace(self, where: str | None = None, **sections) -> "SceneConfig":
        """A copy with keys of some tables set, e.g. ``replace(output={"frames": 3})``;
        validated like a file (a value of ``None`` removes the key; ``output.frames`` and
        ``output.end_time`` replace each other unless both are given). ``where`` labels error
        messages (default: the source file, "with overrides")."""
        where = where or f"{self.source or 'scene config'} (with overrides)"
        d = self.to_dict()
        for section, values in sections.items():
            if section in ("name", "description", "stage", "collider", "emitter", "sink"):
                if values is None:
                    d.pop(section, None)
                else:
                    d[section] = values
                continue
            if section not in top_level():
                raise SceneFileError(_unknown(where, section, top_level()))
            if not isinstance(values, dict):
                raise SceneFileError(f"{where}: {section}: expected a dict of keys, got {type(values).__name__}")
            table = d.setdefault(section, {})
            if section == "output":  # a new frame count or end time replaces the other
                for one, other in (("frames", "end_time"), ("end_time", "frames")):
                    if values.get(one) is not None and other not in values:
                        table.pop(other, None)
            for k, v in values.items():
                if v is None:
                    table.pop(k, None)
                else:
                    table[k] = v
        return scene_from_dict(d, source=self.source, where=where)

    def collider_objects(self) -> list:
        """The scene file's colliders as :class:`~skelsph_warp.boundary.Collider` s (meshes read,
        stage prims resolved; :func:`skelsph_warp.collider_files.colliders_from_tables`).

        Raises:
            SceneFileError: a mesh or prim that does not make a collider (names the key)."""
        if not self.colliders:
            return []
        from .collider_files import colliders_from_tables

        try:
            return colliders_from_tables(self.colliders, self.stage, self._where())
        except ValueError as err:
            raise SceneFileError(str(err)) from None

    def _where(self) -> str:
        if self.origin:
            return self.origin
        return str(self.source) if self.source is not None else "scene config"


# -- validation ------------------------------------------------------------------------------


def _plain(table: dict) -> dict:
    """A checked collider table as scene-file data (nested tables copied)."""
    return {k: (dict(v) if isinstance(v, dict) else v) for k, v in table.items()}


def _unknown(where: str, key: str, allowed) -> str:
    """Message for an unknown key: the nearest allowed one, then the whole list."""
    leaf = key.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(leaf, list(allowed), n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return f"{where}: {key}: unknown key{hint} (allowed: {', '.join(allowed)})"


def _type_name(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


def _shown(value, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters for a one-line message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


_KIND_WORDS = {"number": "a number", "integer": "an integer", "bool": "true or false", "string": "a string",
               "array": "an array of numbers", "any": "a value"}


def _finite(value) -> bool:
    """A finite number, as a float (an integer beyond float's range is not)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _numeric_array(value) -> bool:
    """A (nested) list of finite numbers."""
    if isinstance(value, (list, tuple)):
        return all(_numeric_array(v) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool) and _finite(value)


def _check(where: str, key: str, value, kinds, nullable: bool, option: Option | None = None):
    """Validate one value; return it normalised (numbers as float, integers as int)."""
    if value is None:
        if nullable:
            return None
        raise SceneFileError(f"{where}: {key}: null is not allowed; expected {_KIND_WORDS[kinds[0]]}")
    for kind in kinds:
        if kind == "any":
            return value
        if kind == "bool" and isinstance(value, bool):
            return value
        if isinstance(value, bool):
            continue
        if kind == "integer" and isinstance(value, int):
            return _range(where, key, value, option)
        if kind == "number" and isinstance(value, (int, float)):
            if not _finite(value):
                raise SceneFileError(f"{where}: {key}: must be finite, got {_shown(value)}")
            return _range(where, key, float(value), option)
        if kind == "string" and isinstance(value, str):
            if option is not None and option.choices is not None and value not in option.choices:
                close = difflib.get_close_matches(value, list(option.choices), n=1, cutoff=0.6)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise SceneFileError(
                    f"{where}: {key}: unknown value {value!r}{hint} (allowed: {', '.join(option.choices)})"
                )
            return value
        if kind == "array" and isinstance(value, (list, tuple)):
            if not _numeric_array(value):
                raise SceneFileError(f"{where}: {key}: expected an array of finite numbers, got {_shown(value)}")
            if option is not None and option.lengths is not None and len(value) not in option.lengths:
                raise SceneFileError(
                    f"{where}: {key}: expected {' or '.join(map(str, option.lengths))} numbers, got {len(value)}"
                )
            return [float(v) if not isinstance(v, list) else v for v in value]
    want = " or ".join(_KIND_WORDS[k] for k in kinds)
    if option is not None and option.choices is not None and "string" in kinds:
        want += f" ({', '.join(map(repr, option.choices))})"
    raise SceneFileError(f"{where}: {key}: expected {want}, got {_type_name(value)} {_shown(value)}")


def _bound(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _range(where, key, v, option):
    if isinstance(v, float):  # every number goes to the device as float32 (or feeds one that does)
        from ._validate import float32_text

        why = float32_text(v)
        if why is not None:
            raise SceneFileError(f"{where}: {key}: {why}; got {v!r}")
    if option is None:
        return v
    if option.lo is not None and (v < option.lo or (option.lo_open and v == option.lo)):
        bound = f"> {_bound(option.lo)}" if option.lo_open else f">= {_bound(option.lo)}"
        raise SceneFileError(f"{where}: {key}: out of range, must be {bound}; got {v!r}")
    if option.hi is not None and v > option.hi:
        lo = "-inf" if option.lo is None else _bound(option.lo)
        raise SceneFileError(f"{where}: {key}: out of range, must be in {'(' if option.lo_open else '['}{lo}, "
                             f"{_bound(option.hi)}]; got {v!r}")
    return v


def _table(where: str, name: str, value) -> dict:
    if not isinstance(value, dict):
        raise SceneFileError(f"{where}: {name}: expected a table ([{name}]), got {_type_name(value)}")
    return value


def check_table(where: str, at: str, table: dict, options: dict, convert=None, also=()) -> dict:
    """One table's keys checked against ``options`` (key -> :class:`Option`, or anything with
    ``kinds`` and ``nullable``): an unknown key is refused naming the nearest known one (``also``:
    more keys the message lists), each value checked by its option and then, where ``convert``
    names the key, passed through ``convert[key](value)``; keys left null are dropped. ``at``
    prefixes the keys in messages (``"fluid"``, ``"emitter[0]"``)."""
    convert = convert or {}
    out = {}
    for key, value in table.items():
        if key not in options:
            raise SceneFileError(_unknown(where, f"{at}.{key}", tuple(also) + tuple(options)))
        opt = options[key]
        checked = _check(where, f"{at}.{key}", value, opt.kinds, opt.nullable, opt if isinstance(opt, Option) else None)
        if checked is not None and key in convert:
            checked = convert[key](checked)
        if checked is not None:
            out[key] = checked
    return out


def _resolved(path: str, source) -> str:
    """A file path a scene file names, relative ones from its folder (as given without a file)."""
    if source is None:
        return path
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else (Path(source).parent / p).resolve())


def _field_names(where: str, names) -> list:
    try:
        return list(check_field_names(f"{where}: output.fields", names))
    except ValueError as err:
        raise SceneFileError(str(err)) from None


def _check_section(where: str, section: str, values: dict) -> dict:
    convert = {"fields": lambda names: _field_names(where, names)} if section == "output" else None
    return check_table(where, section, values, section_options()[section], convert)


def _constructor_check(where: str, section: str, make, given=()):
    """Run a constructor for its own (cross-field) checks; its ValueError names the argument.
    Where that argument was left at its default but the message names one of the ``given``
    keys, the error is reported against the key the user wrote."""
    try:
        make()
    except ValueError as err:
        field, sep, rest = str(err).partition(":")
        if sep and field not in given:
            written = next((k for k in given if k in rest), None)
            if written is not None:
                raise SceneFileError(f"{where}: {section}.{written}: conflicts with the default {field}:{rest}") from None
        raise SceneFileError(f"{where}: {section}.{err}") from None


def scene_from_dict(data: dict, source=None, where: str | None = None) -> SceneConfig:
    """Validate a scene description (the tables of a scene file, as a dict).

    ``source``: the file it came from (relative mesh paths are taken from its folder);
    ``where``: how error messages name it (default the file, else "scene config").

    Raises:
        SceneFileError: naming the file and the bad key.
    """
    from .builders import BUILDERS, FILE_ARGUMENTS, builder_arguments

    source = None if source is None else Path(source)
    if where is None:
        where = str(source) if source is not None else "scene config"
    data = _table(where, "(top level)", data)
    allowed = top_level()
    for key in data:
        if key not in allowed:
            raise SceneFileError(_unknown(where, key, allowed))
    name = data.get("name", source.stem if source is not None else "scene")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise SceneFileError(f"{where}: {key}: expected a string, got {_type_name(value)} {_shown(value)}")
    if not name or any(c in name for c in "/\\") or name.startswith("."):
        raise SceneFileError(f"{where}: name: {name!r} must be a plain label (it names the output file)")

    if "scene" not in data:
        raise SceneFileError(f"{where}: scene: missing table [scene] with a builder (allowed: {', '.join(BUILDERS)})")
    scene = dict(_table(where, "scene", data["scene"]))
    if "builder" not in scene:
        raise SceneFileError(f"{where}: scene.builder: missing (allowed: {', '.join(BUILDERS)})")
    builder = scene.pop("builder")
    if not isinstance(builder, str):
        raise SceneFileError(f"{where}: scene.builder: expected a string, got {_type_name(builder)} {_shown(builder)}")
    if builder not in BUILDERS:
        close = difflib.get_close_matches(builder, list(BUILDERS), n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise SceneFileError(f"{where}: scene.builder: unknown builder {builder!r}{hint} (allowed: {', '.join(BUILDERS)})")
    args = builder_arguments(builder)
    files = {key: lambda path: _resolved(path, source) if isinstance(path, str) else path for key in FILE_ARGUMENTS}
    scene_args = check_table(where, "scene", scene, args, files, also=("builder",))

    tables = {}
    for section in _SECTIONS:
        tables[section] = _check_section(where, section, _table(where, section, data.get(section, {})))
    plugin_tables = {name: _check_section(where, name, _table(where, name, data[name]))
                     for name in allowed[len(TOP_LEVEL):] if name in data}
    stage = data.get("stage")
    if stage is not None:
        if not isinstance(stage, str) or not stage:
            raise SceneFileError(f"{where}: stage: expected a USD file path, got {_type_name(stage)} {_shown(stage)}")
        p = Path(stage).expanduser()
        if not p.is_absolute() and source is not None:
            p = (source.parent / p).resolve()
        if not p.is_file():
            raise SceneFileError(f"{where}: stage: file not found: {str(p)!r}")
        stage = str(p)
    colliders = []
    if data.get("collider") is not None:
        from .collider_files import resolve_collider_paths

        try:
            colliders = resolve_collider_paths(where, data["collider"], source)
        except ValueError as err:
            raise SceneFileError(str(err)) from None
        if any("prim" in c for c in colliders) and stage is None:
            k = next(i for i, c in enumerate(colliders) if "prim" in c)
            raise SceneFileError(f"{where}: collider[{k}].prim: a stage prim needs the scene's stage: add "
                                 "stage = \"layout.usda\" at the top of the scene file")

    _cross_checks(where, {**tables, **plugin_tables})
    emitters = _check_list(where, "emitter", data.get("emitter", []), source)
    sinks = _check_list(where, "sink", data.get("sink", []), source)
    for key, tables_ in (("emitter", emitters), ("sink", sinks)):
        for i, t in enumerate(tables_):
            if "prim" in t and stage is None:
                raise SceneFileError(f"{where}: {key}[{i}].prim: needs a top-level stage = \"layout.usda\" key "
                                     f"to read {t['prim']} from")
    if tables["output"].get("layer") and stage is None:
        raise SceneFileError(f"{where}: output.layer: needs a top-level stage = \"layout.usda\" key (the layer "
                             "sublayers the cache into that stage)")
    prim_args = [k for k in scene_args if k.endswith("_prim")]
    if prim_args and stage is None:
        raise SceneFileError(f"{where}: scene.{prim_args[0]}: needs a top-level stage = \"layout.usda\" key "
                             f"to read {scene_args[prim_args[0]]} from")
    origin = where if where != (str(source) if source is not None else "scene config") else None
    return SceneConfig(name=name, builder=builder, scene=scene_args, description=description, source=source,
                       origin=origin, stage=stage, colliders=colliders, emitters=emitters, sinks=sinks,
                       plugins=plugin_tables, **tables)


def _cross_checks(where: str, t: dict) -> None:
    """Checks that need several keys: the constructors of the objects the tables configure."""
    from .plugins import registered
    from .solver import FluidParams

    fluid = t["fluid"]
    if fluid:
        _constructor_check(where, "fluid", lambda: FluidParams(**fluid), tuple(fluid))
    for name, spec in registered().items():  # the plug-ins' tables (control, adaptive, registered ones)
        table = t.get(name)
        if table:
            _constructor_check(where, name, lambda spec=spec, table=table: spec.check_table(table), tuple(table))
    device = t["run"].get("device")
    if device is not None and not _device_name_ok(device):
        raise SceneFileError(f"{where}: run.device: {device!r} is not a device name (allowed: auto, cpu, cuda, cuda:N)")


def _device_name_ok(name: str) -> bool:
    if name in ("auto", "cpu", "cuda"):
        return True
    return name.startswith("cuda:") and name[5:].isdigit()


# -- files -----------------------------------------------------------------------------------


def builtin_scenes() -> dict[str, Path]:
    """Built-in scene names -> their files (``skelsph_warp/scenes/*.toml``)."""
    return {p.stem: p for p in sorted(SCENES_DIR.glob("*.toml"))}


def builtin_scene_path(name: str) -> Path:
    scenes = builtin_scenes()
    if name not in scenes:
        close = difflib.get_close_matches(name, list(scenes), n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise FileNotFoundError(f"{name}: no such scene file or built-in scene{hint} (built-ins: {', '.join(scenes)})")
    return scenes[name]


def _read(path: Path) -> dict:
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            with open(path, encoding="utf-8") as f:
                return json.load(f)
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise SceneFileError(f"{path}: not valid TOML: {err}") from None
    except json.JSONDecodeError as err:
        raise SceneFileError(f"{path}: not valid JSON: {err}") from None
    except UnicodeDecodeError as err:
        raise SceneFileError(f"{path}: not a text file ({err.reason})") from None


def load_scene(scene="default") -> SceneConfig:
    """Load and validate a scene: a file path (``.toml`` or ``.json``), a built-in scene's
    name (``skelsph scenes`` lists them) or an already loaded :class:`SceneConfig`.

    Raises:
        FileNotFoundError: no such file and no built-in scene of that name.
        SceneFileError: the file does not parse or validate (the message names file and key).
    """
    if isinstance(scene, SceneConfig):
        return scene
    if isinstance(scene, dict):
        return scene_from_dict(scene)
    if not isinstance(scene, (str, os.PathLike)):
        raise ValueError(f"scene: expected a file path, a built-in scene name or a SceneConfig, got {type(scene).__name__}")
    path = Path(os.fspath(scene)).expanduser()
    if not path.exists():
        text = os.fspath(scene)
        if path.suffix.lower() in SCENE_SUFFIXES or os.sep in text or "/" in text:
            raise FileNotFoundError(f"{path}: no such scene file")
        path = builtin_scene_path(text)
    if path.is_dir():
        raise FileNotFoundError(f"{path}: is a directory, not a scene file")
    if path.suffix.lower() not in SCENE_SUFFIXES:
        raise SceneFileError(f"{path}: a scene file ends in .toml or .json")
    return scene_from_dict(_read(path), source=path)

