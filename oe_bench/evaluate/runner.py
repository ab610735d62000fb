"""Runs an evaluation: rollouts on one env per worker, results streamed to a resumable log, then the report.

Workers run in-process, in a process pool or as Ray actors; a model policy is served apart; results are merged in
sequence order; a time estimate comes before the run.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from oe_bench.evaluate import report as reports
from oe_bench.evaluate.calvin import CalvinEnvSpec, require_calvin_env, resolve_render, validation_dir
from oe_bench.evaluate.estimate import Estimate
from oe_bench.evaluate import executors as env_executors
from oe_bench.evaluate.inputs import Selection, load_inputs, parse_range
from oe_bench.evaluate.policy import HTTPFactory, ReplayFactory, is_servable, parse_policy
from oe_bench.evaluate.rollout import EP_LEN, HORIZON, RolloutConfig, SequenceResult, SequenceSpec
from oe_bench.evaluate.serving import local_policy_server, ray_policy_server
from oe_bench.evaluate.stats import average_length, chain_rates
from oe_bench.evaluate.video import FORMATS
from oe_data import outdir
from oe_data.errors import ConfigError
from oe_data.executors import check_options, ray_session
from oe_data.shards.files import write_text

RUN_JSON = "run.json"  # what this output folder evaluates: checked on --resume
LOG = "sequences.jsonl"  # one finished sequence per line, appended as results arrive (the resume point)
TIMING_JSON = "timing.json"  # wall time and throughput: kept apart so the report never depends on them
VIDEOS_DIR = "videos"

Progress = Callable[[str, dict], None]


@dataclass(frozen=True)
class RunOptions:
    workers: int = 1  # env workers (processes, or Ray actors): one CALVIN env each
    executor: str = "local"  # where env workers run: local (process pool) or ray
    # Address of a running Ray cluster, ray://... or host:port (with --executor ray; default: start a local one).
    ray_address: str | None = None
    resume: bool = False  # continue an interrupted evaluation in --out (keeps finished sequences)
    videos: int = 0  # record rollout videos of the first N sequences of each subset
    video_format: str = "mp4"  # video container: mp4 or gif
    calibrate_steps: int = 8  # env steps timed before the run for the time estimate; 0 skips it
    # Load the model once and serve it (batched) to every env worker (default: when there is more than one worker).
    serve_policy: bool | None = None
    max_batch: int = 32  # largest batch of concurrent act calls the policy server forms

    def __post_init__(self) -> None:
        check_options(self.executor, self.workers)
        if self.videos < 0:
            raise ConfigError(f"--videos must be >= 0, got {self.videos}")
        if self.video_format not in FORMATS:
            raise ConfigError(f"unknown video format '{self.video_format}'; choose {', '.join(FORMATS)}")


# -- the resumable log ---------------------------------------------------------------------------------------------


def read_log(path: Path) -> dict[tuple[str, int], SequenceResult]:
    """Finished sequences; a line cut short by an interruption is ignored (that sequence runs again)."""
    done: dict[tuple[str, int], SequenceResult] = {}
    if not path.is_file():
        return done
    for line in path.read_text().splitlines():
        try:
            r = SequenceResult.from_dict(json.loads(line))
        except (ValueError, KeyError, TypeError):
            continue
        done[r.key] = r
    return done


def _drop_partial_line(path: Path) -> None:
    """Cut a last line left half written by an interruption, so that appended lines start on their own line."""
    if not path.is_file():
        return
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


def _check_run(out: Path, identity: dict, resume: bool) -> None:
    """The folder's identity (run.json) on --resume, or a folder holding no earlier results; then run.json."""
    run_file, log = out / RUN_JSON, out / LOG
    if resume and run_file.is_file():
        before = outdir.read_identity(run_file, "run description")
        outdir.refuse_differences(outdir.identity_diff(before, identity), run_file, "this run")
        return
    if not resume and log.is_file() and log.stat().st_size:
        raise ConfigError("holds results of an earlier evaluation; pass --resume to continue it, or another --out",
                          out)
    out.mkdir(parents=True, exist_ok=True)
    _write_json(run_file, identity)


# -- the evaluation ------------------------------------------------------------------------------------------------


def run_evaluation(sequences: Sequence[SequenceSpec], subsets: Sequence[str], env_factory, policy_factory,
                   out: str | Path, rollout: RolloutConfig = RolloutConfig(), options: RunOptions = RunOptions(),
                   meta: dict | None = None, progress: Progress | None = None) -> dict:
    """Roll out every sequence not yet in OUT's log, then write the report (results.json / .md / .png)."""
    out = Path(out)
    emit = progress or (lambda event, data: None)
    report_meta = _report_meta(env_factory, policy_factory, rollout, meta)
    identity = {k: report_meta[k] for k in ("policy", "env", "protocol")}
    identity["source"] = report_meta["source"].get("fingerprint")
    _check_run(out, identity, options.resume)

    log_path = out / LOG
    _drop_partial_line(log_path)
    done = read_log(log_path) if options.resume else {}
    selected = {s.key for s in sequences}
    items = _todo(sequences, done, options.videos)
    totals = {t: sum(1 for s in sequences if s.subset == t) for t in subsets}
    lengths = {t: [r.completed for k, r in done.items() if k in selected and k[0] == t] for t in subsets}
    emit("plan", {"totals": totals, "done": {t: len(v) for t, v in lengths.items()}, "todo": len(items),
                  "lh": {t: chain_rates(v) for t, v in lengths.items()}})

    timing: dict = {"sequences_run": len(items), "workers": options.workers, "executor": options.executor,
                    "render_every_step": rollout.render_every_step}
    started = time.perf_counter()
    steps = 0
    if items:
        with ExitStack() as stack:
            executor, served = _open_executor(stack, env_factory, policy_factory, rollout, options, out)
            timing["policy_server"] = served
            timing["workers"] = executor.workers
            if options.calibrate_steps > 0:
                estimate = _estimate(executor, items, timing["workers"], rollout, options.calibrate_steps)
                timing["estimate"] = estimate.to_dict()
                emit("estimate", {"estimate": estimate, "text": estimate.text()})
            with open(log_path, "a") as log:
                for d in env_executors.results(executor, items):
                    log.write(json.dumps(d) + "\n")
                    log.flush()
                    os.fsync(log.fileno())
                    r = SequenceResult.from_dict(d)
                    done[r.key] = r
                    steps += r.env_steps
                    so_far = lengths[r.subset]
                    so_far.append(r.completed)
                    emit("sequence", {"subset": r.subset, "done": len(so_far), "total": totals[r.subset],
                                      "lh": chain_rates(so_far), "avg_len": average_length(so_far),
                                      "result": d})
    wall = time.perf_counter() - started
    timing.update({"wall_s": wall, "env_steps": steps, "steps_per_s": steps / wall if wall > 0 and steps else None})

    results = [r for k, r in done.items() if k in selected]
    report = reports.build_report(results, subsets, report_meta)
    paths = reports.write_report(out, report)
    _write_json(out / TIMING_JSON, timing)
    emit("done", {"paths": {k: str(v) for k, v in paths.items()}, "timing": timing})
    return report


def _report_meta(env_factory, policy_factory, rollout: RolloutConfig, meta: dict | None) -> dict:
    """What the report says it evaluated: the source, the policy, the env and the protocol."""
    policy_name = policy_factory.describe() if hasattr(policy_factory, "describe") else repr(policy_factory)
    env_info = env_factory.describe() if hasattr(env_factory, "describe") else {"env": repr(env_factory)}
    return {"source": dict(meta or {}), "policy": policy_name, "env": env_info,
            "protocol": {"max_steps": rollout.max_steps, "execute_steps": rollout.execute_steps, "horizon": HORIZON}}


def _todo(sequences: Sequence[SequenceSpec], done: dict, videos: int) -> list[tuple[SequenceSpec, bool]]:
    """(sequence, record a video) for each sequence not yet done; videos go to the first `videos` of each subset."""
    rank: dict[str, int] = {}
    items = []
    for seq in sequences:
        position = rank[seq.subset] = rank.get(seq.subset, -1) + 1  # position within its subset, in the given order
        if seq.key not in done:
            items.append((seq, position < videos))
    return items


def _estimate(executor, items: list, workers: int, rollout: RolloutConfig, calibrate_steps: int) -> Estimate:
    """The run's time, from a few env steps and policy calls timed on the first sequence."""
    cal = executor.call(env_executors.calibrate, items[0][0], calibrate_steps)
    subtasks = sum(len(seq.subtasks) for seq, _ in items) / len(items)
    return Estimate(len(items), workers, cal["step_s"], cal["act_s"], cal["steps_per_call"], cal["reset_s"],
                    rollout.max_steps, subtasks)


def _open_executor(stack: ExitStack, env_factory, policy_factory, rollout, options: RunOptions, out: Path):
    video_dir = str(out / VIDEOS_DIR) if options.videos else None
    serve = options.serve_policy
    if serve is None:
        serve = is_servable(policy_factory) and (options.workers > 1 or options.executor == "ray")
    elif serve and not is_servable(policy_factory):
        raise ConfigError("--serve-policy needs a model policy (a run directory); scripted and http policies "
                          "run as they are")
    url = None
    if serve:
        if options.executor == "ray":  # the model in one actor; the session stays open for the env actors
            ray = stack.enter_context(ray_session(options.ray_address, options.workers))
            url = stack.enter_context(ray_policy_server(ray, policy_factory, options.max_batch))
        else:
            url = stack.enter_context(local_policy_server(policy_factory, options.max_batch))
        policy_factory = HTTPFactory(url)
    args = (env_factory, policy_factory, rollout, video_dir, options.video_format)
    executor = stack.enter_context(env_executors.env_workers(args, options.executor, options.workers,
                                                             options.ray_address))
    return executor, url


def _write_json(path: Path, data: dict) -> None:
    write_text(path, json.dumps(data, indent=1, default=str) + "\n")


# -- from the command line's options ------------------------------------------------------------------------------


@dataclass(frozen=True)
class EvalConfig:
    # An OE-CALVIN suite folder (oe-bench build), or a CALVIN split / dataset root with --policy replay (its
    # annotated windows, replayed).
    suite: str
    # A trained run directory, http://host:port (any policy speaking the oe-vla policy protocol), or replay
    # (replay:rel).
    policy: str
    out: str  # results folder: results.json, results.md, results.png, videos/
    subsets: tuple[str, ...] | None = None  # comma-separated subsets to evaluate (default: all of the suite)
    sequences: str | None = None  # sequence ids START:STOP, e.g. 0:50 for a quick look
    limit: int | None = None  # at most this many sequences per subset
    max_steps: int = EP_LEN  # env steps per subtask (CALVIN: 360)
    # Actions of each predicted chunk executed before re-planning (default: the whole chunk).
    execute_steps: int | None = None
    render: str = "auto"  # renderer: egl (GPU), cpu (TinyRenderer) or auto; scores differ between the two
    # Render the cameras after every env step (the old, slower way; same results). Default: only when the policy reads
    # an image or a video frame is due.
    render_every_step: bool = False
    # CALVIN dataset whose validation/.hydra/merged_config.yaml builds the env (default: the suite's source).
    dataset: str | None = None
    device: str | None = None  # torch device of an in-process model policy (default: cuda if present)
    run: RunOptions = field(default_factory=RunOptions)  # how the evaluation runs: workers, executor, videos, resume

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ConfigError(f"--max-steps must be at least 1, got {self.max_steps}")
        if self.execute_steps is not None and self.execute_steps < 1:
            raise ConfigError(f"--execute-steps must be at least 1, got {self.execute_steps}")
        if self.limit is not None and self.limit < 0:
            raise ConfigError(f"--limit must be >= 0, got {self.limit}")


def make_env_factory(dataset: str | None, render: str) -> CalvinEnvSpec:
    require_calvin_env()  # the most basic problem first: without calvin_env nothing else matters
    if dataset is None:
        raise ConfigError("the suite does not say which CALVIN dataset it came from; pass --dataset CALVIN_ROOT")
    return CalvinEnvSpec(str(validation_dir(dataset)), resolve_render(render))


def evaluate(config: EvalConfig, progress: Progress | None = None) -> dict:
    """`oe-bench eval`: load the sequences, build the env spec and the policy factory, run, report."""
    factory = parse_policy(config.policy, config.device)
    start, stop = parse_range(config.sequences)
    selection = Selection(config.subsets, start, stop, config.limit)
    replay_key = "rel_actions" if factory == ReplayFactory("rel") else "actions"
    inputs = load_inputs(config.suite, selection, replay_key)
    if isinstance(factory, ReplayFactory) and inputs.meta.get("kind") != "calvin-split":
        raise ConfigError("--policy replay needs a CALVIN split (annotated windows with recorded actions) as SUITE",
                          config.suite)
    env_factory = make_env_factory(config.dataset or inputs.dataset, config.render)
    env_factory.check()
    rollout = RolloutConfig(config.max_steps, config.execute_steps, config.render_every_step)
    return run_evaluation(inputs.sequences, inputs.subsets, env_factory, factory, config.out, rollout, config.run,
                          inputs.meta, progress)
