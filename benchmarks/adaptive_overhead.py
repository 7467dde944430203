# SPDX-License-Identifier: Apache-2.0
"""Cost of adapting smoothing lengths: fixed h against AKDE, skeletal-only and sparse modes.

One 3D dam break, N fluid particles, h = 1.2 dx; each row times full solver steps with one
:class:`skelsph_warp.adaptive.AdaptiveSmoothing` mode (the same bounds h in [0.5, 2] h0 for
every adaptive row, so the neighbour grid is sized alike). ``skeletal`` adapts 64 particles
(the thesis' use: a few skeletal particles with round contours of radius 2 h0), ``sparse``
the particles with fewer than 20 neighbours or a pilot density below half the geometric mean.
``skeletal_band`` is ``skeletal`` with ``contour_band=0.25`` (the thesis' distance criterion,
section 6.2: adapt only where a contour point lies within 0.25 H of the kernel's circumference).
Reports ms per step and the ratio to the fixed-h step (``--repeat R``: R interleaved rounds,
the fastest counts). Where few lengths adapt (``skeletal``, ``sparse``: far marks) the
particles whose 3^d block holds only lengths h0 read the fixed-h rows: ``--plain-launch`` picks
how (``split``: a launch of the fixed-h kernels for them and one of the adapted kernels for the
rest; ``branch``: one launch, a branch per particle; ``both``: a row of each, ``mode:split`` and
``mode:branch``; default: the solver's, split), and ``--cellwise`` adds a row
``mode:cellwise`` with no cell left plain (every particle on the adapted rows with per-cell tests,
the adapted kernel as before the plain cells, plus one launch that finds no plain particle), all
timed in the same interleaved rounds. ``--max-registers 85`` adds ``mode:r85``: the adapted-h kernels
built with CUDA ``__maxnreg__(85)`` (``Simulation.adapted_max_registers``; the CPU ignores it);
``--walls-apart`` adds ``mode:walls``, their wall rows in a launch of their own
(``Simulation.adapted_walls_apart``); ``--akde-marks`` adds ``akde:marks``, AKDE with far marks on
(``AdaptiveSmoothing(far_marks=True)``; measured slower at 1M: every cell is marked).

    python benchmarks/adaptive_overhead.py --device cuda:0 --n 1e6 --out benchmarks/results
    python benchmarks/adaptive_overhead.py --device cuda:0 --n 1e6 --cellwise --plain-launch both --repeat 3
    python benchmarks/adaptive_overhead.py --device cuda:0 --n 1e6 --max-registers 85 --walls-apart --repeat 3
    python benchmarks/adaptive_overhead.py --quick
    python benchmarks/adaptive_overhead.py --n 1.6e4 --steps 10 --repeat 5 --modes fixed skeletal skeletal_band sparse
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

import numpy as np
import warp as wp

from skelsph_warp.adaptive import AdaptiveSmoothing
from skelsph_warp.kernels import cells as ck
from skelsph_warp.kernels.bundles import CellGrid
from skelsph_warp.scene import dam_break
from skelsph_warp.solver import FluidParams, Simulation

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import substep_breakdown, write_results  # noqa: E402  (benchmarks/throughput.py)

BOUNDS = dict(h_min_ratio=0.5, h_max_ratio=2.0)
MODES = ("fixed", "akde", "skeletal", "skeletal_band", "sparse")
DEFAULT_MODES = ("fixed", "akde", "skeletal", "sparse")  # skeletal_band: ask for it with --modes
VARIANTS = {"split": True, "branch": False, "cellwise": True}  # row suffix -> Simulation.split_plain_cells


@wp.kernel
def mark_far_cells_cellwise(xh: wp.array(dtype=wp.vec4), cells: CellGrid, support: float, reach_z: int, h0: float,
                            every_cell: int, cell_far: wp.array(dtype=wp.int32)):
    """``kernels.cells.mark_far_cells`` (same arguments, same marks), and every particle's own
    cell at least ``CELL_NEAR_LENGTH``: no cell stays plain, so every particle reads the adapted
    rows with per-cell tests (3^d of them where its own length fits one cell), as before the
    plain cells. Costs one atomic per particle more than the library's marks."""
    q = xh[wp.tid()]
    c = ck.cell_of(wp.vec3(q[0], q[1], q[2]), 1.0 / cells.width)
    wp.atomic_max(cell_far, ck.cell_key(c, cells.dims), ck.CELL_NEAR_LENGTH)
    ck.mark_cells_near_length(q, cells, support, reach_z, h0, every_cell, cell_far)


class _Marks:
    """Puts ``mark_far_cells_cellwise`` in place of the library's marks while a cellwise row is
    built or timed (the solver looks ``kernels.cells.mark_far_cells`` up at each launch; a CUDA
    graph keeps the kernel it captured)."""

    def __init__(self, cellwise: bool):
        self.cellwise = cellwise

    def __enter__(self):
        self.saved = ck.mark_far_cells
        if self.cellwise:
            ck.mark_far_cells = mark_far_cells_cellwise

    def __exit__(self, *exc):
        ck.mark_far_cells = self.saved


def make_updater(mode: str, sim) -> AdaptiveSmoothing | None:
    if mode == "fixed":
        return None
    if mode == "akde":
        return AdaptiveSmoothing(mode="all", **BOUNDS)
    if mode == "sparse":
        return AdaptiveSmoothing(mode="sparse", sparse_neighbors=20, sparse_density_fraction=0.5, **BOUNDS)
    # skeletal(_band): 64 particles spread through the column, each with a round contour of radius 2 h0
    x = sim.positions()
    idx = np.linspace(0, sim.n - 1, min(64, sim.n)).astype(np.int32)
    angles = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    contours = []
    for i in idx:
        ring = np.zeros((32, 3))
        ring[:, 0] = x[i, 0] + 2.0 * sim.h0 * np.cos(angles)
        ring[:, 2] = x[i, 2] + 2.0 * sim.h0 * np.sin(angles)
        ring[:, 1] = x[i, 1]
        contours.append(ring)
    band = 0.25 if mode == "skeletal_band" else None
    return AdaptiveSmoothing(mode="skeletal", contours=contours, skeletal_particles=idx, contour_band=band, **BOUNDS)


def build(mode: str, n_target: float, device):
    """``mode``: a row of MODES, or ``mode:variant`` (VARIANTS)."""
    base, _, variant = mode.partition(":")
    side = max(4, round(n_target ** (1.0 / 3.0)))
    sim = Simulation(dam_break(a=1.0, dx=1.0 / side, dim=3), FluidParams(), device=device)
    if variant.startswith("r"):  # mode:rNN, the adapted kernels at NN registers
        sim.adapted_max_registers = int(variant[1:])  # read when the update is set
    elif variant == "walls":  # mode:walls, the adapted kernels' wall rows in a launch of their own
        sim.adapted_walls_apart = True
    elif variant and variant != "marks":
        sim.split_plain_cells = VARIANTS[variant]
    updater = make_updater(base, sim)
    if updater is not None and variant == "marks":  # mode:marks, far marks on (AdaptiveSmoothing.far_marks)
        updater.far_marks = True
    if updater is not None:
        sim.set_smoothing_update(updater)
    with _Marks(variant == "cellwise"):
        sim.run_substeps(3)
        wp.synchronize_device(device)
    return sim, updater


def time_steps(sim, steps: int) -> tuple[float, float]:
    """(wall, CPU process) ms per sub-step."""
    cpu = time.process_time()
    with wp.ScopedTimer("steps", print=False, synchronize=True) as timer:
        sim.run_substeps(steps)
    return timer.elapsed / steps, 1e3 * (time.process_time() - cpu) / steps


def plain_share(sim) -> float | None:
    """Share of the particles in cells the far marks left plain (None: no far marks)."""
    if not sim.far_marks:
        return None
    c = sim.cells
    x = sim.state.x.numpy()[: sim.n].astype(np.float64)
    cell = np.floor(x / c.cell).astype(np.int64)
    dims = np.array([int(c.dims[k]) for k in range(3)])
    keys = ((cell[:, 0] % dims[0]) * dims[1] + cell[:, 1] % dims[1]) * dims[2] + cell[:, 2] % dims[2]
    return float(np.mean(c.cell_far.numpy()[keys] == ck.CELL_PLAIN))


def time_modes(modes, n_target: float, device, steps: int, repeat: int, kernel_steps: int = 0) -> list:
    """Every mode's sim built first, then ``repeat`` interleaved rounds; the fastest round counts
    (on a shared CPU the minimum is the least disturbed sample). ``kernel_steps`` > 0 (CUDA): each
    row also gets its device ms per sub-step by kernel (``throughput.substep_breakdown``)."""
    built = [build(mode, n_target, device) for mode in modes]
    samples = [[] for _ in modes]
    cpu_samples = [[] for _ in modes]
    for _ in range(repeat):
        for k, (sim, _) in enumerate(built):
            with _Marks(modes[k].endswith(":cellwise")):
                wall_ms, cpu_ms = time_steps(sim, steps)
                samples[k].append(wall_ms)
                cpu_samples[k].append(cpu_ms)
    rows = []
    for mode, (sim, updater), ms, cpu_ms in zip(modes, built, samples, cpu_samples):
        h = sim.smoothing_length()
        adapted = updater.report().adapted if updater is not None else 0
        rows.append({"mode": mode, "adapted_last_step": adapted, "n": sim.n, "ms_per_step": min(ms),
                     "ms_per_step_rounds": ms, "cpu_ms_per_step_rounds": cpu_ms, "plain_share": plain_share(sim), "h_min": float(h.min()), "h_mean": float(h.mean()),
                     "h_max": float(h.max())})
        if kernel_steps and wp.get_device(device).is_cuda:
            with _Marks(mode.endswith(":cellwise")):
                kernels = substep_breakdown(sim, device, kernel_steps)
            rows[-1]["kernels_ms"] = kernels
            rows[-1]["kernels_total_ms"] = sum(kernels.values())
            top = ", ".join(f"{k} {v:.3f}" for k, v in list(kernels.items())[:14])
            print(f"{mode}: device {sum(kernels.values()):.3f} ms per sub-step: {top}")
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default=None)
    parser.add_argument("--n", type=float, default=None, help="target fluid particle count")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--repeat", type=int, default=1, help="interleaved timing rounds; the fastest counts")
    parser.add_argument("--modes", nargs="+", default=list(DEFAULT_MODES), choices=MODES, help="rows to time (first: the base)")
    parser.add_argument("--plain-launch", choices=("default", "split", "branch", "both"), default="default",
                        help="how skeletal/sparse rows run the particles of plain cells (default: the solver's choice)")
    parser.add_argument("--max-registers", type=int, nargs="*", default=[],
                        help="after each adapted row, rows mode:rNN with the adapted kernels capped at NN registers (CUDA)")
    parser.add_argument("--walls-apart", action="store_true",
                        help="after each adapted row, a row mode:walls with the adapted kernels' wall rows in a launch of their own")
    parser.add_argument("--cellwise", action="store_true",
                        help="after each skeletal/sparse row, the same scene with no plain cell (the traversal before)")
    parser.add_argument("--akde-marks", action="store_true",
                        help="after the akde row, a row akde:marks with far marks on (AdaptiveSmoothing.far_marks)")
    parser.add_argument("--kernels", type=int, default=0, metavar="K",
                        help="CUDA: also each row's device time per kernel over K eager sub-steps (no graph), "
                             "in the JSON and printed")
    args = parser.parse_args(argv)
    for r in args.max_registers:
        if r < 1:
            parser.error(f"--max-registers: expected register counts >= 1, got {r}")
    few = ("skeletal", "skeletal_band", "sparse")
    variants = {"default": [""], "split": [":split"], "branch": [":branch"], "both": [":split", ":branch"]}
    suffixes = variants[args.plain_launch] + ([":cellwise"] if args.cellwise else [])
    args.modes = [m for mode in args.modes for m in ([mode + v for v in suffixes] if mode in few else [mode])]
    args.modes = [m for mode in args.modes
                  for m in ([mode] + ([f"{mode.partition(':')[0]}:r{r}" for r in args.max_registers]
                                      + ([f"{mode}:walls"] if args.walls_apart else [])
                                      if mode != "fixed" and not mode.partition(":")[2] else []))]
    if args.akde_marks and "akde" in args.modes:
        args.modes.insert(args.modes.index("akde") + 1, "akde:marks")
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    device = wp.get_device(args.device)
    n = args.n or (2e3 if args.quick else (1e6 if device.is_cuda else 2e4))
    steps = args.steps or (3 if args.quick else (50 if device.is_cuda else 10))
    rows = time_modes(args.modes, n, device, steps, max(1, args.repeat), args.kernels)
    base = rows[0]["ms_per_step"]
    for r in rows:
        r["ratio_to_fixed"] = r["ms_per_step"] / base
    meta = {"device": device.name if device.is_cuda else "cpu", "date": datetime.date.today().isoformat(),
            "warp": wp.__version__, "commit": os.environ.get("SKELSPH_COMMIT", "")}
    md = [f"Device: {meta['device']}, {meta['date']}, Warp {meta['warp']}", "",
          f"| h mode | N | ms / step | x {rows[0]['mode']} | adapted | plain cells' share | h min / mean / max [m] |",
          "|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        share = "-" if r["plain_share"] is None else f"{r['plain_share']:.3f}"
        md.append(f"| {r['mode']} | {r['n']:,} | {r['ms_per_step']:.3f} | {r['ratio_to_fixed']:.2f} | {r['adapted_last_step']} | "
                  f"{share} | {r['h_min']:.4f} / {r['h_mean']:.4f} / {r['h_max']:.4f} |")
    md = "\n".join(md) + "\n"
    print(md)
    if args.out:
        write_results(args.out, "adaptive_overhead_quick" if args.quick else "adaptive_overhead", meta, rows, md)
    return rows


if __name__ == "__main__":
    main()
