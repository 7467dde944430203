# SPDX-License-Identifier: Apache-2.0
"""The equation of state on the host: pressure from density and its inverse, in numpy.

These are the host twins of the ``@wp.func``s the pair passes use
(:func:`skelsph_warp.kernels.forces.tait_pressure`, ``linear_pressure``, ``tait_density``,
``linear_density``), written with the same operations so that host and device agree to
float32 rounding (tests/test_eos.py checks it). The solver uses them where it needs the EOS
outside a kernel: the stiffness constant at construction and the hydrostatic start
(density at a column's pressure).

- Tait, seed eq. (2.16): p = B ((rho/rho0)^gamma - 1), B = rho0 c0^2 / gamma.
- Linear, seed eq. (2.15): p = k (rho - rho0), k = c0^2 unless given.

Limitation: the Tait inverse clamps 1 + p/B at 1e-6 as the device does, so a tension below
-B (which the EOS cannot reach from a positive density) maps to a tiny positive density
instead of NaN.
"""

from __future__ import annotations

import numpy as np

EOS_NAMES = ("tait", "linear")


def eos_stiffness(eos: str, rest_density: float, sound_speed: float, gamma: float,
                  linear_stiffness: float | None = None) -> float:
    """The EOS constant the kernels take as ``stiffness``: B = rho0 c0^2 / gamma [Pa] for
    ``"tait"`` (eq. 2.16), k [m^2/s^2] for ``"linear"`` (eq. 2.15; ``linear_stiffness``, by
    default c0^2). ``rest_density`` rho0 [kg/m^d], ``sound_speed`` c0 [m/s]."""
    if eos == "tait":
        return rest_density * sound_speed**2 / gamma
    if eos == "linear":
        return linear_stiffness if linear_stiffness is not None else sound_speed**2
    raise ValueError(f"eos: unknown value {eos!r} (choose from {', '.join(EOS_NAMES)})")


def pressure(eos: str, rho, rest_density: float, stiffness: float, gamma: float):
    """p(rho) [Pa] of density ``rho`` [kg/m^d]: eq. (2.16) (``"tait"``) or (2.15)
    (``"linear"``); ``stiffness`` from :func:`eos_stiffness`. Host twin of
    ``tait_pressure`` / ``linear_pressure``."""
    rho = np.asarray(rho, dtype=np.float64)
    if eos == "tait":
        return stiffness * ((rho / rest_density) ** gamma - 1.0)
    if eos == "linear":
        return stiffness * (rho - rest_density)
    raise ValueError(f"eos: unknown value {eos!r} (choose from {', '.join(EOS_NAMES)})")


def density(eos: str, p, rest_density: float, stiffness: float, gamma: float):
    """rho(p) [kg/m^d], the inverse of :func:`pressure` for pressure ``p`` [Pa]. Host twin of
    ``tait_density`` / ``linear_density`` (same 1e-6 floor under the Tait root)."""
    p = np.asarray(p, dtype=np.float64)
    if eos == "tait":
        return rest_density * np.maximum(1.0 + p / stiffness, 1.0e-6) ** (1.0 / gamma)
    if eos == "linear":
        return rest_density + p / stiffness
    raise ValueError(f"eos: unknown value {eos!r} (choose from {', '.join(EOS_NAMES)})")
