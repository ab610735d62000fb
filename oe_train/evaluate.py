"""Offline metrics on held-out shards (teacher forced): action-token accuracy, L1 of decoded actions, gripper.

L1 is in the dataset's units per dimension; gripper accuracy is over the binary dimensions (None without one)."""

from __future__ import annotations

import json
from collections import defaultdict
from functools import partial
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from oe_train.action_tokenizer import ActionTokenizer
from oe_train.baselines import BASELINES_JSON, fit_shards, verdict
from oe_train.prompt import Encoder, Example, collate
from oe_train.sampling import evenly_spaced


def predict_chunks(model, batch: dict, token_ids: Sequence[int], n_tokens: int) -> tuple[np.ndarray, float, int]:
    """Teacher-forced argmax over the action tokens at each of the last n_tokens target positions.

    Returns (batch, n_tokens) predicted token ids, the summed cross-entropy over labelled tokens and their count.
    """
    import torch

    device = next(model.parameters()).device
    batch = {k: v.to(device) for k, v in batch.items()}
    with torch.no_grad():
        logits = model(**{k: v for k, v in batch.items() if k != "labels"}).logits.float()
    labels = batch["labels"]
    shift_logits, shift_labels = logits[:, :-1], labels[:, 1:]
    loss = torch.nn.functional.cross_entropy(shift_logits.reshape(-1, shift_logits.shape[-1]), shift_labels.reshape(-1),
                                             ignore_index=-100, reduction="sum")
    ids = torch.as_tensor(list(token_ids), device=device)
    lengths = batch["attention_mask"].sum(1)
    preds = []
    for row in range(len(lengths)):
        n = int(lengths[row])
        # The sequence ends with n_tokens action tokens and the end token; token j is predicted at j - 1.
        pos = torch.arange(n - 2 - n_tokens, n - 2, device=device)
        preds.append(ids[logits[row, pos][:, ids].argmax(-1)].cpu().numpy())
    return np.stack(preds), float(loss), int((shift_labels != -100).sum())


class Tally:
    """Running sums for one group (overall, a subset, a task)."""

    def __init__(self, action_tokenizer: ActionTokenizer):
        dim = action_tokenizer.dim
        self.binary = list(action_tokenizer.binary_dims)
        # A binary dimension's state: above the middle of its range (CALVIN's gripper: > 0 is open).
        low, high = np.asarray(action_tokenizer.low), np.asarray(action_tokenizer.high)
        self.middle = 0.5 * (low[self.binary] + high[self.binary])
        self.items = 0
        self.tokens = self.correct = 0
        self.steps = 0
        self.l1 = np.zeros(dim)
        self.gripper_correct = 0
        self.loss = 0.0
        self.loss_tokens = 0

    def add(self, pred_ids, true_ids, pred_act, true_act, real) -> None:
        self.items += 1
        tok_real = np.repeat(real[:, None], true_ids.shape[1], axis=1)
        self.tokens += int(tok_real.sum())
        self.correct += int(((pred_ids == true_ids) & tok_real).sum())
        self.steps += int(real.sum())
        self.l1 += np.abs(pred_act - true_act)[real].sum(0)
        pred, true = pred_act[real][:, self.binary], true_act[real][:, self.binary]
        self.gripper_correct += int(((pred > self.middle) == (true > self.middle)).sum())

    def result(self) -> dict:
        steps = max(self.steps, 1)
        out = {"items": self.items, "action_token_acc": self.correct / max(self.tokens, 1),
               "l1": float((self.l1 / steps).mean()), "l1_per_dim": (self.l1 / steps).round(6).tolist(),
               "gripper_acc": self.gripper_correct / (steps * len(self.binary)) if self.binary else None}
        if self.loss_tokens:
            out["loss"] = self.loss / self.loss_tokens
        return out


def evaluate(model, encoder: Encoder, action_tokenizer: ActionTokenizer, examples: Iterable[Example],
             batch_size: int = 8, baselines: dict[str, Sequence[float]] | None = None,
             progress: Callable[[int], None] | None = None) -> dict:
    """Metrics overall, per subset and per (subset, task) over examples built by ShardExamples.

    `baselines` (name -> constant action) are scored on the same items, overall and per subset, with a verdict.
    """
    was_training = model.training
    model.eval()
    dim, new = action_tokenizer.dim, partial(Tally, action_tokenizer)
    overall = new()
    subsets: dict[str, Tally] = defaultdict(new)
    tasks: dict[str, dict[str, Tally]] = defaultdict(lambda: defaultdict(new))
    constants = {n: np.asarray(a, dtype=np.float64) for n, a in (baselines or {}).items()}
    base_overall = {n: new() for n in constants}
    base_subsets: dict[str, dict[str, Tally]] = defaultdict(lambda: {n: new() for n in constants})
    pending: list[Example] = []

    def flush() -> None:
        if not pending:
            return
        batch = collate([encoder.encode(e) for e in pending], encoder.tokenizer.pad_token_id or 0)
        chunk = len(pending[0].meta["actions"])
        pred, loss, n = predict_chunks(model, batch, action_tokenizer.token_ids, chunk * dim)
        # Each baseline's chunk and its token ids, the same for every example of the batch.
        const_chunks = {name: np.repeat(action[None], chunk, axis=0) for name, action in constants.items()}
        base_chunks = {name: (action_tokenizer.encode(c), c) for name, c in const_chunks.items()}
        overall.loss += loss
        overall.loss_tokens += n
        for e, p in zip(pending, pred):
            p = p.reshape(chunk, dim)
            true_act, real = e.meta["actions"], e.meta["action_mask"]
            args = (p, action_tokenizer.encode(true_act), action_tokenizer.decode(p), true_act, real)
            for tally in (overall, subsets[e.meta["subset"]], tasks[e.meta["subset"]][e.meta["task"] or "-"]):
                tally.add(*args)
            for name, (const_ids, const) in base_chunks.items():
                const_args = (const_ids, args[1], const, true_act, real)
                for tally in (base_overall[name], base_subsets[e.meta["subset"]][name]):
                    tally.add(*const_args)
        if progress is not None:
            progress(len(pending))
        pending.clear()

    for example in examples:
        pending.append(example)
        if len(pending) == batch_size:
            flush()
    flush()
    model.train(was_training)
    return {"overall": _with_baselines(overall, base_overall),
            "subsets": {s: _with_baselines(t, base_subsets[s]) for s, t in sorted(subsets.items())},
            "tasks": {s: {k: t.result() for k, t in sorted(v.items())} for s, v in sorted(tasks.items())}}


def _with_baselines(model: Tally, baselines: dict[str, Tally]) -> dict:
    out = model.result()
    if baselines:
        out["baselines"] = {n: t.result() for n, t in baselines.items()}
        out.update(verdict(out, out["baselines"]))
    return out


def held_out_examples(shard, per_subset: int) -> Iterable[Example]:
    """A deterministic evaluation set: up to `per_subset` items spread evenly over each subset."""
    for subset in shard.subsets:
        for item in evenly_spaced(shard.count(subset), per_subset):
            yield shard.example(subset, item)


def evaluate_run(run: str | Path, shards: str | Path, per_subset: int = 64, batch_size: int = 8,
                 subsets: list[str] | None = None, progress: Callable[[int, int], None] | None = None) -> dict:
    """Offline metrics of a run's newest checkpoint (or a checkpoint) on a shard set (a root: its validation/),
    beside the baselines fitted on the run's training shards. progress(done, total) is called per batch.

    Subsets default to those the run was trained on that the shard set has.
    """
    import oe_data.shards
    import oe_train.checkpoint as checkpoint
    from oe_train.data import ShardExamples
    from oe_train.policy import OEVLAPolicy
    from oe_train.prepare import split_roots

    ckpt = checkpoint.resolve(run)
    state = checkpoint.read_state(ckpt)
    policy = OEVLAPolicy.load(ckpt)
    train_path, val_path = split_roots(shards)
    path = val_path or train_path
    present = oe_data.shards.open(path).subsets
    if subsets is None:
        subsets = [s for s in present if s in state.get("subsets", present)]
    shard = ShardExamples(path, subsets, policy.action_tokenizer, policy.options)
    baselines = load_baselines(ckpt, policy.action_tokenizer, train_path, state.get("subsets", subsets))
    total = sum(len(evenly_spaced(shard.count(s), per_subset)) for s in shard.subsets)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    report = evaluate(policy.model, policy.encoder, policy.action_tokenizer, held_out_examples(shard, per_subset),
                      batch_size=batch_size, baselines=baselines["actions"], progress=tick)
    report.update(shards=str(path), checkpoint=str(ckpt), step=state["step"], fingerprint=shard.fingerprint,
                  teacher_forced=True, baselines_fitted_on=baselines["fitted_on"])
    return report


def load_baselines(ckpt: Path, action_tokenizer: ActionTokenizer, fallback: Path, subsets: list[str]) -> dict:
    """The checkpoint's baselines.json (fitted on its run's training shards); else fitted on `fallback`."""
    import oe_data.shards

    path = Path(ckpt) / BASELINES_JSON
    if path.is_file():
        return json.loads(path.read_text())
    present = oe_data.shards.open(fallback).subsets
    return fit_shards(fallback, action_tokenizer, [s for s in subsets if s in present])
