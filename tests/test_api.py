# SPDX-License-Identifier: Apache-2.0
"""The Python API: build from a scene, iterate frames as numpy, write USD, round trip."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import skelsph_warp
from skelsph_warp import api
from skelsph_warp.api import FRAME_KEYS, Run, build
from skelsph_warp.config import load_scene
from skelsph_warp.config import SceneFileError
from skelsph_warp.usd import cache_info, read_frames

README = Path(__file__).resolve().parents[1] / "README.md"
TINY_DAM = {"dx": 0.0146}  # a/10: 200 particles


def test_import_is_light():
    code = ("import sys, skelsph_warp; assert callable(skelsph_warp.__getattr__); "
            "heavy = [m for m in ('warp', 'pxr', 'trimesh', 'matplotlib') if m in sys.modules]; "
            "assert not heavy, heavy; print(skelsph_warp.__version__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert skelsph_warp.build is build and "build" in dir(skelsph_warp)


def test_frames_round_trip_through_usd(device, tmp_path):
    pytest.importorskip("pxr")  # usd-core: a declared dependency, absent on bare GPU hosts
    run = build("dam_break_2d", device=device, scene=TINY_DAM)
    assert isinstance(run, Run) and run.sim.n == 200 and run.device == device
    frames = list(run.frames(3, fps=24))
    assert [f["frame"] for f in frames] == [0, 1, 2]
    assert [f["time"] for f in frames] == pytest.approx([0.0, 1 / 24, 2 / 24])
    for f in frames:
        assert set(FRAME_KEYS) <= set(f)
        assert f["positions"].shape == (200, 2) and f["positions"].dtype == np.float32
        assert f["ids"].dtype == np.int32 and f["skeletal"].dtype == np.int32
    assert not np.array_equal(frames[0]["positions"], frames[2]["positions"])  # copies, not live views
    assert np.array_equal(frames[0]["ids"], np.arange(200))

    result = run.write_usd(tmp_path / "dam.usdc", frames, fps=24)
    assert result["frames"] == 3 and (result["first"], result["last"]) == (0, 2)
    back = read_frames(tmp_path / "dam.usdc")
    assert sorted(back) == [0.0, 1.0, 2.0]
    for f in frames:
        b = back[float(f["frame"])]
        np.testing.assert_array_equal(b["points"][:, :2], f["positions"])
        np.testing.assert_array_equal(b["points"][:, 2], 0.0)
        np.testing.assert_array_equal(b["velocities"][:, :2], f["velocities"])
        np.testing.assert_array_equal(b["ids"], f["ids"])
        for key in ("density", "pressure", "smoothing_length", "skeletal"):
            np.testing.assert_array_equal(b[key], f[key])
        np.testing.assert_allclose(b["widths"], np.sqrt(f["mass"] / f["density"]), rtol=1e-6)
    info = cache_info(tmp_path / "dam.usdc")
    assert info["fps"] == 24.0 and info["dim"] == 2 and (info["start"], info["end"]) == (0.0, 2.0)


def test_write_usd_runs_on_and_refuses_existing_output(tmp_path):
    run = build("dam_break_2d", device="cpu", scene=TINY_DAM, output={"fps": 30})
    first = next(run.frames(1))
    assert first["frame"] == 0 and run.fps == 30
    seen = []
    out = run.write_usd(tmp_path / "a.usdc", 2, progress=seen.append)
    assert out["frames"] == 2 and (out["first"], out["last"]) == (1, 2)  # the run goes on
    assert [s["frame"] for s in seen] == [1, 2] and all(s["substeps"] > 0 for s in seen)
    assert {"index", "total", "time", "particles", "substeps_per_second", "elapsed"} <= set(seen[0])
    assert sorted(read_frames(tmp_path / "a.usdc")) == [1.0, 2.0]
    with pytest.raises(FileExistsError, match="overwrite=True"):
        run.write_usd(tmp_path / "a.usdc", 5)
    assert run.frame == 2  # refused before stepping
    with pytest.raises(ValueError, match="fps: this run's frames are at 30 fps"):
        next(run.frames(1, fps=24))
    run.write_usd(tmp_path / "a.usdc", 1, overwrite=True)
    assert sorted(read_frames(tmp_path / "a.usdc")) == [3.0]


def test_interrupt_keeps_finished_frames(tmp_path):
    run = build("dam_break_2d", device="cpu", scene=TINY_DAM)

    def stop_after_second(info):
        if info["index"] == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run.write_usd(tmp_path / "k.usdc", 10, fps=24, progress=stop_after_second)
    assert sorted(read_frames(tmp_path / "k.usdc")) == [0.0, 1.0]


def test_path_following_scene_writes_its_skeleton(tmp_path):
    run = build("default", device="cpu", scene={"dx": 0.06, "nodes": 8})
    assert run.skeleton is not None and run.control is not None and run.emitters
    run.write_usd(tmp_path / "p.usdc", 3)
    back = read_frames(tmp_path / "p.usdc")
    last = back[2.0]
    assert last["skeleton_segments"].shape == (7, 2, 3) and len(last["critical_points"]) == 8
    np.testing.assert_allclose(last["critical_points"], run.skeleton.nodes, atol=1e-6)
    assert len(last["mesh_points"]) > 0  # the path's tube
    assert last["skeletal"].sum() >= 1  # nodes near the nozzle hold skeletal particles
    assert len(last["ids"]) >= len(back[0.0]["ids"])  # the emitter adds particles


def test_keyframed_scene_animates_skeleton_and_mesh(tmp_path):
    run = build("keyframed_torus", device="cpu")
    assert not run.skeleton.is_static
    frames = list(run.frames(2))
    assert "skeleton_nodes" in frames[1]
    t_last = float(run.skeleton.times[-1])
    later = {**frames[1], "frame": 90, "time": t_last, "skeleton_nodes": run.skeleton.positions(t_last)}
    run.write_usd(tmp_path / "k.usdc", [frames[0], later])
    back = read_frames(tmp_path / "k.usdc")
    np.testing.assert_allclose(back[0.0]["mesh_transform"], np.eye(4), atol=1e-5)
    moved = back[90.0]
    np.testing.assert_allclose(moved["critical_points"], run.skeleton.positions(t_last), atol=1e-5)
    # the guide mesh follows the key-frame poses: at each key it lies on that key's object
    rest = np.asarray(run.guide_mesh.vertices)
    for t, target in run.builder_result.targets:
        m = run.guide_mesh_transform(t)
        np.testing.assert_allclose(rest @ m[:3, :3].T + m[:3, 3], target.vertices, atol=1e-6)
    np.testing.assert_allclose(moved["mesh_transform"], run.guide_mesh_transform(t_last), atol=1e-6)
    between = run.guide_mesh_transform(0.5 * t_last)
    np.testing.assert_allclose(between[:3, :3] @ between[:3, :3].T, np.eye(3), atol=1e-9)  # stays rigid


def test_adaptive_scene_adapts_lengths():
    run = build("akde_dam_break", device="cpu", scene=TINY_DAM)
    assert run.smoothing is not None and run.smoothing.mode == "all"
    frames = list(run.frames(2))
    h = frames[1]["smoothing_length"]
    assert h.min() < h.max()  # lengths differ from particle to particle
    assert h.min() >= 0.75 * run.sim.h0 * (1 - 1e-6) and h.max() <= 2.0 * run.sim.h0 * (1 + 1e-6)


def test_skeletal_lengths_under_path_guiding():
    # path guiding re-chooses the skeletal particles every step; each node's length carries over
    # to its new particle and the ring contour (tube radius r) draws its circumference kappa*h
    # towards r (eq. 4.2)
    # the h0 reach (twice the tube): the stream reaches the nodes this test counts within 6 frames
    run = build("default", device="cpu", adaptive={"mode": "skeletal", "h_max_ratio": 4.0}, control={"reach": "h0"})
    h0, r = run.sim.h0, float(run.skeleton.radius[0])
    frames = list(run.frames(6))
    assert run.control.skeletal_particles()[-1] == -1  # the path's far end holds no particle yet
    f = frames[-1]
    held = np.unique(run.control.skeletal_particles())
    held = held[held >= 0]
    assert held.size >= 3 and np.all(np.isfinite(f["positions"]))
    h = f["smoothing_length"]
    others = np.delete(h, held)
    assert np.allclose(others, h0)  # only skeletal particles adapt
    fixed_point = r / run.sim.support  # kappa h = r (1.25 h0 for the default 0.12 m tube at dx = 0.04)
    assert np.all(h[held] > 1.1 * h0) and np.all(h[held] <= 4.0 * h0 * (1 + 1e-6))  # grown towards it
    assert abs(np.median(h[held]) - fixed_point) < 0.2 * fixed_point


def test_build_errors_name_the_key():
    with pytest.raises(SceneFileError, match=r"dam_break_2d\.toml.*: scene\.dx: must be finite and > 0"):
        build("dam_break_2d", scene={"dx": -1.0})
    with pytest.raises(SceneFileError, match=r"control: scene builder 'dam_break' has no skeleton"):
        build("dam_break_2d", control={"stiffness": 10.0})
    with pytest.raises(ValueError, match=r"device: 'cuda:99' is not available"):
        build("dam_break_2d", device="cuda:99")
    with pytest.raises(SceneFileError, match=r"fluid\.gravity: a 2D scene needs gz = 0"):
        build("dam_break_2d", scene=TINY_DAM, fluid={"gravity": [0.0, -9.81, 1.0]})


def test_readme_api_example_runs(tmp_path, monkeypatch):
    text = README.read_text()
    section = text.split("## Python API", 1)[1]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert blocks, "README's Python API section has no python code block"
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], "README.md", "exec"), {"__name__": "readme"})
    assert list(tmp_path.glob("out/*.usdc"))


# -- end time, resume, quiet output ---------------------------------------------------------

SMALL_STREAM = {"dx": 0.06, "duration": 1.0}  # the default scene at a coarse resolution


def _same_frames(a, b):
    fa, fb = read_frames(a), read_frames(b)
    assert list(fa) == list(fb)
    for t in fa:
        for key in fa[t]:
            np.testing.assert_array_equal(fa[t][key], fb[t][key], err_msg=f"time {t}, {key}")
    return fa


def test_end_time_sets_the_frame_count():
    run = build("dam_break_2d", device="cpu", scene=TINY_DAM, output={"end_time": 0.5})
    assert run.fps == 24 and run.frames_default == 13  # frames 0..12, the last at 0.5 s
    assert api.frames_for_end_time(0.51, 24) == 14 and api.frames_for_end_time(0.0, 24) == 1
    with pytest.raises(SceneFileError, match=r"output\.end_time: 0\.5 s at 24 fps is 13 frames .* "
                                             r"output\.frames = 12 disagrees"):
        build("dam_break_2d", scene=TINY_DAM, output={"end_time": 0.5, "frames": 12})


@pytest.mark.parametrize("scene, tables, stop", [
    ("default", {"scene": SMALL_STREAM}, 4),  # path guiding, emitter, inflow
    ("keyframed_torus", {"scene": {"dx": 0.08}, "adaptive": {"mode": "skeletal"}}, 3),  # object guiding, adapted h
])
def test_resume_continues_bit_identically(tmp_path, scene, tables, stop):
    """Stop after frame `stop`, resume: every frame equals an uninterrupted run's, bit for bit
    (CPU: Warp's CPU kernels run in index order, so float atomics sum in the same order)."""
    total = 9
    whole = tmp_path / "whole.usdc"
    build(scene, device="cpu", **tables).write_usd(whole, total)
    part = tmp_path / "part.usdc"
    first = build(scene, device="cpu", **tables)
    first.write_usd(part, stop + 1)  # frames 0..stop, then the process "stops"
    run = skelsph_warp.resume(part, frames=total)  # the package-level name is the function
    assert run.frame == stop and run.sim.time == pytest.approx(stop / run.fps, abs=1e-12)
    result = run.write_usd()
    assert (result["first"], result["last"]) == (stop + 1, total - 1)
    frames = _same_frames(whole, part)
    assert len(frames) == total and cache_info(part)["end"] == total - 1


def test_resume_refuses_another_scene_version_or_dimension(tmp_path):
    import json

    from skelsph_warp.resume_state import state_path
    from skelsph_warp.usd import ResumeError

    out = tmp_path / "d.usdc"
    build("dam_break_2d", device="cpu", scene=TINY_DAM).write_usd(out, 2)
    folder = out.with_suffix(".frames")
    snapshot = lambda: (out.read_bytes(), {p.name: p.read_bytes() for p in sorted(folder.iterdir())})  # noqa: E731
    before = snapshot()
    with pytest.raises(ResumeError, match=r"another scene .*scene\.dx: 0\.0146 in the cache, 0\.0073 now"):
        api.resume(out, "dam_break_2d")  # the file's own dx
    with pytest.raises(ResumeError, match=r"scene\.dim: 2 in the cache, 3 now"):
        api.resume(out, load_scene("dam_break_2d").replace(scene={**TINY_DAM, "dim": 3}))
    with pytest.raises(ResumeError, match="only output.frames"):
        api.resume(out, fluid={"viscosity": "laminar"})
    data = dict(np.load(state_path(out)))
    header = json.loads(str(data.pop("header")))
    header["version"] = "0.0.1"
    with open(state_path(out), "wb") as f:
        np.savez(f, header=np.array(json.dumps(header)), **data)
    with pytest.raises(ResumeError, match="written by skelsph_warp 0.0.1"):
        api.resume(out)
    before = snapshot()  # (the state file was rewritten by the test itself)
    state_path(out).unlink()
    with pytest.raises(ResumeError, match="no resume state"):
        api.resume(out)
    after = snapshot()
    assert after[0] == before[0] and set(after[1]) == set(before[1]) - {"resume.npz"}


QUIET_RUN = ("import skelsph_warp{extra}; "
             "run = skelsph_warp.build('dam_break_2d', device='cpu', scene={{'dx': 0.0146}}); "
             "list(run.frames(2))")


def test_api_is_quiet_by_default_and_verbose_on_request():
    """No Warp banner, module-load lines or CUDA-driver warning from the API unless
    skelsph_warp.set_verbose(True)."""
    quiet = subprocess.run([sys.executable, "-c", QUIET_RUN.format(extra="")], capture_output=True, text=True,
                           timeout=300)
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout == "" and quiet.stderr == ""
    loud = subprocess.run([sys.executable, "-c", QUIET_RUN.format(extra="; skelsph_warp.set_verbose(True)")],
                          capture_output=True, text=True, timeout=300)
    assert loud.returncode == 0, loud.stderr
    assert "Module " in loud.stdout and "Warp " in loud.stdout


def test_warp_filter_counts_compiles_and_drops_the_driver_warning():
    from skelsph_warp import _warp_output as wo

    passed = []

    class Previous:
        def warning(self, message, category=None, stacklevel=1):
            passed.append(message)

        def error(self, message):
            passed.append("error: " + message)

    calls = []
    wo.set_compile_callback(lambda: calls.append(1))
    try:
        f = wo._Filter(Previous())
        before = wo.compile_count()
        f.info("Module a 1234567 load on device 'cpu' took 1.00 ms  (cached)")
        f.info("Module b 1234567 load on device 'cpu' took 900.00 ms  (compiled)")
        f.info("Module c 1234567 load on device 'cpu' took 800.00 ms  (compiled)")
        f.warning("Could not find or load the NVIDIA CUDA driver. GPU execution will not be available.")
        f.warning("something else")
        f.error("bad")
        assert wo.compile_count() - before == 2 and calls == [1]  # announced once
        assert passed == ["something else", "error: bad"]
    finally:
        wo.set_compile_callback(None)


def test_preview_samples_the_fluid_at_the_coarse_spacing(tmp_path):
    final = build("keyframed_torus", device="cpu", scene={"dx": 0.06})
    preview = build("keyframed_torus", device="cpu", preview=2, scene={"dx": 0.06})
    assert preview.preview == 2 and preview.scene.dx == pytest.approx(0.12)
    a, b = final.snapshot(), preview.snapshot()
    assert len(b["ids"]) < len(a["ids"]) / 2  # 1/8 inside; a ring 3 dx thick is mostly edge cells
    np.testing.assert_allclose(b["mass"], 8 * a["mass"].max(), rtol=1e-6)  # the rest density at dx'
    np.testing.assert_allclose(b["mass"] @ b["positions"] / b["mass"].sum(),
                               a["mass"] @ a["positions"] / a["mass"].sum(), atol=1e-5)
    with pytest.raises(SceneFileError, match="preview: expected a coarsening factor"):
        build("keyframed_torus", preview=5)
    out = preview.write_usd(tmp_path / "p.usdc", 2)
    assert out["frames"] == 2


def test_resume_after_a_kill_between_a_frame_and_its_state(tmp_path):
    """A kill after frame k is on disk but before its state file: the state is frame k-1's;
    resuming recomputes frame k without writing it again and continues identically."""
    import shutil

    from skelsph_warp.resume_state import state_path

    whole, part = tmp_path / "whole.usdc", tmp_path / "part.usdc"
    build("dam_break_2d", device="cpu", scene=TINY_DAM).write_usd(whole, 6)
    older = tmp_path / "older.npz"

    def keep_frame_2_state(info):
        if info["frame"] == 2:
            shutil.copy(state_path(part), older)

    build("dam_break_2d", device="cpu", scene=TINY_DAM).write_usd(part, 4, progress=keep_frame_2_state)
    shutil.copy(older, state_path(part))  # frames 0-3 on disk, the state of frame 2
    run = skelsph_warp.resume(part, frames=6)
    assert run.frame == 2
    result = run.write_usd()
    assert (result["first"], result["last"], result["frames"]) == (4, 5, 2)
    _same_frames(whole, part)


def test_preview_emitter_keeps_the_mass_flow():
    final = build("default", device="cpu")
    preview = build("default", device="cpu", preview=2)
    flow = [r.emitters[0].rate * r.sim.particle_mass for r in (final, preview)]  # [kg/s]
    assert preview.sim.particle_mass == pytest.approx(8 * final.sim.particle_mass)
    assert flow[1] == pytest.approx(flow[0], rel=1e-9)
