"""Continuous actions <-> discrete action-token ids: per-dimension normalisation, uniform bins, one token per bin."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Sequence

import numpy as np

from oe_data.errors import ConfigError
from oe_data.shards.files import write_text
from oe_train.spec import CALVIN_ACTION, CALVIN_ACTION_DIM, binary_dims as detect_binary_dims

N_BINS = 256
CALVIN_GRIPPER = (6,)  # CALVIN's rel_actions gripper command: -1 close, +1 open


@dataclass(frozen=True)
class ActionTokenizer:
    """Maps (..., dim) actions to (..., dim) token ids and back; decode(encode(a)) == a up to half a bin."""

    # Per-dimension range mapped onto [-1, 1] before binning (from the manifest's stats or declared bounds).
    low: tuple[float, ...]
    high: tuple[float, ...]
    # Token id of each bin (len == n_bins): the least-used ids of the vocabulary or newly added tokens.
    token_ids: tuple[int, ...]
    n_bins: int = N_BINS
    # Dimensions that take only their range's two ends (a binary gripper command): decoded to exactly low or high.
    binary_dims: tuple[int, ...] = ()
    # Where the range came from, kept for the record: "stats:<key>" or "bounds".
    source: str = "bounds"
    # The frames vector these actions are (the manifest's source.action); checkpoints before it: CALVIN's.
    action: str = CALVIN_ACTION
    # Derived once: bin -> token id, and the ids sorted (with their bins) for the inverse lookup.
    _lookup: np.ndarray = field(default=None, init=False, repr=False, compare=False)
    _order: np.ndarray = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.low) != len(self.high) or not self.low:
            raise ConfigError(f"action range has {len(self.low)} lows and {len(self.high)} highs")
        if len(self.token_ids) != self.n_bins:
            raise ConfigError(f"action tokenizer needs {self.n_bins} token ids, got {len(self.token_ids)}")
        if len(set(self.token_ids)) != self.n_bins:
            raise ConfigError("action token ids are not distinct")
        if any(not 0 <= d < len(self.low) for d in self.binary_dims):
            raise ConfigError(f"binary dimensions {list(self.binary_dims)} lie outside the {len(self.low)} action dims")
        lookup = np.asarray(self.token_ids, dtype=np.int64)
        object.__setattr__(self, "_lookup", lookup)
        object.__setattr__(self, "_order", np.argsort(lookup))

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def from_stats(cls, stats: dict, token_ids: Sequence[int], key: str = CALVIN_ACTION,
                   binary_dims: Sequence[int] | None = None, **kw) -> "ActionTokenizer":
        """Range per dimension = the converter's min/max of `key`; a constant dimension keeps [-1, 1].

        Binary dimensions default to those the stats show to take only their min and max (spec.binary_dims)."""
        if key not in stats or "min" not in stats[key] or "max" not in stats[key]:
            raise ConfigError(f"manifest stats have no min/max for '{key}'")
        low = np.asarray(stats[key]["min"], dtype=np.float64)
        high = np.asarray(stats[key]["max"], dtype=np.float64)
        if not (np.isfinite(low).all() and np.isfinite(high).all()):  # never a silent [-1, 1] because of NaN
            raise ConfigError(f"manifest stats of '{key}' are not finite (min {low.tolist()}, max {high.tolist()}); "
                              "reconvert the dataset with this version of oe-data")
        flat = ~(high > low)
        low[flat], high[flat] = -1.0, 1.0
        if binary_dims is None:
            binary_dims = detect_binary_dims(stats[key], low.tolist(), high.tolist())
        return cls(tuple(low.tolist()), tuple(high.tolist()), tuple(int(i) for i in token_ids),
                   binary_dims=tuple(binary_dims), source=f"stats:{key}", action=key, **kw)

    @classmethod
    def from_bounds(cls, token_ids: Sequence[int], bounds: tuple[float, float], dim: int, key: str,
                    binary_dims: Sequence[int] = (), **kw) -> "ActionTokenizer":
        """The same declared range [low, high] for every dimension ([-1, 1]: the identity, CALVIN's rel_actions)."""
        lo, hi = (float(b) for b in bounds)
        return cls((lo,) * dim, (hi,) * dim, tuple(int(i) for i in token_ids), binary_dims=tuple(binary_dims),
                   source="bounds", action=key, **kw)

    @classmethod
    def unit(cls, token_ids: Sequence[int], dim: int = CALVIN_ACTION_DIM, binary_dims: Sequence[int] = CALVIN_GRIPPER,
             key: str = CALVIN_ACTION, **kw) -> "ActionTokenizer":
        """Identity normalisation: actions already lie in [-1, 1] (the defaults: CALVIN's rel_actions)."""
        return cls.from_bounds(token_ids, (-1.0, 1.0), dim, key, binary_dims, **kw)

    # -- the two inverse maps -------------------------------------------------------------------

    @property
    def dim(self) -> int:
        return len(self.low)

    @property
    def bin_width(self) -> float:
        """Width of one bin in normalised units ([-1, 1] holds n_bins bins)."""
        return 2.0 / self.n_bins

    def normalise(self, actions: np.ndarray) -> np.ndarray:
        low, high = np.asarray(self.low), np.asarray(self.high)
        x = 2.0 * (np.asarray(actions, dtype=np.float64) - low) / (high - low) - 1.0
        return np.clip(x, -1.0, 1.0)

    def denormalise(self, x: np.ndarray) -> np.ndarray:
        low, high = np.asarray(self.low), np.asarray(self.high)
        return (np.asarray(x, dtype=np.float64) + 1.0) / 2.0 * (high - low) + low

    def bins(self, actions: np.ndarray) -> np.ndarray:
        """(..., dim) actions -> (..., dim) bin indices in [0, n_bins)."""
        x = self.normalise(actions)
        return np.clip(np.floor((x + 1.0) / self.bin_width), 0, self.n_bins - 1).astype(np.int64)

    def encode(self, actions: np.ndarray) -> np.ndarray:
        """(..., dim) actions -> (..., dim) token ids."""
        actions = np.asarray(actions)
        if actions.shape[-1] != self.dim:
            raise ConfigError(f"actions have {actions.shape[-1]} dimensions, the tokenizer {self.dim}")
        return self._lookup[self.bins(actions)]

    def decode(self, token_ids: np.ndarray) -> np.ndarray:
        """(..., dim) token ids -> (..., dim) actions at the bin centres (binary dims snapped to ±1)."""
        ids = np.asarray(token_ids, dtype=np.int64)
        if ids.shape[-1] != self.dim:
            raise ConfigError(f"token ids have {ids.shape[-1]} per step, the tokenizer {self.dim}")
        bins = self.bin_of(ids)
        if (bins < 0).any():
            raise ConfigError("token id is not an action token")
        actions = self.denormalise(-1.0 + (bins + 0.5) * self.bin_width)
        for d in self.binary_dims:
            actions[..., d] = np.where(actions[..., d] >= 0.5 * (self.low[d] + self.high[d]), self.high[d], self.low[d])
        return actions

    def bin_of(self, token_ids: np.ndarray) -> np.ndarray:
        """Bin index of each token id, -1 where it is not an action token."""
        ids = np.asarray(token_ids, dtype=np.int64)
        sorted_ids = self._lookup[self._order]
        pos = np.clip(np.searchsorted(sorted_ids, ids), 0, self.n_bins - 1)
        return np.where(sorted_ids[pos] == ids, self._order[pos], -1)

    # -- persistence ----------------------------------------------------------------------------

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.init}

    @classmethod
    def from_dict(cls, d: dict) -> "ActionTokenizer":
        return cls(tuple(d["low"]), tuple(d["high"]), tuple(d["token_ids"]), int(d["n_bins"]),
                   tuple(d.get("binary_dims", ())), d.get("source", "bounds"), d.get("action", CALVIN_ACTION))

    def save(self, path: str | Path) -> None:
        write_text(Path(path), json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "ActionTokenizer":
        path = Path(path)
        if not path.is_file():
            raise ConfigError("action tokenizer config is missing", path)
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"is not an action tokenizer config ({type(exc).__name__}: {exc})", path) from None


def least_used_ids(vocab_size: int, special_ids: Sequence[int], n: int = N_BINS) -> list[int]:
    """The last `n` ids of the base vocabulary, skipping special ids.

    BPE learns merges in falling order of frequency, so the highest ids of the base vocabulary are its
    least-used tokens (the paper's choice, as in OpenVLA). They are chosen by id: many tail ids of the
    Qwen vocabulary do not survive a decode -> encode round trip, so text is never involved.
    """
    special = set(int(i) for i in special_ids)
    ids = [i for i in range(vocab_size - 1, -1, -1) if i not in special][:n]
    if len(ids) < n:
        raise ConfigError(f"vocabulary of {vocab_size} ids has fewer than {n} non-special ids")
    return sorted(ids)
