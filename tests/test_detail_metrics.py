# SPDX-License-Identifier: Apache-2.0
"""The detail measure of issue 12: the detached mass fraction (skelsph_warp.metrics)."""

import numpy as np
import pytest

from skelsph_warp import metrics


def test_detached_mass_fraction_counts_mass_off_the_main_body(device):
    dx = 0.02
    g = np.stack(np.meshgrid(np.arange(-10, 11), np.arange(-10, 11)), -1).reshape(-1, 2) * dx
    body = g[np.linalg.norm(g, axis=1) <= 0.2 + 1e-9]
    drops = np.array([[1.0, 1.0], [1.01, 1.0], [2.0, 2.0], [-3.0, 0.0]])
    x = np.vstack([drops, body])  # the main body is not the first group found
    m = np.concatenate([[0.4, 0.4, 1.0, 3.0], np.full(len(body), 0.4)])
    out = metrics.detached_groups(x, np.full(len(x), 1.2 * dx), dim=2, device=device, masses=m)
    assert out["detached_mass_fraction"] == pytest.approx(4.8 / (0.4 * len(body) + 4.8), rel=1e-6)
    equal = metrics.detached_groups(x, np.full(len(x), 1.2 * dx), dim=2, device=device)
    assert equal["detached_mass_fraction"] == pytest.approx(4 / len(x), rel=1e-6)
    whole = metrics.detached_groups(body, np.full(len(body), 1.2 * dx), dim=2, device=device, masses=0.4)
    assert whole["detached_mass_fraction"] == 0.0
    with pytest.raises(ValueError, match="masses"):
        metrics.detached_groups(x, np.full(len(x), 1.2 * dx), dim=2, device=device, masses=np.ones(3))
