"""Timing distributions for benchmarks (never for tests): median, p90, p99, max."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Distribution", "sample"]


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
