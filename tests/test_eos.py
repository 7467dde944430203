# SPDX-License-Identifier: Apache-2.0
"""The host EOS (skelsph_warp/eos.py) against the @wp.funcs the pair passes use (eqs. 2.15, 2.16)."""

import numpy as np
import pytest
import warp as wp

from skelsph_warp import eos
from skelsph_warp.kernels import forces as fk


@wp.kernel
def _evaluate_eos(rho: wp.array(dtype=float), p: wp.array(dtype=float), rho0: float, tait_b: float,
                  linear_k: float, gamma: float, out: wp.array2d(dtype=float)):
    i = wp.tid()
    out[i, 0] = fk.tait_pressure(rho[i], rho0, tait_b, gamma)
    out[i, 1] = fk.linear_pressure(rho[i], rho0, linear_k, gamma)
    out[i, 2] = fk.tait_density(p[i], rho0, tait_b, gamma)
    out[i, 3] = fk.linear_density(p[i], rho0, linear_k, gamma)


def test_host_eos_equals_device_eos(device):
    """Float32 device values equal the float64 host ones to rtol 1e-5 (Tait's 7th power
    amplifies float32 rounding of rho/rho0 ~7x), and the host inverse undoes the host EOS."""
    rho0, c0, gamma = 1000.0, 20.0, 7.0
    b = eos.eos_stiffness("tait", rho0, c0, gamma)
    k = eos.eos_stiffness("linear", rho0, c0, gamma)
    assert b == pytest.approx(rho0 * c0**2 / gamma) and k == c0**2
    assert eos.eos_stiffness("linear", rho0, c0, gamma, linear_stiffness=123.0) == 123.0
    rho = np.linspace(950.0, 1080.0, 27)
    p = np.linspace(-0.5 * b, 2.0 * b, 27)
    out = wp.zeros((27, 4), dtype=float, device=device)
    wp.launch(_evaluate_eos, 27, (wp.array(rho, dtype=float, device=device), wp.array(p, dtype=float, device=device),
                                  rho0, b, k, gamma, out), device=device)
    got = out.numpy()
    host = np.stack([eos.pressure("tait", rho, rho0, b, gamma), eos.pressure("linear", rho, rho0, k, gamma),
                     eos.density("tait", p, rho0, b, gamma), eos.density("linear", p, rho0, k, gamma)], axis=1)
    for col, what in enumerate(("tait_pressure", "linear_pressure", "tait_density", "linear_density")):
        np.testing.assert_allclose(got[:, col], host[:, col], rtol=1e-5, atol=1e-5 * np.abs(host[:, col]).max(),
                                   err_msg=what)
    for name, s in (("tait", b), ("linear", k)):
        np.testing.assert_allclose(eos.density(name, eos.pressure(name, rho, rho0, s, gamma), rho0, s, gamma), rho,
                                   rtol=1e-12)


def test_host_eos_rejects_unknown_name():
    for f in (lambda: eos.eos_stiffness("stiff", 1000.0, 10.0, 7.0), lambda: eos.pressure("stiff", 1000.0, 1000.0, 1.0, 7.0),
              lambda: eos.density("stiff", 0.0, 1000.0, 1.0, 7.0)):
        with pytest.raises(ValueError, match="eos: unknown value 'stiff'"):
            f()
