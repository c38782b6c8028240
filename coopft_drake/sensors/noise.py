"""Counter-based Gaussian noise: a pure function of (seed, stream, tick, channel).

The sensor noise of a run must be reproducible from the scenario seed, identical however often and in
whatever order a system is evaluated, and held in no Python member. A counter-based generator gives
that with no state at all: sample ``tick`` of channel ``c`` of stream ``s`` is
``N(0, 1) = BoxMuller(u1, u2)`` with ``u1, u2`` from the splitmix64 hash of (seed, stream, tick, c).
The streams keep the encoders' and the wrist sensors' noise independent.
"""

import functools
import math

import numpy as np

_MASK = (1 << 64) - 1

STREAM_ENCODERS = 1
STREAM_WRENCH = 2
STREAM_ACTUATOR = 3


def _splitmix64(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _hash2(z: int) -> int:
    """_splitmix64(_splitmix64(z)) on one Python int (the reference of :func:`_uniform_block`)."""
    return _splitmix64(_splitmix64(z))


BLOCK_TICKS = 64
"""Ticks whose uniforms :func:`_uniform_block` hashes in one vectorized pass."""

_U64 = np.uint64
_C0, _C1, _C2 = _U64(0x9E3779B97F4A7C15), _U64(0xBF58476D1CE4E5B9), _U64(0x94D049BB133111EB)


def _tick_base(seed: int, stream: int, tick: int) -> int:
    return (int(seed) * 0x100000001B3 + int(stream) * 0x9E3779B1 + int(tick) * 0x632BE59BD9B4E019) & _MASK


@functools.lru_cache(maxsize=64)
def _uniform_block(seed: int, stream: int, block: int, n: int) -> list:
    """The 2n uniforms in (0, 1) of each of the ticks ``block * BLOCK_TICKS ...`` (one row per tick): the
    double splitmix64 hash of (tick base + channel), vectorized in wrapping uint64 arithmetic (the same
    bits as the Python-int form, tested). A memo of a pure function: what it returns depends on the
    arguments only, whatever was asked before."""
    bases = [_tick_base(seed, stream, block * BLOCK_TICKS + k) for k in range(BLOCK_TICKS)]
    z = np.array(bases, dtype=_U64)[:, None] + np.arange(2 * n, dtype=_U64)[None, :]
    with np.errstate(over="ignore"):
        for _ in range(2):
            z = z + _C0
            z = (z ^ (z >> _U64(30))) * _C1
            z = (z ^ (z >> _U64(27))) * _C2
            z = z ^ (z >> _U64(31))
    return (((z >> _U64(11)).astype(np.float64) + 0.5) * (1.0 / 9007199254740992.0)).tolist()


def gaussian_list(seed: int, stream: int, tick: int, n: int) -> list:
    """n independent standard normal samples for one tick of one stream, as Python floats."""
    u = _uniform_block(int(seed), int(stream), int(tick) // BLOCK_TICKS, int(n))[int(tick) % BLOCK_TICKS]
    return [math.sqrt(-2.0 * math.log(u[i])) * math.cos(2.0 * math.pi * u[n + i]) for i in range(n)]


def gaussian_reference(seed: int, stream: int, tick: int, n: int) -> list:
    """:func:`gaussian_list` one value at a time on Python ints: the definition the block form is tested
    bit-identical against."""
    base = _tick_base(seed, stream, tick)
    u = [((_hash2(base + i) >> 11) + 0.5) * (1.0 / 9007199254740992.0) for i in range(2 * n)]
    return [math.sqrt(-2.0 * math.log(u[i])) * math.cos(2.0 * math.pi * u[n + i]) for i in range(n)]


def gaussian(seed: int, stream: int, tick: int, n: int) -> np.ndarray:
    """(n,) independent standard normal samples for one tick of one stream."""
    return np.array(gaussian_list(seed, stream, tick, n))


def tick_index(t: float, period: float) -> int:
    """The sampling tick a time belongs to (robust to floating-point tick times)."""
    return int(math.floor(t / period + 1e-6))
