"""Counter-based random numbers: u = U(seed, key_1, ..., key_n) in [0, 1).

Every random decision of a run (a message's fate on a link, measurement
noise) is a pure function of the run's seed and what the decision is about
(link, sequence number, channel), not of a stream's position. So a robot
process and the in-process engine draw the same numbers for the same
message whatever order things happen in, and a batch of trials can draw
them all at once with numpy. The mixer is SplitMix64's finaliser.

One hash, two evaluations: on uint64 arrays (the engine's batches) and, when
every input is a Python int, on Python ints modulo 2**64 (an agent's one
draw: ~1 µs instead of ~15 µs of 0-d numpy calls); the constants below are the
one source of both, and tests/test_links.py checks they agree bit for bit.
"""

from __future__ import annotations

import zlib

import numpy as np

GOLDEN, M1, M2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
_MASK = (1 << 64) - 1
_GOLDEN, _M1, _M2 = np.uint64(GOLDEN), np.uint64(M1), np.uint64(M2)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))
#: 2**-53: the top 53 bits of a state as a number in [0, 1)
_UNIT = 1.0 / 9007199254740992.0


def _ints(*values) -> bool:
    for v in values:  # noqa: SIM110 (a loop: all(genexpr) costs 2x on an agent's tick)
        if type(v) is not int:
            return False
    return True


def _mix_int(z: int) -> int:
    """:func:`_mix` on a Python int in [0, 2**64)."""
    z ^= z >> 30
    z = (z * M1) & _MASK
    z ^= z >> 27
    z = (z * M2) & _MASK
    return z ^ (z >> 31)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser, in place on ``z`` (a fresh array of the caller's)."""
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31
    return z


def stable_id(name: str) -> int:
    """A stable 32-bit number for a name (robot id, channel); not Python's
    salted ``hash``, so every process agrees."""
    return zlib.crc32(name.encode("utf-8"))


def mix_keys(seed, *keys) -> np.ndarray:
    """The mixer's state (uint64) after ``seed`` and then each of ``keys``.

    ``uniform(seed, *keys) == to_unit(mix_keys(seed, *keys))`` and
    ``mix_keys(seed, *a, *b) == extend(mix_keys(seed, *a), *b)``: a caller
    that draws for many values of the last keys (a link's messages) mixes
    the fixed ones (seed, link) once.
    """
    if _ints(seed, *keys):
        return extend(_mix_int((seed + GOLDEN) & _MASK), *keys)
    seed = np.asarray(seed, dtype=np.uint64)
    if seed.ndim:  # numpy does not check array integers for overflow: no errstate needed
        return extend(_mix(seed + _GOLDEN), *keys)
    with np.errstate(over="ignore"):  # 0-d: numpy scalars, which warn on overflow
        return extend(_mix(seed + _GOLDEN), *keys)


def extend(state, *keys) -> np.ndarray:
    """``state`` (from :func:`mix_keys`) with ``keys`` mixed in, in order."""
    if _ints(state, *keys):
        for key in keys:
            state = _mix_int(state ^ ((key + GOLDEN) & _MASK))
        return state
    h = np.asarray(state, dtype=np.uint64)
    keys = [np.asarray(key, dtype=np.uint64) for key in keys]
    if h.ndim or any(key.ndim for key in keys):  # arrays: no overflow checks, no errstate
        for key in keys:
            h = _mix(h ^ (key + _GOLDEN))
        return h
    with np.errstate(over="ignore"):  # all 0-d: numpy scalars, which warn on overflow
        for key in keys:
            h = _mix(h ^ (key + _GOLDEN))
    return h


def extend_int(state: int, key: int) -> int:
    """:func:`extend` by one key, both Python ints, without the type checks (an
    agent's noise draws: the same arithmetic as extend's int path)."""
    return _mix_int(state ^ ((key + GOLDEN) & _MASK))


def uniform_int(state: int, key: int) -> float:
    """``to_unit(extend(state, key))`` on Python ints, without the type checks."""
    return (_mix_int(state ^ ((key + GOLDEN) & _MASK)) >> 11) * _UNIT


def to_unit(state) -> np.ndarray:
    """A mixer state as a uniform number in [0, 1) (its top 53 bits)."""
    if type(state) is int:
        return (state >> 11) * _UNIT  # exact: an int below 2**53 converts exactly
    return (np.asarray(state, dtype=np.uint64) >> _S11).astype(np.float64) * _UNIT


def signed_unit(state: np.ndarray, scale) -> np.ndarray:
    """``scale * (2 * to_unit(state) - 1)``, bit for bit, in place on ``state`` (a
    fresh uint64 array of the caller's) and one float64 array: a batch's noise
    draws without four temporaries. (2 * (n * 2**-53) == n * 2**-52 exactly, for
    n < 2**53, and a product does not depend on its operands' order.)"""
    state >>= _S11
    u = state.astype(np.float64)
    u *= 2.0 * _UNIT
    u -= 1.0
    if np.broadcast_shapes(u.shape, np.shape(scale)) != u.shape:
        return scale * u  # a scale that widens the draws: not in place
    u *= scale
    return u


def uniform(seed, *keys) -> np.ndarray:
    """Uniform numbers in [0, 1), one per broadcast element of the inputs.

    ``seed`` and ``keys`` are non-negative integers or integer arrays.
    """
    return to_unit(mix_keys(seed, *keys))


# Channels: one per kind of random decision, the last key of a draw, so that two
# kinds never draw the same number (kept here, in one list, so none collide).
CH_DROP, CH_BURST, CH_BURST_LOSS, CH_JITTER, CH_DUP, CH_REORDER = range(1, 7)
#: measurement noise: CH_NOISE + the component's index in (x, y, θ, v, ω)
CH_NOISE = 16
#: range sensing noise: CH_SENSE + 0 (forward), + 1 (left)
CH_SENSE = 32
