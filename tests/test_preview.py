# SPDX-License-Identifier: Apache-2.0
"""The preview (``build(..., preview=factor)``) of a fluid that fills a walled box wall to wall."""

import numpy as np
import pytest

from skelsph_warp import build
from skelsph_warp.config import SceneFileError

DX = 0.02
BOX = {"builder": "box", "lo": [0.0, 0.0, 0.0], "hi": [0.24, 0.16, 0.3], "dx": DX}  # 15 layers across z


# factor 4: three coarse layers across the 0.3 m leave 0.06 m more room by the far wall than by the
# near one, and the fluid settles into it (0.51 m/s measured; the full run 0.04 m/s)
@pytest.mark.parametrize("factor, limit", [(2, 0.3), (4, 1.0)])
def test_preview_of_a_box_with_a_layer_count_the_factor_does_not_divide_stays_at_rest(factor, limit):
    run = build({"name": "box15", "scene": BOX}, device="cpu", preview=factor)
    final = build({"name": "box15", "scene": BOX}, device="cpu")
    sim, dx = run.sim, factor * DX
    assert 15 % factor and run.scene.dx == pytest.approx(dx)
    x = sim.state.x.numpy()[: sim.n]
    # the coarse lattice from the walls: half a coarse spacing off every wall face, none nearer
    assert x[:, 0].min() == pytest.approx(dx / 2, abs=1e-6) and x[:, 2].min() == pytest.approx(dx / 2, abs=1e-6)
    assert 0.3 - x[:, 2].max() >= dx / 2 - 1e-6 and 0.24 - x[:, 0].max() >= dx / 2 - 1e-6
    # each particle weighs factor^3 fine ones: the coarse lattice starts at the rest density
    assert sim.particle_mass == pytest.approx(factor ** 3 * final.sim.particle_mass, rel=1e-6)
    top = 0.0
    for _ in range(60):
        sim.run_substeps(1)
        top = max(top, float(np.linalg.norm(sim.state.v.numpy()[: sim.n], axis=1).max()))
    assert top < limit, f"preview {factor}: max |v| = {top:.3g} m/s in the first 60 sub-steps of a fluid at rest"


def test_preview_of_fluid_thinner_than_the_coarse_spacing_is_refused_naming_the_factor():
    thin = {**BOX, "hi": [0.24, 0.16, 0.03]}  # one layer of 0.02 across z
    with pytest.raises(SceneFileError, match=r"preview 2: at dx' = 2 x 0.02 = 0.04 m, scene.dx: .*smaller preview factor"):
        build({"name": "thin", "scene": thin}, device="cpu", preview=2)
    assert build({"name": "thin", "scene": thin}, device="cpu").sim.n == 12 * 8
