"""What the benchmarks share: the best of a few timed runs, and the JSON report they leave."""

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


def write_report(path: Path, report: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, default=float) + "\n")
