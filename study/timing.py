"""Timing distributions for benchmarks and the timing pass (never for tests): median, p90,
p99, max, one sample set (:class:`Distribution`) or repeated (:class:`RepeatedDistribution`),
and what the timer is (:func:`timer_info`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["Distribution", "RepeatedDistribution", "sample", "timer_info"]

#: Statistics of a :class:`Distribution` (its fields ``<name>_us``).
STATISTICS = ("median", "p90", "p99", "max")


@dataclass(frozen=True)
class Distribution:
    """Summary of timing samples, in microseconds."""

    name: str
    samples: int
    median_us: float
    p90_us: float
    p99_us: float
    max_us: float

    @classmethod
    def of(cls, name: str, seconds: np.ndarray) -> Distribution:
        us = np.asarray(seconds, dtype=float) * 1e6
        p50, p90, p99 = np.percentile(us, [50, 90, 99])
        return cls(name, int(us.size), float(p50), float(p90), float(p99), float(us.max()))

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def sample(fn: Callable[[], object], repeats: int, warmup: int = 50) -> np.ndarray:
    """Wall time of ``repeats`` calls of ``fn`` [s], one sample per call."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out


@dataclass(frozen=True)
class RepeatedDistribution:
    """One timed quantity measured in R independent repeats of the same samples.

    Each statistic of :class:`Distribution` (median, p90, p99, max) is computed per repeat;
    ``<stat>_us`` is its median over the repeats and ``[<stat>_lo_us, <stat>_hi_us]`` the
    smallest and largest per-repeat value. That interval is distribution-free: for R
    independent repeats it covers the population median of the per-repeat statistic with
    probability :attr:`coverage` = 1 - 2^(1-R) (93.75 % at R = 5), and it always brackets
    ``<stat>_us``.

    Attributes
    ----------
    name : str
        What was timed.
    samples : int
        Samples per repeat.
    repeats : int
        R, >= 1.
    median_us, p90_us, p99_us, max_us : float
        Median over the repeats of each per-repeat statistic [us].
    median_lo_us, median_hi_us, p90_lo_us, p90_hi_us, p99_lo_us, p99_hi_us, max_lo_us, \
max_hi_us : float
        The interval of each statistic over the repeats [us].
    """

    name: str
    samples: int
    repeats: int
    median_us: float
    median_lo_us: float
    median_hi_us: float
    p90_us: float
    p90_lo_us: float
    p90_hi_us: float
    p99_us: float
    p99_lo_us: float
    p99_hi_us: float
    max_us: float
    max_lo_us: float
    max_hi_us: float

    @classmethod
    def of(cls, name: str, repeats: Sequence[np.ndarray]) -> RepeatedDistribution:
        """From ``repeats``: one array of samples [s] per repeat, each of the same size > 0."""
        per = [Distribution.of(name, np.asarray(r)) for r in repeats]
        if not per or len({d.samples for d in per}) != 1:
            raise ValueError(f"{name}: need >= 1 repeat of equal sample counts")
        values: dict[str, float] = {}
        for stat in STATISTICS:
            v = np.array([getattr(d, f"{stat}_us") for d in per])
            values[f"{stat}_us"] = float(np.median(v))
            values[f"{stat}_lo_us"] = float(v.min())
            values[f"{stat}_hi_us"] = float(v.max())
        return cls(name=name, samples=per[0].samples, repeats=len(per), **values)

    @property
    def coverage(self) -> float:
        """Probability that a ``[lo, hi]`` interval covers the per-repeat statistic's
        population median: 1 - 2^(1-R)."""
        return 1.0 - 2.0 ** (1 - self.repeats)

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def timer_info(reads: int = 20000) -> dict[str, Any]:
    """The wall clock of the timings: ``time.perf_counter``'s implementation and declared
    resolution [s], and the measured cost of one ``perf_counter_ns`` read [ns] (median over
    ``reads`` back-to-back pairs), which every timed sample includes once."""
    clock = time.perf_counter_ns
    gaps = np.empty(reads)
    for i in range(reads):
        a = clock()
        gaps[i] = clock() - a
    info = time.get_clock_info("perf_counter")
    return {
        "timer": f"time.perf_counter_ns ({info.implementation})",
        "timer_resolution_s": info.resolution,
        "timer_read_ns": float(np.median(gaps)),
    }
