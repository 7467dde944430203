# SPDX-License-Identifier: Apache-2.0
"""Resume against an uninterrupted run, on any device: are the frames bit-identical?

Writes a scene's cache in one go, and again stopped after frame ``--stop`` and continued with
``skelsph_warp.resume``; compares every frame's points, velocities, density, h and ids and
writes the largest differences as JSON. On the CPU the test suite requires them to be zero
(tests/test_api.py); this script is for CUDA, where float atomics may add in another order::

    python benchmarks/resume_check.py --device cuda:0 --set scene.dx=0.02 --out resume_cuda0.json

It also runs the uninterrupted scene a second time, so the JSON says how far two uninterrupted
runs on that device already differ (``repeat``), the yardstick for the resumed one.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import skelsph_warp  # noqa: E402
from skelsph_warp.cli import parse_overrides  # noqa: E402
from skelsph_warp.usd import read_frames  # noqa: E402

KEYS = ("points", "velocities", "density", "smoothing_length", "ids")


def _compare(a, b) -> dict:
    fa, fb = read_frames(a), read_frames(b)
    out = {"frames": len(fa), "same_frames": list(fa) == list(fb), "identical": True, "max_abs": {}}
    for key in KEYS:
        worst = 0.0
        for t in fa:
            x, y = fa[t].get(key), fb.get(t, {}).get(key)
            if x is None or y is None or x.shape != y.shape:
                worst = float("inf")
                continue
            if not np.array_equal(x, y):
                out["identical"] = False
                worst = max(worst, float(np.max(np.abs(x.astype(np.float64) - y))))
        out["max_abs"][key] = worst
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="default")
    p.add_argument("--device", default="cpu")
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--stop", type=int, default=10, help="last frame of the stopped run")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    tables = parse_overrides(args.set)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in ("whole", "again"):
            skelsph_warp.build(args.scene, device=args.device, **tables).write_usd(tmp / f"{name}.usdc", args.frames)
        skelsph_warp.build(args.scene, device=args.device, **tables).write_usd(tmp / "part.usdc", args.stop + 1)
        skelsph_warp.resume(tmp / "part.usdc", device=args.device, frames=args.frames).write_usd()
        result = {"resumed": _compare(tmp / "whole.usdc", tmp / "part.usdc"),
                  "repeat": _compare(tmp / "whole.usdc", tmp / "again.usdc")}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    import warp as wp

    doc = {"scene": args.scene, "overrides": tables, "device": args.device, "device_name": wp.get_device(args.device).name,
           "frames": args.frames, "stop": args.stop, "commit": commit, **result}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1))
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
