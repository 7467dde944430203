# SPDX-License-Identifier: Apache-2.0
"""skelsph_warp: controllable SPH fluid animation on NVIDIA Warp."""

__version__ = "0.1.0"
