# SPDX-License-Identifier: Apache-2.0
"""No-slip walls (issue 16, ``FluidParams.wall_velocity = "no_slip"``, Adami et al. 2012):
Stokes' first problem, a layer of fluid sliding over a floor at rest, against its analytic
profile u(y, t) = U erf(y / (2 sqrt(nu t))), y from the wall face."""

import math

import numpy as np
import pytest

from skelsph_warp.scene import Scene, fill_box
from skelsph_warp.solver import FluidParams, Simulation

DX, LENGTH, DEPTH, U, NU, T = 0.01, 0.3, 0.1, 0.1, 5.0e-3, 0.15


def stokes_layer_error(device, wall_velocity: str, density: str = "summation") -> float:
    """Largest |u_sim - u_exact| / U over the first 8 particle layers above the floor, in the
    middle of a 0.3 m x 0.1 m layer (300 particles) started at U along the floor, at t = T."""
    x = fill_box([0.0, 0.0], [LENGTH, DEPTH], DX)
    v = np.zeros_like(x)
    v[:, 0] = U
    scene = Scene(dim=2, dx=DX, positions=x, velocities=v, domain_lo=[0.0, 0.0], domain_hi=[LENGTH, DEPTH],
                  walls="floor", expected_max_speed=U)
    sim = Simulation(scene, FluidParams(viscosity="laminar", kinematic_viscosity=NU, gravity=(0.0, 0.0, 0.0),
                                        wall_velocity=wall_velocity, density=density), device=device)
    sim.advance(T)
    xs, vs = sim.positions(), sim.velocities()
    mid = np.abs(xs[:, 0] - (0.5 * LENGTH + U * T)) < 0.05  # away from the layer's free ends
    err = 0.0
    for layer in range(8):
        y = (layer + 0.5) * DX
        near = mid & (np.abs(xs[:, 1] - y) < 0.5 * DX)
        exact = U * math.erf(y / (2.0 * math.sqrt(NU * T)))
        err = max(err, abs(vs[near, 0].mean() - exact) / U)
    assert sim.stats()["wall_clamps"] == 0
    return err


@pytest.mark.parametrize("density", ["summation", "continuity"])
def test_no_slip_floor_gives_the_stokes_layer(device, density):
    """Measured (CPU): 0.5% of U with no-slip walls; 10.5% with the walls at rest, whose
    velocity falls to zero inside the wall layers, so the fluid slips over the face."""
    err = stokes_layer_error(device, "no_slip", density)
    print(f"no-slip Stokes layer ({density}): max error {err:.4f} U")
    assert err < 0.015


def test_walls_at_rest_slip(device):
    err = stokes_layer_error(device, "rest")
    print(f"walls at rest, Stokes layer: max error {err:.4f} U")
    assert err > 0.05  # the default stays what it was (no-slip is an option)


def test_no_slip_needs_the_cell_passes():
    with pytest.raises(ValueError, match=r'wall_velocity: "no_slip" runs in the cell-list pair passes only'):
        FluidParams(wall_velocity="no_slip", neighbor_search="hashgrid")
    with pytest.raises(ValueError, match="wall_velocity"):
        FluidParams(wall_velocity="sticky")
