"""Counter-based standard normal numbers, regenerable block by block (plain Python).

The turbulence of a seed is driven by two streams of standard normal numbers
``xi[k]`` and ``eta[k]``, k = 0, 1, 2, ... (one per point of the internal time
grid).  They are cut into blocks of :data:`BLOCK_SIZE` numbers; block ``b`` of
stream ``s`` is a pure function of ``(seed, s, b)``:

* key: the 128-bit Philox key is numpy's
  ``SeedSequence(entropy=seed, spawn_key=(s,)).generate_state(2, uint64)``,
  computed here by :func:`stream_key` with SeedSequence's documented hash-mix
  (pool of four 32-bit words, numpy ``bit_generator.pyx``) in plain integers;
  different seeds or streams give unrelated keys;
* counter: the Philox4x64-10 counter starts at ``b * 2**64``; a block uses fewer
  than 2**64 counter increments, so blocks never overlap;
* raw bits: Philox4x64-10 (Salmon et al. 2011, "Parallel random numbers: as easy
  as 1, 2, 3"), in the order of numpy's ``Philox(key=..., counter=b << 64)
  .random_raw(size)``: the counter is incremented before each bundle of four
  64-bit outputs;
* normals: the raw 64-bit outputs become uniforms ``u = (r >> 11) * 2**-53`` and
  pairs of normals by Box-Muller, ``sqrt(-2 ln(1 - u1)) * (cos, sin)(2 pi u2)``,
  with the C library's ``log``/``cos``/``sin`` (:mod:`math`).

Keys and raw bits are bitwise those of numpy (tests/test_noise.py checks them
against numpy over many seeds, streams and blocks).  The normals agree with a
numpy evaluation of the same formulas up to numpy's own SIMD ``log``/``cos``/
``sin`` kernels, which may differ from the C library's in the last bit (see
the test); the numbers here are what the FMU uses, on every host, with no
numpy.

Box-Muller from raw bits is used instead of ``Generator.standard_normal``
because numpy does not promise that the latter's stream stays the same across
versions.

Any block can be regenerated on demand, so a model state needs only the grid
index it reached, never the generator's internal state.

The module imports only :mod:`math`; it is written for mypyc (annotated ints
and floats) and compiled into Wind.fmu when a compiler is available.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:        # a type for mypyc only: local annotations are never evaluated
    from mypy_extensions import i64

__all__ = ["BLOCK_SIZE", "BLOCK_BITS", "COMPILED", "stream_key", "normal_block", "raw_block",
           "STREAM_COMMON", "STREAM_PAYLOAD"]

#: log2 of the block size.
BLOCK_BITS: Final = 12
#: Normals per block (4096: 204.8 s of the default 0.05 s grid).
BLOCK_SIZE: Final = 1 << BLOCK_BITS

#: Stream of the common (head) noise xi.
STREAM_COMMON: Final = 0
#: Stream of the payload's own noise eta (mixed in when probe_correlation < 1).
STREAM_PAYLOAD: Final = 1

_TWO_PI: Final = 2.0 * math.pi
_SCALE: Final = 2.0 ** -53

_M32: Final = 0xFFFFFFFF
_M64: Final = 0xFFFFFFFFFFFFFFFF

# SeedSequence constants (numpy/random/bit_generator.pyx, after M. O'Neill's seed_seq_fe)
_POOL_SIZE: Final = 4
_INIT_A: Final = 0x43B0D7E5
_MULT_A: Final = 0x931E8875
_INIT_B: Final = 0x8B51F9DD
_MULT_B: Final = 0x58F38DED
_MIX_MULT_L: Final = 0xCA01F9DD
_MIX_MULT_R: Final = 0x4973F715
_XSHIFT: Final = 16

# Philox4x64 constants (Random123 philox.h)
_PHILOX_M0: Final = 0xD2E7470EE14C6C93
_PHILOX_M1: Final = 0xCA5A826395121157
_PHILOX_W0: Final = 0x9E3779B97F4A7C15
_PHILOX_W1: Final = 0xBB67AE8584CAA73B


# ------------------------------------------------------------------ SeedSequence
def _uint32_words(n: int) -> list[int]:
    """Little-endian 32-bit words of ``n >= 0`` (``[0]`` for 0), as SeedSequence."""
    if n < 0:
        raise ValueError(f"seed and stream must be >= 0, got {n}")
    if n == 0:
        return [0]
    words: list[int] = []
    while n > 0:
        words.append(n & _M32)
        n >>= 32
    return words


def _seed_pool(entropy: list[int]) -> list[int]:
    """SeedSequence's ``mix_entropy`` into a pool of four 32-bit words."""
    hash_const = _INIT_A
    pool = [0] * _POOL_SIZE

    def hashmix(value: int, hc: int) -> tuple[int, int]:
        value ^= hc
        hc = (hc * _MULT_A) & _M32
        value = (value * hc) & _M32
        value ^= value >> _XSHIFT
        return value, hc

    for i in range(_POOL_SIZE):
        v = entropy[i] if i < len(entropy) else 0
        pool[i], hash_const = hashmix(v, hash_const)
    for i_src in range(_POOL_SIZE):
        for i_dst in range(_POOL_SIZE):
            if i_src != i_dst:
                h, hash_const = hashmix(pool[i_src], hash_const)
                r = (_MIX_MULT_L * pool[i_dst] - _MIX_MULT_R * h) & _M32
                pool[i_dst] = r ^ (r >> _XSHIFT)
    for i_src in range(_POOL_SIZE, len(entropy)):
        for i_dst in range(_POOL_SIZE):
            h, hash_const = hashmix(entropy[i_src], hash_const)
            r = (_MIX_MULT_L * pool[i_dst] - _MIX_MULT_R * h) & _M32
            pool[i_dst] = r ^ (r >> _XSHIFT)
    return pool


def stream_key(seed: int, stream: int) -> tuple[int, int]:
    """128-bit Philox key (two 64-bit words) of stream ``stream`` of ``seed``.

    Bitwise ``numpy.random.SeedSequence(entropy=seed, spawn_key=(stream,))
    .generate_state(2, numpy.uint64)`` for integers ``seed, stream >= 0``.
    """
    run = _uint32_words(int(seed))
    spawn = _uint32_words(int(stream))
    if len(run) < _POOL_SIZE:              # zero-filled to the pool size before a spawn key
        run = run + [0] * (_POOL_SIZE - len(run))
    pool = _seed_pool(run + spawn)
    hash_const = _INIT_B
    words: list[int] = []
    for i in range(4):                     # 2 uint64 = 4 uint32, little-endian pairs
        v = pool[i % _POOL_SIZE] ^ hash_const
        hash_const = (hash_const * _MULT_B) & _M32
        v = (v * hash_const) & _M32
        words.append(v ^ (v >> _XSHIFT))
    return (words[0] | (words[1] << 32), words[2] | (words[3] << 32))


# ------------------------------------------------------------------ Philox4x64-10
# Two implementations of the same function, both checked against numpy by
# tests/test_noise.py; one is chosen at import (:data:`COMPILED`):
#
# * compiled by mypyc (Wind.fmu's usual case): a loop over the bundles on 32-bit halves
#   held in 64-bit native integers (``i64``), :func:`_philox_limbs`;
# * plain Python (no compiler at build time, or a host whose ABI the FMU's extension
#   does not match): all the bundles of a block at once, lane-parallel in Python's big
#   integers, :func:`_philox_lanes` (the limb loop is some 50 times slower there).

#: True when this module runs compiled by mypyc (then :func:`_philox_limbs` is used).
COMPILED: Final = not __file__.endswith(".py")


def _check_block(block: int) -> None:
    if block < 0:
        raise ValueError(f"noise block index must be >= 0, got {block}")
    if block >> 192:
        raise ValueError(f"noise block index must be < 2**192, got {block}")


def _philox_limbs(key: tuple[int, int], block: int, n: int, uniform: bool) -> list[int]:
    """The 4 n words of the first ``n`` bundles of block ``block``, bundle by bundle.

    Each 64-bit word is two 32-bit halves in ``i64`` variables.  A product of halves may
    exceed 2**63, where mypyc's ``i64`` wraps modulo 2**64 (C with ``-fwrapv``) and a
    plain Python int does not, but every value is masked to 32 bits before it is used,
    so both give the same bits.  With ``uniform`` the words come as ``word >> 11``.
    """
    _check_block(block)
    m: i64 = 0xFFFFFFFF
    k0 = key[0] & _M64
    k1 = key[1] & _M64
    k0h: i64 = k0 >> 32
    k0l: i64 = k0 & _M32
    k1h: i64 = k1 >> 32
    k1l: i64 = k1 & _M32
    c1 = block & _M64
    c1h: i64 = c1 >> 32
    c1l: i64 = c1 & _M32
    c2 = (block >> 64) & _M64
    c2h: i64 = c2 >> 32
    c2l: i64 = c2 & _M32
    c3 = block >> 128
    c3h: i64 = c3 >> 32
    c3l: i64 = c3 & _M32
    out: list[int] = []
    for k in range(n):
        c0 = k + 1                        # numpy increments the counter before a bundle
        x0h: i64 = c0 >> 32
        x0l: i64 = c0 & _M32
        x1h: i64 = c1h
        x1l: i64 = c1l
        x2h: i64 = c2h
        x2l: i64 = c2l
        x3h: i64 = c3h
        x3l: i64 = c3l
        a0h: i64 = k0h
        a0l: i64 = k0l
        a1h: i64 = k1h
        a1l: i64 = k1l
        for r in range(10):
            if r:                         # bump the key by the Weyl constants W0, W1
                t: i64 = a0l + 0x7F4A7C15
                a0l = t & m
                a0h = (a0h + 0x9E3779B9 + (t >> 32)) & m
                t = a1l + 0x84CAA73B
                a1l = t & m
                a1h = (a1h + 0xBB67AE85 + (t >> 32)) & m
            # (hi0, lo0) = M0 * x0 with M0 = 0xD2E7470E_E14C6C93
            ll: i64 = x0l * 0xE14C6C93
            lh: i64 = x0l * 0xD2E7470E
            hl: i64 = x0h * 0xE14C6C93
            hh: i64 = x0h * 0xD2E7470E
            mid: i64 = ((ll >> 32) & m) + (lh & m) + (hl & m)
            lo0l: i64 = ll & m
            lo0h: i64 = mid & m
            hi: i64 = hh + ((lh >> 32) & m) + ((hl >> 32) & m) + ((mid >> 32) & m)
            hi0l: i64 = hi & m
            hi0h: i64 = (hi >> 32) & m
            # (hi1, lo1) = M1 * x2 with M1 = 0xCA5A8263_95121157
            ll = x2l * 0x95121157
            lh = x2l * 0xCA5A8263
            hl = x2h * 0x95121157
            hh = x2h * 0xCA5A8263
            mid = ((ll >> 32) & m) + (lh & m) + (hl & m)
            lo1l: i64 = ll & m
            lo1h: i64 = mid & m
            hi = hh + ((lh >> 32) & m) + ((hl >> 32) & m) + ((mid >> 32) & m)
            # (x0, x1, x2, x3) = (hi1 ^ x1 ^ a0, lo1, hi0 ^ x3 ^ a1, lo0)
            x0l = (hi & m) ^ x1l ^ a0l
            x0h = ((hi >> 32) & m) ^ x1h ^ a0h
            x2l = hi0l ^ x3l ^ a1l
            x2h = hi0h ^ x3h ^ a1h
            x1l = lo1l
            x1h = lo1h
            x3l = lo0l
            x3h = lo0h
        if uniform:                       # word >> 11 < 2**53: a short int
            out.append((x0h << 21) | (x0l >> 11))
            out.append((x1h << 21) | (x1l >> 11))
            out.append((x2h << 21) | (x2l >> 11))
            out.append((x3h << 21) | (x3l >> 11))
        else:
            out.append((int(x0h) << 32) | int(x0l))
            out.append((int(x1h) << 32) | int(x1l))
            out.append((int(x2h) << 32) | int(x2l))
            out.append((int(x3h) << 32) | int(x3l))
    return out


# Lane-parallel: lane k (bits 128 k .. 128 k + 127) of a big integer holds one word of
# bundle k, a 64-bit value, so one multiplication by a 64-bit constant gives every
# lane's 128-bit product without carries between lanes, and shifts, masks and xors act
# lane by lane.
_LANES: dict[int, tuple[int, int, int]] = {}
_ROUND_KEYS: dict[tuple[int, int, int], list[int]] = {}
_ROUND_KEYS_MAX: Final = 8


def _lanes(n: int) -> tuple[int, int, int]:
    """(ones, counters, mask) for ``n`` lanes: 1 in every lane; ``k + 1`` in lane k (the
    low counter word of bundle k, incremented before use as numpy does); 2**64 - 1 in
    every lane."""
    got = _LANES.get(n)
    if got is None:
        ones = int.from_bytes((b"\x01" + bytes(15)) * n, "little")
        counters = int.from_bytes(b"".join((k + 1).to_bytes(16, "little")
                                           for k in range(n)), "little")
        got = (ones, counters, _M64 * ones)
        _LANES[n] = got
    return got


def _round_keys(k0: int, k1: int, n: int) -> list[int]:
    """The 10 round keys (k0, k1 bumped by the Weyl constants), each in ``n`` lanes."""
    tag = (k0, k1, n)
    got = _ROUND_KEYS.get(tag)
    if got is None:
        got = []
        for _ in range(10):
            got.append(int.from_bytes(k0.to_bytes(16, "little") * n, "little"))
            got.append(int.from_bytes(k1.to_bytes(16, "little") * n, "little"))
            k0 = (k0 + _PHILOX_W0) & _M64
            k1 = (k1 + _PHILOX_W1) & _M64
        if len(_ROUND_KEYS) >= _ROUND_KEYS_MAX:
            _ROUND_KEYS.pop(next(iter(_ROUND_KEYS)))
        _ROUND_KEYS[tag] = got
    return got


def _philox_lanes(key: tuple[int, int], block: int, n: int, uniform: bool) -> list[int]:
    """As :func:`_philox_limbs`, all bundles at once in lane-packed big integers."""
    _check_block(block)
    ones, x0, mask = _lanes(n)
    keys = _round_keys(key[0] & _M64, key[1] & _M64, n)
    x1 = (block & _M64) * ones
    x2 = ((block >> 64) & _M64) * ones
    x3 = (block >> 128) * ones
    for r in range(10):
        p0 = _PHILOX_M0 * x0
        p1 = _PHILOX_M1 * x2
        y0 = ((p1 >> 64) & mask) ^ x1 ^ keys[2 * r]
        y2 = ((p0 >> 64) & mask) ^ x3 ^ keys[2 * r + 1]
        x1 = p1 & mask
        x3 = p0 & mask
        x0 = y0
        x2 = y2
    if uniform:
        m53 = ((1 << 53) - 1) * ones
        x0 = (x0 >> 11) & m53
        x1 = (x1 >> 11) & m53
        x2 = (x2 >> 11) & m53
        x3 = (x3 >> 11) & m53
    out: list[int] = [0] * (4 * n)
    words = memoryview((x0 | (x1 << 64)).to_bytes(16 * n, "little")).cast("Q")
    out[0::4] = words[0::2].tolist()
    out[1::4] = words[1::2].tolist()
    words = memoryview((x2 | (x3 << 64)).to_bytes(16 * n, "little")).cast("Q")
    out[2::4] = words[0::2].tolist()
    out[3::4] = words[1::2].tolist()
    return out


def raw_block(key: tuple[int, int], block: int, size: int) -> list[int]:
    """``size`` raw 64-bit outputs of Philox4x64-10 keyed ``key``, counter ``block << 64``.

    Bitwise ``numpy.random.Philox(key=numpy.array(key, numpy.uint64),
    counter=block << 64).random_raw(size)`` for ``0 <= block < 2**192``.
    """
    n = (max(size, 0) + 3) >> 2                        # bundles of four words
    philox = _philox_limbs if COMPILED else _philox_lanes
    out = philox(key, block, n, False)
    del out[max(size, 0):]
    return out


# ------------------------------------------------------------------ normals
def normal_block(key: tuple[int, int], block: int, size: int = BLOCK_SIZE) -> list[float]:
    """Block ``block`` (>= 0) of standard normals of the stream keyed ``key``.

    Returns a list of ``size`` (even) floats; ``out[2 i]`` and ``out[2 i + 1]`` come
    from raw words ``2 i`` and ``2 i + 1`` of :func:`raw_block`.  Pure function of
    ``(key, block, size)``.
    """
    if block < 0:
        raise ValueError(f"noise block index must be >= 0, got {block}")
    if size % 2:
        raise ValueError(f"noise block size must be even, got {size}")
    size = max(size, 0)
    philox = _philox_limbs if COMPILED else _philox_lanes
    u = philox(key, block, (size + 3) >> 2, True)       # raw words >> 11
    out: list[float] = [0.0] * size
    for i in range(0, size, 2):
        radius = math.sqrt(-2.0 * math.log(1.0 - float(u[i]) * _SCALE))   # 1 - u1 in (0, 1]
        angle = _TWO_PI * (float(u[i + 1]) * _SCALE)
        out[i] = radius * math.cos(angle)
        out[i + 1] = radius * math.sin(angle)
    return out
