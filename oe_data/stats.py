"""Per-dimension statistics of each vector of a source, accumulated per job and merged in job order."""

from __future__ import annotations

import numpy as np


class RunningStats:
    def __init__(self, dim: int):
        self.count = 0
        self.sum = np.zeros(dim)
        self.sumsq = np.zeros(dim)
        self.min = np.full(dim, np.inf)
        self.max = np.full(dim, -np.inf)

    def add(self, values: np.ndarray) -> None:
        values = np.atleast_2d(values)
        self.count += len(values)
        self.sum += values.sum(0)
        self.sumsq += np.square(values).sum(0)
        self.min = np.minimum(self.min, values.min(0))
        self.max = np.maximum(self.max, values.max(0))

    def to_partial(self) -> dict:
        return {"count": self.count, "sum": self.sum.tolist(), "sumsq": self.sumsq.tolist(),
                "min": self.min.tolist(), "max": self.max.tolist()}


def merge(partials: list[dict]) -> dict:
    """Merge job partials (in job order) into count, mean, std, min, max."""
    partials = [p for p in partials if p["count"]]
    if not partials:
        return {}
    count = sum(p["count"] for p in partials)
    total = np.sum([p["sum"] for p in partials], axis=0)
    totalsq = np.sum([p["sumsq"] for p in partials], axis=0)
    mean = total / count
    std = np.sqrt(np.maximum(totalsq / count - mean**2, 0.0))
    return {
        "count": int(count),
        "mean": mean.tolist(),
        "std": std.tolist(),
        "min": np.min([p["min"] for p in partials], axis=0).tolist(),
        "max": np.max([p["max"] for p in partials], axis=0).tolist(),
    }
