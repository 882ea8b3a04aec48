"""Python's random.Random (MT19937, genrand_res53), number for number, and its normals.

The sensors' noise streams: each channel's state is a uint32[625] row (624 words + index) that
`random.Random` seeded (sitl_plant.sensors); the kernels draw from it exactly as CPython does.
"""

from __future__ import annotations

import math

import numpy as np

from aerotool.mission.jit import njit

__all__ = ["mt_random", "normal3"]

_TWO_PI = 2.0 * math.pi

@njit
def _mt_twist(st):
    U = np.uint32(0x80000000)
    L = np.uint32(0x7fffffff)
    A = np.uint32(0x9908b0df)
    one = np.uint32(1)
    for kk in range(227):
        y = (st[kk] & U) | (st[kk + 1] & L)
        st[kk] = st[kk + 397] ^ (y >> one) ^ (A * (y & one))
    for kk in range(227, 623):
        y = (st[kk] & U) | (st[kk + 1] & L)
        st[kk] = st[kk - 227] ^ (y >> one) ^ (A * (y & one))
    y = (st[623] & U) | (st[0] & L)
    st[623] = st[396] ^ (y >> one) ^ (A * (y & one))


@njit
def _mt_u32(st):
    idx = np.int64(st[624])
    if idx >= 624:
        _mt_twist(st)
        idx = 0
    y = st[idx]
    st[624] = np.uint32(idx + 1)
    y ^= (y >> np.uint32(11))
    y ^= (y << np.uint32(7)) & np.uint32(0x9d2c5680)
    y ^= (y << np.uint32(15)) & np.uint32(0xefc60000)
    y ^= (y >> np.uint32(18))
    return y


@njit
def mt_random(st):
    """random.Random.random() on the state st (uint32[625]: 624 words + index)."""
    a = _mt_u32(st) >> np.uint32(5)
    b = _mt_u32(st) >> np.uint32(6)
    return (float(a) * 67108864.0 + float(b)) * (1.0 / 9007199254740992.0)


@njit
def normal3(st):
    """Three N(0, 1) from four uniforms (Box-Muller, the fourth cosine)."""
    a = math.sqrt(-2.0 * math.log(1.0 - mt_random(st)))
    t = _TWO_PI * mt_random(st)
    b = math.sqrt(-2.0 * math.log(1.0 - mt_random(st)))
    return a * math.cos(t), a * math.sin(t), b * math.cos(_TWO_PI * mt_random(st))


