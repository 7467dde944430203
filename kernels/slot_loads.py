# SPDX-License-Identifier: Apache-2.0
"""Loads of one element of a contiguous array at a slot the pass itself computed (``a[k]``, k >= 0).

A pair pass loads every candidate slot's ``xh``, each kept neighbour's (v, rho), (p/rho^2, m) and
mass, and each row's cell ranges (``start``, ``end``, ``split`` of the cell tables). Warp's ``a[k]``
is general: it wraps a negative index (Python style), multiplies by the array's runtime stride in 64
bits and, on CUDA, checks at run time that a 16-byte element is aligned for one wide load
(``element_load`` in Warp's ``native/array.h``). In the compacted density pass' PTX that is about 12
of the ~21 instructions per candidate slot (``benchmarks/NOTES.md``, "What the test phase costs in
instructions"), and the pair passes are issue-bound. These loads read ``a.data[k]``: the stride is
the element's size, known at compile time, so NVCC strength-reduces a slot loop into one pointer
walk, and a ``vec4`` / ``vec2`` is one 16- / 8-byte load.

Contract (what makes that safe): the array is contiguous and its data pointer aligned to the element's
size (every array Warp allocates is; ``kernels.bundles`` checks the sorted bundles), and ``0 <= k <
len(a)``, which every caller's loop bounds guarantee (the ranges of the cell tables). On the CPU the
load is the same element, so a pass gives the same result bit for bit.
"""

import warp as wp

_VEC4 = """
#if defined(__CUDA_ARCH__)
    const float4 q = reinterpret_cast<const float4*>(a.data)[k];
    return wp::vec4(q.x, q.y, q.z, q.w);
#else
    return a.data[k];
#endif
"""

_VEC2 = """
#if defined(__CUDA_ARCH__)
    const float2 q = reinterpret_cast<const float2*>(a.data)[k];
    return wp::vec2(q.x, q.y);
#else
    return a.data[k];
#endif
"""

_ELEMENT = "return a.data[k];"


@wp.func_native(_VEC4)
def slot_vec4(a: wp.array(dtype=wp.vec4), k: int) -> wp.vec4:
    """``a[k]`` of a contiguous, 16-byte aligned ``vec4`` array, ``0 <= k < len(a)``: one 16-byte load on CUDA."""
    ...


@wp.func_native(_VEC2)
def slot_vec2(a: wp.array(dtype=wp.vec2), k: int) -> wp.vec2:
    """``a[k]`` of a contiguous, 8-byte aligned ``vec2`` array, ``0 <= k < len(a)``: one 8-byte load on CUDA."""
    ...


@wp.func_native(_ELEMENT)
def slot_vec3(a: wp.array(dtype=wp.vec3), k: int) -> wp.vec3:
    """``a[k]`` of a contiguous ``vec3`` array, ``0 <= k < len(a)``."""
    ...


@wp.func_native(_ELEMENT)
def slot_float(a: wp.array(dtype=float), k: int) -> float:
    """``a[k]`` of a contiguous ``float`` array, ``0 <= k < len(a)``."""
    ...


@wp.func_native(_ELEMENT)
def slot_int(a: wp.array(dtype=wp.int32), k: int) -> int:
    """``a[k]`` of a contiguous ``int32`` array, ``0 <= k < len(a)`` (the cell tables' per-cell entries)."""
    ...


def unchecked_slot_array(arr, field: str, element_bytes: int):
    """``arr`` if the slot loads may read it (contiguous, data aligned to ``element_bytes``), else a
    ValueError naming ``field``. A null array (nothing allocated) passes: no pass built for it reads it."""
    if arr is None or getattr(arr, "ptr", None) in (None, 0):
        return arr
    if not arr.is_contiguous:
        raise ValueError(f"{field}: the pair passes read it by slot and need a contiguous array, got strides "
                         f"{arr.strides} for shape {arr.shape}")
    if arr.ptr % element_bytes:
        raise ValueError(f"{field}: the pair passes load it {element_bytes} bytes at a time and need its data "
                         f"aligned to {element_bytes} bytes, got address {arr.ptr:#x}")
    return arr
