"""Constant predictors fitted on the training shards' actions: what a model must beat to have learnt anything."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oe_train.action_tokenizer import ActionTokenizer

BASELINES_JSON = "baselines.json"
# majority_bin: the most frequent bin of every dimension; median: the median bin of every dimension (the
# constant with the least L1); constant_gripper: no motion (the bin of 0, clipped into the range) with each binary
# (gripper) dimension in its most frequent state (without a binary dimension: the zero action).
NAMES = ("majority_bin", "median", "constant_gripper")


def action_histogram(shard_path: str | Path, action_tokenizer: ActionTokenizer, subsets: list[str]) -> np.ndarray:
    """(dim, n_bins) counts of the action bins of every training item (each sample's window frames), streamed."""
    import oe_data.shards

    ds = oe_data.shards.open(shard_path)
    counts = np.zeros((action_tokenizer.dim, action_tokenizer.n_bins), dtype=np.int64)
    rows = np.arange(action_tokenizer.dim)[None, :]
    for subset in subsets:
        table = ds.samples(subset).select(["start_frame", "end_frame"])
        for start, end in zip(table.column("start_frame").to_pylist(), table.column("end_frame").to_pylist()):
            bins = action_tokenizer.bins(ds.vectors(action_tokenizer.action, start, end))
            np.add.at(counts, (np.broadcast_to(rows, bins.shape), bins), 1)
    return counts


def fit(counts: np.ndarray, action_tokenizer: ActionTokenizer) -> dict[str, list[float]]:
    """Each baseline as one constant action vector (decoded bin centres)."""
    majority = counts.argmax(1)
    cumulative = counts.cumsum(1)
    median = (cumulative >= cumulative[:, -1:] / 2).argmax(1)
    decode = lambda bins: action_tokenizer.decode(np.asarray(action_tokenizer.token_ids)[bins][None])[0]  # noqa: E731
    still = action_tokenizer.bins(np.zeros((1, action_tokenizer.dim)))[0]
    for d in action_tokenizer.binary_dims:
        still[d] = majority[d]
    gripper = decode(still)
    return dict(zip(NAMES, (decode(majority).tolist(), decode(median).tolist(), gripper.tolist())))


def fit_shards(shard_path: str | Path, action_tokenizer: ActionTokenizer, subsets: list[str]) -> dict:
    """The baselines of a training shard set, with where they came from (what baselines.json holds)."""
    counts = action_histogram(shard_path, action_tokenizer, subsets)
    return {"fitted_on": str(shard_path), "subsets": list(subsets), "items": int(counts[0].sum()),
            "actions": fit(counts, action_tokenizer)}


def verdict(model: dict, baselines: dict[str, dict]) -> dict:
    """beats_baseline: better token accuracy and L1 than every baseline, and a gripper accuracy at least as good
    (where the actions have a binary dimension; else gripper accuracy is None and not checked)."""
    best_acc = max(b["action_token_acc"] for b in baselines.values())
    best_l1 = min(b["l1"] for b in baselines.values())
    checks = {"action_token_acc": model["action_token_acc"] > best_acc, "l1": model["l1"] < best_l1}
    best_gripper = None
    if model["gripper_acc"] is not None:
        best_gripper = max(b["gripper_acc"] for b in baselines.values())
        checks["gripper_acc"] = model["gripper_acc"] >= best_gripper
    return {"beats_baseline": all(checks.values()), "beats": checks,
            "best_baseline": {"action_token_acc": best_acc, "l1": best_l1, "gripper_acc": best_gripper}}
