"""What the trainer reads from a shard set's manifest: the action vector (name, size, bounds) and the cameras.

A manifest's "source" section (shard-set format 3) names them; a manifest without them (format 2) is CALVIN's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from oe_data.errors import ConfigError

# What a manifest that does not say (format 2, always CALVIN) means.
CALVIN_ACTION = "rel_actions"
CALVIN_ACTION_DIM = 7
CALVIN_BOUNDS = (-1.0, 1.0)
CALVIN_CAMERAS = ("rgb_static", "rgb_gripper")


@dataclass(frozen=True)
class DatasetSpec:
    """The action vector a policy outputs and the cameras an observation may show, as the manifest states them."""

    action: str
    action_dim: int
    action_bounds: tuple[float, float] | None  # the declared range of every dimension; None: use the stats
    cameras: tuple[str, ...]  # in the manifest's (observation) order
    stats: dict  # per-vector statistics (count, mean, std, min, max per dimension)

    def choose_cameras(self, names: str | None) -> tuple[str, ...]:
        """`a,b` -> those cameras in the given order (each must exist); None -> every camera."""
        if names is None or not names.strip():
            return self.cameras
        chosen = tuple(n.strip() for n in names.split(",") if n.strip())
        for name in chosen:
            if name not in self.cameras:
                raise ConfigError(f"--cameras: unknown camera '{name}' (the shard set has {', '.join(self.cameras)})")
        if len(set(chosen)) != len(chosen):
            raise ConfigError(f"--cameras: a camera is named twice ({names})")
        return chosen


def dataset_spec(manifest: dict, where: str | Path | None = None) -> DatasetSpec:
    """The spec of a manifest; `where` (the shard set) names the file in errors."""
    source = manifest.get("source") or {}
    stats = manifest.get("stats") or {}
    declared = "action" in source
    action = source["action"] if declared else CALVIN_ACTION
    bounds = source.get("action_bounds") if declared else CALVIN_BOUNDS
    cameras = tuple(c["name"] for c in source["cameras"]) if source.get("cameras") else CALVIN_CAMERAS
    return DatasetSpec(action, _dim(source, stats, action, where), _bounds(bounds, where), cameras, stats)


def _dim(source: dict, stats: dict, action: str, where) -> int:
    vectors = source.get("vectors")
    if vectors:
        for v in vectors:
            if v["name"] == action:
                return int(v["dim"])
        raise ConfigError(f"manifest's action '{action}' is not one of its vectors "
                          f"({', '.join(v['name'] for v in vectors)})", where)
    if action in stats and stats[action].get("min") is not None:
        return len(stats[action]["min"])
    if action == CALVIN_ACTION:
        return CALVIN_ACTION_DIM
    raise ConfigError(f"manifest gives no size for the action vector '{action}' (no vectors, no stats)", where)


def _bounds(bounds, where) -> tuple[float, float] | None:
    if bounds is None:
        return None
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise ConfigError(f"manifest's action_bounds {bounds!r} are not [low, high]", where) from None
    if not lo < hi:
        raise ConfigError(f"manifest's action_bounds {bounds!r} are empty (low >= high)", where)
    return lo, hi


def binary_dims(entry: dict | None, low=None, high=None, tol: float = 1e-6) -> tuple[int, ...]:
    """Dimensions whose every value is its min or its max (a gripper command), read from count/mean/std/min/max.

    Values in [min, max] have variance <= (max - mean)(mean - min), with equality exactly when every value lies at
    an end (Bhatia-Davis); a continuous dimension falls clearly short (CALVIN's most extreme, the wrapping roll
    angle in robot_obs, reaches 0.998). With `low`/`high` (the tokenizer's range), only dimensions whose two values
    are the range's ends count: those decode to exactly those two values.
    """
    if not entry or any(entry.get(k) is None for k in ("mean", "std", "min", "max")):
        return ()
    found = []
    for d, (lo, hi, mean, std) in enumerate(zip(entry["min"], entry["max"], entry["mean"], entry["std"])):
        if not hi > lo:
            continue
        if low is not None and (lo != low[d] or hi != high[d]):
            continue
        if std * std >= (1.0 - tol) * (hi - mean) * (mean - lo):
            found.append(d)
    return tuple(found)
