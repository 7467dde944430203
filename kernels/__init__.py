# SPDX-License-Identifier: Apache-2.0
"""Warp code of skelsph_warp: ``@wp.func`` building blocks and ``@wp.kernel`` passes only.

Installed as ``skelsph_warp.kernels``; holds no Python-side state.
"""
