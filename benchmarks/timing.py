"""What the benchmarks share: the best of a few timed runs (of one function, or of several interleaved), and the
JSON report they leave."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable


def best(fn: Callable[[], object], repeat: int = 5, clock: Callable[[], float] = time.perf_counter) -> float:
    """The shortest of `repeat` runs of fn(), in seconds of `clock` (wall time, or time.process_time for CPU)."""
    times = []
    for _ in range(repeat):
        start = clock()
        fn()
        times.append(clock() - start)
    return min(times)


def least_each(measures: dict[str, Callable[[], float]], repeat: int) -> dict[str, float]:
    """Per name, the smallest of `repeat` values of measures[name]() (seconds a function timed itself, without its
    set-up), interleaved: each pass calls every measure once, in order, so that machine noise hits all alike."""
    least = {name: float("inf") for name in measures}
    for _ in range(repeat):
        for name, measure in measures.items():
            least[name] = min(least[name], measure())
    return least


def best_each(runs: dict[str, Callable[[], object]], repeat: int,
              clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Per name, the shortest of `repeat` runs of runs[name](), in seconds of `clock`, interleaved as least_each."""
    return least_each({name: (lambda fn=fn: best(fn, 1, clock)) for name, fn in runs.items()}, repeat)


def write_report(path: Path, report: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, default=float) + "\n")
