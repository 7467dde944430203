# SPDX-License-Identifier: Apache-2.0
"""SPHERIC Test 2 (Kleefsman et al. 2005): water heights H1-H4 and pressures P1-P8 against the
measured data (``/work/shared/data/spheric_test2``, its README).

    python benchmarks/spheric_test2.py --device cuda:0 --dx 0.02 [--end-time 6] --out DIR
    python benchmarks/spheric_test2.py --device cpu --dx 0.08 --end-time 1 --out /tmp/t2   # a smoke run

The scene is the built-in ``spheric_test2`` (:func:`skelsph_warp.collider_scenes.spheric_test2_scene`;
project frame y up: x_p = x_K, y_p = z_K, z_p = 1 - y_K from the data's frame K). The run is
sampled every ``--sample-dt`` (1 ms) of simulated time:

- **Water height** at a probe (a vertical line at (x, y_K = 0.5)): the fluid volume per unit
  area over the line, H = sum_j V_j W2(r_j, h0), V_j = dx^3 m_j / m_0 (the particle's rest share
  of the lattice; not m_j / rho_j, which summation density inflates near a free surface: :func:`probe_volume`),
  r_j its horizontal distance from the line, W2 the 2D cubic spline (support 2 h0). A gap-free column of any
  height gives its height; spray above it adds only its own volume (a "max y of the particles
  nearby" rule would jump to every drop).
- **Pressure** at a sensor: the Shepard-normalised kernel interpolation
  p = sum_j p_j V_j W / sum_j V_j W (3D cubic spline, support 2 h0) at a probe 1.5 h0 off the box
  face into the fluid, as DBC-type codes place theirs (0 where sum_j V_j W < 0.1: dry). P1-P4 on
  the front face x_K = 2.3955 at z_K = 0.021 ... 0.141, P5-P8 on the top face z_K = 0.161 at
  x_K = 2.4165 ... 2.5365.
- **Face pressure** at a sensor (``P<n>_face``): the pressure averaged over the sensor's 9 mm
  face on the box (:func:`face_pressure` at :func:`disc_points`), each point's value the wall
  pressure of the solver's boundary model, Adami et al. (2012) eq. 27, from the fluid on the
  face's side: the pressure *on* the face, where the point probe reads it 1.5 h0 into the fluid.
  Across the tank the sensors stand where SPHERIC Fig. 7 puts them, 0.176 m from the box's sides
  (y_K 0.5255 for P1-P4, 0.4745 for P5-P8; both probes).
- Pressure is filtered with a 10 ms moving average (simulation and measurement alike).

Measures (written to ``DIR/spheric_test2_dx<dx>.json``, ``_t<end>`` before the suffix for a run shorter
or longer than the experiment's 6 s; the series to ``.npz``, a plot to ``.png``):
H2 and H4 RMS error over [0, min(end, 6)] s divided by 0.55 m (the measurement interpolated at the
samples); arrival times (first H > 0.02 m; first filtered p > 1 kPa) of H1-H3 by position and of
P1-P8; for H4, in the column and wet at t = 0, the time its height first falls below
:data:`FALL_FRACTION` of its t = 0 value (``fall_time_sim`` / ``fall_time_measured``); per sensor and probe the peak (10 ms filtered) and the plateau (mean over 0.6-1.0 s on the
front face, 1.6-2.0 s on the top: :func:`plateau_window`) with their errors against the
measurement filtered the same way (``pressures[P<n>]["sim" | "face"]``). Compare
heights by position, not by label (README: the file's H1 column is the probe nearest the gate).
What the model leaves out: air, and by default the gate (it lifts in about 0.1 s in the experiment;
the column is released at t = 0); ``--gate-speed V`` lifts a rigid gate at the column's face at V
[m/s] from t = 0 (the scene's ``gate_speed``); ``--viscosity laminar_sps`` and ``--wall-velocity
no_slip`` set those ``[fluid]`` keys over the scene's (file names gain ``_sps`` / ``_noslip``).

Resolution: ``--dx 0.02 / 0.015 / 0.01`` hold about 84k / 200k / 675k particles.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = Path(os.environ.get("SKELSPH_SPHERIC_DATA", "/work/shared/data/spheric_test2/test_case_2_exp_data.dat"))

#: height probes by data column (README "Positions"): x_K [m] at y_K = 0.5
PROBES_X = {"H1": 1.732, "H2": 2.228, "H3": 2.724, "H4": 0.582}
BOX_FRONT_X, BOX_TOP_Z = 2.3955, 0.161
SENSOR_HEIGHTS = (0.021, 0.061, 0.101, 0.141)  # P1-P4 on the front face, z_K
SENSOR_TOP_X = (2.4165, 2.4565, 2.4965, 2.5365)  # P5-P8 on the top face, x_K
#: across the tank: SPHERIC Fig. 7 puts P1-P4 0.176 m from one side edge of the box (y_K 0.2985 ..
#: 0.7015) and P5-P8 0.176 m from the other (the sides as GPUSPH's Spheric2LJ.cu: 0.529 / 0.471)
SENSOR_FRONT_Y, SENSOR_TOP_Y = 0.7015 - 0.176, 0.2985 + 0.176
#: the sensors' face diameter [m] (Kleefsman et al. 2005: 9 mm) the face probe averages over
SENSOR_DIAMETER = 0.009
#: plateau windows [s]: the front face after the impact; the top once the water over it has settled
PLATEAU_FRONT, PLATEAU_TOP = (0.6, 1.0), (1.6, 2.0)
MEASURED_P1 = {"peak": 10100.0, "plateau": 3660.0}  # the figures [Pa]
FILTER_SECONDS = 0.010
PLATEAU = (0.6, 1.0)
RMS_WINDOW = 6.0
COLUMN = 0.55
#: a probe wet at t = 0 (H4) "falls" when its height drops below this fraction of its t = 0 value
FALL_FRACTION = 0.8


def cubic_2d(r, h):
    """2D cubic spline W(r, h), support 2h, integral 1 over the plane."""
    q = r / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return w * 10.0 / (7.0 * np.pi * h * h)


def cubic_3d(r, h):
    """3D cubic spline W(r, h), support 2h."""
    q = r / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return w / (np.pi * h**3)


def sensor_positions(h0: float) -> dict[str, np.ndarray]:
    """P1-P8 point probes in the project frame (y up), 1.5 h0 off the box face into the fluid, at
    the sensors' SPHERIC Fig. 7 positions across the tank (:data:`SENSOR_FRONT_Y`, :data:`SENSOR_TOP_Y`)."""
    from skelsph_warp.collider_scenes import spheric_to_project

    off = 1.5 * h0
    k = {f"P{i + 1}": (BOX_FRONT_X - off, SENSOR_FRONT_Y, z) for i, z in enumerate(SENSOR_HEIGHTS)}
    k.update({f"P{i + 5}": (x, SENSOR_TOP_Y, BOX_TOP_Z + off) for i, x in enumerate(SENSOR_TOP_X)})
    return {name: spheric_to_project([p])[0] for name, p in k.items()}


def sensor_faces() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """P1-P8 on the box's faces: ``{name: (centre (3,), outward normal (3,))}`` in the project frame
    (y up), at the SPHERIC Fig. 7 positions (:data:`SENSOR_FRONT_Y`, :data:`SENSOR_TOP_Y`)."""
    from skelsph_warp.collider_scenes import spheric_to_project

    k = {f"P{i + 1}": ((BOX_FRONT_X, SENSOR_FRONT_Y, z), (-1.0, 0.0, 0.0)) for i, z in enumerate(SENSOR_HEIGHTS)}
    k.update({f"P{i + 5}": ((x, SENSOR_TOP_Y, BOX_TOP_Z), (0.0, 0.0, 1.0)) for i, x in enumerate(SENSOR_TOP_X)})
    out = {}
    for name, (c, n) in k.items():
        cp = spheric_to_project([c])[0]
        npj = spheric_to_project([n])[0] - spheric_to_project([(0.0, 0.0, 0.0)])[0]
        out[name] = (cp, npj)
    return out


def disc_points(centre: np.ndarray, normal: np.ndarray, diameter: float = SENSOR_DIAMETER) -> np.ndarray:
    """(7, 3) points standing for a sensor's disc face of radius R: its centre (for the inner disc
    of radius R / sqrt(7), 1/7 of the area) and six at R sqrt(4/7) (the annulus' 6/7, split into six
    equal sectors at their mid-area radius): equal weights."""
    n = normal / np.linalg.norm(normal)
    a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    r = 0.5 * diameter * math.sqrt(4.0 / 7.0)
    ang = np.arange(6) * np.pi / 3.0
    ring = centre + r * (np.cos(ang)[:, None] * a + np.sin(ang)[:, None] * b)
    return np.vstack([centre, ring])


def face_pressure(x, p, rho, volume, h0, points, normal, gravity=(0.0, -9.81, 0.0)):
    """The pressure on a box face averaged over ``points`` (:func:`disc_points`) [Pa]: at each the
    wall pressure the solver's boundary model extrapolates (Adami et al. 2012, eq. 27:
    p_s = sum_f (p_f + rho_f g . (x_s - x_f)) W_sf / sum_f W_sf over the fluid on the face's side,
    3D cubic spline, support 2 h0). A point is dry (0) where sum_f V_f W_sf < 0.05 (a wet
    half-space gives 0.5)."""
    g = np.asarray(gravity, dtype=np.float64)
    support = 2.0 * h0
    values = []
    for s in points:
        rv = s - x
        d = np.linalg.norm(rv, axis=1)
        near = (d < support) & ((x - s) @ normal > 0.0)
        w = cubic_3d(d[near], h0)
        if float(np.dot(volume[near], w)) < 0.05:
            values.append(0.0)
            continue
        values.append(float(np.dot(p[near] + rho[near] * (rv[near] @ g), w) / w.sum()))
    return float(np.mean(values))


def probe_lines() -> dict[str, np.ndarray]:
    """H1-H4 as (x, z) of the project frame."""
    from skelsph_warp.collider_scenes import spheric_to_project

    return {name: spheric_to_project([(x, 0.5, 0.0)])[0][[0, 2]] for name, x in PROBES_X.items()}


def probe_volume(dx: float, masses: np.ndarray, mass0: float) -> np.ndarray:
    """Each particle's rest volume [m^3]: its share of the initial lattice, dx^3 m_j / m_0.

    Not m_j / rho_j: summation density falls short near a free surface (0.78 rho0 in the top
    layer of the column at rest, dx = 0.06), so dividing by it counts that layer 29% too thick
    (the column at rest read 0.555 m for 0.54); water's compression at these sound speeds is < 1%."""
    return dx**3 * masses / mass0


def sample(x, p, volume, h0, lines, sensors, rho=None, faces=None):
    """Heights and pressures of one state (numpy, project frame); with ``rho`` and ``faces``
    (name -> (points, normal)) also each sensor's face pressure (:func:`face_pressure`) under the
    name ``<sensor>_face``."""
    support = 2.0 * h0
    heights = {}
    for name, (px, pz) in lines.items():
        near = (np.abs(x[:, 0] - px) < support) & (np.abs(x[:, 2] - pz) < support)
        r = np.hypot(x[near, 0] - px, x[near, 2] - pz)
        heights[name] = float(np.sum(volume[near] * cubic_2d(r, h0)))
    pressures = {}
    box = (x[:, 0] > BOX_FRONT_X - 2.0 * support) & (x[:, 1] < BOX_TOP_Z + 2.0 * support)
    xb, pb, vb = x[box], p[box], volume[box]
    for name, s in sensors.items():
        d = np.linalg.norm(xb - s, axis=1)
        near = d < support
        w = vb[near] * cubic_3d(d[near], h0)
        total = float(w.sum())
        pressures[name] = float(np.dot(w, pb[near]) / total) if total > 0.1 else 0.0
    if faces is not None:
        rb = rho[box]
        for name, (points, normal) in faces.items():
            pressures[f"{name}_face"] = face_pressure(xb, pb, rb, vb, h0, points, normal)
    return heights, pressures


def moving_average(values: np.ndarray, dt: float, window: float = FILTER_SECONDS) -> np.ndarray:
    """Centred moving average over ``window`` [s] of a series sampled every ``dt`` [s]."""
    n = max(1, int(round(window / dt)))
    if n == 1:
        return values.astype(np.float64)
    kernel = np.ones(n) / n
    padded = np.pad(values.astype(np.float64), (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def first_above(t: np.ndarray, values: np.ndarray, level: float):
    k = np.flatnonzero(values > level)
    return float(t[k[0]]) if len(k) else None


def read_measured(path: Path) -> dict:
    data = np.genfromtxt(path, skip_header=1)
    data = data[np.all(np.isfinite(data), axis=1)]
    t = data[:, 0]
    out = {"t": t}
    for i in range(8):
        out[f"P{i + 1}"] = data[:, 1 + i]
    for i, name in enumerate(("H1", "H2", "H3", "H4")):
        out[name] = data[:, 9 + i]
    return out


def plateau_window(name: str) -> tuple[float, float]:
    """The plateau window of sensor ``name`` [s]: :data:`PLATEAU_FRONT` for P1-P4, :data:`PLATEAU_TOP`
    for P5-P8 (the top is wet from about 1.3 s; measured 1.6-1.7 kPa over 1.6-2.0 s)."""
    return PLATEAU_FRONT if int(name[1:].split("_")[0]) <= 4 else PLATEAU_TOP


def pressure_metrics(t, p_filtered, end, window=PLATEAU):
    lo, hi = window
    in_plateau = (t >= lo) & (t <= hi)
    return {"peak": float(p_filtered.max()) if len(p_filtered) else None,
            "peak_time": float(t[int(np.argmax(p_filtered))]) if len(p_filtered) else None,
            "plateau": float(p_filtered[in_plateau].mean()) if end >= hi - 1e-6 and in_plateau.any() else None,
            "arrival": first_above(t, p_filtered, 1000.0)}


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout.splitlines():
            if line.startswith("Model name"):
                cpu = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    commit = os.environ.get("SKELSPH_COMMIT")
    if not commit:
        try:
            commit = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                                    capture_output=True, text=True, timeout=10).stdout.strip() or None
        except (OSError, subprocess.SubprocessError):
            commit = None
    return {"cpu": cpu, "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "python": sys.version.split()[0]}


def run(dx: float, device: str, end_time: float, sample_dt: float, obstacle: bool = True, progress=None,
        checkpoint=None, checkpoint_every: int = 500, gate_speed: float | None = None,
        fluid: dict | None = None) -> dict:
    """The simulation and its samples: ``{"t", "H1".., "P1".., "box_force", meta}``;
    ``checkpoint(series, substeps, wall)`` is called every ``checkpoint_every`` samples (a run
    cut short keeps what it measured); ``gate_speed`` [m/s] lifts the scene's gate at that speed
    (None: the column is released at t = 0); ``fluid``: ``[fluid]`` keys over the scene's (the
    viscosity model, the wall velocity)."""
    import skelsph_warp
    from skelsph_warp._warp_output import quiet_warp

    keys = {"dx": dx, "duration": end_time, "obstacle": obstacle}
    if gate_speed is not None:
        keys["gate_speed"] = gate_speed
    r = skelsph_warp.build("spheric_test2", device=device, scene=keys, **({"fluid": fluid} if fluid else {}))
    sim = r.sim
    h0 = float(sim.h0)
    mass0 = float(np.median(sim.masses())) if sim.n else 1.0
    meta = _run_meta(r, sim, dx, h0, sample_dt)
    lines, sensors = probe_lines(), sensor_positions(h0)
    faces = {name: (disc_points(c, n), n) for name, (c, n) in sensor_faces().items()} if obstacle else None
    series = {k: [] for k in ["t", *lines, *sensors, *(f"{k}_face" for k in (faces or {}))]}
    forces = []
    steps = 0
    start = time.perf_counter()
    t_next = 0.0
    k = 0
    with quiet_warp():
        while True:
            # the arrays the probes read (one device-to-host copy each)
            x = np.asarray(sim.positions(), dtype=np.float64)
            volume = probe_volume(dx, np.asarray(sim.masses(), dtype=np.float64), mass0)
            heights, pressures = sample(x, np.asarray(sim.pressure(), dtype=np.float64), volume, h0, lines, sensors,
                                        np.asarray(sim.density(), dtype=np.float64), faces)
            series["t"].append(float(sim.time))
            for name, v in {**heights, **pressures}.items():
                series[name].append(v)
            if obstacle:
                forces.append(np.asarray(sim.collider_loads().get("box", (np.zeros(3), np.zeros(3)))[0]).tolist())
            if sim.time >= end_time - 1e-9:
                break
            k += 1
            t_next = min(k * sample_dt, end_time)
            steps += sim.advance(t_next - sim.time)
            if progress is not None and k % 200 == 0:
                progress(sim.time, steps, time.perf_counter() - start)
            if checkpoint is not None and k % checkpoint_every == 0:
                checkpoint(_series(series, forces), steps, time.perf_counter() - start)
    wall = time.perf_counter() - start
    out = _series(series, forces)
    out["meta"] = meta(steps, wall)
    return out


def _series(series: dict, forces: list) -> dict:
    out = {k: np.asarray(v, dtype=np.float64) for k, v in series.items()}
    out["box_force"] = np.asarray(forces, dtype=np.float64).reshape(-1, 3)
    return out


def _run_meta(r, sim, dx, h0, sample_dt):
    import warp as wp

    dev = wp.get_device(r.device)

    def meta(steps, wall):
        return {"dx": dx, "h0": h0, "particles": int(sim.n), "substeps": int(steps), "wall_seconds": wall,
                   "ms_per_substep": 1e3 * wall / max(steps, 1), "device": r.device,
                   "card": dev.name if dev.is_cuda else None, "sound_speed": float(sim.c0),
                   "column_height": float(r.scene.extras.get("column_height", COLUMN)),
                "removed_inside_colliders": int(getattr(sim, "removed_inside_colliders", 0) or 0),
                "end_time": float(sim.time), "sample_dt": sample_dt,
                "gate_speed": r.scene.extras.get("gate_speed"), "gate_open_time": r.scene.extras.get("gate_open_time")}

    return meta


def compare(sim: dict, measured: dict) -> dict:
    """The metrics of one run against the measurement."""
    t = sim["t"]
    end = float(t[-1])
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    mt = measured["t"]
    mdt = float(np.median(np.diff(mt)))
    window = min(end, RMS_WINDOW)
    inside = (mt >= 0.0) & (mt <= window)
    res = {"heights": {}, "pressures": {}}
    for name in PROBES_X:
        s = np.interp(mt[inside], t, sim[name])
        m = measured[name][inside]
        res["heights"][name] = {"x_K": PROBES_X[name], "rms_error_over_0.55": float(np.sqrt(np.mean((s - m) ** 2))
                                                                                     / COLUMN),
                                "arrival_sim": first_above(t, sim[name], 0.02),
                                "arrival_measured": first_above(mt, measured[name], 0.02),
                                "max_sim": float(sim[name].max()), "max_measured": float(m.max())}
        if sim[name][0] > 0.02:  # a probe in the column (H4) is wet at t = 0: when its level falls instead
            level = 1.0 - FALL_FRACTION
            res["heights"][name]["fall_time_sim"] = first_above(t, sim[name][0] - sim[name], level * sim[name][0])
            m0, m = float(measured[name][0]), measured[name][mt <= end]
            res["heights"][name]["fall_time_measured"] = first_above(mt[mt <= end], m0 - m, level * m0)
    for name in (f"P{i + 1}" for i in range(8)):
        window = plateau_window(name)
        pm = pressure_metrics(mt[mt <= end], moving_average(measured[name][mt <= end], mdt), end, window)
        entry = {"plateau_window": list(window), "measured": pm}
        # "sim": the point probe 1.5 h0 off the face; "face": the 9 mm face average (face_pressure)
        for probe, key in (("sim", name), ("face", f"{name}_face")):
            if key not in sim:
                continue
            ps = pressure_metrics(t, moving_average(sim[key], dt), end, window)
            for what in ("peak", "plateau"):
                ps[f"{what}_error"] = (None if ps[what] is None or not pm[what]
                                       else (ps[what] - pm[what]) / pm[what])
            entry[probe] = ps
        res["pressures"][name] = entry
    res["window_seconds"] = window
    res["h2_rms"] = res["heights"]["H2"]["rms_error_over_0.55"]
    res["h4_rms"] = res["heights"]["H4"]["rms_error_over_0.55"]
    p1 = res["pressures"]["P1"]
    res["p1_peak"] = p1["sim"]["peak"]
    res["p1_plateau"] = p1["sim"]["plateau"]
    res["p1_plateau_error"] = (None if p1["sim"]["plateau"] is None
                               else (p1["sim"]["plateau"] - MEASURED_P1["plateau"]) / MEASURED_P1["plateau"])
    res["p1_peak_error"] = (None if p1["sim"]["peak"] is None
                            else (p1["sim"]["peak"] - MEASURED_P1["peak"]) / MEASURED_P1["peak"])
    res["goals"] = {"h2_h4_rms_at_most_5_percent": bool(max(res["h2_rms"], res["h4_rms"]) <= 0.05),
                    "p1_plateau_within_10_percent": (None if res["p1_plateau_error"] is None
                                                     else bool(abs(res["p1_plateau_error"]) <= 0.10))}
    res["measured_reference"] = {"P1_peak": MEASURED_P1["peak"], "P1_plateau": MEASURED_P1["plateau"]}
    return res


def pyplot_or_none():
    """matplotlib's pyplot on the Agg backend, or None (said on stderr) where it is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install matplotlib): no plot", file=sys.stderr)
        return None
    return plt


def plot(sim: dict, measured: dict, path: Path, label: str) -> bool:
    plt = pyplot_or_none()
    if plt is None:
        return False
    t = sim["t"]
    end = float(t[-1])
    mt = measured["t"]
    keep = mt <= end
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    mdt = float(np.median(np.diff(mt)))
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for ax, name in zip(axes[0], ("H2", "H4", "H1")):
        ax.plot(mt[keep], measured[name][keep], "k-", lw=0.8, label="measured")
        ax.plot(t, sim[name], "C0-", lw=1.0, label=label)
        ax.set_title(f"{name} (x_K = {PROBES_X[name]} m)")
        ax.set_ylabel("water height [m]")
    for ax, name in zip(axes[1], ("P1", "P3", "P5")):
        ax.plot(mt[keep], moving_average(measured[name][keep], mdt) / 1e3, "k-", lw=0.8, label="measured")
        ax.plot(t, moving_average(sim[name], dt) / 1e3, "C3-", lw=1.0, label=label + " (point)")
        if f"{name}_face" in sim:
            ax.plot(t, moving_average(sim[f"{name}_face"], dt) / 1e3, "C2-", lw=1.0, label=label + " (face)")
        ax.set_title(f"{name} (10 ms filter)")
        ax.set_ylabel("pressure [kPa]")
        ax.set_xlabel("t [s]")
    axes[0][0].legend(loc="upper right", fontsize=8)
    axes[1][0].legend(loc="upper right", fontsize=8)
    fig.suptitle("SPHERIC Test 2: skelsph_warp against Kleefsman et al. (2005)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--dx", type=float, default=0.02, help="particle spacing [m] (0.02, 0.015, 0.01)")
    ap.add_argument("--end-time", type=float, default=6.0, help="simulated time [s]")
    ap.add_argument("--sample-dt", type=float, default=0.001, help="sampling interval [s]")
    ap.add_argument("--data", type=Path, default=DATA, help="the measured data file")
    ap.add_argument("--no-obstacle", action="store_true", help="leave the box out (plain dam break)")
    ap.add_argument("--gate-speed", type=float, default=None, metavar="V",
                    help="lift a gate at the column's face at V [m/s] from t = 0 (default: no gate)")
    ap.add_argument("--viscosity", choices=("artificial", "laminar_sps"), default=None,
                    help="viscosity model (default: the scene's, Monaghan's artificial viscosity); laminar_sps: "
                         "water's laminar nu plus the Smagorinsky eddy viscosity (FluidParams)")
    ap.add_argument("--wall-velocity", choices=("rest", "no_slip"), default=None,
                    help="the wall particles' velocity in the viscous terms (default: the scene's, rest)")
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if not args.data.is_file():
        ap.error(f"--data: {args.data}: no such file (set SKELSPH_SPHERIC_DATA or pass --data)")
    if not (args.dx > 0 and args.end_time > 0 and args.sample_dt > 0):
        ap.error("--dx, --end-time and --sample-dt must be > 0")
    if args.gate_speed is not None and not (math.isfinite(args.gate_speed) and args.gate_speed > 0):
        ap.error(f"--gate-speed: {args.gate_speed:g} m/s must be > 0")
    args.out.mkdir(parents=True, exist_ok=True)
    measured = read_measured(args.data)

    def progress(t, steps, wall):
        print(f"t = {t:.3f} s, {steps} sub-steps, {wall:.1f} s wall", flush=True)

    stem = (f"spheric_test2_dx{args.dx:g}{'_noobstacle' if args.no_obstacle else ''}"
            f"{'' if args.end_time == 6.0 else f'_t{args.end_time:g}'}"
            f"{'' if args.gate_speed is None else f'_gate{args.gate_speed:g}'}"  # a short run keeps the 6 s files
            f"{'_sps' if args.viscosity == 'laminar_sps' else ''}{'_noslip' if args.wall_velocity == 'no_slip' else ''}")
    fluid = {k: v for k, v in (("viscosity", args.viscosity), ("wall_velocity", args.wall_velocity)) if v is not None}
    files = {ext: args.out / f"{stem}.{ext}" for ext in ("npz", "png", "json")}
    host = machine()

    def write(sim, partial: bool, plot_it: bool) -> dict:
        result = {"meta": {**host, **sim["meta"], "data": str(args.data), "axes": "x_p = x_K, y_p = z_K, "
                           "z_p = 1 - y_K", "obstacle": not args.no_obstacle, "gate_speed": args.gate_speed,
                           "fluid_overrides": fluid,
                           "partial": partial}}
        result.update(compare(sim, measured))
        np.savez_compressed(files["npz"], **{k: v for k, v in sim.items() if k != "meta"})
        if plot_it:
            result["plot"] = str(files["png"]) if plot(sim, measured, files["png"], f"dx = {args.dx:g} m") else None
        result["files"] = {k: str(v) for k, v in files.items()}
        with open(files["json"], "w") as fh:
            json.dump(result, fh, indent=1)
        return result

    def checkpoint(series, steps, wall):  # a run cut short (timeout) keeps its samples and metrics
        if len(series["t"]) > 1:
            write({**series, "meta": {"substeps": int(steps), "wall_seconds": wall, "dx": args.dx,
                                      "end_time": float(series["t"][-1])}}, True, False)

    sim = run(args.dx, args.device, args.end_time, args.sample_dt, obstacle=not args.no_obstacle, progress=progress,
              checkpoint=checkpoint, gate_speed=args.gate_speed, fluid=fluid)
    result = write(sim, False, not args.no_plot)
    print(json.dumps({k: result[k] for k in ("h2_rms", "h4_rms", "p1_peak", "p1_plateau", "goals")}), flush=True)
    print(f"wrote {files['json']}", flush=True)
    return result


if __name__ == "__main__":
    main()
