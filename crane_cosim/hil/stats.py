"""Fixed-size statistics for the real-time loop: nothing grows per frame.

:class:`Histogram` counts values (nanoseconds in, microseconds out) in 3701 buckets with a
resolution of 1 us below 1 ms, 10 us below 10 ms, 100 us below 100 ms, 1 ms below 1 s and
one overflow bucket; the exact maximum and the sum are kept beside. A percentile is the
upper edge of the bucket it falls in (clipped to the maximum), so it is never optimistic by
more than one bucket width.
"""

from __future__ import annotations

__all__ = ["Histogram", "BUCKETS"]

BUCKETS = 3701
#: (upper bound of the band in us, bucket width in us, first bucket index of the band)
_BANDS = ((1_000, 1, 0), (10_000, 10, 1000), (100_000, 100, 1900), (1_000_000, 1000, 2800))


def _index(us: float) -> int:
    if us < 1_000:
        return int(us) if us > 0 else 0
    if us < 10_000:
        return 1000 + int((us - 1_000) / 10)
    if us < 100_000:
        return 1900 + int((us - 10_000) / 100)
    if us < 1_000_000:
        return 2800 + int((us - 100_000) / 1000)
    return BUCKETS - 1


def _upper(i: int) -> float:
    """Upper edge (us) of bucket ``i``."""
    lo = 0.0
    for top, width, first in _BANDS:
        n = int((top - lo) / width)
        if i < first + n:
            return lo + (i - first + 1) * width
        lo = top
    return float("inf")


class Histogram:
    """Counts of values given in nanoseconds; percentiles and max in microseconds."""

    __slots__ = ("counts", "n", "max_ns", "sum_ns")

    def __init__(self):
        self.counts = [0] * BUCKETS
        self.n = 0
        self.max_ns = 0
        self.sum_ns = 0

    def add(self, ns: int) -> None:
        self.counts[_index(ns * 1e-3)] += 1
        self.n += 1
        self.sum_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns

    def reset(self) -> None:
        c = self.counts
        for i in range(BUCKETS):
            c[i] = 0
        self.n = 0
        self.max_ns = 0
        self.sum_ns = 0

    def percentile(self, p: float) -> float:
        """The ``p``-th percentile (0-100) in us (NaN when empty)."""
        if self.n == 0:
            return float("nan")
        rank = p / 100.0 * self.n
        acc = 0
        for i, c in enumerate(self.counts):
            acc += c
            if c and acc >= rank:
                return min(_upper(i), self.max_ns * 1e-3)
        return self.max_ns * 1e-3

    def summary(self) -> dict:
        """``{"count", "p50_us", "p99_us", "p99.9_us", "max_us", "mean_us"}``."""
        return {"count": self.n, "p50_us": self.percentile(50), "p99_us": self.percentile(99),
                "p99.9_us": self.percentile(99.9), "max_us": self.max_ns * 1e-3,
                "mean_us": self.sum_ns * 1e-3 / self.n if self.n else float("nan")}

    def edges_us(self) -> list[float]:
        """Upper edges of all buckets (for plots)."""
        return [_upper(i) for i in range(BUCKETS)]
