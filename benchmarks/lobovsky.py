# SPDX-License-Identifier: Apache-2.0
"""Lobovsky et al. (2014): the pressures on the far wall of a 3D dam break against measurement.

    python benchmarks/lobovsky.py --device cpu --dx 0.025 0.02 0.015 --out DIR        # a CPU study
    python benchmarks/lobovsky.py --device cuda:0 --dx 0.01 0.0075 0.005 --out DIR    # a GPU study

The scene is the built-in ``lobovsky_dam_break`` (:func:`skelsph_warp.collider_scenes.lobovsky_dam_break_scene`:
a 0.6 m x 0.3 m column in a 1.61 x 0.6 x 0.15 m tank, the gate gone at t = 0). Every
``--sample-dt`` (1 ms) of simulated time it reads the four sensors on the far wall x = 1.61 m
(3, 15, 30 and 80 mm up, on the centreline z = 0.075 m) two ways:

- **face**: the pressure averaged over the sensor's face (a disc of ``--sensor-diameter``, 9 mm
  assumed: the paper's sensor size was not checked here), each point's pressure the wall pressure
  of the boundary model, Adami et al. (2012) eq. 27 (``spheric_test2.face_pressure``);
- **point**: the Shepard-interpolated pressure 1.5 h0 off the wall (``spheric_test2.sample``).

Against (``benchmarks/data/lobovsky2014/``, its README): sensor 2's median and 2.5 / 97.5 %
percentile series of 100 runs (H = 300 mm); for all four sensors the median peaks quoted in text,
91.4 / 57.5 / 43.8 / 30.2 mbar. Measures, in the paper's units p / (rho g H) and t sqrt(g / H)
(each side with its own rho: 1000 here, 997 there): the peak of the series filtered with a 10 ms
centred moving average (both sides alike) and raw (1 ms samples), and the plateau, the mean of the
filtered series over t sqrt(g/H) in [3.5, 5.0] (0.61-0.87 s, after the impact, before the reflected
wave returns); sensor 2 also its RMS error against the median over t sqrt(g/H) in [2, 7.1].

Writes ``DIR/lobovsky_dx<dx>.{json,npz}`` per run, ``DIR/lobovsky_summary.{json,md}`` and a
plot ``DIR/lobovsky.png`` (matplotlib, if installed).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE / "data" / "lobovsky2014" / "sensor2_H300_percentiles.csv"
G = 9.81
RHO0 = 1000.0
#: median peaks at H = 300 mm [Pa] (91.4, 57.5, 43.8, 30.2 mbar; the data README says where from)
QUOTED_MEDIAN_PEAKS = {"S1": 9140.0, "S2": 5750.0, "S3": 4380.0, "S4": 3020.0}
QUOTED_S1_BAND = (7500.0, 13100.0)
PLATEAU = (3.5, 5.0)  # t sqrt(g / H)
RMS_WINDOW = (2.0, 7.1)
FILTER_SECONDS = 0.010


def _test2():
    spec = importlib.util.spec_from_file_location("spheric_test2", HERE / "spheric_test2.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


T2 = _test2()


def sensors(h0: float, diameter: float) -> dict:
    """``{name: (disc points (7, 3), normal (3,), point probe (3,))}`` of sensors S1-S4 [m]."""
    from skelsph_warp.collider_scenes import LOBOVSKY_SENSOR_HEIGHTS, LOBOVSKY_TANK

    wall, width = LOBOVSKY_TANK[0], LOBOVSKY_TANK[2]
    normal = np.array([-1.0, 0.0, 0.0])
    out = {}
    for k, y in enumerate(LOBOVSKY_SENSOR_HEIGHTS):
        centre = np.array([wall, y, 0.5 * width])
        out[f"S{k + 1}"] = (T2.disc_points(centre, normal, diameter), normal, centre + 1.5 * h0 * normal)
    return out


def sample(x, p, rho, volume, h0, probes) -> dict:
    """Face and point pressures [Pa] of one state (numpy)."""
    from skelsph_warp.collider_scenes import LOBOVSKY_TANK

    support = 2.0 * h0
    near_wall = x[:, 0] > LOBOVSKY_TANK[0] - 4.0 * support  # every probe's support lies within 3 supports
    xw, pw, rw, vw = x[near_wall], p[near_wall], rho[near_wall], volume[near_wall]
    out = {}
    for name, (points, normal, point) in probes.items():
        out[f"{name}_face"] = T2.face_pressure(xw, pw, rw, vw, h0, points, normal) if len(xw) else 0.0
        d = np.linalg.norm(xw - point, axis=1)
        near = d < support
        w = vw[near] * T2.cubic_3d(d[near], h0)
        out[f"{name}_point"] = float(np.dot(w, pw[near]) / w.sum()) if w.sum() > 0.1 else 0.0
    return out


def run(dx: float, device: str, end_time: float, sample_dt: float, height: float, diameter: float,
        progress=None, row_subcells: int | None = None) -> dict:
    import skelsph_warp
    from skelsph_warp._warp_output import quiet_warp

    fluid = {} if row_subcells is None else {"row_subcells": row_subcells}
    r = skelsph_warp.build("lobovsky_dam_break", device=device,
                           scene={"dx": dx, "height": height, "duration": end_time}, fluid=fluid)
    sim = r.sim
    h0 = float(sim.h0)
    mass0 = float(np.median(sim.masses()))
    probes = sensors(h0, diameter)
    series = {"t": []}
    steps, k = 0, 0
    start, cpu_start = time.perf_counter(), time.process_time()
    with quiet_warp():
        while True:
            x = np.asarray(sim.positions(), dtype=np.float64)
            volume = T2.probe_volume(dx, np.asarray(sim.masses(), dtype=np.float64), mass0)
            values = sample(x, np.asarray(sim.pressure(), dtype=np.float64), np.asarray(sim.density(), np.float64),
                            volume, h0, probes)
            series["t"].append(float(sim.time))
            for name, v in values.items():
                series.setdefault(name, []).append(v)
            if sim.time >= end_time - 1e-9:
                break
            k += 1
            steps += sim.advance(min(k * sample_dt, end_time) - sim.time)
            if progress is not None and k % 100 == 0:
                progress(sim.time, steps, time.perf_counter() - start)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    out = {name: np.asarray(v, dtype=np.float64) for name, v in series.items()}
    import warp as wp

    dev = wp.get_device(r.device)
    out["meta"] = {"dx": dx, "h0": h0, "height": height, "particles": int(sim.n), "substeps": int(steps),
                   "wall_seconds": wall, "device": r.device, "card": dev.name if dev.is_cuda else None,
                   "sound_speed": float(sim.c0), "column": r.scene.extras.get("column"),
                   "sensor_diameter": diameter, "end_time": float(sim.time), "sample_dt": sample_dt,
                   "row_subcells": int(sim.row_subcells), "cpu_seconds": cpu}
    return out


def read_measured(path: Path = DATA) -> dict:
    d = np.genfromtxt(path, delimiter=",", skip_header=1)
    d = d[np.all(np.isfinite(d), axis=1)]
    return {"t": d[:, 0], "p2.5": d[:, 1], "median": d[:, 2], "p97.5": d[:, 3]}


def series_metrics(t_star, p_star, dt_seconds, end_star) -> dict:
    """Filtered / raw peak, peak time and plateau of a dimensionless series."""
    filtered = T2.moving_average(p_star, dt_seconds, FILTER_SECONDS)
    lo, hi = PLATEAU
    inside = (t_star >= lo) & (t_star <= hi)
    k = int(np.argmax(filtered))
    return {"peak": float(filtered[k]), "peak_time": float(t_star[k]), "raw_peak": float(p_star.max()),
            "plateau": float(filtered[inside].mean()) if end_star >= hi - 1e-6 and inside.any() else None}


def compare(sim: dict, measured: dict, height: float) -> dict:
    T = math.sqrt(height / G)
    scale = RHO0 * G * height
    t = sim["t"]
    ts = t / T
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    mdt = float(np.median(np.diff(measured["t"]))) * T
    end = float(ts[-1])
    res = {"sensors": {}}
    for name in QUOTED_MEDIAN_PEAKS:
        entry = {"quoted_median_peak": QUOTED_MEDIAN_PEAKS[name] / (997.0 * G * 0.3) if height == 0.3 else None}
        for probe in ("face", "point"):
            m = series_metrics(ts, sim[f"{name}_{probe}"] / scale, dt, end)
            if entry["quoted_median_peak"]:
                m["raw_peak_error_vs_quoted"] = m["raw_peak"] / entry["quoted_median_peak"] - 1.0
                m["peak_error_vs_quoted"] = m["peak"] / entry["quoted_median_peak"] - 1.0
            entry[probe] = m
        res["sensors"][name] = entry
    if height == 0.3:
        mt = measured["t"]
        keep = mt <= end
        ref = {q: series_metrics(mt[keep], measured[q][keep], mdt, end) for q in ("p2.5", "median", "p97.5")}
        s2 = res["sensors"]["S2"]
        s2["measured"] = ref
        lo, hi = RMS_WINDOW
        inside = (mt >= lo) & (mt <= min(hi, end))
        med = T2.moving_average(measured["median"], mdt, FILTER_SECONDS)
        for probe in ("face", "point"):
            m = s2[probe]
            for what in ("peak", "plateau"):
                m[f"{what}_error"] = (None if m[what] is None or ref["median"][what] is None
                                      else m[what] / ref["median"][what] - 1.0)
            m["plateau_in_band"] = (None if m["plateau"] is None or ref["p2.5"]["plateau"] is None
                                    else bool(ref["p2.5"]["plateau"] <= m["plateau"] <= ref["p97.5"]["plateau"]))
            filt = T2.moving_average(sim[f"S2_{probe}"] / scale, dt, FILTER_SECONDS)
            if inside.any():
                m["rms_error"] = float(np.sqrt(np.mean((np.interp(mt[inside], ts, filt) - med[inside]) ** 2)))
        res["s1_quoted_band"] = [v / (997.0 * G * 0.3) for v in QUOTED_S1_BAND]
    res["units"] = "p / (rho g H), t sqrt(g / H)"
    return res


def plot(runs: list, measured: dict, height: float, path: Path) -> bool:
    plt = T2.pyplot_or_none()
    if plt is None:
        return False
    T = math.sqrt(height / G)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, name in zip(axes.ravel(), QUOTED_MEDIAN_PEAKS):
        if name == "S2" and height == 0.3:
            mdt = float(np.median(np.diff(measured["t"]))) * T
            for q, style in (("median", "k-"), ("p2.5", "k:"), ("p97.5", "k:")):
                ax.plot(measured["t"], T2.moving_average(measured[q], mdt, FILTER_SECONDS), style, lw=0.9,
                        label="measured " + q if q == "median" else None)
        for k, (sim, _) in enumerate(runs):
            dt = float(np.median(np.diff(sim["t"])))
            ax.plot(sim["t"] / T, T2.moving_average(sim[f"{name}_face"] / (RHO0 * G * height), dt, FILTER_SECONDS),
                    f"C{k}-", lw=1.0, label=f"dx = {sim['meta']['dx']:g} m")
        if height == 0.3:
            ax.axhline(QUOTED_MEDIAN_PEAKS[name] / (997.0 * G * 0.3), color="0.6", ls="--", lw=0.8)
        ax.set_title(f"{name} (face, 10 ms filter)")
        ax.set_ylabel("p / (rho g H)")
    for ax in axes[1]:
        ax.set_xlabel("t sqrt(g / H)")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Lobovsky et al. (2014), H = %g m: skelsph_warp against the measurement" % height)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def table(rows: list) -> str:
    head = ("| dx [m] | particles | wall [s] | probe | S1 peak (raw) | S2 peak (raw) | S3 peak (raw) | S4 peak (raw) "
            "| S2 filtered peak error | S2 plateau | S2 plateau error | S2 RMS |\n|" + "---|" * 12)
    lines = [head]
    for r in rows:
        m, s = r["meta"], r["sensors"]
        for probe in ("face", "point"):
            def pk(n):
                return f"{s[n][probe]['peak']:.2f} ({s[n][probe]['raw_peak']:.2f})"
            s2 = s["S2"][probe]

            def pct(v):
                return "-" if v is None else f"{100 * v:+.1f} %"
            lines.append(f"| {m['dx']:g} | {m['particles']} | {m['wall_seconds']:.0f} | {probe} | {pk('S1')} | {pk('S2')} | "
                         f"{pk('S3')} | {pk('S4')} | {pct(s2.get('peak_error'))} | "
                         f"{'-' if s2['plateau'] is None else format(s2['plateau'], '.3f')} | {pct(s2.get('plateau_error'))} | "
                         f"{'-' if s2.get('rms_error') is None else format(s2['rms_error'], '.3f')} |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--dx", type=float, nargs="+", default=[0.01, 0.0075, 0.005], help="particle spacings [m]")
    ap.add_argument("--height", type=float, default=0.3, help="the column's height [m] (the data: 0.3)")
    ap.add_argument("--end-time", type=float, default=1.25, help="simulated time [s]")
    ap.add_argument("--sample-dt", type=float, default=0.001, help="sampling interval [s]")
    ap.add_argument("--sensor-diameter", type=float, default=0.009, help="the face probe's disc [m]")
    ap.add_argument("--row-subcells", type=int, choices=[1, 2], default=None,
                    help="FluidParams.row_subcells (default: the scene's; output names gain _sub<value>)")
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if not all(d > 0 for d in args.dx) or not (args.end_time > 0 and args.sample_dt > 0 and args.sensor_diameter > 0):
        ap.error("--dx, --end-time, --sample-dt and --sensor-diameter must be > 0")
    if not DATA.is_file():
        ap.error(f"{DATA}: no such file (the measured series)")
    args.out.mkdir(parents=True, exist_ok=True)
    measured = read_measured()
    host = T2.machine()
    runs, rows = [], []
    for dx in args.dx:
        def progress(t, steps, wall):
            print(f"dx {dx:g}: t = {t:.3f} s, {steps} sub-steps, {wall:.1f} s wall", flush=True)

        sim = run(dx, args.device, args.end_time, args.sample_dt, args.height, args.sensor_diameter, progress,
                  args.row_subcells)
        result = {"meta": {**host, **sim["meta"], "data": str(DATA.relative_to(HERE.parent))}}
        result.update(compare(sim, measured, args.height))
        stem = f"lobovsky_dx{dx:g}" + ("" if args.row_subcells is None else f"_sub{args.row_subcells}")
        np.savez_compressed(args.out / f"{stem}.npz", **{k: v for k, v in sim.items() if k != "meta"})
        with open(args.out / f"{stem}.json", "w") as fh:
            json.dump(result, fh, indent=1)
        runs.append((sim, result))
        rows.append(result)
        print(f"wrote {args.out / stem}.json", flush=True)
    md = table(rows)
    (args.out / "lobovsky_summary.md").write_text(md + "\n")
    with open(args.out / "lobovsky_summary.json", "w") as fh:
        json.dump(rows, fh, indent=1)
    if not args.no_plot:
        plot(runs, measured, args.height, args.out / "lobovsky.png")
    print(md, flush=True)
    return {"runs": rows}


if __name__ == "__main__":
    main()
