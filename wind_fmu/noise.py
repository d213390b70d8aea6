"""Counter-based standard normal numbers, regenerable block by block.

The turbulence of a seed is driven by two streams of standard normal numbers
``xi[k]`` and ``eta[k]``, k = 0, 1, 2, ... (one per point of the internal time
grid).  They are cut into blocks of :data:`BLOCK_SIZE` numbers; block ``b`` of
stream ``s`` is a pure function of ``(seed, s, b)``:

* key: ``numpy.random.SeedSequence(entropy=seed, spawn_key=(s,))`` gives the
  128-bit Philox key (SeedSequence's hashing is a documented, stable algorithm;
  different seeds or streams give unrelated keys);
* counter: the Philox4x64-10 counter starts at ``b * 2**64``; a block uses fewer
  than 2**64 counter increments, so blocks never overlap;
* normals: the raw 64-bit outputs (fixed by the Philox specification, Salmon et
  al. 2011, and by numpy's ``random_raw``) become uniforms
  ``u = (r >> 11) * 2**-53`` and pairs of normals by Box-Muller,
  ``sqrt(-2 ln(1 - u1)) * (cos, sin)(2 pi u2)``.

Box-Muller from raw bits is used instead of ``Generator.standard_normal``
because numpy does not promise that the latter's stream stays the same across
versions.  ``log``/``cos``/``sin`` may still differ in the last bit between math
libraries; on one machine and numpy build the numbers are bitwise reproducible.

Any block can be regenerated on demand, so a model state needs only the grid
index it reached, never the generator's internal state.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BLOCK_SIZE", "BLOCK_BITS", "stream_key", "normal_block",
           "STREAM_COMMON", "STREAM_PAYLOAD"]

#: log2 of the block size.
BLOCK_BITS = 12
#: Normals per block (4096: 204.8 s of the default 0.05 s grid).
BLOCK_SIZE = 1 << BLOCK_BITS

#: Stream of the common (head) noise xi.
STREAM_COMMON = 0
#: Stream of the payload's own noise eta (mixed in when probe_correlation < 1).
STREAM_PAYLOAD = 1

_TWO_PI = 2.0 * np.pi
_SCALE = 2.0 ** -53


def stream_key(seed: int, stream: int) -> np.ndarray:
    """128-bit Philox key (two uint64) of stream ``stream`` of ``seed``."""
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(int(stream),)) \
        .generate_state(2, np.uint64)


def normal_block(key: np.ndarray, block: int, size: int = BLOCK_SIZE) -> np.ndarray:
    """Block ``block`` (>= 0) of standard normals of the stream keyed ``key``.

    Returns a float64 array of ``size`` (even) numbers.  Pure function of
    ``(key, block, size)``.
    """
    if block < 0:
        raise ValueError(f"noise block index must be >= 0, got {block}")
    if size % 2:
        raise ValueError(f"noise block size must be even, got {size}")
    bits = np.random.Philox(key=key, counter=int(block) << 64).random_raw(size)
    u = (bits >> np.uint64(11)).astype(np.float64) * _SCALE     # [0, 1)
    radius = np.sqrt(-2.0 * np.log(1.0 - u[0::2]))               # 1 - u in (0, 1]
    angle = _TWO_PI * u[1::2]
    out = np.empty(size, dtype=np.float64)
    out[0::2] = radius * np.cos(angle)
    out[1::2] = radius * np.sin(angle)
    return out
