"""CALVIN's long-horizon metrics (LH-1..LH-5, Avg. Len, per-task counts) with 95% confidence intervals."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field
from typing import Iterable, Sequence

import numpy as np

from oe_bench.evaluate.rollout import HORIZON, SequenceResult

Z95 = 1.959963984540054  # two-sided 95% normal quantile
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def chain_rates(lengths: Sequence[int], horizon: int = HORIZON) -> list[float]:
    """LH-i = fraction of sequences that completed at least i subtasks in a row, i = 1..horizon."""
    n = len(lengths)
    if n == 0:
        return [float("nan")] * horizon
    arr = np.asarray(lengths)
    return [float((arr >= i).mean()) for i in range(1, horizon + 1)]


def average_length(lengths: Sequence[int]) -> float:
    """Mean completed subtasks per sequence (equals the sum of LH-1..LH-5)."""
    return float(np.mean(lengths)) if len(lengths) else float("nan")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate (sound at 0%, 100% and small n, unlike the normal interval)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At 0 and n the bound is exactly 0 (1); float rounding would miss it by ~1e-17 (and flip an error bar's sign).
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return (float(min(lo, p)), float(max(hi, p)))


def bootstrap_mean_interval(values: Sequence[float], seed: int = BOOTSTRAP_SEED,
                            resamples: int = BOOTSTRAP_RESAMPLES, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean, seeded; depends on the values only, not on their order."""
    arr = np.asarray(values, dtype=np.float64)
    if len(arr) == 0:
        return (float("nan"), float("nan"))
    # Resampling n values with replacement = multinomial counts over the distinct values: the same distribution
    # at O(distinct) memory (chain lengths take six values), and independent of the input order.
    distinct, counts = np.unique(arr, return_counts=True)
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(len(arr), counts / len(arr), size=resamples)
    means = draws @ distinct / len(arr)
    tail = (1.0 - level) / 2 * 100
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return (float(lo), float(hi))


@dataclass
class SubsetSummary:
    """The paper's row for one subset."""

    subset: str
    n: int
    lh: list[float]  # LH-1..LH-5
    lh_ci: list[tuple[float, float]]  # Wilson 95% interval of each
    avg_len: float
    avg_len_ci: tuple[float, float]  # bootstrap 95% interval
    tasks: dict[str, dict[str, int]] = field(default_factory=dict)  # task -> {"success", "total"} (CALVIN's counting)
    # fallback kind -> {"subtasks": in these chains, "attempted", "success"}: instructions the suite built otherwise
    fallbacks: dict[str, dict[str, int]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["lh_ci"] = [list(c) for c in self.lh_ci]
        d["avg_len_ci"] = list(self.avg_len_ci)
        return d


def task_counts(results: Iterable[SequenceResult]) -> dict[str, dict[str, int]]:
    """Every completed subtask is a success of its task, the failing one a failure; later subtasks do not count."""
    counts: dict[str, dict[str, int]] = defaultdict(lambda: {"success": 0, "total": 0})
    for r in results:
        for sub in r.subtasks:
            counts[sub.task]["total"] += 1
            counts[sub.task]["success"] += int(sub.success)
    return {t: counts[t] for t in sorted(counts)}


def fallback_counts(results: Iterable[SequenceResult]) -> dict[str, dict[str, int]]:
    """Per fallback kind: subtasks of the chains that carry it, how many were attempted and how many succeeded."""
    counts: dict[str, dict[str, int]] = defaultdict(lambda: {"subtasks": 0, "attempted": 0, "success": 0})
    for r in results:
        for position, kind in enumerate(r.fallbacks):
            if not kind:
                continue
            c = counts[kind]
            c["subtasks"] += 1
            if position < len(r.subtasks):
                c["attempted"] += 1
                c["success"] += int(r.subtasks[position].success)
    return {k: counts[k] for k in sorted(counts)}


def summarize(subset: str, results: Sequence[SequenceResult], horizon: int = HORIZON) -> SubsetSummary:
    """Summary of one subset's results."""
    lengths = [r.completed for r in results]
    n = len(lengths)
    lh = chain_rates(lengths, horizon)
    cis = [wilson_interval(sum(1 for x in lengths if x >= i), n) for i in range(1, horizon + 1)]
    return SubsetSummary(subset, n, lh, cis, average_length(lengths), bootstrap_mean_interval(lengths),
                       task_counts(results), fallback_counts(results))
