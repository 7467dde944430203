# SPDX-License-Identifier: Apache-2.0
"""What Warp prints while skelsph_warp runs: quiet by default, everything with a switch.

Warp writes a banner and one line per module load at INFO, and its native library prints
"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver" straight to the C stderr
when it initialises on a machine without a GPU. Neither helps a user who only wants a run;
both hide the one line that matters on a first run, that the kernels are being compiled.

While skelsph_warp works (building a :class:`~skelsph_warp.api.Run`, stepping it) it routes
Warp's messages through :class:`_Filter` (``warp.set_logger``), which

* counts module loads that compiled (Warp's "(compiled)" timer message), calling the
  ``on_compile`` callback once per process at the first one (the CLI prints "compiling kernels
  for this scene (first run only)"; later loads come from Warp's kernel cache);
* drops INFO/DEBUG lines and the CUDA-driver warning, passes other warnings and errors on;

and it captures the C stderr while Warp initialises, dropping only the CUDA-driver line. The
previous logger and log level are restored when each call returns, so Warp code of the
user's own is not affected outside skelsph_warp's calls.

Switch: :func:`set_verbose` (``skelsph_warp.set_verbose(True)``; the CLI's ``--debug``) lets
every Warp message through unchanged.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading

__all__ = ["set_verbose", "is_verbose", "quiet_warp", "init_warp", "compile_count", "set_compile_callback"]

_CUDA_DRIVER_LINE = "Could not find or load the NVIDIA CUDA driver"
_lock = threading.RLock()
_state = {"verbose": False, "compiled": 0, "announced": False, "on_compile": None, "depth": 0}


def set_verbose(verbose: bool = True) -> None:
    """Let Warp print everything (banner, module loads, the CUDA-driver warning) while
    skelsph_warp runs (True), or keep it quiet (False, the default)."""
    if not isinstance(verbose, bool):
        raise ValueError(f"verbose: expected True or False, got {verbose!r}")
    _state["verbose"] = verbose


def is_verbose() -> bool:
    """Whether :func:`set_verbose` turned Warp's messages on."""
    return _state["verbose"]


def compile_count() -> int:
    """Warp modules compiled (not loaded from the kernel cache) inside skelsph_warp calls so far."""
    return _state["compiled"]


def set_compile_callback(callback) -> None:
    """``callback()`` is called once, at the first module that compiles (None: no callback)."""
    _state["on_compile"] = callback
    _state["announced"] = False


class _Filter:
    """A Warp logger (``warp.set_logger`` protocol) that keeps errors and real warnings."""

    def __init__(self, previous):
        self.previous = previous

    def debug(self, message: str) -> None:
        pass

    def info(self, message: str) -> None:
        if message.rstrip().endswith("(compiled)"):
            _state["compiled"] += 1
            callback = _state["on_compile"]
            if callback is not None and not _state["announced"]:
                _state["announced"] = True
                callback()

    def warning(self, message: str, category=None, stacklevel: int = 1) -> None:
        if _CUDA_DRIVER_LINE not in str(message):
            self.previous.warning(message, category, stacklevel + 1)

    def error(self, message: str) -> None:
        self.previous.error(message)


@contextlib.contextmanager
def quiet_warp():
    """Route Warp's messages through :class:`_Filter` inside the block (nothing if verbose)."""
    import warp as wp

    if _state["verbose"]:
        yield
        return
    with _lock:
        outer = _state["depth"] == 0
        _state["depth"] += 1
        if outer:
            previous_logger, previous_level = wp.get_logger(), wp.config.log_level
            wp.set_logger(_Filter(previous_logger))
            wp.config.log_level = wp.LOG_INFO  # module-load timers report only at INFO
    try:
        if outer:
            init_warp()
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if outer:
                wp.set_logger(previous_logger)
                wp.config.log_level = previous_level


def init_warp() -> None:
    """``warp.init()`` with the native CUDA-driver warning taken out of the C stderr (unless
    verbose); any other line Warp's library prints there is passed on. Nothing happens when
    Warp is already initialised."""
    import warp as wp

    if _state["verbose"]:
        wp.init()
        return
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (a notebook): nothing to filter
        wp.init()
        return
    with tempfile.TemporaryFile(mode="w+b") as sink:
        sys.stderr.flush()
        saved = os.dup(fd)
        try:
            os.dup2(sink.fileno(), fd)
            wp.init()
        finally:
            sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
        sink.seek(0)
        text = sink.read().decode(errors="replace")
    kept = [line for line in text.splitlines(keepends=True) if _CUDA_DRIVER_LINE not in line]
    if kept:
        sys.stderr.write("".join(kept))
        sys.stderr.flush()
