"""Fixed-size statistics for the real-time loop: nothing grows per frame.

:class:`Histogram` counts values (nanoseconds in, microseconds out) in 3701 buckets with a
resolution of 1 us below 1 ms, 10 us below 10 ms, 100 us below 100 ms, 1 ms below 1 s and
one overflow bucket; the exact maximum and the sum are kept beside. A percentile is the
upper edge of the bucket it falls in (clipped to the maximum), so it is never optimistic by
more than one bucket width.

:class:`Series` keeps the same values over time in at most ``size`` bins of consecutive
frames (the maximum and the sum of each): when the bins are full, neighbours merge and the
bins get twice as wide, so a run of any length ends with between ``size / 2`` and ``size``
bins (the lateness figure's time series).
"""

from __future__ import annotations

__all__ = ["Histogram", "Series", "BUCKETS"]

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


class Series:
    """Values (ns) of consecutive frames in at most ``size`` bins of ``width`` frames each
    (``width`` doubles when the bins are full): per bin the maximum and the sum."""

    __slots__ = ("size", "width", "max_ns", "sum_ns", "_m", "_s", "_c", "n")

    def __init__(self, size: int = 1024):
        if size < 2 or size % 2:
            raise ValueError(f"size {size} must be an even number >= 2")
        self.size = size
        self.width = 1
        self.max_ns: list[int] = []
        self.sum_ns: list[int] = []
        self._m = self._s = self._c = 0
        self.n = 0

    def add(self, ns: int) -> None:
        if ns > self._m or not self._c:
            self._m = ns
        self._s += ns
        self._c += 1
        self.n += 1
        if self._c == self.width:
            self.max_ns.append(self._m)
            self.sum_ns.append(self._s)
            self._m = self._s = self._c = 0
            if len(self.max_ns) == self.size:
                m, s = self.max_ns, self.sum_ns
                self.max_ns = [max(m[i], m[i + 1]) for i in range(0, self.size, 2)]
                self.sum_ns = [s[i] + s[i + 1] for i in range(0, self.size, 2)]
                self.width *= 2

    def bins(self) -> list[tuple[int, int, float, float]]:
        """``(first frame, frames, max us, mean us)`` of every bin, the last one partial."""
        out = [(i * self.width, self.width, m * 1e-3, s * 1e-3 / self.width)
               for i, (m, s) in enumerate(zip(self.max_ns, self.sum_ns))]
        if self._c:
            out.append((len(self.max_ns) * self.width, self._c, self._m * 1e-3,
                        self._s * 1e-3 / self._c))
        return out
