"""A run's start, phase by phase: the checked run directory, the start model, the data, the optimisation state.

Every process runs each phase, in this order, from oe_train.loop.train; --resume is checked and loaded here.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from oe_data import outdir
from oe_data.errors import ConfigError
from oe_data.shards.files import write_json
import oe_train.checkpoint as checkpoint
import oe_train.model as models
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.config import TrainConfig
from oe_train.data import ShardExamples
from oe_train.prepare import (Sources, encoder_for, grounding_sources, instruct_sources, load_start_model,
                              make_action_tokenizer, split_roots)
from oe_train.prompt import Encoder, collate
from oe_train.sampling import ExampleDataset, MixStream, StreamSampler
from oe_train.spec import DatasetSpec, dataset_spec

if TYPE_CHECKING:
    from accelerate import Accelerator


def _worker_init(_: int) -> None:
    """One torch thread per loader worker."""
    import torch

    torch.set_num_threads(1)


def _check_run(cfg: TrainConfig, fingerprint: str) -> tuple[TrainConfig, Path | None]:
    """Check the run directory (nothing is written yet); returns the config (on --resume with the saved run's
    values for options left at their default) and the checkpoint --resume continues from."""
    run = Path(cfg.out)
    run_json = run / checkpoint.RUN_JSON
    if cfg.resume:
        if not run_json.is_file():
            raise ConfigError(f"--resume: no {checkpoint.RUN_JSON} here; not a run directory", run)
        saved = outdir.read_identity(run_json, "run description")
        filled = {k: saved["config"][k] for k in ("lr", "warmup_steps") if getattr(cfg, k) is None}
        if cfg.max_steps is None and cfg.epochs is None:
            filled["max_steps"] = saved["config"]["max_steps"]
        cfg = replace(cfg, **filled)
        diff = cfg.differences(TrainConfig.from_dict(saved["config"]))
        if saved.get("fingerprint") != fingerprint:
            diff.append("the shard set (fingerprint)")
        outdir.refuse_differences(diff, run, "this run")
        return cfg, checkpoint.latest(run)
    if not outdir.is_empty(run):
        raise ConfigError("run directory exists; pass --resume to continue it or choose another --out", run)
    return cfg, None


def create_run(cfg: TrainConfig, fingerprint: str, defaults: dict) -> None:
    """Create the run directory with its run.json (config, shard fingerprint, the defaults that were used)."""
    run = Path(cfg.out)
    run.mkdir(parents=True, exist_ok=True)
    write_json(run / checkpoint.RUN_JSON, {"config": cfg.to_dict(), "fingerprint": fingerprint, "defaults": defaults})


def rng_state() -> dict:
    """The global RNG states (Python, NumPy, torch) a checkpoint saves."""
    import torch

    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def _set_rng_state(state: dict) -> None:
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


@dataclass
class Setup:
    """The checked run: its config, accelerate, the shard sets and the checkpoint --resume continues from."""

    cfg: TrainConfig
    accelerator: Accelerator
    run: Path
    train_set: object  # oe_data.shards shard set
    train_path: Path
    val_path: Path | None
    resume_from: Path | None
    spec: DatasetSpec  # the training shard set's action vector and cameras


@dataclass
class Start:
    """The model the run starts from, with its action tokenizer, prompt encoder and (resumed) trainer state."""

    loaded: models.Loaded
    action_tok: ActionTokenizer | None
    encoder: Encoder
    state: dict


@dataclass
class Data:
    """The example sources, the mixed draw stream over them and the loader that batches it."""

    sources: Sources
    shard: ShardExamples | None
    stream: MixStream
    loader: object  # torch DataLoader
    per_step: int
    total_draws: int


@dataclass
class Optim:
    """What accelerate prepared (model, optimizer, loader) and the learning-rate scheduler."""

    model: object
    optimizer: object
    scheduler: object
    loader: object


def _cpu_launch_is_one_run() -> None:
    """torchrun/accelerate launch without a GPU: tell accelerate so, or each process runs alone as the main one
    (duplicate metrics lines, racing checkpoint writes)."""
    import torch

    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not torch.cuda.is_available():
        os.environ.setdefault("ACCELERATE_USE_CPU", "true")


def open_run(cfg: TrainConfig) -> Setup:
    """Open the training shards, start accelerate, check the run directory (every process) and seed."""
    from accelerate import Accelerator, DistributedDataParallelKwargs
    from accelerate.utils import set_seed
    from transformers.utils import logging as hf_logging

    import oe_data.shards

    hf_logging.disable_progress_bar()
    train_path, val_path = split_roots(cfg.shards)
    train_set = oe_data.shards.open(train_path)
    _cpu_launch_is_one_run()
    # LLaVA reads the vision tower's second-to-last layer, so its last layer gets no gradient: DDP must look for them.
    accelerator = Accelerator(mixed_precision=cfg.mixed_precision, gradient_accumulation_steps=cfg.grad_accum,
                              kwargs_handlers=[DistributedDataParallelKwargs(find_unused_parameters=True)])
    cfg, resume_from = _check_run(cfg, train_set.fingerprint)
    accelerator.wait_for_everyone()  # every process checks before the main one creates the directory
    set_seed(cfg.seed)
    return Setup(cfg, accelerator, Path(cfg.out), train_set, train_path, val_path, resume_from,
                 dataset_spec(train_set.manifest, train_path))


def start_model(s: Setup) -> Start:
    """The model, action tokenizer and prompt format: the checkpoint's on --resume, else fresh."""
    cfg, resume_from = s.cfg, s.resume_from
    state: dict = {"step": 0, "draws": 0}
    if resume_from is not None:
        loaded = models.load(str(resume_from))
        state = checkpoint.read_state(resume_from)
        action_tok = (ActionTokenizer.load(resume_from / checkpoint.ACTION_TOKENIZER)
                      if (resume_from / checkpoint.ACTION_TOKENIZER).is_file() else None)
    else:
        loaded = load_start_model(cfg)
        action_tok = None
        if cfg.stage == "instruct":
            ids = models.action_token_ids(loaded, cfg.action_tokens)
            action_tok = make_action_tokenizer(cfg, s.spec, ids)
    encoder = encoder_for(loaded, state.get("prompt_style"))
    if cfg.gradient_checkpointing:
        loaded.model.gradient_checkpointing_enable()
    return Start(loaded, action_tok, encoder, state)


def make_data(s: Setup, start: Start) -> tuple[Data, TrainConfig, TrainConfig]:
    """Sources, draw stream and loader; returns them with the config as given and as resolved (run length)."""
    import torch

    cfg, shard = s.cfg, None
    if cfg.stage == "instruct":
        sources, shard = instruct_sources(cfg, s.train_path, s.spec, start.action_tok)
    else:
        sources = grounding_sources(cfg, s.train_path)
    per_step = cfg.batch_size * cfg.grad_accum * s.accelerator.num_processes
    items = sum(n for name, n in sources.counts.items() if sources.weights.get(name, 0) > 0)  # what one epoch draws
    requested, cfg = cfg, cfg.resolved(items, per_step)
    stream = MixStream(sources.counts, sources.weights, cfg.seed)
    total_draws = cfg.max_steps * per_step
    sampler = StreamSampler(stream, start.state["draws"], total_draws)
    dataset = ExampleDataset(sources.examples, start.encoder.encode, sources.counts)
    if cfg.num_workers:
        os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")  # forked workers tokenise on their own
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.num_workers,
        collate_fn=partial(collate, pad_id=start.encoder.tokenizer.pad_token_id or 0),
        worker_init_fn=_worker_init if cfg.num_workers else None, prefetch_factor=4 if cfg.num_workers else None,
        # Its own generator: starting an iterator then never draws from the global RNG (dropout), so a resumed
        # run's RNG stream is the uninterrupted run's.
        generator=torch.Generator().manual_seed(cfg.seed))
    return Data(sources, shard, stream, loader, per_step, total_draws), requested, cfg


def make_optim(s: Setup, start: Start, data: Data) -> Optim:
    """AdamW and the cosine schedule (with the checkpoint's states and RNG on --resume), prepared by accelerate."""
    import torch
    from transformers import get_cosine_schedule_with_warmup

    cfg, resume_from = s.cfg, s.resume_from
    model = start.loaded.model
    model.train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = get_cosine_schedule_with_warmup(optimizer, cfg.warmup_steps, cfg.max_steps)
    if resume_from is not None:
        optimizer.load_state_dict(torch.load(resume_from / checkpoint.OPTIMIZER, weights_only=False))
        scheduler.load_state_dict(torch.load(resume_from / checkpoint.SCHEDULER, weights_only=False))
        _set_rng_state(torch.load(resume_from / checkpoint.RNG, weights_only=False))
    if cfg.resume and s.accelerator.is_main_process:
        checkpoint.truncate_metrics(s.run, start.state["step"])  # lines after the checkpoint are logged again
    # The scheduler is stepped by hand once per optimizer step, so it is not handed to accelerate.
    model, optimizer, loader = s.accelerator.prepare(model, optimizer, data.loader)
    return Optim(model, optimizer, scheduler, loader)
