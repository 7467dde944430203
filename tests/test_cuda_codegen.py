# SPDX-License-Identifier: Apache-2.0
"""The CUDA builds of the pair passes compile without a GPU: Warp's NVRTC turns each variant the
CUDA solver specialises (fast math, the walls' gather, lanes per particle, half-cell rows, the
compacted loops, adapted h with far marks, colliders, the skeletal pilot and its slot lists, the
liquid surface's kernels) into sm_90 PTX on any machine, so a CUDA codegen error shows in a CPU-only run instead of on the first
GPU session."""

import pytest
import warp as wp

from skelsph_warp.kernels import adaptive as ak
from skelsph_warp.kernels import boundary as bk
from skelsph_warp.kernels import cells as ck
from skelsph_warp.kernels import density as dk
from skelsph_warp.kernels import forces as fk
from skelsph_warp.kernels import integrate as ik
from skelsph_warp.kernels import surface as sk


def cuda_variants():
    """(name, kernel) of the CUDA solver's 3D pair-pass variants (cubic, Tait, fast math)."""
    out = []
    for lanes in (False, True):
        tag = "_lanes" if lanes else ""
        out.append(("density" + tag, dk.density_pressure_cells_kernel(
            "cubic", 3, True, "tait", True, fast_math=True, lanes=lanes, row_subcells=2, compact=True)))
        out.append(("forces" + tag, fk.fluid_acceleration_cells_kernel(
            "cubic", 3, "artificial", True, "tait", True, fast_math=True, lanes=lanes, row_subcells=2, compact=True)))
        out.append(("wall_sums" + tag, bk.wall_pressure_sums_kernel(
            "cubic", 3, False, "tait", True, True, lanes=lanes, row_subcells=2, compact=True)))
    out += [
        ("wall_sums_far_marks", bk.wall_pressure_sums_kernel("cubic", 3, True, "tait", True, True, row_subcells=2,
                                                             far_marks=True, compact=True)),
        ("pilot", ak.pilot_density_cells_kernel("cubic", 3, True, True, True, False, True, row_subcells=2, compact=True)),
        ("density_marked", dk.density_pressure_cells_kernel("cubic", 3, True, "tait", True, True, True, fast_math=True,
                                                            cell_subset="marked", compact=True)),
        ("forces_marked", fk.fluid_acceleration_cells_kernel("cubic", 3, "artificial", True, "tait", True, True, True,
                                                             fast_math=True, cell_subset="marked", compact=True)),
        ("forces_colliders", fk.fluid_acceleration_cells_kernel("cubic", 3, "artificial", True, "tait", True,
                                                                fast_math=True, row_subcells=2, colliders=True,
                                                                sided=True, compact=True)),
        ("integrate", ik.symplectic_euler),
        ("pilot_masked", ak.pilot_density_cells_kernel("cubic", 3, True, False, False, True, True, row_subcells=2,
                                                       compact=True)),
        ("skeletal_marks", ak.mark_skeletal_neighborhoods_cells_kernel(3)),
        ("adaptive_module", ak.list_needed_slots),  # the module's plain kernels (the needed slots' list, ...)
        ("cells_module", ck.list_marked_slots),  # (the marked slots' list, the far marks, ...)
        ("surface_module", sk.resolve_vertex_ids),  # (the blocked surface's device weld, the normals, ...)
    ]
    return out


@pytest.mark.parametrize("name,kernel", cuda_variants(), ids=[name for name, _ in cuda_variants()])
def test_cuda_variant_compiles_to_ptx(tmp_path, name, kernel):
    try:
        files = wp.compile_aot_module(kernel.module, arch=90, use_ptx=True, module_dir=str(tmp_path))
    except RuntimeError as err:  # a Warp build without NVRTC
        if "NVRTC" in str(err) or "nvrtc" in str(err):
            pytest.skip(f"no CUDA compiler in this Warp build: {err}")
        raise
    ptx = [f for f in files if str(f).endswith(".ptx")] or list(tmp_path.glob("*.ptx"))
    assert ptx and all(f.stat().st_size > 1000 for f in ptx), files
