# SPDX-License-Identifier: Apache-2.0
"""Reference data and error measures for the validation cases (tests and benchmarks).

Dam-break surge front, column of width a and height 2a (n^2 = 2): dimensionless front
position Z = z/a against T = t sqrt(2 g / a), digitised from
- Martin & Moyce (1952), Phil. Trans. R. Soc. A 244, 312-324, Fig. 3 (a = 2.25 in);
- Koshizuka & Oka (1996), Nucl. Sci. Eng. 123, 421-434 (experiment, a = 0.146 m).
(The numbers are the digitisation distributed with PySPH's dam-break example.)
"""

from __future__ import annotations

import math

import numpy as np

MARTIN_MOYCE_N2_2 = np.array(
    [[0.832, 1.217], [1.219, 1.474], [1.997, 2.292], [2.547, 2.995], [3.345, 4.134], [4.034, 4.944]]
)
KOSHIZUKA_OKA = np.array(
    [[0.0, 1.0], [0.381, 1.111], [0.769, 1.252], [1.153, 1.505], [1.537, 1.892], [1.935, 2.241],
     [2.323, 2.615], [2.719, 3.003], [3.096, 3.624]]
)


def dimensionless_time(t, a: float, g: float = 9.81):
    """T = t sqrt(2 g / a)."""
    return np.asarray(t) * math.sqrt(2.0 * g / a)


def surge_front(x: np.ndarray, dx: float) -> float:
    """Front position [m]: the largest x over fluid particles plus half a spacing (their extent)."""
    return float(x[:, 0].max() + 0.5 * dx) if len(x) else 0.0


def surge_front_error(T_sim, Z_sim, T_max: float = 2.5) -> dict:
    """Relative error of a simulated Z(T) curve against both experiments for 0 < T <= T_max.

    Returns mean and max |Z_sim - Z_exp| / Z_exp over the experimental points (the simulated
    curve interpolated linearly at the experimental times), per data set and pooled.
    """
    T_sim = np.asarray(T_sim, dtype=np.float64)
    Z_sim = np.asarray(Z_sim, dtype=np.float64)
    out = {}
    pooled = []
    for name, data in (("martin_moyce", MARTIN_MOYCE_N2_2), ("koshizuka_oka", KOSHIZUKA_OKA)):
        sel = (data[:, 0] > 0.0) & (data[:, 0] <= T_max) & (data[:, 0] <= T_sim.max())
        rel = np.abs(np.interp(data[sel, 0], T_sim, Z_sim) - data[sel, 1]) / data[sel, 1]
        out[name] = {"mean": float(rel.mean()), "max": float(rel.max()), "points": int(sel.sum())}
        pooled.append(rel)
    pooled = np.concatenate(pooled)
    out["mean"] = float(pooled.mean())
    out["max"] = float(pooled.max())
    return out
