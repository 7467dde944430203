# SPDX-License-Identifier: Apache-2.0
"""The ``skelsph`` command line, run in-process through ``main(argv)`` (one console-script run)."""

import io
import shutil
import subprocess
import sys

import numpy as np
import pytest

from skelsph_warp import api
from skelsph_warp.cli import ProgressBar, main
from skelsph_warp.config import builtin_scenes
from skelsph_warp.usd import cache_info, read_frames

TINY_DAM = ["dam_break_2d", "--set", "scene.dx=0.0146"]  # 200 particles


def one_line_error(capsys, code, rc=2):
    assert code == rc
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skelsph: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def test_help_lists_every_option(capsys):
    assert main(["--help"]) == 0
    top = capsys.readouterr().out
    for word in ("run", "scenes", "validate", "render", "--debug", "--quiet", "--version"):
        assert word in top
    assert main(["run", "--help"]) == 0
    run_help = capsys.readouterr().out
    for opt in ("SCENE", "--output", "--frames", "--end-time", "--fps", "--device", "--set", "--force", "--resume",
                "--preview", "--debug", "--quiet"):
        assert opt in run_help
    assert main(["render", "--help"]) == 0
    render_help = capsys.readouterr().out
    for opt in ("CACHE", "--output", "--time", "--color-by", "--axes", "--dpi"):
        assert opt in render_help
    assert main([]) == 2  # no command: help, usage exit code


def test_run_default_scene_writes_a_valid_cache(tmp_path, capsys):
    out = tmp_path / "default.usdc"
    assert main(["run", "-o", str(out), "--frames", "3", "--device", "cpu", "--set", "scene.dx=0.06"]) == 0
    text = capsys.readouterr()
    assert "wrote" in text.out and str(out) in text.out
    assert "frame 1/3" not in text.err  # no progress bar when stderr is not a terminal
    frames = read_frames(out)
    assert sorted(frames) == [0.0, 1.0, 2.0]
    assert "skeleton_segments" in frames[2.0] and frames[2.0]["skeletal"].sum() >= 1
    info = cache_info(out)
    assert info["fps"] == 24.0 and info["default_prim"] == "/World" and info["up_axis"] == "Y"


def test_existing_output_needs_force(tmp_path, capsys, monkeypatch):
    out = tmp_path / "d.usdc"
    out.write_bytes(b"not mine")
    built = []
    monkeypatch.setattr(api.Run, "__init__", lambda self, *a, **k: built.append(1) or None)
    msg = one_line_error(capsys, main(["run", *TINY_DAM, "-o", str(out)]))
    assert "already exists" in msg and "--force" in msg
    assert built == [] and out.read_bytes() == b"not mine"  # refused before building anything
    monkeypatch.undo()
    assert main(["run", *TINY_DAM, "-o", str(out), "--frames", "2", "--force", "-q"]) == 0
    assert capsys.readouterr().out == ""  # --quiet
    assert sorted(read_frames(out)) == [0.0, 1.0]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["run", "--frames", "0"], ["--frames", ">= 1"]),
        (["run", "--fps", "fast"], ["--fps", "expected a number"]),
        (["run", "no_such_scene"], ["no_such_scene", "no such scene", "built-ins"]),
        (["run", "dam_break_2d", "--set", "fluid.viscosty=1"], ["fluid.viscosty", "did you mean 'viscosity'"]),
        (["run", "dam_break_2d", "--set", "fluid.cfl=9"], ["fluid.cfl", "out of range"]),
        (["run", "dam_break_2d", "--set", "viscosity"], ["--set", "TABLE.KEY=VALUE"]),
        (["run", "dam_break_2d", "--device", "cuda:99"], ["device", "'cuda:99'"]),
        (["run", "dam_break_2d", "-o", "out.abc"], ["-o", ".usdc"]),
        (["run", "dam_break_2d", "--bogus"], ["unrecognized arguments: --bogus"]),
        (["explode"], ["invalid choice: 'explode'"]),
        (["render", "missing.usdc"], ["missing.usdc", "no such USD cache"]),
    ],
)
def test_bad_arguments_exit_nonzero_with_one_line(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    msg = one_line_error(capsys, main(argv))
    for w in words:
        assert w in msg, msg


def test_debug_shows_the_traceback(capsys):
    assert main(["run", "no_such_scene", "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_scenes_and_validate(tmp_path, capsys):
    assert main(["scenes"]) == 0
    listing = capsys.readouterr().out
    for name in builtin_scenes():
        assert name in listing
    assert main(["validate", "dam_break_2d", "hydrostatic_tank"]) == 0
    assert capsys.readouterr().out.count(": ok (") == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('[scene]\nbuilder = "dam_break"\n[output]\nfsp = 24\n')
    msg = one_line_error(capsys, main(["validate", str(bad)]))
    assert str(bad) in msg and "output.fsp" in msg and "did you mean 'fps'" in msg


def test_ctrl_c_stops_cleanly_keeping_finished_frames(tmp_path, capsys, monkeypatch):
    calls = []
    advance = api.Run.advance_frame

    def interrupted(self, fps=None):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return advance(self, fps)

    monkeypatch.setattr(api.Run, "advance_frame", interrupted)
    out = tmp_path / "k.usdc"
    assert main(["run", *TINY_DAM, "-o", str(out), "--frames", "10"]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "keeps 2 finished frames (0-1)" in err
    assert f"continue with: skelsph run --resume {out}" in err
    assert sorted(read_frames(out)) == [0.0, 1.0]


def test_render_writes_a_png(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    cache = tmp_path / "r.usdc"
    assert main(["run", *TINY_DAM, "-o", str(cache), "--frames", "2", "-q"]) == 0
    png = tmp_path / "f.png"
    assert main(["render", str(cache), "-o", str(png), "--time", "1", "--color-by", "skeletal", "-q"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    msg = one_line_error(capsys, main(["render", str(cache), "-o", str(png), "--time", "7"]))
    assert "time: 7.0 is not a frame" in msg


def test_progress_bar_only_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    info = {"index": 1, "total": 4, "elapsed": 2.0, "substeps_per_second": 1234.0, "particles": 5320, "time": 0.5,
            "frame_seconds": 1.5, "timed": True}
    quiet = io.StringIO()
    ProgressBar(quiet)(info)
    assert quiet.getvalue() == ""
    tty = Tty()
    bar = ProgressBar(tty)
    bar(info)
    bar.close()
    text = tty.getvalue()
    assert "frame 2/4" in text and "1,234 sub-steps/s" in text and "5,320 particles" in text and text.endswith("\n")
    off = Tty()
    ProgressBar(off, enabled=False)(info)  # --quiet
    assert off.getvalue() == ""


def test_console_script(tmp_path):
    exe = shutil.which("skelsph")
    cmd = [exe] if exe else [sys.executable, "-m", "skelsph_warp"]
    out = tmp_path / "c.usdc"
    done = subprocess.run([*cmd, "run", *TINY_DAM, "-o", str(out), "--frames", "2", "--device", "cpu"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stdout and "frame 1/2" not in done.stderr
    frames = read_frames(out)
    assert sorted(frames) == [0.0, 1.0] and np.all(np.isfinite(frames[1.0]["points"]))
    bad = subprocess.run([*cmd, "run", "--frames", "-3"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("skelsph: error: ")


# -- output lock, writability, regime warning ---------------------------------------------------


def _refuse_building(monkeypatch):
    built = []
    monkeypatch.setattr(api.Run, "__init__", lambda self, *a, **k: built.append(1) or None)
    return built


def test_second_writer_on_one_output_is_refused_before_building(tmp_path, capsys, monkeypatch):
    import os

    from skelsph_warp.outlock import OutputLock

    out = tmp_path / "shared.usdc"
    built = _refuse_building(monkeypatch)
    with OutputLock(out):  # another run holds it (flock: a second descriptor conflicts even in-process)
        msg = one_line_error(capsys, main(["run", *TINY_DAM, "-o", str(out), "--force"]))
        assert "another skelsph run" in msg and f"pid {os.getpid()}" in msg and "shared.usdc.lock" in msg
    assert built == [] and not out.exists()
    assert not (tmp_path / "shared.usdc.lock").exists()  # released and removed
    with OutputLock(out) as again:
        assert again.held


def test_lock_of_a_killed_run_does_not_block(tmp_path):
    import os
    import signal

    from skelsph_warp.outlock import OutputLock, OutputLockedError

    out = tmp_path / "k.usdc"
    code = ("import sys, time; from skelsph_warp.outlock import OutputLock; "
            "OutputLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(120)")
    child = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        with pytest.raises(OutputLockedError, match=f"pid {child.pid} "):
            OutputLock(out).acquire()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert (tmp_path / "k.usdc.lock").exists()  # left behind by the killed run ...
    with OutputLock(out) as lock:  # ... and taken over
        assert lock.held


def test_lock_without_fcntl_checks_the_pid(tmp_path, monkeypatch):
    import os
    import socket

    from skelsph_warp import outlock
    from skelsph_warp.outlock import OutputLock, OutputLockedError

    monkeypatch.setattr(outlock, "fcntl", None)  # the Windows path: exclusive create + pid check
    out = tmp_path / "w.usdc"
    lock_file = tmp_path / "w.usdc.lock"
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    lock_file.write_text(f"{int(gone.stdout)} {socket.gethostname()} 2026-01-01T00:00:00\n")  # a dead process
    with OutputLock(out):
        assert lock_file.read_text().split()[0] == str(os.getpid())
        with pytest.raises(OutputLockedError, match=f"pid {os.getpid()} "):
            OutputLock(out).acquire()  # a live one
    assert not lock_file.exists()


def test_unwritable_output_is_refused_before_building(tmp_path, capsys, monkeypatch):
    import errno
    import os

    from skelsph_warp import outlock

    built = _refuse_building(monkeypatch)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    msg = one_line_error(capsys, main(["run", *TINY_DAM, "-o", str(blocker / "sub" / "x.usdc")]))
    assert "a_file is a file, not a folder" in msg
    real_open = os.open

    def denied(path, *a, **k):
        if str(path).endswith(".lock"):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(outlock.os, "open", denied)  # also as root, who ignores chmod
    msg = one_line_error(capsys, main(["run", *TINY_DAM, "-o", str(tmp_path / "ro" / "x.usdc")]))
    assert "cannot write in" in msg and "Permission denied" in msg and "Traceback" not in msg
    assert built == []


def test_leaving_the_weakly_compressible_regime_is_reported(tmp_path, capsys):
    from skelsph_warp.api import CompressibilityWarning

    slow_sound = ["--set", "fluid.sound_speed=1.5"]  # c0/3 = 0.5 m/s; the collapsing column is faster
    run = api.build("dam_break_2d", device="cpu", scene={"dx": 0.0146}, fluid={"sound_speed": 1.5})
    with pytest.warns(CompressibilityWarning, match=r"passed c0/3 = 0.5 m/s.*raise fluid\.sound_speed"):
        result = run.write_usd(tmp_path / "api.usdc", 3)
    assert result["max_speed"] > 0.5 and result["sound_speed"] == 1.5 and len(result["warnings"]) == 1
    assert main(["run", *TINY_DAM, *slow_sound, "-o", str(tmp_path / "w.usdc"), "--frames", "3", "-q"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skelsph: warning: max |v| = ") and "c0/3" in err[0], err
    assert main(["run", *TINY_DAM, "-o", str(tmp_path / "ok.usdc"), "--frames", "3"]) == 0
    text = capsys.readouterr()
    assert "warning" not in text.err and "max |v|" in text.out and "(c0 23.9 m/s)" in text.out

def test_eta_only_after_a_timed_frame():
    """The first stepped frame compiles kernels: no ETA until a frame without compiling is timed."""
    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    bar = ProgressBar(tty)
    base = {"total": 11, "elapsed": 0.0, "substeps_per_second": 10.0, "particles": 9, "time": 0.0}
    bar({**base, "index": 0, "frame_seconds": 0.0, "timed": False})  # frame 0: the initial state
    bar({**base, "index": 1, "frame_seconds": 80.0, "timed": False})  # compiled: 80 s is no measure
    assert "ETA --" in tty.getvalue() and not bar.eta_known
    bar({**base, "index": 2, "frame_seconds": 2.0, "timed": True})
    bar({**base, "index": 3, "frame_seconds": 4.0, "timed": True})
    assert tty.getvalue().endswith("ETA 0:00:21") and bar.eta_known  # 3 s a frame, 7 left
    bar.note("skelsph: compiling kernels for this scene (first run only)")
    assert "\nskelsph: compiling kernels" not in tty.getvalue().split("ETA 0:00:21")[0]
    assert tty.getvalue().endswith("(first run only)\n")


def test_end_time_beside_frames(tmp_path, capsys):
    out = tmp_path / "e.usdc"
    msg = one_line_error(capsys, main(["run", *TINY_DAM, "-o", str(out), "--end-time", "0.1", "--frames", "5", "-q"]))
    assert "--end-time 0.1 at 24 fps is 4 frames (0-3); --frames 5 disagrees" in msg
    assert not out.exists()
    assert main(["run", *TINY_DAM, "-o", str(out), "--end-time", "0.125", "--frames", "4", "-q"]) == 0
    assert sorted(read_frames(out)) == [0.0, 1.0, 2.0, 3.0]
    assert main(["run", *TINY_DAM, "-o", str(out), "--end-time", "0.05", "-q", "-f"]) == 0
    assert sorted(read_frames(out)) == [0.0, 1.0, 2.0]  # 0.05 s at 24 fps: frames 0..ceil(1.2)


def test_resume_a_stopped_run(tmp_path, capsys):
    out = tmp_path / "r.usdc"
    assert main(["run", *TINY_DAM, "-o", str(out), "--frames", "2", "-q"]) == 0
    assert main(["run", "--resume", str(out), "--frames", "4"]) == 0
    text = capsys.readouterr().out
    assert "resuming dam_break_2d" in text and "at frame 1" in text and "frames (2-3)" in text
    assert sorted(read_frames(out)) == [0.0, 1.0, 2.0, 3.0]
    assert main(["run", "--resume", str(out)]) == 0  # the shot is complete: nothing to add
    assert "nothing to add" in capsys.readouterr().out
    msg = one_line_error(capsys, main(["run", "--resume", str(out), "--force"]))
    assert "--force" in msg
    msg = one_line_error(capsys, main(["run", "dam_break_3d", "--resume", str(out), "-q"]))
    assert "another scene" in msg and "scene.dim" in msg
    msg = one_line_error(capsys, main(["run", "--resume", str(tmp_path / "none.usdc")]))
    assert "no such cache" in msg
    before = out.read_bytes()
    manifest = out.with_suffix(".frames") / "manifest.usdc"
    manifest.rename(tmp_path / "aside.usdc")
    msg = one_line_error(capsys, main(["run", "--resume", str(out), "--frames", "6"]))
    assert "partial" in msg and "manifest.usdc is missing" in msg
    (tmp_path / "aside.usdc").rename(manifest)
    assert out.read_bytes() == before and sorted(read_frames(out)) == [0.0, 1.0, 2.0, 3.0]


def test_preview_writes_beside_the_final(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", *TINY_DAM, "--preview", "--frames", "2"]) == 0
    text = capsys.readouterr().out
    assert "preview at 2 dx" in text and "50 particles" in text
    frames = read_frames(tmp_path / "out" / "dam_break_2d_preview.usdc")
    assert sorted(frames) == [0.0, 1.0] and len(frames[0.0]["ids"]) == 50  # 200 particles at dx, 50 at 2 dx
    msg = one_line_error(capsys, main(["run", *TINY_DAM, "--preview", "5"]))
    assert "--preview" in msg and "invalid choice" in msg
    cache = tmp_path / "out" / "dam_break_2d_preview.usdc"
    assert main(["run", "--resume", str(cache), "--frames", "3", "-q"]) == 0  # a preview resumes as one
    again = read_frames(cache)
    assert sorted(again) == [0.0, 1.0, 2.0] and len(again[2.0]["ids"]) == 50
