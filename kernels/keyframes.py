# SPDX-License-Identifier: Apache-2.0
"""Key-frame interpolation on the device: cubic Hermite positions and velocities (Catmull-Rom
rates given per key) and the Hermite turn angle of a rotating node frame.

The control's target kernel (:func:`skelsph_warp.kernels.control.keyframe_targets_kernel`)
evaluates these every step at the device clock. Host twin: :mod:`skelsph_warp.motion`
(``hermite``, ``hermite_basis``), which :class:`skelsph_warp.skeleton.KeyframedSkeleton`
uses; tests/test_motion.py checks that both give the same values to float32 rounding.
"""

import warp as wp


@wp.func
def key_segment(key_time: wp.array(dtype=wp.float64), t: wp.float64) -> int:
    # the key segment [key_time[i], key_time[i + 1]] holding t (t inside the keys' range)
    i = int(0)
    for k in range(key_time.shape[0] - 1):
        if t >= key_time[k]:
            i = k
    return i


@wp.func
def segment_fraction(key_time: wp.array(dtype=wp.float64), i: int, t: wp.float64) -> float:
    # u in [0, 1]: how far t lies into key segment i
    return float((t - key_time[i]) / (key_time[i + 1] - key_time[i]))


@wp.func
def hermite_weights(u: float) -> wp.vec4:
    # cubic Hermite basis (h00, h10, h01, h11) at u in [0, 1]
    u2 = u * u
    u3 = u2 * u
    return wp.vec4(2.0 * u3 - 3.0 * u2 + 1.0, u3 - 2.0 * u2 + u, 3.0 * u2 - 2.0 * u3, u3 - u2)


@wp.func
def hermite_rate_weights(u: float) -> wp.vec4:
    # d/du of hermite_weights
    u2 = u * u
    return wp.vec4(6.0 * u2 - 6.0 * u, 3.0 * u2 - 4.0 * u + 1.0, 6.0 * u - 6.0 * u2, 3.0 * u2 - 2.0 * u)


@wp.func
def hermite_position(p0: wp.vec3, m0: wp.vec3, p1: wp.vec3, m1: wp.vec3, u: float, span: float) -> wp.vec3:
    # cubic Hermite p(u) = h00 p0 + h10 span m0 + h01 p1 + h11 span m1 (Catmull-Rom with m_i)
    h = hermite_weights(u)
    return h[0] * p0 + h[1] * span * m0 + h[2] * p1 + h[3] * span * m1


@wp.func
def hermite_velocity(p0: wp.vec3, m0: wp.vec3, p1: wp.vec3, m1: wp.vec3, u: float, span: float) -> wp.vec3:
    # dp/dt of hermite_position: the h_ij'(u) / span
    d = hermite_rate_weights(u)
    return (d[0] * p0 + d[1] * span * m0 + d[2] * p1 + d[3] * span * m1) / span


@wp.func
def segment_turn_angle(turn: wp.vec3, u: float, span: float, cubic: int) -> wp.vec2:
    # angle [rad] turned into a key segment and its rate [rad/s]; turn = (rate at the start,
    # rate at the end, the segment's whole angle): constant rate, or a cubic Hermite angle
    # with those end rates (Catmull-Rom rates: smooth starts and stops)
    if cubic == 0:
        return wp.vec2(u * turn[2], turn[2] / span)
    h = hermite_weights(u)
    d = hermite_rate_weights(u)
    angle = h[1] * span * turn[0] + h[2] * turn[2] + h[3] * span * turn[1]
    return wp.vec2(angle, (d[1] * span * turn[0] + d[2] * turn[2] + d[3] * span * turn[1]) / span)
