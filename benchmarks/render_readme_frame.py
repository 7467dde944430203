# SPDX-License-Identifier: Apache-2.0
"""Make the README's picture: run the built-in default scene, then draw one frame of its cache.

    python benchmarks/render_readme_frame.py [--device cpu] [--frames 48] [--docs docs]

The picture is drawn from the USD cache (``skelsph_warp.render.render_frame``), not from the
simulation's memory, so it shows what a DCC loading the cache gets: a top view (x-z, the
path is a descending helix about the vertical) and a side view (x-y). The cache goes to
``out/readme/default.usdc`` (replaced on each run).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import skelsph_warp
from skelsph_warp.render import render_frame

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cpu", help="Warp device (default: cpu)")
    parser.add_argument("--frames", type=int, default=48, help="frames to run (default: 48)")
    parser.add_argument("--cache", default=str(ROOT / "out" / "readme" / "default.usdc"))
    parser.add_argument("--docs", default=str(ROOT / "docs"), help="folder of the two PNGs (top and side view)")
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no banner or module-load lines

    run = skelsph_warp.build("default", device=args.device)
    start = time.perf_counter()
    result = run.write_usd(args.cache, args.frames, overwrite=True)
    seconds = time.perf_counter() - start
    last = result["last"]
    pngs = []
    for view, axes in (("top", "xz"), ("side", "xy")):
        title = f"default scene, frame {last} ({last / run.fps:.2f} s), {view} view"
        pngs.append(render_frame(args.cache, Path(args.docs) / f"default_frame_{view}.png", time=last,
                                 color_by="skeletal", axes=axes, title=title, size_inches=5.0, dpi=100))
    print(f"{result['frames']} frames on {run.device} in {seconds:.1f} s ({run.total_substeps} sub-steps, "
          f"{result['particles']} particles at the end) -> {args.cache}; frame {last} -> "
          f"{', '.join(map(str, pngs))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
