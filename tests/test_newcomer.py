# SPDX-License-Identifier: Apache-2.0
"""What a new user hit (issue 26, item 5): the memory estimate, quiet --surface, install hints
that work outside a checkout, the README synopsis, resume messages, stale locks, farm-log
progress and an ETA that sees the particle count grow, the movie's colour scale."""

import io
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from skelsph_warp.cli import ProgressBar, main, synopsis

ROOT = Path(__file__).resolve().parents[1]
TINY_DAM = ["dam_break_2d", "--set", "scene.dx=0.0146"]  # 200 particles


def one_line_error(capsys, code, rc=2):
    assert code == rc
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skelsph: error: "), err
    return err[0]


# -- memory ------------------------------------------------------------------------------------


def test_a_fine_dx_is_refused_before_allocating(tmp_path, capsys):
    # the default scene at dx = 0.5 mm: a stream of 434M particles; refused in well under a second
    msg = one_line_error(capsys, main(["run", "--set", "scene.dx=0.0005", "--frames", "2", "-q", "-o",
                                       str(tmp_path / "x.usdc")]))
    assert "scene.dx: 0.0005 m needs about" in msg and "emitters included" in msg and "this machine's" in msg
    msg = one_line_error(capsys, main(["run", "--set", "scene.dx=0.0001", "--frames", "2", "-q", "-o",
                                       str(tmp_path / "x.usdc")]))
    assert "scene.dx: 0.0001 m makes a run of" in msg and "int32 ids" in msg
    # finer still: the path stream's nozzle lattice is refused before it is built (it took minutes)
    t0 = time.perf_counter()
    msg = one_line_error(capsys, main(["run", "--set", "scene.dx=0.00001", "--frames", "2", "-q", "-o",
                                       str(tmp_path / "x.usdc")]))
    assert "scene.dx: a nozzle of radius" in msg and "use a larger spacing" in msg
    assert time.perf_counter() - t0 < 20.0


def test_memory_estimate_counts_capacity_walls_and_surface():
    from skelsph_warp.memory import check_run_memory, estimate_run_memory
    from skelsph_warp.scene import Scene, fill_box
    from skelsph_warp.surface import BYTES_PER_GRID_NODE

    dx = 0.02
    scene = Scene(dim=3, dx=dx, positions=fill_box([0, 0, 0], [0.2, 0.2, 0.2], dx), domain_lo=np.zeros(3),
                  domain_hi=np.ones(3), walls="open_box")
    small = estimate_run_memory(scene, 1.2, None)
    stream = estimate_run_memory(scene, 1.2, 10**6, surface_nodes=10**6)
    assert stream["fluid"] > 100 * small["fluid"] and stream["surface grid"] == BYTES_PER_GRID_NODE * 10**6 == 64 * 10**6
    assert small["walls"] > 0 and estimate_run_memory(Scene(dim=3, dx=dx, positions=scene.positions,
                                                            walls="none"), 1.2, None)["walls"] == 0
    with pytest.raises(ValueError, match=r"dx: 0.02 m needs about .* more than this machine's 0.0977 GiB"):
        check_run_memory(scene, 1.2, 10**6, available=100 * 2**20)
    with pytest.raises(ValueError, match="on the GPU"):
        check_run_memory(scene, 1.2, 10**6, available=2**40, device_memory=2**20)
    assert check_run_memory(scene, 1.2, None, available=2**40).total == small.total


# -- quiet and hints ---------------------------------------------------------------------------


def test_quiet_surface_run_prints_nothing(tmp_path):
    # a fresh process: Warp prints "Module ... load" lines on stdout for every module it loads
    cmd = [sys.executable, "-m", "skelsph_warp", "run", "dam_break_3d", "--set", "scene.dx=0.04", "--frames", "2",
           "--surface", "-q", "--device", "cpu", "-o", str(tmp_path / "d.usdc")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and done.stderr == ""


def test_install_hints_work_outside_a_checkout():
    # skelsph_warp is not on PyPI: "pip install 'skelsph_warp[x]'" fails anywhere but here
    wrong = re.compile(r"pip install [\"']?skelsph_warp\[")
    files = [*ROOT.glob("skelsph_warp/**/*.py"), *ROOT.glob("benchmarks/*.py"), *ROOT.glob("docs/*.md"),
             ROOT / "README.md"]
    bad = [f"{f.relative_to(ROOT)}:{i + 1}" for f in files for i, line in enumerate(f.read_text().splitlines())
           if wrong.search(line)]
    assert not bad, bad
    from skelsph_warp.sweep import INSTALL_HINT

    assert "pip install 'ray>=2.9' matplotlib" in INSTALL_HINT


def test_readme_synopsis_is_the_parsers():
    text = (ROOT / "README.md").read_text()
    block = text.split("## Command line\n\n```\n", 1)[1].split("```\n", 1)[0]
    assert block == synopsis(), ("README's synopsis is stale; regenerate it with "
                                 "python -c 'from skelsph_warp.cli import synopsis; print(synopsis())'")
    for option in ("--surface", "--resume", "--preview", "--end-time", "--frames A:B", "--dry-run", "--wedge"):
        assert option in block, option
    assert len(text.splitlines()) < 250


# -- resume ------------------------------------------------------------------------------------


def test_resume_of_a_finished_cache_says_there_is_nothing_to_add(tmp_path, capsys):
    out = tmp_path / "r.usdc"
    assert main(["run", *TINY_DAM, "-o", str(out), "--frames", "2", "-q"]) == 0
    assert main(["run", "--resume", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames 2-1" not in text and "no frame to add" in text and "nothing to add" in text


def test_resume_refusal_names_every_key_that_may_change(tmp_path):
    from skelsph_warp import api, build
    from skelsph_warp.usd import ResumeError

    out = tmp_path / "d.usdc"
    build("dam_break_2d", device="cpu", scene={"dx": 0.0146}).write_usd(out, 2)
    with pytest.raises(ResumeError, match="only output.frames, output.end_time, output.path and run.device may"):
        api.resume(out, fluid={"viscosity": "laminar"})
    assert "`output.path`" in (ROOT / "docs" / "shot.md").read_text()  # and docs/shot.md says the same


# -- lock --------------------------------------------------------------------------------------


def test_a_dead_runs_lock_is_taken_over_with_a_message(tmp_path, capsys):
    import socket

    from skelsph_warp.outlock import OutputLock

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    out = tmp_path / "k.usdc"
    lock_file = out.with_name(out.name + ".lock")
    lock_file.write_text(f"{gone.pid} {socket.gethostname()} 2026-01-01T00:00:00\n")  # what a SIGKILL leaves
    with OutputLock(out) as lock:
        assert lock.stale_owner == f"pid {gone.pid} on {socket.gethostname()} since 2026-01-01T00:00:00"
    assert not lock_file.exists()
    lock_file.write_text(f"{gone.pid} {socket.gethostname()} 2026-01-01T00:00:00\n")
    assert main(["run", *TINY_DAM, "-o", str(out), "--frames", "2", "-q"]) == 0
    err = capsys.readouterr().err
    assert f"took over {lock_file}: its run (pid {gone.pid}" in err and "no longer running" in err
    assert not lock_file.exists()


# -- progress ----------------------------------------------------------------------------------


def _info(index, total, particles, seconds, elapsed):
    return {"index": index, "total": total, "elapsed": elapsed, "substeps_per_second": 100.0,
            "particles": particles, "time": index / 24.0, "frame_seconds": seconds, "timed": index > 0}


def test_farm_log_gets_a_line_every_n_frames_or_seconds():
    log = io.StringIO()  # not a terminal
    bar = ProgressBar(log, log_every="3")
    for i in range(8):
        bar(_info(i, 8, 100, 1.0, float(i)))
    lines = log.getvalue().splitlines()
    assert [line.split()[2] for line in lines] == ["3/8", "6/8", "8/8"] and all("ETA" in line for line in lines)
    log = io.StringIO()
    bar = ProgressBar(log, log_every="2.5s")
    for i in range(8):
        bar(_info(i, 8, 100, 1.0, float(i)))
    assert [line.split()[2] for line in log.getvalue().splitlines()] == ["4/8", "7/8", "8/8"]
    quiet = io.StringIO()
    ProgressBar(quiet, enabled=False, log_every="1")(_info(0, 1, 1, 0.0, 0.0))
    assert quiet.getvalue() == ""
    from skelsph_warp.cli import UsageError, parse_log_every

    assert parse_log_every("30s") == (30.0, 0) and parse_log_every("10") == (0.0, 10)
    for bad in ("0", "-3s", "soon", "infs"):
        with pytest.raises(UsageError, match="--log-every"):
            parse_log_every(bad)


def test_eta_follows_a_growing_particle_count():
    # a stream: 100 more particles a frame, each frame's time grows with them (1 ms a particle)
    bar = ProgressBar(io.StringIO(), enabled=False)
    for i in range(1, 6):
        n = 100 * i
        bar(_info(i, 11, n, 0.001 * n, 0.0))
    remaining = 5  # frames 6..10: 600..1000 particles
    want = sum(0.001 * 100 * (5 + k) for k in range(1, remaining + 1))
    assert bar.eta(remaining) == pytest.approx(want, rel=1e-6)
    flat = ProgressBar(io.StringIO(), enabled=False)
    for i in range(1, 6):
        flat(_info(i, 11, 500, 0.5, 0.0))
    assert flat.eta(remaining) == pytest.approx(2.5)


# -- movie colour scale ------------------------------------------------------------------------


def test_movie_colour_scale_spans_every_frame(tmp_path):
    pytest.importorskip("matplotlib")
    pytest.importorskip("pxr")
    from skelsph_warp import render
    from skelsph_warp.usd import UsdCacheWriter

    rng = np.random.default_rng(3)
    path = tmp_path / "s.usdc"
    pooled = []
    with UsdCacheWriter(path, fps=24, dim=2) as w:
        for i, (lo, hi) in enumerate(((990.0, 1010.0), (350.0, 1035.0), (350.0, 1035.0))):  # a stream thins out
            n = 40 + 200 * i
            x = rng.uniform(0, 1, (n, 2)).astype(np.float32)
            rho = rng.uniform(lo, hi, n).astype(np.float32)
            pooled.append(rho)
            w.write_frame(i, x, x, np.arange(n), rho, 0.0, 0.02, 1e-3)
    seen = []
    real = render._draw
    render._draw = lambda *a, norm=None, **k: (seen.append(norm), real(*a, norm=norm, **k))[1]
    try:
        render.render_movie(path, tmp_path / "s.gif", frames="0:2", dpi=30, size_inches=2.0)
    finally:
        render._draw = real
    lo, hi = seen[0]
    assert all(n == seen[0] for n in seen)
    assert lo < 400.0 and hi > 1020.0  # the first frame's 990-1010 would clip nearly every later particle
    want = np.percentile(np.concatenate(pooled), render.COLOUR_PERCENTILES)
    np.testing.assert_allclose((lo, hi), want, rtol=0.02)
