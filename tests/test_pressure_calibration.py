# SPDX-License-Identifier: Apache-2.0
"""The lattice-calibrated pressure gradient (issue 16, ``FluidParams.calibrate_pressure_gradient``):
the symmetric pressure term recovers M grad p / rho on the rest lattice, M < 1, so a resting
tank's pressure ran steep (bottom +0.75% cubic, +0.73% Wendland in the 45-deep tank)."""

import numpy as np
import pytest

from skelsph_warp.scene import hydrostatic_tank
from skelsph_warp.solver import FluidParams, Simulation, lattice_density_factor, lattice_gradient_moment

G = 9.81


def brute_force_moment(kernel: str, ratio: float) -> float:
    """M of a 2D lattice, in float64 numpy from the kernels' closed forms (V = dx^2 / S)."""
    h = ratio
    o = np.arange(-6, 7, dtype=np.float64)
    x, y = [a.ravel() for a in np.meshgrid(o, o, indexing="ij")]
    r = np.hypot(x, y)
    q = r / h
    if kernel == "cubic":
        sigma = 10.0 / (7.0 * np.pi * h * h)
        f = np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))
        df = np.where(q < 1, -3 * q + 2.25 * q**2, np.where(q < 2, -0.75 * (2 - q) ** 2, 0.0))
    else:
        sigma = 7.0 / (4.0 * np.pi * h * h)
        f = np.where(q < 2, (1 - q / 2) ** 4 * (2 * q + 1), 0.0)
        df = np.where(q < 2, -5 * q * (1 - q / 2) ** 3, 0.0)
    s = (sigma * f).sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        dwdx = np.where(r > 0, sigma * df / h * (-x) / np.where(r > 0, r, 1.0), 0.0)  # at x_i - x_j = -(x, y)
    return float((x * dwdx).sum() / s)


@pytest.mark.parametrize("kernel, ratio", [("cubic", 1.2), ("wendland", 1.5), ("cubic", 1.3)])
def test_lattice_gradient_moment(kernel, ratio):
    m = lattice_gradient_moment(kernel, 2, ratio)
    assert m == pytest.approx(brute_force_moment(kernel, ratio), rel=1e-5)
    assert lattice_density_factor(kernel, 2, ratio) != 1.0 and abs(m - 1.0) > 1e-3  # the lattice is off both ways


def mean_bottom_error(kernel: str, calibrate: bool, device) -> float:
    """Signed bottom-pressure error of a 0.2 m tank 20 deep, 0.3 s gravity ramp, no damping,
    averaged over t = 0.55 .. 1.0 s (the column still rings at +-0.5%)."""
    sim = Simulation(hydrostatic_tank(width=0.2, height=0.2, dx=0.01, dim=2),
                     FluidParams(kernel=kernel, initial_pressure="zero", gravity_ramp=0.3,
                                 calibrate_pressure_gradient=calibrate), device=device)
    errs = []
    while sim.time < 1.0 - 1e-9:
        sim.advance(0.05)
        if sim.time > 0.5 + 1e-9:
            x, p = sim.positions(), sim.pressure()
            bottom = x[:, 1] < sim.dx
            errs.append(p[bottom].mean() / (1000.0 * G * (0.2 - x[bottom, 1])).mean() - 1.0)
    assert sim.stats()["wall_clamps"] == 0
    return float(np.mean(errs))


@pytest.mark.parametrize("kernel", ["cubic", "wendland"])
def test_calibrated_tank_bottom_is_hydrostatic(device, kernel):
    err = mean_bottom_error(kernel, True, device)
    print(f"{kernel} calibrated: mean signed bottom error {100 * err:+.3f}%")
    assert abs(err) < 0.004


def test_uncalibrated_tank_bottom_reads_high():
    err = mean_bottom_error("cubic", False, "cpu")
    print(f"cubic uncalibrated: mean signed bottom error {100 * err:+.3f}%")
    assert err > 0.005  # what the calibration removes


def test_calibration_flag_is_validated():
    with pytest.raises(ValueError, match="calibrate_pressure_gradient: expected true or false"):
        FluidParams(calibrate_pressure_gradient="yes")
