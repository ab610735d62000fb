"""The training loop: accelerate (devices, mixed precision, multi-GPU), AdamW + cosine warm-up, checkpoints, resume.

`train` runs the start phases of oe_train/startup.py, then the step loop, checkpoints and the final offline eval.

Multi-GPU uses an existing launcher: `accelerate launch -m cli.train SHARDS --out RUN` (or
`torchrun --nproc-per-node 8 -m cli.train ...`); every process runs this same function.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from oe_data.shards.files import TMP_SUFFIX, commit, write_json
import oe_train.checkpoint as checkpoint
import oe_train.model as models
import oe_train.startup as startup
from oe_train.baselines import BASELINES_JSON, fit_shards
from oe_train.config import TrainConfig
from oe_train.prepare import sample_options

StepHook = Callable[[dict], None]  # called on the main process after every optimizer step


@dataclass
class TrainResult:
    run: Path
    step: int
    losses: list[float] = field(default_factory=list)  # per optimizer step, this invocation only
    eval: dict | None = None
    notes: list[str] = field(default_factory=list)
    subset_draws: dict[str, int] = field(default_factory=dict)  # samples drawn per source, this invocation


@dataclass
class _Run:
    """Everything the step loop, the checkpoints and the final evaluation use."""

    setup: startup.Setup
    start: startup.Start
    data: startup.Data
    opt: startup.Optim
    baselines: dict | None


def train(cfg: TrainConfig, on_step: StepHook | None = None) -> TrainResult:
    """Train (or resume) one run; returns the losses of this invocation and the offline metrics."""
    setup = startup.open_run(cfg)
    start = startup.start_model(setup)
    data, requested, resolved = startup.make_data(setup, start)
    setup = replace(setup, cfg=resolved)
    # Constant predictors fitted on the training actions: the offline metrics are reported beside them.
    baselines = (fit_shards(setup.train_path, start.action_tok, list(data.sources.counts))
                 if resolved.stage == "instruct" and setup.accelerator.is_main_process else None)

    # Every option has been checked (model, subsets, data): only now does the run directory appear.
    if setup.accelerator.is_main_process and not resolved.resume:
        startup.create_run(resolved, setup.train_set.fingerprint, requested.defaults_used())
    setup.accelerator.wait_for_everyone()

    r = _Run(setup, start, data, startup.make_optim(setup, start, data), baselines)
    state = start.state
    result = TrainResult(setup.run, state["step"], notes=list(data.sources.notes),
                         subset_draws=data.stream.tally(state["draws"], data.total_draws))
    result.step = _steps(r, result, on_step)
    if (setup.accelerator.is_main_process and resolved.stage == "instruct" and setup.val_path is not None
            and resolved.eval_items):
        result.eval = _final_eval(r, result.step)
    setup.accelerator.wait_for_everyone()
    return result


def _steps(r: _Run, result: TrainResult, on_step: StepHook | None) -> int:
    """The step loop to --max-steps: metrics lines, the step hook, checkpoints; returns the last step."""
    cfg, accelerator, opt = r.setup.cfg, r.setup.accelerator, r.opt
    step = r.start.state["step"]
    window: list[dict] = []
    micro: list[tuple[float, int, int]] = []
    t_last = time.perf_counter()
    for batch in opt.loader:
        grad_norm = _micro_step(r, batch, micro)
        if not accelerator.sync_gradients:
            continue
        opt.scheduler.step()
        step += 1
        now = time.perf_counter()
        stats = _reduce(accelerator, micro)
        micro.clear()
        stats.update(step=step, lr=opt.scheduler.get_last_lr()[0],
                     samples_per_s=r.data.per_step / max(now - t_last, 1e-9),
                     grad_norm=None if grad_norm is None else float(grad_norm))
        t_last = now
        result.losses.append(stats["loss"])
        window.append(stats)
        if accelerator.is_main_process:
            if step % cfg.log_every == 0 or step == cfg.max_steps:
                _log(r.setup.run, _summarise(window))
                window.clear()
            if on_step:
                on_step({**stats, "max_steps": cfg.max_steps})
        if step % cfg.save_every == 0 or step == cfg.max_steps:
            _save(r, step)
    return step


def _micro_step(r: _Run, batch: dict, micro: list[tuple[float, int, int]]) -> object | None:
    """Forward, backward and (on the accumulation boundary) clip and step; returns the gradient norm if clipped."""
    accelerator, opt, cfg = r.setup.accelerator, r.opt, r.setup.cfg
    with accelerator.accumulate(opt.model):
        out = opt.model(**batch)
        accelerator.backward(out.loss)
        micro.append(_micro_stats(out, batch))
        grad_norm = None
        if accelerator.sync_gradients and cfg.max_grad_norm > 0:
            grad_norm = accelerator.clip_grad_norm_(opt.model.parameters(), cfg.max_grad_norm)
        opt.optimizer.step()
        opt.optimizer.zero_grad(set_to_none=True)
    return grad_norm


def _save(r: _Run, step: int) -> None:
    """Write the checkpoint of this step (main process, after every process reaches it) and prune old ones."""
    import torch

    s, start, opt = r.setup, r.start, r.opt
    s.accelerator.wait_for_everyone()
    if not s.accelerator.is_main_process:
        return
    final = checkpoint.checkpoint_dir(s.run, step)
    tmp = final.with_name(final.name + TMP_SUFFIX)
    tmp.mkdir(parents=True, exist_ok=True)
    models.save(models.Loaded(s.accelerator.unwrap_model(opt.model), start.loaded.processor), tmp)
    if start.action_tok is not None:
        start.action_tok.save(tmp / checkpoint.ACTION_TOKENIZER)
    if r.baselines is not None:
        write_json(tmp / BASELINES_JSON, r.baselines)
    torch.save(opt.optimizer.state_dict(), tmp / checkpoint.OPTIMIZER)
    torch.save(opt.scheduler.state_dict(), tmp / checkpoint.SCHEDULER)
    torch.save(startup.rng_state(), tmp / checkpoint.RNG)
    write_json(tmp / checkpoint.TRAINER_STATE, {
        "step": step, "draws": step * r.data.per_step, "stage": s.cfg.stage, "fingerprint": s.train_set.fingerprint,
        "prompt_style": start.encoder.format.style, "sample_options": _options(r).__dict__,
        "subsets": sorted(r.data.sources.counts), "config": s.cfg.to_dict()})
    commit(tmp, final)  # a crash leaves only the .tmp folder
    checkpoint.prune(s.run, s.cfg.keep_checkpoints)


def _options(r: _Run):
    """The sample options the run's examples are built with (cameras resolved against the training shards)."""
    return r.data.shard.options if r.data.shard is not None else sample_options(r.setup.cfg, r.setup.spec)


def _final_eval(r: _Run, step: int) -> dict:
    """Offline metrics on the validation shards (main process): written to eval.json and one metrics line."""
    import oe_data.shards
    from oe_train.data import ShardExamples
    from oe_train.evaluate import evaluate, held_out_examples

    s, start, cfg = r.setup, r.start, r.setup.cfg
    val = ShardExamples(s.val_path, [x for x in r.data.shard.subsets if x in oe_data.shards.open(s.val_path).subsets],
                        start.action_tok, _options(r))
    report = evaluate(s.accelerator.unwrap_model(r.opt.model), start.encoder, start.action_tok,
                      held_out_examples(val, cfg.eval_items), batch_size=cfg.batch_size,
                      baselines=r.baselines["actions"])
    report["baselines_fitted_on"] = r.baselines["fitted_on"]
    report["shards"] = str(s.val_path)
    report["step"] = step
    write_json(s.run / checkpoint.EVAL_JSON, report)
    _log(s.run, {"step": step, "split": "validation",
                 **{k: v for k, v in report["overall"].items() if k not in ("baselines", "beats")}})
    return report


def _log(run: Path, row: dict) -> None:
    """Append one metrics line (opened per line: nothing is left open if the run is interrupted)."""
    with open(run / checkpoint.METRICS, "a") as f:
        f.write(json.dumps(row) + "\n")


def _micro_stats(out, batch: dict) -> tuple[float, int, int]:
    """(loss, correct, tokens) of one micro-batch: next-token accuracy over the labelled tokens."""
    import torch

    with torch.no_grad():
        labels = batch["labels"][:, 1:]
        pred = out.logits[:, :-1].argmax(-1)
        keep = labels != -100
        return float(out.loss.detach()), int(((pred == labels) & keep).sum()), int(keep.sum())


def _reduce(accelerator, micro: list[tuple[float, int, int]]) -> dict:
    import torch

    loss = sum(m[0] for m in micro) / len(micro)
    if accelerator.num_processes > 1:
        t = torch.tensor([loss, sum(m[1] for m in micro), sum(m[2] for m in micro)], device=accelerator.device)
        t = accelerator.reduce(t, reduction="sum")
        return {"loss": float(t[0]) / accelerator.num_processes, "token_acc": float(t[1] / max(t[2], 1))}
    return {"loss": loss, "token_acc": sum(m[1] for m in micro) / max(sum(m[2] for m in micro), 1)}


def _summarise(window: list[dict]) -> dict:
    """One metrics line for the steps since the last one (loss and accuracy averaged)."""
    last = window[-1]
    return {"step": last["step"], "split": "train", "loss": float(np.mean([w["loss"] for w in window])),
            "token_acc": float(np.mean([w["token_acc"] for w in window])), "lr": last["lr"],
            "grad_norm": last["grad_norm"], "samples_per_s": float(np.mean([w["samples_per_s"] for w in window]))}
