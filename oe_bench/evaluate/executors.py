"""What an eval worker does: one env and one policy per worker, kept for every sequence it runs; the workers are
those of oe_data/executors.py (in this process, a spawn process pool, or Ray actors)."""

from __future__ import annotations

import statistics
import time
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Iterable, Iterator

from oe_bench.evaluate import report as reports
from oe_bench.evaluate.observation import LazyObservation
from oe_bench.evaluate.policy import action_space_of, as_chunk
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, run_sequence, start_subtask
from oe_bench.evaluate.video import VideoRecorder, video_name
from oe_data.errors import OEError
from oe_data.executors import make_executor


# -- one env worker: the same class in-process, in a pool process and as a Ray actor -----------------------------


class EnvWorker:
    """Owns one env and one policy, built on first use (pybullet allows one env per process)."""

    def __init__(self, env_factory, policy_factory, rollout: RolloutConfig, video_dir: str | None = None,
                 video_format: str = "mp4"):
        self.env_factory, self.policy_factory = env_factory, policy_factory
        self.rollout, self.video_dir, self.video_format = rollout, video_dir, video_format
        self.env = self.oracle = self.policy = None

    def _build(self) -> None:
        if self.env is None:
            self.policy = self.policy_factory()
            self.env, self.oracle = self.env_factory(action_space_of(self.policy))

    def warm(self) -> tuple[str, object]:
        """Build the env and the policy now (workers start together, and a bad setting fails before any rollout)."""
        try:
            self._build()
            return "ok", None
        except OEError as exc:
            return "error", exc

    def run(self, seq: SequenceSpec, record: bool = False) -> tuple[str, object]:
        """("ok", result dict) or ("error", OEError): a user error crosses process boundaries intact."""
        try:
            self._build()
            recorder = None
            if record and self.video_dir:
                path = Path(self.video_dir) / video_name(seq.subset, seq.sequence_id, self.video_format)
                recorder = VideoRecorder(path, f"{reports.display(seq.subset)} #{seq.sequence_id}", seq.tasks,
                                         self.video_format)
            try:
                result = run_sequence(self.env, self.oracle, self.policy, seq, self.rollout, recorder)
            except BaseException:
                if recorder is not None:
                    recorder.abort()
                raise
            if recorder is not None:
                recorder.close()
            return "ok", result.to_dict()
        except OEError as exc:
            return "error", exc

    def calibrate(self, seq: SequenceSpec, steps: int) -> tuple[str, object]:
        """Median times of a reset, a policy call (rendering what it reads) and an env step with its oracle check, on
        `seq`'s first subtask, rendering as the rollout does."""
        try:
            self._build()
            sub = seq.subtasks[0]
            every = self.rollout.render_every_step
            t = time.perf_counter()
            self.env.reset(seq.robot_obs, seq.scene_obs)
            reset_s = time.perf_counter() - t
            state = self.env.get_obs(every)
            start_subtask(self.policy, sub)
            start = self.env.get_info()
            acts, chunk = [], None
            for _ in range(3):
                obs = LazyObservation(state, self.env.get_obs, rendered=every)
                t = time.perf_counter()
                chunk = as_chunk(self.policy.act(obs, list(sub.instruction)), f"calibration on {seq.subset} "
                                 f"sequence {seq.sequence_id}")
                acts.append(time.perf_counter() - t)
            per_call = min(self.rollout.execute_steps or len(chunk), len(chunk))
            step_times = []
            for k in range(steps):
                t = time.perf_counter()
                self.env.step(chunk[k % len(chunk)], every)
                self.oracle.get_task_info_for_set(start, self.env.get_info(), {sub.task})
                step_times.append(time.perf_counter() - t)
            return "ok", {"reset_s": reset_s, "act_s": statistics.median(acts),
                          "step_s": statistics.median(step_times) if step_times else 0.0, "steps_per_call": per_call}
        except OEError as exc:
            return "error", exc

    def close(self) -> None:
        for part in (self.policy, self.env):  # an HTTP policy holds a kept-alive connection
            close = getattr(part, "close", None)
            if close is not None:
                close()


def unwrap(reply: tuple[str, object]):
    status, value = reply
    if status == "error":
        raise value
    return value


# -- jobs on the one executor abstraction (oe_data/executors.py): each worker's state is its EnvWorker -------------


def make_worker(worker_args: tuple) -> EnvWorker:
    """The state of one executor worker: an EnvWorker with its env and policy built (a bad setting fails here)."""
    worker = EnvWorker(*worker_args)
    unwrap(worker.warm())
    return worker


def run_item(worker: EnvWorker, item: tuple[SequenceSpec, bool]) -> dict:
    """One sequence rolled out by this worker's env: its result dict."""
    return unwrap(worker.run(*item))


def calibrate(worker: EnvWorker, seq: SequenceSpec, steps: int) -> dict:
    return unwrap(worker.calibrate(seq, steps))


@contextmanager
def env_workers(worker_args: tuple, kind: str, workers: int, address: str | None) -> Iterator:
    """The executor whose workers each own one env: in this process for one local worker, else a spawn process
    pool or one Ray actor each. Every worker builds its env and policy before the first sequence is handed out."""
    with make_executor(kind, workers, address, state=partial(make_worker, worker_args)) as executor:
        executor.warm()
        yield executor


def results(executor, items: Iterable[tuple[SequenceSpec, bool]]) -> Iterator[dict]:
    """Result dicts as sequences finish (in any order); the caller merges them in sequence order."""
    for _item, result in executor.map_unordered(run_item, items):
        yield result
