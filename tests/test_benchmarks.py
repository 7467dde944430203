# SPDX-License-Identifier: Apache-2.0
"""The benchmarks' --quick runs (CI smoke tests: they run, and their numbers are sane)."""

import importlib.util
import math
import os

import numpy as np
import pytest

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")


def load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(BENCH, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_throughput_quick(tmp_path):
    rows = load("throughput").main(["--quick", "--device", "cpu", "--out", str(tmp_path)])
    names = {r["name"] for r in rows}
    assert {"skelsph_cells", "hashgrid_density", "warp_example_sph"} <= names
    for r in rows:
        assert r["ms_per_step"] > 0 and math.isfinite(r["pair_interactions_per_s"])
    assert 20 < next(r for r in rows if r["name"] == "skelsph_cells")["mean_neighbors"] < 80
    assert (tmp_path / "throughput_quick.json").exists() and (tmp_path / "throughput_quick.md").exists()


def test_speed_vs_error_quick(tmp_path):
    rows = load("speed_vs_error").main(["--quick", "--device", "cpu", "--out", str(tmp_path)])
    (row,) = rows
    assert row["case"] == "dam_break" and 0 <= row["error"] < 0.2 and row["seconds_per_sim_second"] > 0
    assert (tmp_path / "speed_vs_error_quick.json").exists()


def test_adaptive_overhead_quick(tmp_path):
    rows = load("adaptive_overhead").main(["--quick", "--device", "cpu", "--out", str(tmp_path)])
    assert [r["mode"] for r in rows] == ["fixed", "akde", "skeletal", "sparse"]
    assert rows[0]["ratio_to_fixed"] == pytest.approx(1.0)
    assert rows[0]["h_min"] == rows[0]["h_max"]  # fixed h stays fixed
    assert rows[1]["h_max"] > rows[1]["h_min"]  # AKDE adapts


def test_example_scenes_smoke(tmp_path):
    rows = load("example_scenes").main(["--device", "cpu", "--dx", "0.08", "--frames", "2", "--baseline",
                                        "--adaptive", "none", "skeletal", "--out", str(tmp_path)])
    assert [(r["scene"], r["controlled"], r["adaptive"]) for r in rows] == [
        ("path_following", True, "none"), ("path_following", True, "skeletal"), ("path_following", False, "none"),
        ("keyframed_object", True, "none"), ("keyframed_object", True, "skeletal"), ("keyframed_object", False, "none")]
    for r in rows:
        assert r["finite"] and r["substeps"] > 0 and r["samples"]
        last = r["samples"][-1]
        assert 0.0 <= last["small_scale_energy_fraction"] <= 1.0 and last["groups"] >= 1
    assert 0.0 <= rows[0]["samples"][-1]["fraction_within_1.5_tube_radii"] <= 1.0
    assert rows[4]["samples"][-1]["h_over_h0_max"] > 1.0 and rows[3]["samples"][-1]["h_over_h0_max"] == 1.0
    first = rows[3]["samples"][0]  # a frame after the first key: kept apart from the key shares
    assert first["fraction_inside_key_mesh"] is None and first["fraction_inside_first_key_mesh_a_frame_late"] > 0.5
    assert rows[5]["samples"][0]["tracking_error_mean"] is None
    assert (tmp_path / "example_scenes_cpu.json").exists()


def test_surface_timing_smoke(tmp_path):
    out = tmp_path / "surface.json"
    rows = load("surface_timing").main(["--sizes", "1500", "--methods", "warp", "warp_uniform_h", "--repeat", "1",
                                        "--out", str(out)])
    assert [r["method"] for r in rows] == ["warp", "warp_uniform_h"]
    for r in rows:
        assert r["ms_per_frame"] > 0 and r["triangles"] > 100 and r["closed"] and r["open_edges"] == 0
    assert out.exists()

def test_preview_smoke(tmp_path):
    import json

    out = tmp_path / "preview.json"
    assert load("preview").main(["--device", "cpu", "--set", "scene.dx=0.06", "--set", "scene.duration=0.3",
                                 "--frames", "3", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    final, preview = doc["runs"]["final"], doc["runs"]["preview"]
    assert final["particles"][-1] > preview["particles"][-1] > 0
    assert preview["mass"][-1] > 0 and final["mass"][-1] > 0  # (3 frames: one layer each, no flow to compare)
    assert doc["summary"]["centroid_gap_max_m"] >= 0.0 and doc["commit"]


def test_preview_at_rest_smoke(tmp_path):
    import json

    out = tmp_path / "rest.json"
    assert load("preview_at_rest").main(["--hi", "0.16", "0.08", "0.1", "--factors", "2", "--substeps", "3",
                                         "--seconds", "0.05", "--out", str(out)]) == 0
    final, preview = json.loads(out.read_text())["runs"]
    assert final["particles"] == 8 * 4 * 5 and preview["particles"] == 4 * 2 * 2 and preview["dx"] == 0.04
    assert 0.0 <= preview["max_speed_first_substeps"] < 1.0 and preview["mass_kg"] < final["mass_kg"]


def test_example_scenes_contour_reach_headline(tmp_path):
    # --reach contour runs pair with the default-reach fixed-h run; --cost-rounds re-times them
    mod = load("example_scenes")
    rows = mod.main(["--device", "cpu", "--dx", "0.08", "--frames", "2", "--scenes", "keyframed_object",
                     "--reach", "h0", "contour", "--contour-scale", "1.5", "--cost-rounds", "1", "--cost-frames", "2"])
    assert [(r["reach"], r["contour_scale"]) for r in rows] == [("h0", None), ("contour", 1.5)]
    (item,) = mod.headline(rows)
    assert item["reach"] == "contour" and item["adaptive"] == "none"
    assert item["cost"]["rounds"] == 1 and item["cost"]["ratio"] > 0.0
    assert item["tracking_error_common"]["fixed"] == item["tracking_error"]["fixed"]  # the default reach is the common one
    first = rows[1]["samples"][0]
    assert first["region_radius_mean_over_h0"] < rows[0]["samples"][0]["region_radius_mean_over_h0"]


def test_example_scenes_merge_and_minor_points(tmp_path):
    # runs split over two calls join into one headline; minor-point runs pair with the plain skeleton
    mod = load("example_scenes")
    common = ["--device", "cpu", "--dx", "0.08", "--frames", "2", "--scenes", "keyframed_object", "--out", str(tmp_path)]
    mod.main(common + ["--reach", "h0", "--tag", "_a"])
    mod.main(common + ["--reach", "contour", "--minor-points", "--tag", "_b"])
    rows = mod.main(["--merge", str(tmp_path / "example_scenes_a_cpu.json"), str(tmp_path / "example_scenes_b_cpu.json"),
                     "--out", str(tmp_path), "--tag", "_ab"])
    assert len(rows) == 3
    items = mod.headline(rows)
    assert [(i["reach"], bool(i["options"].get("minor_points"))) for i in items] == [("contour", False),
                                                                                     ("contour", True)]
    assert (tmp_path / "example_scenes_ab_cpu.json").exists()
    # with an h0 run that has minor points too, a contour run with minor points is also compared with it
    rows = mod.main(common + ["--reach", "h0", "contour", "--minor-points", "--tag", "_c"])
    items = {(i["reach"], bool(i["options"].get("minor_points"))): i for i in mod.headline(rows)}
    minor_h0 = next(r for r in rows if r["reach"] == "h0" and r["options"].get("minor_points"))
    assert "against_minor_h0" not in items[("h0", True)] and "against_minor_h0" not in items[("contour", False)]
    against = items[("contour", True)]["against_minor_h0"]
    assert against["cost"]["fixed_s_per_frame"] == minor_h0["seconds_per_frame"]


def test_example_scenes_c_scene_and_stiffness(tmp_path):
    # --scenes keyframed_c is the concave C; its contour runs pair with the C's own baseline, and
    # --stiffness runs them with other k_a (recorded per run)
    mod = load("example_scenes")
    rows = mod.main(["--device", "cpu", "--dx", "0.08", "--frames", "2", "--scenes", "keyframed_c",
                     "--reach", "h0", "contour", "--contour-scale", "1.5", "--stiffness", "scene", "300"])
    assert [(r["scene"], r["reach"], r["stiffness"]) for r in rows] == [("keyframed_c", "h0", 100.0),
                                                                         ("keyframed_c", "contour", 100.0),
                                                                         ("keyframed_c", "contour", 300.0)]
    items = mod.headline(rows)
    assert [i["stiffness"] for i in items] == [100.0, 300.0] and all(i["scene"] == "keyframed_c" for i in items)
    # --stiffness-h0: an h0 run at each given k_a too; the baseline stays the scene's own stiffness
    rows = mod.main(["--device", "cpu", "--dx", "0.08", "--frames", "2", "--scenes", "keyframed_c",
                     "--reach", "h0", "--stiffness", "scene", "300", "--stiffness-h0"])
    assert [(r["reach"], r["stiffness"], r["stiffness_set"]) for r in rows] == [("h0", 100.0, False), ("h0", 300.0, True)]
    (item,) = mod.headline(rows)
    assert item["stiffness"] == 300.0 and item["cost"]["fixed_s_per_frame"] == rows[0]["seconds_per_frame"]


def test_stream_tube_loss_smoke(tmp_path):
    # where the stream leaves its band: per-sample shares and the rim forces through the control's funcs
    out = tmp_path / "loss.json"
    res = load("stream_tube_loss").main(["--device", "cpu", "--dx", "0.08", "--frames", "4", "--samples", "2",
                                         "--cases", "h0", "contour:1.5,stiffness=500", "--out", str(out)])
    assert out.exists() and [r["case"] for r in res["runs"]] == ["h0", "contour:1.5,stiffness=500"]
    assert res["runs"][1]["control"] == {"reach": "contour", "contour_scale": 1.5, "match_pull": False, "stiffness": 500.0}
    rim = res["rim"]["regions"]
    assert rim["contour:1.5,stiffness=500"]["stiffness"] == 500.0
    # at the tube's edge nothing pulls; beyond it the smaller region pulls less and leaves more gravity
    h0, c = rim["h0"], rim["contour:1.5,stiffness=500"]
    assert h0["attraction_m_s2"][0] == 0.0 and c["gravity_left"][-1] > 0.5 and h0["gravity_left"][-1] == 0.0
    assert all(a < b for a, b in zip(c["attraction_m_s2"][1:], h0["attraction_m_s2"][1:]))
    tube, d, R = res["rim"]["tube_m"], 1.1 * res["rim"]["tube_m"], c["region_m"]  # k_a w(d, R) (d - tube)
    assert c["attraction_m_s2"][1] == pytest.approx(500.0 * (1.0 - (d / R) ** 2) ** 3 * (d - tube), rel=1e-3)
    for s in res["runs"][0]["samples"]:
        assert 0.0 <= s["band_share"] <= 1.0 and s["active_nodes"] >= 0


def test_launch_count_smoke(tmp_path):
    """One sub-step's device work: the fixed-h and continuity steps zero, copy and fill nothing of
    their own (the wall-mass pass leaves the wall sums ready, choose_time_step resets the limits),
    AKDE builds no grid of its own (its pilot reads the solver's cell sort), none reads the host."""
    import warp as wp

    launch = wp.launch
    res = load("launch_count").main(["--device", "cpu", "--n", "1e3", "--steps", "1",
                                     "--scenes", "fixed", "continuity", "akde", "--out", str(tmp_path / "lc.json")])
    assert wp.launch is launch  # the shim is gone again
    for name, row in res["scenes"].items():
        items = row["items"]
        assert row["host_reads_per_substep"] == 0, name
        assert not any(k.startswith(("array.zero_", "array.fill_", "copy")) for k in items) or name == "akde", (name, items)
        assert "HashGrid.build" not in items, name
    # rebin, sort, ranges, gather, 2 pair passes, the walls' pressure terms (on CUDA their gather of
    # the sums writes them; the CPU density pass scatters the sums, one small pass makes the terms),
    # face, walls, dt, integrate
    assert res["scenes"]["fixed"]["items_per_substep"] == 11
    assert res["scenes"]["akde"]["items"]["launch pilot_density_cells"] == 1
    assert (tmp_path / "lc.json").exists()


def test_pair_pass_anatomy_smoke(tmp_path):
    """gpu_all.sh part6 runs it at 1M: every row launches on the solver's own sort and is timed."""
    res = load("pair_pass_anatomy").main(["--device", "cpu", "--n", "1e3", "--repeat", "1", "--out", str(tmp_path)])
    assert set(res["ms"]) >= {"bare_hashgrid", "cells27", "rows", "production", "wall_sums", "forces", "forces_nowall",
                              "production_lanes32", "wall_sums_lanes32", "forces_lanes32"}
    assert all(ms > 0.0 for ms in res["ms"].values()) and res["walls"] > 0
    # the wall_sums row's list holds the wall particles with fluid within reach, not all of them
    assert 0 < res["active_walls"] < res["walls"]
    assert (tmp_path / "pair_pass_anatomy.json").exists()


def test_adaptive_passes_smoke(tmp_path):
    """gpu_all.sh part6 runs it at 1M: the far-mark rules and the three pilots run, and the pilot on
    the solver's cells gives the HashGrid pilot's neighbour counts and its densities to rounding."""
    rows = load("adaptive_passes").main(["--device", "cpu", "--n", "2e3", "--repeat", "1", "--out", str(tmp_path)])
    marks = [r for r in rows if r["part"] == "marks"]
    (pilot,) = [r for r in rows if r["part"] == "pilot"]
    assert [r["mode"] for r in marks] == ["skeletal", "sparse"] and all(r["ms_pair_passes"]["fixed h"] > 0 for r in marks)
    assert pilot["identical"] and pilot["cells_counts_identical"] and pilot["cells_rho_max_rel_diff"] < 1e-5
    assert (tmp_path / "adaptive_passes_cpu.json").exists()


def test_c_minor_coverage_counts_the_medial_nodes():
    # the minor nodes' summed region weight on the C after one frame: the medial points (spacing 2)
    # add two nodes per level and leave fewer particles uncovered than the critical points alone
    mod = load("c_minor_coverage")
    none, medial = mod.coverage(0.08, None, "cpu"), mod.coverage(0.08, 2.0, "cpu")
    assert none["minor_nodes"] == 24 and medial["minor_nodes"] == 40
    assert medial["share_below_0.1"] <= none["share_below_0.1"]
    assert medial["arms_middle_median"] > none["arms_middle_median"]


def test_spheric_test2_smoke(tmp_path):
    """Test 2 at a very coarse dx for 0.3 s: finite heights and pressures, every key, the files."""
    result = load("spheric_test2").main(["--device", "cpu", "--dx", "0.08", "--end-time", "0.3", "--sample-dt", "0.005",
                                         "--no-plot", "--out", str(tmp_path)])
    assert {"meta", "heights", "pressures", "h2_rms", "h4_rms", "p1_peak", "p1_plateau", "goals"} <= set(result)
    assert set(result["heights"]) == {"H1", "H2", "H3", "H4"} and len(result["pressures"]) == 8
    assert math.isfinite(result["h2_rms"]) and math.isfinite(result["h4_rms"]) and math.isfinite(result["p1_peak"])
    assert result["p1_plateau"] is None  # the run stops before the 0.6-1.0 s plateau
    h4 = result["heights"]["H4"]
    assert 0.4 < h4["max_sim"] < 0.7  # the reservoir probe starts in the 0.55 m column
    assert result["heights"]["H1"]["arrival_measured"] == pytest.approx(0.218, abs=0.01)
    meta = result["meta"]
    assert meta["particles"] > 1000 and meta["substeps"] > 0 and meta["commit"] is not None and meta["cpu"]
    assert (tmp_path / "spheric_test2_dx0.08_t0.3.json").exists() and (tmp_path / "spheric_test2_dx0.08_t0.3.npz").exists()


def test_spheric_test2_probe_rules_on_a_resting_lattice():
    """The height and pressure probes of benchmarks/spheric_test2.py on water at rest: a lattice
    0.4 m deep with p = rho0 g (H - y) reads H at every height probe and rho0 g (H - y) at the
    sensors (1.5 h0 off the box face, kernel-interpolated; on the face, the 9 mm face probe), 0 where
    the probe is dry."""
    b = load("spheric_test2")
    dx, h0, depth = 0.02, 0.024, 0.4
    axes = [np.arange(0.5 * dx, 3.0, dx), np.arange(0.5 * dx, depth, dx), np.arange(0.5 * dx, 1.0, dx)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    p = 1000.0 * 9.81 * (depth - x[:, 1])
    volume = np.full(len(x), dx**3)
    heights, pressures = b.sample(x, p, volume, h0, b.probe_lines(), b.sensor_positions(h0))
    for name, h in heights.items():
        assert h == pytest.approx(depth, rel=0.01), name
    sensors = b.sensor_positions(h0)
    # 1.5 h0 off the box's front face (x) and its top (y, the data's z), 0.176 m from the box's sides
    np.testing.assert_allclose(sensors["P1"], [2.3955 - 1.5 * h0, 0.021, 1.0 - (0.7015 - 0.176)])
    np.testing.assert_allclose(sensors["P5"], [2.4165, 0.161 + 1.5 * h0, 1.0 - (0.2985 + 0.176)])
    for name in ("P2", "P3", "P4", "P5"):  # clear of the floor: the linear field is read exactly
        assert pressures[name] == pytest.approx(1000.0 * 9.81 * (depth - sensors[name][1]), rel=0.01), name
    # the face probe extrapolates to the face with the hydrostatic term (Adami et al. 2012): exact for
    # water at rest at every sensor, the floor's corner (P1, 2.1 cm up) included; the box is kept dry
    box = (x[:, 0] > 2.3955) & (x[:, 0] < 2.5565) & (x[:, 1] < 0.161) & (np.abs(x[:, 2] - 0.5) < 0.2015)
    faces = {name: (b.disc_points(c, n), n) for name, (c, n) in b.sensor_faces().items()}
    rho = np.full(len(x), 1000.0)
    _, on_faces = b.sample(x[~box], p[~box], volume[~box], h0, b.probe_lines(), sensors, rho[~box], faces)
    for name, (c, n) in b.sensor_faces().items():
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12 and abs(np.dot(faces[name][0][1:] - c, n)).max() < 1e-12
        assert on_faces[f"{name}_face"] == pytest.approx(1000.0 * 9.81 * (depth - c[1]), rel=1e-6), name
    np.testing.assert_allclose(b.sensor_faces()["P1"][0], [2.3955, 0.021, 1.0 - (0.7015 - 0.176)])
    np.testing.assert_allclose(b.sensor_faces()["P5"][1], [0.0, 1.0, 0.0], atol=1e-12)
    dry = x[:, 1] < 0.04  # two layers, 4 cm of water: the top sensors are dry
    heights, pressures = b.sample(x[dry], p[dry], volume[dry], h0, b.probe_lines(), sensors, rho[dry], faces)
    assert pressures["P8"] == 0.0 and heights["H2"] == pytest.approx(0.04, rel=0.01)
    assert pressures["P8_face"] == 0.0 and pressures["P1_face"] > 0.0


def test_spheric_test2_heights_of_the_built_column_at_rest():
    """The reservoir probe H4 on the built scene at t = 0 reads the column's height (9 lattice
    layers, 0.54 m at dx = 0.06) to 1%: the probe volume is the particle's rest share dx^3 m / m0,
    not m / rho, which the free surface's summation-density deficit inflates (0.555 m)."""
    import skelsph_warp

    b = load("spheric_test2")
    dx = 0.06
    r = skelsph_warp.build("spheric_test2", device="cpu", scene={"dx": dx, "duration": 0.1})
    sim = r.sim
    masses = np.asarray(sim.masses(), dtype=np.float64)
    volume = b.probe_volume(dx, masses, float(np.median(masses)))
    x = np.asarray(sim.positions(), dtype=np.float64)
    h0 = float(sim.h0)
    heights, _ = b.sample(x, np.asarray(sim.pressure(), dtype=np.float64), volume, h0, b.probe_lines(),
                          b.sensor_positions(h0))
    column = r.scene.extras["column_height"]
    assert column == pytest.approx(0.54)
    assert heights["H4"] == pytest.approx(column, rel=0.01)
    assert heights["H1"] == heights["H2"] == heights["H3"] == 0.0  # downstream of the column: dry


def test_spheric_test2_summary_return_wave_and_common_window(tmp_path):
    """The summary's H4 return-wave time (3 cm over the 2.3-2.5 s minimum) and its RMS over a
    window every run reaches, on a synthetic series equal to the measurement but shifted."""
    summary = load("spheric_test2_summary")
    bench = load("spheric_test2")
    t = np.arange(0.0, 4.0, 0.001)
    h4 = np.where(t < 2.8, 0.12, 0.30)
    assert summary.return_wave(t, h4) == pytest.approx(2.8, abs=0.002)
    assert summary.return_wave(t[t < 2.4], h4[t < 2.4]) is None  # the run ends first
    measured = {"t": t, "H2": np.full_like(t, 0.2), "H4": h4}
    np.savez(tmp_path / "run.npz", t=t, H2=np.full_like(t, 0.2 + 0.011), H4=h4)
    rms = summary.rms_over({"_npz": tmp_path / "run.npz"}, measured, 3.0, bench)
    assert rms["H2"] == pytest.approx(0.011 / 0.55, rel=1e-6) and rms["H4"] == pytest.approx(0.0, abs=1e-12)


def test_deforming_keys_smoke(tmp_path):
    out = tmp_path / "deform.json"
    rows = load("deforming_keys").main(["--device", "cpu", "--dx", "0.08", "--motions", "bend", "--cases",
                                        "vertices+plain:new", "levels+plain:old", "--out", str(out)])
    assert out.exists() and [r["case"] for r in rows] == ["vertices+plain:new", "levels+plain:old"]
    assert rows[0]["reach"] == "contour" and rows[1]["reach"] == "h0" and all(r["finite"] for r in rows)
    assert all(0.0 <= s <= 1.0 for r in rows for _, s in r["inside_at_keys"]) and len(rows[0]["inside_at_keys"]) == 2
    with pytest.raises(SystemExit):
        load("deforming_keys").main(["--cases", "mesh:new"])


def test_lobovsky_probes_on_water_at_rest(tmp_path):
    """benchmarks/lobovsky.py's sensors on the far wall: on a lattice 0.3 m deep with
    p = rho0 g (H - y) the face probe reads rho0 g (H - y_s) at each sensor's height (3 mm
    included: the wall model's hydrostatic extrapolation), the point probe 1.5 h0 off the wall
    the same to 1% above the floor's reach; the measured series reads as the data README says."""
    b = load("lobovsky")
    dx, h0, depth = 0.02, 0.024, 0.3
    axes = [np.arange(0.5 * dx, 1.61, dx), np.arange(0.5 * dx, depth, dx), np.arange(0.5 * dx, 0.15, dx)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    p = 1000.0 * 9.81 * (depth - x[:, 1])
    probes = b.sensors(h0, 0.009)
    values = b.sample(x, p, np.full(len(x), 1000.0), np.full(len(x), dx**3), h0, probes)
    for name, height in zip(("S1", "S2", "S3", "S4"), (0.003, 0.015, 0.030, 0.080)):
        assert values[f"{name}_face"] == pytest.approx(1000.0 * 9.81 * (depth - height), rel=1e-6), name
    assert values["S4_point"] == pytest.approx(1000.0 * 9.81 * (depth - 0.080), rel=0.01)
    np.testing.assert_allclose(probes["S2"][2], [1.61 - 1.5 * h0, 0.015, 0.075])
    measured = b.read_measured()
    assert len(measured["t"]) == 6251 and measured["t"][-1] == pytest.approx(7.148, abs=1e-3)
    assert np.all(measured["p2.5"] <= measured["median"] + 1e-12) and np.all(measured["median"] <= measured["p97.5"] + 1e-12)
    ref = b.series_metrics(measured["t"], measured["median"], 0.2e-3, 7.148)
    assert 1.8 < ref["peak"] < 1.9 and 2.5 < ref["peak_time"] < 2.7 and 0.55 < ref["plateau"] < 0.65


def test_lobovsky_smoke(tmp_path):
    """A very coarse, very short run: every sensor and probe, the files, the table."""
    out = load("lobovsky").main(["--device", "cpu", "--dx", "0.05", "--end-time", "0.05", "--sample-dt", "0.01",
                                 "--no-plot", "--out", str(tmp_path)])
    (run,) = out["runs"]
    assert set(run["sensors"]) == {"S1", "S2", "S3", "S4"} and run["meta"]["particles"] == 216
    assert run["sensors"]["S2"]["face"]["peak"] == 0.0  # the water has not reached the wall
    assert (tmp_path / "lobovsky_dx0.05.json").exists() and (tmp_path / "lobovsky_summary.md").exists()


def test_step_cpu_time_smoke(capsys):
    import json

    load("step_cpu_time").main(["--size", "512", "--repeats", "2", "--densities", "continuity"])
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["density"] == "continuity" and row["n"] == 512 and row["repeats"] == 2
    assert 0.0 < row["ms_wall_min"] <= row["ms_wall_median"] and 0.0 < row["ms_cpu_min"] <= row["ms_cpu_median"]
