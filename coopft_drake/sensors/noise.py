"""Counter-based Gaussian noise: a pure function of (seed, stream, tick, channel).

The sensor noise of a run must be reproducible from the scenario seed, identical however often and in
whatever order a system is evaluated, and held in no Python member. A counter-based generator gives
that with no state at all: sample ``tick`` of channel ``c`` of stream ``s`` is
``N(0, 1) = BoxMuller(u1, u2)`` with ``u1, u2`` from the splitmix64 hash of (seed, stream, tick, c).
The streams keep the encoders' and the wrist sensors' noise independent.
"""

import math

import numpy as np

_MASK = (1 << 64) - 1

STREAM_ENCODERS = 1
STREAM_WRENCH = 2


def _splitmix64(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _hash2(z: int) -> int:
    """_splitmix64(_splitmix64(z)), inlined (this runs 4 n times per sensor tick)."""
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    z = ((z ^ (z >> 31)) + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def gaussian_list(seed: int, stream: int, tick: int, n: int) -> list:
    """n independent standard normal samples for one tick of one stream, as Python floats."""
    base = (int(seed) * 0x100000001B3 + int(stream) * 0x9E3779B1 + int(tick) * 0x632BE59BD9B4E019) & _MASK
    u = [((_hash2(base + i) >> 11) + 0.5) * (1.0 / 9007199254740992.0) for i in range(2 * n)]
    return [math.sqrt(-2.0 * math.log(u[i])) * math.cos(2.0 * math.pi * u[n + i]) for i in range(n)]


def gaussian(seed: int, stream: int, tick: int, n: int) -> np.ndarray:
    """(n,) independent standard normal samples for one tick of one stream."""
    return np.array(gaussian_list(seed, stream, tick, n))


def tick_index(t: float, period: float) -> int:
    """The sampling tick a time belongs to (robust to floating-point tick times)."""
    return int(math.floor(t / period + 1e-6))
