# SPDX-License-Identifier: Apache-2.0
"""Time the liquid-surface step per frame: this library's Warp path against splashsurf.

Rows, one subprocess each (so peak memory is the row's own):
- ``warp``: :class:`skelsph_warp.surface.SurfaceReconstructor` (colour field splatted with each
  particle's own h, Warp marching cubes, vertex normals and velocities), host copies included,
  on ``--device``; the first call (kernel compilation) is excluded, the median of ``--repeat``
  warm calls reported.
- ``warp_uniform_h``: the same with every particle at h0 (densities recomputed with h0): the
  input splashsurf sees, so its triangles and area compare like for like.
- ``warp_dense`` / ``warp_blocked``: ``warp`` with ``grid_budget`` so large that the frame is
  meshed in one dense grid over the bounding box, or ``--block-budget`` bytes (default 64 MiB),
  so that a box larger than that is meshed block by block (``warp`` itself runs with the library's
  default budget, 2 GiB: dense where the box fits, blocked where not).
- ``splashsurf``: ``pysplashsurf.reconstruction_pipeline`` (PyPI ``pysplashsurf``, CPU, all
  cores) with the same kernel radius (2 h0 = 2.4 dx) and cube size, its default iso level 0.6
  and its normals; one particle radius for all particles (it takes no per-particle h). Needs
  ``pip install pysplashsurf`` (not a dependency of the library); without it the row says so.

The particles are a synthetic frame of N particles: 90 % a jittered lattice block (2:1:1, the
pool) and 10 % a loose splash above it (spacing about 1.6 dx, adapted h = 2 h0, as the adaptive
length gives sparse particles), densities by summation (``skelsph_warp.density``) so the
colour field is what a run would give. ``--scenes two_blobs`` splits the same N into two such
frames 8 pool lengths apart along x (a sparse frame: the bounding box is mostly empty). Reports ms
per frame, triangles, vertices, whether the mesh is closed (every edge shared by exactly two
triangles, trimesh), its area and volume, the path taken (``dense``/``blocked``, blocks meshed,
cubes per block side), the peak bytes of the Warp arrays made by ``wp.zeros``/``wp.empty`` alive
at once during a frame (the grids, marching cubes' scratch, the mesh; particle arrays excluded)
against the dense grid's size (and apart the particle-to-block lists' bytes and the blocked
frame's mesh, welded on the device block by block), peak RSS above the process's baseline [MiB] and, on CUDA, the
Warp mempool high-water mark [MiB]. ``--kernels`` adds, on CUDA, one more warm frame's device ms
by kernel, memcpy and memset name with their counts (Warp's CUDA event timing), and the frame's
wall time outside them: what a block costs beside its kernels.

    python benchmarks/surface_timing.py --sizes 1e4 1e5 --out benchmarks/results/cpu/surface_timing.json
    python benchmarks/surface_timing.py --device cuda:0 --sizes 1e4 1e5 1e6 --methods warp \\
        --out benchmarks/results/h100/surface_timing_cuda0.json
    python benchmarks/surface_timing.py --device cuda:0 --sizes 1e6 1e7 --scenes pool two_blobs \
        --methods warp warp_dense warp_blocked --out benchmarks/results/h100/surface_blocked_cuda0.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import weakref
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RHO0 = 1000.0
DX = 0.01
H0 = 1.2 * DX


def synthetic_frame(n: int, seed: int = 0):
    """``(positions, h, mass)`` of a pool and a splash, ``n`` particles in all."""
    rng = np.random.default_rng(seed)
    n_pool = int(0.9 * n)
    side = (n_pool / 2.0) ** (1.0 / 3.0)
    nx, ny, nz = int(round(2 * side)), int(round(side)), int(round(side))
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    pool = (g[:n_pool] + 0.5 + rng.uniform(-0.1, 0.1, (min(n_pool, len(g)), 3))) * DX
    n_splash = n - len(pool)
    lo = np.array([0.3 * nx, ny + 2.0, 0.2 * nz]) * DX
    span = np.array([0.4 * nx, 0.6 * ny, 0.6 * nz]) * DX
    # volume for a mean spacing of 1.6 dx
    scale = (n_splash * (1.6 * DX) ** 3 / np.prod(span)) ** (1.0 / 3.0)
    splash = lo + rng.random((n_splash, 3)) * span * scale
    x = np.concatenate([pool, splash]).astype(np.float32)
    h = np.concatenate([np.full(len(pool), H0), np.full(n_splash, 2.0 * H0)]).astype(np.float32)
    return x, h, np.float32(RHO0 * DX**3)


def two_blobs(n: int, seed: int = 0):
    """``(positions, h, mass)``: two :func:`synthetic_frame` halves, the second 8 of its pool
    lengths further along x (the box between them is empty)."""
    xa, ha, m = synthetic_frame(n // 2, seed)
    xb, hb, _ = synthetic_frame(n - n // 2, seed + 1)
    xb = xb + np.array([9.0 * (xa[:, 0].max() - xa[:, 0].min()), 0.0, 0.0], np.float32)
    return np.concatenate([xa, xb]), np.concatenate([ha, hb]), m


SCENES = {"pool": synthetic_frame, "two_blobs": two_blobs}


class LiveWarpBytes:
    """Peak bytes of the Warp arrays made by wp.zeros / wp.empty alive at once (wrapping both),
    the blocked path's particle-to-block lists (``bin_particles``) counted apart, and its frame
    mesh on the device (``frame_mesh_array``: the blocks' welded parts and the joined outputs)
    apart again, its own peak in ``mesh_peak``: the grid's budget holds the block, not the mesh."""

    def __init__(self, wp, patch=setattr):
        """``patch(obj, name, value)`` installs the wrappers (a test passes ``monkeypatch.setattr``
        so they are undone after it)."""
        from skelsph_warp import surface

        self.live = self.peak = self.binning_bytes = self.mesh_live = self.mesh_peak = 0
        self.binning = self.meshing = False
        for name in ("zeros", "empty"):
            patch(wp, name, self.tracked(getattr(wp, name)))
        bin_particles = surface.bin_particles
        frame_mesh_array = surface.frame_mesh_array

        def binned(*args, **kwargs):
            self.binning = True
            try:
                return bin_particles(*args, **kwargs)
            finally:
                self.binning = False

        def meshed(*args, **kwargs):
            self.meshing = True
            try:
                return frame_mesh_array(*args, **kwargs)
            finally:
                self.meshing = False

        patch(surface, "bin_particles", binned)
        patch(surface, "frame_mesh_array", meshed)

    def tracked(self, make):
        def wrapper(*args, **kwargs):
            a = make(*args, **kwargs)
            size = int(a.capacity)
            if self.binning:
                self.binning_bytes += size
            elif self.meshing:
                self.mesh_live += size
                self.mesh_peak = max(self.mesh_peak, self.mesh_live)
                weakref.finalize(a, self.mesh_freed, size)
            else:
                self.live += size
                self.peak = max(self.peak, self.live)
                weakref.finalize(a, self.freed, size)
            return a

        return wrapper

    def freed(self, size):
        self.live -= size

    def mesh_freed(self, size):
        self.mesh_live -= size


def rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def closed(points, faces) -> tuple[bool, int]:
    """(every edge shared by exactly two faces, edges used once)."""
    if len(faces) == 0:
        return False, 0
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts == 2)), int(np.sum(counts == 1))


def area(points, faces) -> float:
    t = points[faces].astype(np.float64)
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


def volume(points, faces) -> float:
    t = points[faces].astype(np.float64)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def frame_kernels(wp, fn, dev) -> dict:
    """One call of ``fn`` under Warp's CUDA event timing: ms and count by kernel / copy name,
    their sum, and the call's wall ms (the rest is host work and waits)."""
    wp.synchronize_device(dev)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(dev)
    wall = 1000.0 * (time.perf_counter() - t0)
    table = {}
    for r in wp.timing_end():
        name = r.name.split("__locals__")[-1][:48]
        ms, count = table.get(name, (0.0, 0))
        table[name] = (ms + r.elapsed, count + 1)
    table = dict(sorted(table.items(), key=lambda kv: -kv[1][0]))
    return {"kernels": {k: {"ms": ms, "count": c} for k, (ms, c) in table.items()},
            "kernels_total_ms": sum(ms for ms, _ in table.values()), "timed_frame_ms": wall}


def one_case(method: str, n: int, device: str, repeat: int, scene: str = "pool",
             block_budget: int = 64 * 2**20, density: str = "summation", kernels: bool = False) -> dict:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    from skelsph_warp.density import summation_density

    x, h, m = SCENES[scene](n)
    if method == "warp_dense":
        from skelsph_warp.surface import SurfaceReconstructor

        probe = SurfaceReconstructor(DX, H0, device="cpu")
        nodes = int(np.prod(probe.grid_for(x, probe.support * probe.smoothing * float(h.max()))[2]))
        if 3 * nodes >= 2**31:  # Warp's marching cubes indexes the grid's edges with int32
            return {"method": method, "n": int(n), "scene": scene, "device": device, "dense_grid_nodes": nodes,
                    "skipped": "the dense grid has more than 2^31 / 3 nodes, past Warp's marching cubes' int32 indices"}
    if method == "warp_uniform_h":
        h = np.full_like(h, H0)
    rho = summation_density(x, h, m, device=device) if density == "summation" else np.full(len(x), RHO0, np.float32)
    v = np.zeros_like(x)
    v[:, 1] = -1.0
    base = rss_mib()
    row = {"method": method, "n": int(n), "scene": scene, "density": density, "device": device if method.startswith("warp") else "cpu"}
    times = []
    if method.startswith("warp"):
        from skelsph_warp.surface import BYTES_PER_GRID_NODE, SurfaceReconstructor

        dev = wp.get_device(device)
        budget = {"warp_dense": 2**62, "warp_blocked": int(block_budget)}.get(method)
        rec = SurfaceReconstructor(DX, H0, device=device, **({} if budget is None else {"grid_budget": budget}))
        t0 = time.perf_counter()
        mesh = rec.reconstruct(x, v, m, rho, h)
        row["first_call_s"] = time.perf_counter() - t0
        if dev.is_cuda:
            mem0 = wp.get_mempool_used_mem_current(dev)
        live = LiveWarpBytes(wp)
        for _ in range(repeat):
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            mesh = rec.reconstruct(x, v, m, rho, h)
            wp.synchronize_device(dev)
            times.append(time.perf_counter() - t0)
        if dev.is_cuda:
            row["gpu_mempool_high_mib"] = (wp.get_mempool_used_mem_high(dev) - mem0) / 2**20
            if kernels:
                row.update(frame_kernels(wp, lambda: rec.reconstruct(x, v, m, rho, h), dev))
        points, faces = mesh.points, mesh.faces
        row["cube_size"] = mesh.cube_size
        row["grid_budget"] = rec.grid_budget
        row["path"] = "dense" if rec.last_blocks == 1 else "blocked"
        row["blocks"] = rec.last_blocks
        row["block_cubes"] = rec.block_cubes if rec.last_blocks > 1 else None
        _, _, shape = rec.grid_for(x, rec.support * rec.smoothing * float(h.max()))
        row["dense_grid_nodes"] = int(np.prod(shape))
        row["dense_grid_mib"] = int(np.prod(shape)) * BYTES_PER_GRID_NODE / 2**20
        row["warp_alloc_peak_mib"] = live.peak / 2**20
        row["mesh_alloc_peak_mib"] = live.mesh_peak / 2**20  # the blocked frame's mesh on the device
        row["binning_alloc_mib_per_call"] = live.binning_bytes / max(repeat, 1) / 2**20
    else:
        import pysplashsurf

        r = DX / 2.0
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = pysplashsurf.reconstruction_pipeline(
                # lengths in particle radii; support 2 x smoothing_length = 2 h0, as ours
                x, particle_radius=r, rest_density=RHO0, smoothing_length=H0 / r, cube_size=0.5 * DX / r,
                iso_surface_threshold=0.6, compute_normals=True)
            times.append(time.perf_counter() - t0)
        mesh = out[0].mesh
        points, faces = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
        row["cube_size"] = 0.5 * DX
    row["ms_per_frame"] = 1000.0 * statistics.median(times)
    row["ms_all"] = [1000.0 * t for t in times]
    row["triangles"] = int(len(faces))
    row["vertices"] = int(len(points))
    row["closed"], row["open_edges"] = closed(points, faces)
    row["area_m2"] = area(points, faces)
    row["volume_m3"] = volume(points, faces)
    row["peak_rss_above_baseline_mib"] = rss_mib() - base
    return row


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cpu", help="Warp device of the warp rows (default: cpu)")
    parser.add_argument("--sizes", nargs="+", type=float, default=[1e4, 1e5], help="particle counts")
    parser.add_argument("--methods", nargs="+", default=["warp", "warp_uniform_h", "splashsurf"],
                        choices=("warp", "warp_uniform_h", "warp_dense", "warp_blocked", "splashsurf"))
    parser.add_argument("--scenes", nargs="+", default=["pool"], choices=tuple(SCENES),
                        help="pool: one pool and splash; two_blobs: two of them far apart (sparse)")
    parser.add_argument("--density", choices=("summation", "rest"), default="summation",
                        help="particle densities: by summation (default), or rho0 for all (skips the summation, "
                        "minutes at 1e7 on a CPU; the colour field then differs at the free surface)")
    parser.add_argument("--block-budget", type=int, default=64 * 2**20,
                        help="grid_budget of the warp_blocked rows [B] (default 64 MiB)")
    parser.add_argument("--repeat", type=int, default=3, help="warm calls per row (median reported)")
    parser.add_argument("--kernels", action="store_true",
                        help="CUDA: one more frame timed by kernel (Warp's CUDA event timing)")
    parser.add_argument("--out", help="JSON file to write")
    parser.add_argument("--case", nargs=3, metavar=("METHOD", "N", "SCENE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case:
        print(json.dumps(one_case(args.case[0], int(float(args.case[1])), args.device, args.repeat, args.case[2],
                                  args.block_budget, args.density, args.kernels)))
        return []
    rows = []
    for n in args.sizes:
        for scene in args.scenes:
            for method in args.methods:
                cmd = [sys.executable, __file__, "--case", method, str(int(n)), scene, "--device", args.device,
                       "--repeat", str(args.repeat if n < 5e5 else 1), "--block-budget", str(args.block_budget),
                       "--density", args.density] + (["--kernels"] if args.kernels else [])
                done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ})
                if done.returncode != 0:
                    row = {"method": method, "n": int(n), "scene": scene, "error": done.stderr.strip().splitlines()[-1:]}
                else:
                    row = json.loads(done.stdout.strip().splitlines()[-1])
                print(json.dumps(row), flush=True)
                rows.append(row)
    # SKELSPH_COMMIT first (gpu_all.sh sets it: a copied checkout may carry another commit's .git, or none)
    commit = os.environ.get("SKELSPH_COMMIT") or subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    result = {"benchmark": "surface_timing", "commit": commit, "machine": cpu_model(),
              "cpu_count": os.cpu_count(), "device": args.device, "rows": rows}
    if args.device.startswith("cuda"):
        import warp as wp

        result["gpu"] = wp.get_device(args.device).name
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return rows


if __name__ == "__main__":
    main()
