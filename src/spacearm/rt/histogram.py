"""A fixed-size histogram of durations: the real-time tasks' timing statistics in constant
memory, whatever the run's length (one bin per 1 % from 0.1 us to 100 s; count, mean and
maximum exact; percentiles to within one bin)."""

from __future__ import annotations

import math

import numpy as np

_LO_NS = 100.0
_RATIO = 1.01
_NBINS = 2 + int(math.ceil(math.log(1e11 / _LO_NS) / math.log(_RATIO)))
_INV_LOG = 1.0 / math.log(_RATIO)


class DurationHistogram:
    """Durations in ns (negative ones count as 0). :meth:`add` is O(1), allocation-free."""

    __slots__ = ("counts", "n", "total", "max", "max_at")

    def __init__(self) -> None:
        self.counts = np.zeros(_NBINS, dtype=np.int64)
        self.n = 0
        self.total = 0.0
        self.max = 0
        self.max_at = -1

    def add(self, ns: int, at: int = -1) -> None:
        if ns < _LO_NS:
            i = 0
            if ns < 0:
                ns = 0
        else:
            i = int(math.log(ns / _LO_NS) * _INV_LOG) + 1
            if i >= _NBINS:
                i = _NBINS - 1
        self.counts[i] += 1
        self.n += 1
        self.total += ns
        if ns > self.max or self.max_at < 0:
            self.max = ns
            self.max_at = at

    def percentile_ns(self, q: float) -> float:
        """The ``q``-th percentile (0-100): the geometric centre of the bin it falls in,
        never above the exact maximum."""
        if self.n == 0:
            return 0.0
        rank = max(1, int(math.ceil(q / 100.0 * self.n)))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        if i == 0:
            v = _LO_NS / 2
        else:
            v = _LO_NS * _RATIO ** (i - 0.5)
        return float(min(v, self.max))

    def summary_us(self, prefix: str = "") -> dict[str, float]:
        """``{p50_us, p99_us, max_us, mean_us}`` (with ``prefix``), all 0 when empty."""
        if self.n == 0:
            vals = (0.0, 0.0, 0.0, 0.0)
        else:
            vals = (self.percentile_ns(50) / 1e3, self.percentile_ns(99) / 1e3,
                    self.max / 1e3, self.total / self.n / 1e3)
        return {f"{prefix}{k}": v for k, v in zip(("p50_us", "p99_us", "max_us", "mean_us"),
                                                   vals, strict=True)}
