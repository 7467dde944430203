# SPDX-License-Identifier: Apache-2.0
"""Render one frame of a USD cache to a PNG with matplotlib (the README picture).

A side view: the horizontal axis is x, the vertical one the stage's up axis (y for Y-up and
2D caches, z for Z-up). Particles are drawn as discs of their own ``widths`` (in data units,
so the picture shows the fluid's volume), coloured by density or by the skeletal flag, with the
skeleton's edges and critical points on top. matplotlib is the optional extra ``plot``; it is
imported only when a frame is drawn, and pyplot is never touched.

    python -m skelsph_warp.render OUT.usdc frame.png --color-by skeletal
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import _validate
from .usd import cache_info, frame_times, read_frames

__all__ = ["render_frame"]

_AXIS = {"x": 0, "y": 1, "z": 2}


def _matplotlib():
    try:
        from matplotlib.collections import EllipseCollection, LineCollection
        from matplotlib.figure import Figure  # no pyplot: the user's backend is left alone
    except ImportError as err:
        raise ImportError("rendering needs matplotlib: pip install 'skelsph_warp[plot]'") from err
    return Figure, EllipseCollection, LineCollection


def render_frame(
    cache,
    png,
    *,
    time=None,
    color_by: str = "density",
    axes: str | None = None,
    size_inches: float = 6.0,
    dpi: int = 150,
    title: str | None = None,
) -> Path:
    """Draw the frame at time code ``time`` (default: the last) of ``cache`` into ``png``.

    Args:
        cache: a cache written by :class:`skelsph_warp.usd.UsdCacheWriter`.
        png: output image path (parent folders are created).
        time: a time code holding a frame; None for the last one.
        color_by: "density" (colour bar in kg/m^d) or "skeletal" (skeletal particles in
            orange, the rest in blue).
        axes: two of x, y, z, horizontal then vertical, e.g. "xz"; default x and the up axis.
        size_inches: figure width [in]; the height follows the data's aspect ratio.
        dpi: resolution [pixels per inch].
        title: figure title; default names the cache and the time code.

    Returns:
        The path written.
    """
    color_by = _validate.choice("color_by", color_by, ("density", "skeletal"))
    size_inches = _validate.positive("size_inches", size_inches)
    dpi = int(_validate.positive("dpi", dpi))
    info = cache_info(cache)
    if axes is None:
        axes = "xz" if info["up_axis"] == "Z" and info["dim"] == 3 else "xy"
    if not (
        isinstance(axes, str) and len(axes) == 2 and set(axes) <= set(_AXIS) and axes[0] != axes[1]
    ):
        raise ValueError(
            f"axes: expected two different letters of x, y, z, e.g. 'xy'; got {axes!r}"
        )
    ia, ib = _AXIS[axes[0]], _AXIS[axes[1]]

    all_times = frame_times(cache)
    if not all_times:
        raise ValueError(f"cache: {cache} holds no frames")
    if time is None:
        time = all_times[-1]
    elif not isinstance(time, (int, float, np.number)) or float(time) not in all_times:
        raise ValueError(
            f"time: {time!r} is not a frame of {cache} (frames {all_times[0]:g}..{all_times[-1]:g})"
        )
    frame = read_frames(cache, times=[float(time)])[float(time)]

    Figure, EllipseCollection, LineCollection = _matplotlib()
    # back to front: the camera sits on the +(e_a x e_b) side of the picture plane
    normal = np.cross(np.eye(3)[ia], np.eye(3)[ib])
    order = np.argsort(frame["points"] @ normal, kind="stable")
    pts = frame["points"][order][:, [ia, ib]]
    widths = frame["widths"][order]
    lo, hi = frame["extent"][0][[ia, ib]], frame["extent"][1][[ia, ib]]
    if "skeleton_segments" in frame and len(frame["skeleton_segments"]):
        seg = frame["skeleton_segments"][:, :, [ia, ib]].reshape(-1, 2)
        lo, hi = np.minimum(lo, seg.min(axis=0)), np.maximum(hi, seg.max(axis=0))
    if not len(pts) and "skeleton_segments" not in frame:
        lo, hi = np.zeros(2), np.ones(2)
    span = np.maximum(hi - lo, 1e-6)
    pad = 0.04 * span.max()
    lo, hi = lo - pad, hi + pad
    aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
    fig = Figure(figsize=(size_inches, max(1.5, min(3.0 * size_inches, size_inches * aspect))))
    ax = fig.subplots()
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")

    discs = EllipseCollection(
        widths,
        widths,
        np.zeros_like(widths),
        units="xy",
        offsets=pts,
        offset_transform=ax.transData,
        linewidths=0,
    )
    if color_by == "density":
        discs.set_array(frame["density"][order])
        discs.set_cmap("viridis")
        if len(pts):
            fig.colorbar(discs, ax=ax, shrink=0.8, label="density [kg/m^%d]" % info["dim"])
    else:
        colors = np.where(
            frame["skeletal"][order][:, None] == 1, (0.95, 0.5, 0.1, 1.0), (0.2, 0.45, 0.8, 1.0)
        )
        discs.set_facecolor(colors)
    ax.add_collection(discs)

    if "skeleton_segments" in frame:
        ax.add_collection(
            LineCollection(
                frame["skeleton_segments"][:, :, [ia, ib]], colors="k", linewidths=1.5, zorder=3
            )
        )
    if "critical_points" in frame and len(frame["critical_points"]):
        c = frame["critical_points"][:, [ia, ib]]
        ax.scatter(c[:, 0], c[:, 1], s=30, c="crimson", edgecolors="k", zorder=4)
    ax.set_xlabel(axes[0])
    ax.set_ylabel(axes[1])
    ax.set_title(
        title if title is not None else f"{Path(cache).name}, frame {time:g}, {len(pts)} particles"
    )
    out = Path(os.fspath(png))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    return out


def main(argv=None) -> int:
    """``python -m skelsph_warp.render CACHE PNG [--time T] [--color-by density|skeletal]``."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m skelsph_warp.render", description=__doc__.split("\n")[0]
    )
    parser.add_argument("cache", help="USD cache written by skelsph_warp")
    parser.add_argument("png", help="output PNG")
    parser.add_argument("--time", type=float, default=None, help="time code (default: last frame)")
    parser.add_argument("--color-by", choices=("density", "skeletal"), default="density")
    parser.add_argument("--axes", default=None, help="two of x, y, z (default: x and the up axis)")
    parser.add_argument("--dpi", type=int, default=150)
    args = parser.parse_args(argv)
    try:
        out = render_frame(
            args.cache,
            args.png,
            time=args.time,
            color_by=args.color_by,
            axes=args.axes,
            dpi=args.dpi,
        )
    except (ValueError, FileNotFoundError, ImportError) as err:
        parser.exit(2, f"error: {err}\n")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
