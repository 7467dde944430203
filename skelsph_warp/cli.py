# SPDX-License-Identifier: Apache-2.0
"""The ``skelsph`` command line (also ``python -m skelsph_warp``).

    skelsph run [SCENE] -o OUT.usdc --frames N | --end-time S --fps F --device cpu|cuda:0 [--force] [--preview [F]]
    skelsph run --resume OUT.usdc [--frames N | --end-time S]
    skelsph scenes
    skelsph validate SCENE [SCENE ...]
    skelsph render CACHE -o frame.png [--time T]
    skelsph render CACHE -o movie.gif|movie.mp4 [--frames A:B]
    skelsph sweep SCENE --vary TABLE.KEY=A,B,C [--vary ...] [--wedge 'K=V K=V'] -o OUT_DIR [--address ADDR]

Errors print one line (``skelsph: error: ...``) and exit non-zero: 2 for a bad argument or
scene, 1 for a failure while running (a sweep: any wedge failed), 130 after Ctrl-C (the cache
keeps every finished frame, and the state to continue from: ``skelsph run --resume OUT.usdc``;
a sweep keeps every finished wedge). ``--debug`` shows the traceback and Warp's own messages
(its banner, module loads and, on machines without a GPU, its CUDA-driver warning); without it
the only Warp-related line is "compiling kernels for this scene (first run only)" while Warp
builds kernels that are not in its cache yet.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
import warnings
from pathlib import Path

__all__ = ["main"]

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """A bad command line (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump) that say where to find help."""

    def error(self, message):
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _number_type(parse, kind: str, rule: str, ok):
    """An argparse ``type``: ``parse(text)`` (refused as not ``kind``), then ``ok(value)`` (refused
    as not ``rule``)."""
    def convert(text):
        try:
            v = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text.strip()}")
        return v

    return convert


_positive_int = _number_type(int, "a whole number", ">= 1", lambda v: v >= 1)
_nonnegative_float = _number_type(float, "a number", "a finite number >= 0", lambda v: 0 <= v < float("inf"))
_positive_float = _number_type(float, "a number", "a finite number > 0", lambda v: 0 < v < float("inf"))


def _parser() -> _Parser:
    common = argparse.ArgumentParser(add_help=False)
    # SUPPRESS: a subcommand's parser must not reset an option given before the subcommand
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks and Warp's messages")
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="print nothing but errors and warnings (and no progress bar)")

    p = _Parser(prog="skelsph", description="Controllable SPH fluid animation on NVIDIA Warp: run scenes, "
                "write USD caches, render frames.", parents=[common])
    from . import __version__

    p.add_argument("--version", action="version", version=f"skelsph_warp {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", parents=[common], help="simulate a scene and write a USD cache",
                       description="Simulate SCENE and stream its frames into a USD cache. Frame k is the "
                       "state at t = k/fps and sits at time code k; frame 0 is the initial state.")
    r.add_argument("scene", nargs="?", default=None, metavar="SCENE",
                   help="scene file (.toml/.json) or built-in name (default: the built-in 'default'; with "
                   "--resume, the scene stored beside the cache)")
    r.add_argument("-o", "--output", metavar="OUT.usdc", help="USD cache to write (default: the scene's "
                   "output.path, else out/<name>.usdc)")
    r.add_argument("--frames", type=_positive_int, metavar="N", help="frames to write, initial state included "
                   "(default: the scene's)")
    r.add_argument("--end-time", type=_nonnegative_float, metavar="SECONDS", help="time of the last frame [s]: "
                   "frames 0..ceil(SECONDS * fps) (instead of --frames; both must agree)")
    r.add_argument("--fps", type=_positive_float, metavar="F", help="frames per second of time codes: frame k "
                   "sits at time code k and is the state at t = k/F s (default: the scene's, 24)")
    r.add_argument("--preview", nargs="?", type=int, const=2, choices=(2, 3, 4), metavar="FACTOR",
                   help="a quick preview of the same shot at FACTOR times the particle spacing, each particle "
                   "standing for FACTOR^d (default 2; thesis section 6.2); default output out/<name>_preview.usdc")
    r.add_argument("--resume", metavar="OUT.usdc", help="continue the stopped run of this cache from its last "
                   "finished frame (--frames / --end-time: the shot's length, default the stopped run's)")
    r.add_argument("--device", metavar="DEVICE", help="cpu, cuda, cuda:N or auto (default: the scene's run.device, "
                   "auto = cuda:0 when present)")
    r.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a scene-file key, e.g. --set fluid.viscosity=laminar --set scene.dx=0.02 "
                   "(VALUE in TOML syntax; repeatable)")
    r.add_argument("-f", "--force", action="store_true", help="replace an existing cache")
    r.add_argument("--log-every", default="30s", metavar="N|Ss", help="where stderr is not a terminal (a farm "
                   "log): one progress line every N frames or S seconds, and at the last frame (default: 30s)")
    r.add_argument("--surface", action="store_true", help="also write a liquid surface mesh per frame "
                   "(/World/Surface; 3D scenes; same as --set output.surface=true, tuned by output.surface_cube_size, "
                   "surface_iso, surface_smoothing, surface_grid_budget)")
    r.add_argument("--layer", action="store_true", help="also write OUT.layer.usda: the scene's layout stage with "
                   "the cache sublayered over it (needs a top-level stage key; same as --set output.layer=true)")

    sub.add_parser("scenes", parents=[common], help="list the built-in scenes",
                   description="List the built-in scenes (skelsph_warp/scenes/*.toml).")

    v = sub.add_parser("validate", parents=[common], help="check scene files",
                       description="Load and check each SCENE: every key, type and range, then build its "
                       "particles on the CPU without stepping.")
    v.add_argument("scenes", nargs="+", metavar="SCENE", help="scene file or built-in name")

    g = sub.add_parser("render", parents=[common], help="draw a cache frame to a PNG, or frames to a movie",
                       description="Draw one frame of a cache to a PNG, or a frame range to a GIF or MP4, with "
                       "matplotlib (side view; the liquid surface where the cache has one, else particles as discs "
                       "of their own width; skeleton on top). Overwrites the output. MP4 needs ffmpeg on the PATH.")
    g.add_argument("cache", metavar="CACHE", help="USD cache written by skelsph")
    g.add_argument("-o", "--output", metavar="OUT", help="image (.png) or movie (.gif, .mp4) to write "
                   "(default: <cache name>.png, or .gif with --frames)")
    g.add_argument("--time", type=float, metavar="T", help="time code (= frame number) to draw (default: the last)")
    g.add_argument("--frames", metavar="A:B", help="frame range of a movie, both ends included (A: or :B leaves "
                   "one end open; default: every frame)")
    g.add_argument("--fps", type=_positive_float, metavar="F", help="movie playback rate (default: the cache's fps)")
    g.add_argument("--show", choices=("auto", "particles", "surface"), default="auto",
                   help="draw the liquid surface or the particles (default auto: the surface where there is one)")
    g.add_argument("--color-by", choices=("density", "skeletal"), default="density",
                   help="colour particles by density or by the skeletal flag (default: density)")
    g.add_argument("--axes", metavar="AB", help="two of x, y, z: horizontal then vertical (default: x and up)")
    g.add_argument("--dpi", type=_positive_int, help="resolution (default: 150 for a PNG, 100 for a movie)")

    w = sub.add_parser("sweep", parents=[common], help="run a wedge of a scene (varied keys) on Ray",
                       description="Run SCENE once per wedge: every combination of the --vary values (and each "
                       "--wedge), each a Ray task writing OUT_DIR/<wedge>/<wedge>.usdc and its metrics; then "
                       "OUT_DIR/results.csv, results.json and contact_sheet.png. A rerun of the same sweep skips "
                       "finished wedges. Needs Ray: pip install 'ray>=2.9' matplotlib (in a checkout: "
                       "pip install -e '.[sweep]').")
    w.add_argument("scene", metavar="SCENE", help="scene file (.toml/.json) or built-in name")
    w.add_argument("--vary", action="append", default=[], metavar="TABLE.KEY=A,B,...",
                   help="values of one key, e.g. --vary control.stiffness=200,400,800 (TOML values split at "
                   "commas outside brackets; repeatable: the wedges are every combination)")
    w.add_argument("--wedge", action="append", default=[], metavar="'TABLE.KEY=V ...'",
                   help="one explicit wedge, its TABLE.KEY=VALUE pairs separated by spaces (repeatable; "
                   "crossed with --vary)")
    w.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a key for every wedge (as run --set)")
    w.add_argument("-o", "--output", required=True, metavar="OUT_DIR", help="the sweep's folder")
    w.add_argument("--frames", type=_positive_int, metavar="N", help="frames per wedge (default: the scene's)")
    w.add_argument("--fps", type=_positive_float, metavar="F", help="frames per second (default: the scene's)")
    w.add_argument("--device", choices=("auto", "cpu", "cuda"), help="auto: one GPU per wedge where the cluster "
                   "has GPUs, else one CPU (default: the scene's run.device)")
    w.add_argument("--address", metavar="ADDRESS", help="join this Ray cluster (auto, HOST:PORT, ray://HOST:PORT); "
                   "default: $RAY_ADDRESS if set, else a new local cluster")
    w.add_argument("--cpus", type=_positive_int, metavar="N", help="CPUs of the local cluster (default: all)")
    w.add_argument("--cpus-per-wedge", type=_positive_float, default=1.0, metavar="N",
                   help="Ray num_cpus of a wedge (default: 1; Warp runs CPU kernels on one thread)")
    w.add_argument("--gpus-per-wedge", type=_positive_float, default=1.0, metavar="N",
                   help="Ray num_gpus of a GPU wedge (default: 1; e.g. 0.25 packs four small wedges on a GPU)")
    w.add_argument("--no-contact-sheet", action="store_true", help="skip the contact sheet")
    w.add_argument("--dry-run", action="store_true", help="list the wedges, check them and exit (1 if one is "
                   "invalid); needs no Ray")
    return p


def synopsis(width: int = 100) -> str:
    """The usage line of every command, from the parser itself (the README's synopsis is this
    text, checked by tests/test_newcomer.py, so it cannot go stale)."""
    parser = _parser()
    lines = []
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        fmt = argparse.HelpFormatter(command.prog, width=width)
        fmt.add_usage(command.usage, command._actions, command._mutually_exclusive_groups, prefix="")
        lines.append(fmt.format_help().strip())
    lines.append(f"{parser.prog} --version")
    return "\n".join(lines) + "\n"


# -- progress --------------------------------------------------------------------------------


class ProgressBar:
    """Progress of a run: frames, sub-steps per second, particles, ETA.

    On a terminal, one status line redrawn after each frame. Elsewhere (a farm log, a pipe),
    one plain line every ``log_every`` (``"30s"``: seconds of the run's elapsed time; ``"10"``:
    frames) and one at the last frame. ``enabled=False`` (``--quiet``) prints nothing.

    ETA: each timed frame's wall time is fitted as a + b n (n its particle count; least squares,
    a, b >= 0), and the remaining frames are summed with the particle count growing as it did
    over the last frames (emitters), so a stream that fills up is not underestimated.
    """

    def __init__(self, stream=None, enabled: bool | None = None, width: int = 24, log_every: str = "30s"):
        self.stream = sys.stderr if stream is None else stream
        self.isatty = getattr(self.stream, "isatty", lambda: False)()
        self.enabled = True if enabled is None else bool(enabled)
        self.width = width
        self.log_seconds, self.log_frames = parse_log_every(log_every)
        self._shown = False
        self._length = 0
        self._timed: list[tuple[int, float]] = []  # (particles, seconds) of timed frames
        self._counts: list[int] = []  # particles after each frame
        self._logged_at = (0, 0.0)  # (frames done, elapsed) at the last log line

    def __call__(self, info: dict) -> None:
        if info.get("timed"):  # a stepped frame during which Warp compiled nothing
            self._timed.append((int(info["particles"]), float(info.get("frame_seconds", 0.0))))
        self._counts.append(int(info["particles"]))
        if not self.enabled:
            return
        done, total = info["index"] + 1, max(info["total"], 1)
        eta = self.eta(total - done)
        eta_text = _clock(eta) if eta is not None else "--"
        if not self.isatty:
            frames_since, seconds_since = done - self._logged_at[0], info.get("elapsed", 0.0) - self._logged_at[1]
            due = (self.log_frames and frames_since >= self.log_frames) or (
                self.log_seconds and seconds_since >= self.log_seconds)
            if due or done >= total:
                self.stream.write(f"skelsph: frame {done}/{total}  {info['substeps_per_second']:,.0f} sub-steps/s  "
                                  f"{info['particles']:,} particles  t={info['time']:.3f} s  "
                                  f"elapsed {_clock(info.get('elapsed', 0.0))}  ETA {eta_text}\n")
                self.stream.flush()
                self._logged_at = (done, info.get("elapsed", 0.0))
            return
        fill = int(round(self.width * done / total))
        line = (f"frame {done}/{total} [{'#' * fill}{'.' * (self.width - fill)}] "
                f"{info['substeps_per_second']:,.0f} sub-steps/s  {info['particles']:,} particles  "
                f"t={info['time']:.3f} s  ETA {eta_text}")
        self.stream.write("\r" + line.ljust(self._length))  # cover a longer previous line
        self._length = len(line)
        self.stream.flush()
        self._shown = True

    def eta(self, remaining: int) -> float | None:
        """Seconds left for ``remaining`` frames (see the class docstring), or None before a timed frame."""
        if not self._timed:
            return None
        import numpy as np

        n = np.array([t[0] for t in self._timed], np.float64)
        sec = np.array([t[1] for t in self._timed], np.float64)
        a, b = float(sec.mean()), 0.0
        if len(n) >= 2 and np.ptp(n) > 0:
            b = max(0.0, float(np.polyfit(n, sec, 1)[0]))
            a = max(0.0, float(sec.mean() - b * n.mean()))
        recent = self._counts[-10:]
        growth = (recent[-1] - recent[0]) / (len(recent) - 1) if len(recent) >= 2 else 0.0
        k = np.arange(1, remaining + 1, dtype=np.float64)
        future = np.maximum(self._counts[-1] + growth * k, 0.0)
        return float(np.sum(a + b * future))

    @property
    def eta_known(self) -> bool:
        """Whether a timed frame has been seen (the ETA is shown from then on)."""
        return bool(self._timed)

    def note(self, text: str) -> None:
        """A line of its own above the status line (which is drawn again at the next frame)."""
        if self._shown:
            self.stream.write("\r" + " " * self._length + "\r")
            self._shown = False
            self._length = 0
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


def parse_log_every(text: str) -> tuple[float, int]:
    """``--log-every``: ``"30s"`` -> (30.0, 0) seconds, ``"10"`` -> (0.0, 10) frames."""
    t = str(text).strip()
    try:
        if t.endswith("s"):
            seconds = float(t[:-1])
            if seconds > 0 and seconds != float("inf"):
                return seconds, 0
        elif int(t) >= 1:
            return 0.0, int(t)
    except ValueError:
        pass
    raise UsageError(f"--log-every: expected a frame count (10) or seconds (30s), got {text!r}")


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


# -- commands ----------------------------------------------------------------------------------


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text, flush=True)


def _toml_value(text: str):
    """A command-line value: TOML syntax (``400``, ``true``, ``[0, -9.81, 0]``), a bare word as a string."""
    from .config import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(pairs: list[str]) -> dict:
    """``--set table.key=value`` -> {table: {key: value}}; values in TOML syntax, bare words as strings.

    Public: the benchmark scripts that take ``--set`` (preview, resume_check) parse it the same way.
    """
    tables: dict = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or "." not in key:
            raise UsageError(f"--set: expected TABLE.KEY=VALUE, got {pair!r}")
        table, _, name = key.strip().partition(".")
        value = _toml_value(text)
        if table in ("name", "description"):
            raise UsageError(f"--set: {table} is not a table; use --set with TABLE.KEY")
        tables.setdefault(table, {})[name] = value
    return tables


def _check_output_free(path: Path, force: bool) -> None:
    from .usd import ROOT_SUFFIXES, frames_dir

    if path.suffix.lower() not in ROOT_SUFFIXES:
        raise UsageError(f"-o: {path} must end in {', '.join(ROOT_SUFFIXES)}")
    if path.is_dir():
        raise UsageError(f"-o: {path} is a directory")
    if not force:
        for p in (path, frames_dir(path)):
            if p.exists():
                raise FileExistsError(f"{p}: already exists; pass --force to replace it")
    frames = frames_dir(path)
    if frames.is_dir() and not os.access(frames, os.W_OK | os.X_OK):
        raise UsageError(f"-o: {frames}: not writable, so the old cache cannot be replaced")


def _claim_output(path: Path):
    """Lock ``path`` for this run (``OUT.usdc.lock``): a second run on the same output, or an
    output folder that cannot be written, is refused here, before the scene is built."""
    from .outlock import OutputLock, OutputLockedError, OutputNotWritableError

    try:
        lock = OutputLock(path).acquire()
    except (OutputLockedError, OutputNotWritableError) as err:
        raise UsageError(f"-o: {err}") from None
    if lock.stale_owner is not None:
        print(f"skelsph: took over {lock.lock_path}: its run ({lock.stale_owner}) is no longer running",
              file=sys.stderr, flush=True)
    return lock


def _cmd_run(args) -> int:
    from .config import load_scene

    tables = parse_overrides(args.set)
    output = tables.setdefault("output", {})
    if args.frames is not None:
        output.update(frames=args.frames, end_time=None)  # the command line wins over the file
    if args.end_time is not None:
        output.update(end_time=args.end_time, frames=None)
    if args.fps is not None:
        output["fps"] = args.fps
    if args.device is not None:
        tables.setdefault("run", {})["device"] = args.device
    if args.surface:
        output["surface"] = True
    if getattr(args, "layer", False):
        output["layer"] = True
    if args.resume:
        out = Path(args.resume)
        if args.output and Path(args.output).absolute() != out.absolute():
            raise UsageError(f"-o: --resume continues {out} itself; leave -o out or give the same path")
        if args.force:
            raise UsageError("--force: --resume keeps the cache's frames and appends; it cannot be combined with --force")
        if args.preview:
            raise UsageError("--preview: --resume continues the cache as it was made (a preview resumes as one)")
        config = load_scene(args.scene) if args.scene is not None else None
        tables = {k: v for k, v in tables.items() if v}
    else:
        config = load_scene(args.scene if args.scene is not None else "default")
        if args.frames is not None and args.end_time is not None:
            output.pop("frames")  # compared once the scene's fps is known
        tables = {k: v for k, v in tables.items() if v}
        if tables:
            config = config.replace(where=f"{config._where()} with the command line's overrides", **tables)
        stem = f"{config.name}_preview" if args.preview else config.name
        out = Path(args.output) if args.output else (
            Path(config.get("output", "path")) if config.get("output", "path") and not args.preview
            else Path("out") / f"{stem}.usdc")
        _check_output_free(out, args.force)  # before anything is built or stepped
    lock = _claim_output(out)
    try:
        return _run_locked(args, config, out, tables)
    finally:
        lock.release()


def _run_locked(args, config, out: Path, tables: dict) -> int:
    from . import _warp_output, api
    from .errors import CacheWriteError
    from .usd import frames_dir

    bar = ProgressBar(enabled=not args.quiet, log_every=args.log_every)
    if not args.quiet:
        _warp_output.set_compile_callback(lambda: bar.note("skelsph: compiling kernels for this scene (first run only)"))
    started = time.perf_counter()
    try:
        if args.resume:
            run = api.resume(out, config, device=args.device, **tables)
            _check_frames_agree(args, run)
            to_add = (f"frames {run.frame + 1}-{run.frames_default - 1}" if run.frames_default - 1 > run.frame
                      else "no frame to add")
            _say(args, f"skelsph: resuming {run.name} ({run.config.builder}, {run.sim.dim}D, {run.sim.n:,} particles) "
                       f"at frame {run.frame} (t = {run.sim.time:.4g} s) on {run.device}: {to_add} at {run.fps:g} fps "
                       f"-> {out}")
        else:
            run = api.Run(config, preview=args.preview)  # on the scene's run.device (--device sets it)
            _check_frames_agree(args, run)
            kind = f"preview at {args.preview} dx, " if args.preview else ""
            _say(args, f"skelsph: {run.name} ({kind}{config.builder}, {run.sim.dim}D, {run.sim.n:,} particles at "
                       f"frame 0) on {run.device}: {run.frames_default} frames at {run.fps:g} fps -> {out}")
    except BaseException:
        _warp_output.set_compile_callback(None)
        raise
    done = {"frames": 0, "first": None, "last": None}
    # --force on an existing cache: the writer keeps it until the new run has stepped a frame
    replacing = bool(args.force) and not args.resume and (out.exists() or frames_dir(out).exists())

    shown = []

    def progress(info):
        done["frames"] += 1
        done["first"] = info["frame"] if done["first"] is None else done["first"]
        done["last"] = info["frame"]
        bar(info)
        for text in run.warnings[len(shown):]:  # as soon as the run sees it, even with --quiet
            bar.close()
            print(f"skelsph: warning: {text}", file=sys.stderr, flush=True)
            shown.append(text)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", api.CompressibilityWarning)  # printed above as one line
            warnings.simplefilter("ignore", api.EmissionWarning)
            if args.resume:
                result = run.write_usd(out, run.frames_default, progress=progress)
            else:
                result = run.write_usd(out, run.frames_default, run.fps, overwrite=args.force, progress=progress)
    except CacheWriteError as err:  # a full disk, a read-only folder: one line, the frames so far kept
        bar.close()
        if done["frames"] and not (replacing and done["frames"] < 2):
            kept = f"{out} keeps {done['frames']} finished frames ({done['first']}-{done['last']})"
            if run.config.get("output", "resume"):
                kept += f"; continue with: skelsph run --resume {out}"
        else:
            kept = f"{out} is as it was" + (" (the cache --force was to replace is kept)" if replacing else "")
        print(f"skelsph: error: {' '.join(str(err).split())}; {kept}", file=sys.stderr, flush=True)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        bar.close()
        if replacing and done["frames"] < 2:  # the writer put the replaced cache back
            print(f"skelsph: interrupted; {out} is as it was (the cache --force was to replace is kept)",
                  file=sys.stderr, flush=True)
            return EXIT_INTERRUPTED
        kept = (f"{done['frames']} finished frames ({done['first']}-{done['last']})" if done["frames"]
                else "no finished frame")
        more = f"; continue with: skelsph run --resume {out}" if done["frames"] and run.config.get("output", "resume") else ""
        print(f"skelsph: interrupted; {out} keeps {kept}{more}", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    finally:
        bar.close()
        _warp_output.set_compile_callback(None)
    if result["frames"] == 0 and args.resume:
        _say(args, f"skelsph: {out} already holds frames 0-{run.frame}; nothing to add (give a larger --frames "
                   "or --end-time to extend the shot)")
        return EXIT_OK
    steps = run.total_substeps
    seconds = time.perf_counter() - started
    _say(args, f"skelsph: wrote {result['path']}: {result['frames']} frames ({result['first']}-{result['last']}), "
               f"{result['particles']:,} particles{' and a surface mesh' if run.surface else ''}, "
               f"{steps:,} sub-steps in {seconds:.1f} s; max |v| "
               f"{result['max_speed']:.3g} m/s (c0 {result['sound_speed']:.3g} m/s)"
               + (f", {len(result['warnings'])} warning(s) above" if result["warnings"] else ""))
    if "colliders" in result:
        _say(args, "skelsph: " + collider_summary(result["colliders"], run.sim.stats().get("collider_corrections")))
    return EXIT_OK


def collider_summary(report: dict, corrections=None) -> str:
    """One line of a run's collider report (:meth:`skelsph_warp.api.Run.write_usd`): each
    collider's largest force and torque over the frames written, the fluid removed at the start
    because it began inside a collider, the safety net's corrections."""
    parts = [f"{name} peak |F| {r['peak_force']:.3g} N, |torque| {r['peak_torque']:.3g} N m"
             for name, r in report.items() if isinstance(r, dict)]
    text = "colliders: " + "; ".join(parts) + f"; {report.get('removed_inside', 0):,} particles removed inside them"
    return text + (f"; {corrections:,} safety-net corrections" if corrections is not None else "")


def _check_frames_agree(args, run) -> None:
    """--frames and --end-time both given: they must name the same frame count at the run's fps."""
    if args.frames is None or args.end_time is None:
        return
    by_time = run.frames_default
    if args.frames != by_time:
        raise UsageError(f"--end-time {args.end_time:g} at {run.fps:g} fps is {by_time} frames (0-{by_time - 1}); "
                         f"--frames {args.frames} disagrees (give one of them)")


def _cmd_scenes(args) -> int:
    from .config import builtin_scenes, load_scene

    rows = []
    for name, path in builtin_scenes().items():
        c = load_scene(path)
        rows.append((name, c.builder, c.description))
    width = max(len(r[0]) for r in rows)
    bwidth = max(len(r[1]) for r in rows)
    for name, builder, description in rows:
        print(f"{name:<{width}}  {builder:<{bwidth}}  {description}")
    return EXIT_OK


def _cmd_validate(args) -> int:
    from . import api
    from .config import load_scene

    for scene in args.scenes:
        config = load_scene(scene)
        run = api.Run(config, device="cpu", settle=False)
        _say(args, f"{scene}: ok ({config.builder}, {run.sim.dim}D, {run.sim.n:,} particles at frame 0, "
                   f"{run.frames_default} frames at {run.fps:g} fps)")
    return EXIT_OK


def _cmd_render(args) -> int:
    from .render import MOVIE_SUFFIXES, render_frame, render_movie

    cache = Path(args.cache)
    if not cache.is_file():
        raise FileNotFoundError(f"{cache}: no such USD cache")
    default = ".gif" if args.frames is not None else ".png"
    target = Path(args.output) if args.output else Path(cache.stem + default)
    if target.suffix.lower() in MOVIE_SUFFIXES:
        if args.time is not None:
            raise UsageError("--time: draws one frame to a PNG; a movie takes --frames A:B")
        out = render_movie(cache, target, frames=args.frames, fps=args.fps, color_by=args.color_by, axes=args.axes,
                           show=args.show, dpi=args.dpi or 100)
    else:
        if args.frames is not None or args.fps is not None:
            raise UsageError(f"--frames/--fps: make a movie; give -o with {' or '.join(MOVIE_SUFFIXES)} "
                             f"(got {target.name})")
        out = render_frame(cache, target, time=args.time, color_by=args.color_by, axes=args.axes, show=args.show,
                           dpi=args.dpi or 150)
    _say(args, str(out))
    return EXIT_OK


def _split_values(text: str) -> list[str]:
    """``a,b,[1,2],"x,y"`` -> ["a", "b", "[1,2]", '"x,y"']: commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, None, 0
    for i, c in enumerate(text):
        if quote:
            quote = None if c == quote else quote
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def _sweep_arguments(args) -> tuple[dict, list | None]:
    """``--vary`` -> {key: [values]}, ``--wedge`` -> [{key: value}] (None without any)."""
    import shlex

    vary = {}
    for item in args.vary:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or "." not in key or not text.strip():
            raise UsageError(f"--vary: expected TABLE.KEY=A,B,..., got {item!r}")
        if key in vary:
            raise UsageError(f"--vary: {key} is given twice; list all its values in one --vary")
        values = _split_values(text)
        if any(v == "" for v in values):
            raise UsageError(f"--vary: {key}: an empty value in {text!r}")
        vary[key] = [_toml_value(v) for v in values]
    wedges = []
    for item in args.wedge:
        try:
            pairs = shlex.split(item)
        except ValueError as err:
            raise UsageError(f"--wedge: {item!r}: {err}") from None
        wedge = {}
        for pair in pairs or [""]:
            key, sep, text = pair.partition("=")
            if not sep or "." not in key:
                raise UsageError(f"--wedge: expected 'TABLE.KEY=VALUE ...', got {item!r}")
            wedge[key.strip()] = _toml_value(text)
        wedges.append(wedge)
    return vary, (wedges or None)


def _sweep_call(fn, *a, **k):
    """``fn`` with its errors about ``vary``, ``wedges[i]``, ``address``, ... named as the flags the user wrote."""
    import re

    try:
        return fn(*a, **k)
    except ValueError as err:
        text = str(err)
        m = re.match(r"(vary|wedges\[(\d+)\]|wedges|address|cpus|device):", text)
        if not m:
            raise
        if m.group(1).startswith("wedges"):
            flag = f"--wedge #{int(m.group(2)) + 1}" if m.group(2) else "--wedge"
        else:
            flag = "--" + m.group(1)
        raise UsageError(flag + text[m.end(1):]) from None


def _cmd_sweep(args) -> int:
    from . import sweep as sw

    vary, wedges = _sweep_arguments(args)
    tables = parse_overrides(args.set)
    if args.dry_run:
        plan = _sweep_call(sw.plan, args.scene, vary, wedges, tables, args.frames, args.fps, args.device)
        for w in plan.wedges:
            print(f"{w.name}: {w.label}" + (f"  (invalid: {' '.join(w.error.split())})" if w.error else ""))
        return EXIT_FAILURE if any(w.error for w in plan.wedges) else EXIT_OK
    started = time.perf_counter()

    def progress(event):
        if "planned" in event:
            plan, todo, skipped = event["planned"], event["todo"], event["skipped"]
            for w in plan.wedges:
                if w.error:
                    print(f"skelsph: {w.name}: invalid override, not run: {' '.join(w.error.split())}",
                          file=sys.stderr, flush=True)
            cluster = event["cluster"]
            on = (f" on Ray ({cluster['CPU']:g} CPUs, {cluster['GPU']:g} GPUs)" if cluster else "")
            _say(args, f"skelsph: sweep of {plan.base.name}: {len(plan.wedges)} wedges, {len(todo)} to run, "
                       f"{len(skipped)} finished earlier{on} -> {args.output}")
            return
        row, done, total = event["row"], event["done"], event["total"]
        if row["status"] == "ok":
            bits = [f"{row.get('substeps', 0):,} sub-steps", f"{row.get('wall_seconds', 0.0):.1f} s",
                    str(row.get("device"))]
            if row.get("tracking_share") is not None:
                bits.insert(0, f"tracking {row['tracking_share']:.2f}")
            _say(args, f"[{done}/{total}] {row['wedge']}: ok ({', '.join(bits)})")
        else:
            print(f"[{done}/{total}] {row['wedge']}: failed: {row['error']}", file=sys.stderr, flush=True)

    try:
        result = _sweep_call(sw.sweep, args.scene, args.output, vary, wedges, tables, args.frames, args.fps,
                             args.device,
                          address=args.address, cpus=args.cpus, cpus_per_wedge=args.cpus_per_wedge,
                          gpus_per_wedge=args.gpus_per_wedge, sheet=not args.no_contact_sheet, progress=progress,
                          debug=args.debug)
    except sw.SweepInterrupted as stop:
        r = stop.result
        kept = len(r.ran) + len(r.skipped)
        print(f"skelsph: interrupted; {r.out_dir} keeps {kept} of {len(r.rows)} wedges finished; run the same "
              "command again to do the rest", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    if result.contact_sheet_error:
        print(f"skelsph: no contact sheet: {result.contact_sheet_error}", file=sys.stderr, flush=True)
    sheet = f", {result.contact_sheet}" if result.contact_sheet else ""
    _say(args, f"skelsph: sweep done in {time.perf_counter() - started:.1f} s: {len(result.ran)} ran, "
               f"{len(result.skipped)} finished earlier, {len(result.failed)} failed -> {result.table_csv}{sheet}")
    return EXIT_OK if result.ok else EXIT_FAILURE


_COMMANDS = {"run": _cmd_run, "scenes": _cmd_scenes, "validate": _cmd_validate, "render": _cmd_render,
             "sweep": _cmd_sweep}


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        parser = _parser()
        args = parser.parse_args(argv)
        args.debug = getattr(args, "debug", False)
        args.quiet = getattr(args, "quiet", False)
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        from . import _warp_output

        _warp_output.set_verbose(args.debug)
        return _COMMANDS[args.command](args)
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if isinstance(exc.code, int) or exc.code is None else EXIT_USAGE
    except KeyboardInterrupt:
        print("skelsph: interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except Exception as exc:  # one line unless --debug
        if debug:
            traceback.print_exc()
        from .errors import SkelsphError

        usage = isinstance(exc, (UsageError, ValueError, FileNotFoundError, FileExistsError, ImportError))
        text = " ".join(str(exc).split()) or type(exc).__name__
        if not usage and not isinstance(exc, SkelsphError):  # the package's own errors say what to do
            text = f"{type(exc).__name__}: {text}" + ("" if debug else " (run with --debug for the traceback)")
        print(f"skelsph: error: {text}", file=sys.stderr, flush=True)
        return EXIT_USAGE if usage else EXIT_FAILURE


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
