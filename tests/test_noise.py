"""wind_fmu.noise (plain Python) against numpy: SeedSequence keys and Philox4x64-10 raw bits
bitwise, both Philox implementations; the normals bitwise the documented formula with the C
library's math functions, and within 4 ulp of numpy's vectorised evaluation (numpy's SIMD
``np.log`` is not always the C library's ``log``)."""

import math
import random

import numpy as np
import pytest

from wind_fmu import noise
from wind_fmu.parameters import SEED_MAX

_R = random.Random(20261216)
SEEDS = sorted({0, 1, 2, 3, 255, 2**31 - 2, SEED_MAX, 2**32 - 1, 2**32, 2**32 + 1,
                2**63 - 1, 2**64 - 1, 2**64, 2**127 + 5, 2**130 + 3}
               | {_R.randrange(SEED_MAX + 1) for _ in range(40)}
               | {_R.randrange(2**64) for _ in range(10)})
STREAMS = (noise.STREAM_COMMON, noise.STREAM_PAYLOAD, 2, 7, 2**32 + 1)
BLOCKS = (0, 1, 2, 3, 4095, 2**20 + 7, 2**32 - 1, 2**32, 2**63 - 1, 2**64 - 1, 2**64,
          2**64 + 1, 2**128 + 9, 2**192 - 1)


def numpy_key(seed, stream):
    return np.random.SeedSequence(entropy=seed, spawn_key=(stream,)).generate_state(2, np.uint64)


def numpy_raw(key, block, size):
    return np.random.Philox(key=np.asarray(key, dtype=np.uint64),
                            counter=block << 64).random_raw(size)


def test_stream_keys_are_numpys_seed_sequence():
    assert SEED_MAX == 2**31 - 1
    for seed in SEEDS:
        for stream in STREAMS:
            ref = numpy_key(seed, stream)
            assert noise.stream_key(seed, stream) == (int(ref[0]), int(ref[1])), (seed, stream)
    with pytest.raises(ValueError, match=">= 0"):
        noise.stream_key(-1, 0)


@pytest.mark.parametrize("impl", ["lanes", "limbs"])
def test_raw_bits_are_numpys_philox_for_both_implementations(impl):
    philox = {"lanes": noise._philox_lanes, "limbs": noise._philox_limbs}[impl]
    # the limb loop is slow uncompiled: fewer bundles, the same seeds, streams and blocks
    n = 1024 if impl == "lanes" else 24
    for seed in SEEDS[::3] + [0, 1, SEED_MAX]:
        for stream in (0, 1):
            key = noise.stream_key(seed, stream)
            for block in BLOCKS:
                ref = numpy_raw(key, block, 4 * n).tolist()
                assert philox(key, block, n, False) == ref, (seed, stream, block)
                assert philox(key, block, n, True) == [r >> 11 for r in ref]


def test_raw_block_sizes_and_range():
    key = noise.stream_key(5, 1)
    for size in (0, 1, 2, 3, 4, 5, 6, 7, 10, 4096, 4098):
        assert noise.raw_block(key, 3, size) == numpy_raw(key, 3, size).tolist()
    for bad in (-1, 2**192):
        with pytest.raises(ValueError, match="noise block index"):
            noise.raw_block(key, bad, 8)


def _formula(raw):
    """Box-Muller as documented, one number at a time with the C library's functions."""
    out = []
    for r1, r2 in zip(raw[0::2], raw[1::2]):
        radius = math.sqrt(-2.0 * math.log(1.0 - (r1 >> 11) * 2.0**-53))
        angle = 2.0 * math.pi * ((r2 >> 11) * 2.0**-53)
        out += [radius * math.cos(angle), radius * math.sin(angle)]
    return out


def _numpy_normals(raw):
    """The same formula vectorised in numpy: the previous numpy implementation."""
    u = (raw >> np.uint64(11)).astype(np.float64) * 2.0**-53
    radius = np.sqrt(-2.0 * np.log(1.0 - u[0::2]))
    angle = 2.0 * np.pi * u[1::2]
    out = np.empty(raw.size)
    out[0::2] = radius * np.cos(angle)
    out[1::2] = radius * np.sin(angle)
    return out


def test_normals_are_the_formula_bitwise_and_numpys_within_4_ulp():
    differ = total = 0
    worst_ulp = 0
    for seed in SEEDS[::4] + [0, 1, SEED_MAX]:
        for stream in (0, 1):
            key = noise.stream_key(seed, stream)
            for block in (0, 1, 2**20 + 7, 2**64 + 1):
                got = noise.normal_block(key, block)
                raw = numpy_raw(key, block, noise.BLOCK_SIZE)
                assert got == _formula(raw.tolist()), (seed, stream, block)
                ref = _numpy_normals(raw)
                g = np.asarray(got)
                ulp = np.abs(g.view(np.int64) - ref.view(np.int64))
                worst_ulp = max(worst_ulp, int(ulp.max()))
                differ += int((g != ref).sum())
                total += g.size
    # measured on the development machine (numpy 2.4 with AVX-512 kernels): 0.16 % of the
    # normals differ, by at most 2 ulp; elsewhere numpy may agree everywhere
    assert worst_ulp <= 4, worst_ulp
    assert differ <= 0.01 * total, (differ, total)


def test_normal_block_sizes_and_refusals():
    key = noise.stream_key(1, 0)
    full = noise.normal_block(key, 9)
    assert len(full) == noise.BLOCK_SIZE and all(math.isfinite(v) for v in full)
    for size in (0, 2, 4, 6, 10):
        assert noise.normal_block(key, 9, size) == full[:size]
    with pytest.raises(ValueError, match="must be even"):
        noise.normal_block(key, 0, 3)
    with pytest.raises(ValueError, match=">= 0"):
        noise.normal_block(key, -1)
