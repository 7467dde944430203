# SPDX-License-Identifier: Apache-2.0
"""Argument checks shared by the public API: every error names the parameter.

Imports no Warp (the light cache reader, :mod:`skelsph_warp.usd`, uses it without Warp): a
Warp array is recognised only once Warp has been imported by someone else."""

from __future__ import annotations

import contextlib
import math

import sys

import numpy as np


def _as_float(name: str, value) -> float:
    # float(value), an integer too large for a float read as inf; anything else names ``name``
    try:
        return float(value)
    except OverflowError:
        return math.inf
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None


#: the largest and the smallest normal magnitude of the device's float32: a number outside
#: [FLOAT32_TINY, FLOAT32_MAX] (other than 0) becomes inf or 0 (or a denormal) on the device
FLOAT32_MAX = float(np.finfo(np.float32).max)
FLOAT32_TINY = float(np.finfo(np.float32).tiny)


def float32_text(v: float) -> str | None:
    """Why ``v`` (finite) cannot be held by the device's float32, or None where it can."""
    if abs(v) > FLOAT32_MAX:
        return f"{v:g} is beyond the device's float32 range (|x| <= {FLOAT32_MAX:.3g})"
    if 0.0 < abs(v) < FLOAT32_TINY:
        return f"{v:g} underflows the device's float32 (|x| >= {FLOAT32_TINY:.3g} or 0)"
    return None


def _representable(name: str, v: float, value) -> float:
    why = float32_text(v)
    if why is not None:
        raise ValueError(f"{name}: {why}; got {value!r}")
    return v


def finite(name: str, value, hi: float | None = None) -> float:
    """A finite float the device's float32 holds (NaN, +-inf, |x| > 3.4e38 and |x| < 1.2e-38 but
    not 0 refused); ``hi``: |x| <= hi."""
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if hi is not None and abs(v) > hi:
        raise ValueError(f"{name}: must lie in [{-hi:g}, {hi:g}], got {value!r}")
    return _representable(name, v, value)


def positive(name: str, value, allow_zero: bool = False, hi: float | None = None, lo: float | None = None) -> float:
    """A finite float > 0 (or >= 0 with ``allow_zero``) that the device's float32 holds;
    ``hi`` / ``lo``: an upper / a lower bound (inclusive) of what the run can use."""
    v = _as_float(name, value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: must be finite and {bound}, got {value!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {hi:g}, got {value!r}")
    if lo is not None and v != 0.0 and v < lo:
        raise ValueError(f"{name}: must be >= {lo:g}{' (or 0)' if allow_zero else ''}, got {value!r}")
    return _representable(name, v, value)


def in_range(name: str, value, lo: float, hi: float) -> float:
    v = _as_float(name, value)
    if not (lo <= v <= hi):
        raise ValueError(f"{name}: must lie in [{lo}, {hi}], got {value!r}")
    return _representable(name, v, value)


#: the largest count a device kernel takes (an int32 launch argument)
INT32_MAX = 2**31 - 1


def integer(name: str, value, lo: int, hi: int = INT32_MAX) -> int:
    """A Python or numpy integer in [``lo``, ``hi``] (bool and floats refused) -> int; ``hi``
    defaults to what an int32 kernel argument holds."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer >= {lo}, got {value!r}")
    if value < lo:
        raise ValueError(f"{name}: must be >= {lo}, got {value}")
    if value > hi:
        raise ValueError(f"{name}: must be <= {hi}, got {value}")
    return int(value)


def transform_matrix(name: str, value) -> np.ndarray:
    """A finite 4x4 affine matrix (column vectors) whose 3x3 part is invertible -> float64."""
    m = np.asarray(value, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: contains NaN or inf")
    if np.linalg.matrix_rank(m[:3, :3]) < 3:
        raise ValueError(f"{name}: the 3x3 part is singular")
    return m


def dimension(dim) -> int:
    if dim not in (2, 3) or isinstance(dim, bool):
        raise ValueError(f"dim: must be 2 or 3, got {dim!r}")
    return int(dim)


def boolean(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected true or false, got {value!r}")
    return bool(value)


def choice(name: str, value, allowed) -> str:
    if value not in allowed:
        raise ValueError(f"{name}: unknown value {value!r}; allowed: {', '.join(map(str, allowed))}")
    return value


def integer_choice(name: str, value, allowed) -> int:
    """``value`` as an int if it is one of the integers ``allowed`` (a bool or a fractional number is refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not float(value).is_integer() or int(value) not in allowed:
        raise ValueError(f"{name}: expected one of {', '.join(map(str, allowed))}, got {value!r}")
    return int(value)


def _numeric_array(name: str, value, what: str) -> np.ndarray:
    # a numpy view of ``value`` (a Warp array is copied to the host) with a numeric dtype
    wp = sys.modules.get("warp")  # no Warp loaded: value cannot be a Warp array
    if wp is not None and isinstance(value, wp.array):
        value = value.numpy()
    a = np.asarray(value)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected {what}, got dtype {a.dtype}")
    return a


def points(name: str, value, dim: int, dtype=np.float32) -> np.ndarray:
    """(N, dim) finite float array -> (N, 3) ``dtype`` (z = 0 in 2D); float64 keeps world
    coordinates far from the origin exact (float32 resolves 1 mm at 1e4 m)."""
    a = _numeric_array(name, value, "a numeric array")
    if a.ndim == 1 and a.size == 0:
        a = a.reshape(0, dim)
    if a.ndim != 2 or a.shape[1] not in (dim, 3):
        raise ValueError(f"{name}: expected shape (N, {dim}) for dim={dim}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a))[0][0])
        raise ValueError(f"{name}: non-finite coordinate (NaN or inf) at row {bad}")
    if a.shape[1] == 3 and dim == 2 and np.any(a[:, 2] != 0.0):
        raise ValueError(f"{name}: 2D points given as (N, 3) must have z = 0")
    out = np.zeros((a.shape[0], 3), dtype=dtype)
    out[:, : a.shape[1]] = a[:, :3]
    return out


def per_particle(name: str, value, n: int, positive_only: bool = True) -> np.ndarray:
    """A scalar or an (n,) array of finite values (> 0 by default) -> (n,) float32."""
    a = _numeric_array(name, value, "numbers")
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    if positive_only and np.any(a <= 0.0):
        bad = int(np.argmax(a <= 0.0))
        raise ValueError(f"{name}: must be > 0 everywhere, got {a[bad]!r} at index {bad}")
    return a.astype(np.float32)


#: lengths a scene may use [m]: float32 positions and kernel sums (W ~ h^-d, grad W ~ h^-(d+1))
#: stay finite and resolved within this range
MIN_LENGTH, MAX_LENGTH = 1.0e-6, 1.0e6


def length(name: str, value) -> float:
    """A length in [MIN_LENGTH, MAX_LENGTH] metres (finite, > 0)."""
    v = positive(name, value)
    if not (MIN_LENGTH <= v <= MAX_LENGTH):
        raise ValueError(f"{name}: {v:g} m is outside the lengths float32 positions resolve "
                         f"[{MIN_LENGTH:g}, {MAX_LENGTH:g}] m")
    return v


def column_bounds(points: np.ndarray, pad=0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` of (N, k) ``points`` minus / plus ``pad`` (a scalar or (N,)), column by column:
    numpy reduces a column of a C-ordered (N, 3) array about 20x faster than ``min(axis=0)``
    (23 ms against 1 ms at 1M rows), and the cache writer and the surface take bounds every frame."""
    pad = np.asarray(pad, dtype=points.dtype)
    lo = np.array([np.min(points[:, k] - pad) for k in range(points.shape[1])], dtype=points.dtype)
    hi = np.array([np.max(points[:, k] + pad) for k in range(points.shape[1])], dtype=points.dtype)
    return lo, hi


def distance_outside(points, lo, hi) -> np.ndarray:
    """Per point, how far it lies outside the box ``[lo, hi]`` [m] (0 inside or on it;
    +-inf bounds for open sides). ``points`` (N, d) or (N, 3); ``lo``, ``hi`` length d."""
    p = np.asarray(points, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    p = p[:, : lo.size]
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.sqrt((gap**2).sum(axis=1)) if len(p) else np.zeros(0)


def inside_domain(name: str, points, lo, hi, what: str = "point", tol: float = 0.0, domain: str | None = None):
    """Refuse points farther than ``tol`` [m] outside the box ``[lo, hi]``: the error names
    ``name``, the farthest point and its distance. ``domain`` describes the box in the message."""
    d = distance_outside(points, lo, hi)
    if len(d) and float(d.max()) > tol:
        k = int(np.argmax(d))
        p = np.asarray(points, dtype=np.float64)[k, : np.asarray(lo).size]
        where = domain or f"the walled domain {box_text(lo, hi)}"
        which = what if len(d) == 1 else f"{what} {k}"
        raise ValueError(f"{name}: {which} at {vec_text(p)} lies {float(d[k]):.3g} m outside {where}")


def vec_text(v) -> str:
    """``(x, y, z)`` with 4 significant digits, for messages."""
    return "(" + ", ".join(f"{float(c):.4g}" for c in v) + ")"


def box_text(lo, hi) -> str:
    """``(lo)-(hi)`` for messages; an infinite bound (an open side) reads ``open``."""
    return f"{vec_text(lo)}-{vec_text(hi)}".replace("-inf", "open").replace("inf", "open")


@contextlib.contextmanager
def renamed(**names):
    """Inside the block, a ValueError whose message starts with ``inner:`` is re-raised as
    ``outer:`` for ``names = {inner: outer}``: a builder passes its arguments on to functions
    that name their own parameters, and the error must name the argument the user wrote."""
    try:
        yield
    except ValueError as err:
        field, sep, rest = str(err).partition(":")
        if sep and field in names:
            raise ValueError(f"{names[field]}:{rest}") from err
        raise
