# SPDX-License-Identifier: Apache-2.0
"""``python -m skelsph_warp``: the ``skelsph`` command line."""

from .cli import main

raise SystemExit(main())
