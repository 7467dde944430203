# SPDX-License-Identifier: Apache-2.0
"""A smoothing-length update for tests of the adapted-h traversals: given lengths, no estimator."""

import numpy as np
import warp as wp


class GivenLengths:
    """Writes the given lengths h [m] (one per particle) every step; ``few``: the solver's far marks
    (``grows_few_lengths``)."""

    graph_safe = True
    uses_sim_grid = False
    local_frame = True

    def __init__(self, h, few):
        self.h = np.asarray(h, np.float32)
        self.grows_few_lengths = few

    def h_bounds(self, sim):
        return 0.5 * sim.h0, 2.5 * sim.h0

    def update(self, sim):
        wp.copy(sim.state.h, wp.array(self.h, dtype=float, device=sim.device), count=sim.n)
