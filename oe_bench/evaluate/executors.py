"""Where rollouts run: one env per worker, in this process, in a spawn process pool, or as Ray actors.
Each executor yields result dicts as sequences finish (in any order); the caller merges them in sequence order."""

from __future__ import annotations

import multiprocessing as mp
import os
import statistics
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from oe_bench.evaluate import report as reports
from oe_bench.evaluate.observation import LazyObservation
from oe_bench.evaluate.policy import action_space_of, as_chunk
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, run_sequence, start_subtask
from oe_bench.evaluate.video import VideoRecorder, video_name
from oe_data.errors import ConfigError, OEError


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


# -- executors: each yields result dicts as sequences finish ------------------------------------------------------


class InProcess:
    def __init__(self, worker_args: tuple):
        self.worker = EnvWorker(*worker_args)

    def calibrate(self, seq, steps):
        return unwrap(self.worker.calibrate(seq, steps))

    def run(self, items) -> Iterator[dict]:
        for seq, record in items:
            yield unwrap(self.worker.run(seq, record))

    def close(self):
        self.worker.close()


_POOL_WORKER: EnvWorker | None = None


def _pool_call(worker_args: tuple, method: str, *args):
    global _POOL_WORKER
    if _POOL_WORKER is None:
        _POOL_WORKER = EnvWorker(*worker_args)
    return getattr(_POOL_WORKER, method)(*args)


def _pool_init(driver: int) -> None:
    # A worker dies with its driver (SIGTERM or SIGKILL leave it no time to stop the pool): else each would idle on,
    # holding its env, since the pool's queues never tell a waiting worker that the other end is gone.
    threading.Thread(target=_exit_with, args=(driver,), daemon=True, name="exit-with-driver").start()
    # One env per core: keep numeric libraries from starting their own thread pools in every worker.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def _exit_with(driver: int, every_s: float = 0.5) -> None:
    while os.getppid() == driver:
        time.sleep(every_s)
    os._exit(1)


class Pool:
    """A spawn process pool; each process builds its env once and keeps it for every sequence it runs."""

    def __init__(self, worker_args: tuple, workers: int):
        self.args = worker_args
        self.workers = workers
        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_pool_init,
                                        initargs=(os.getpid(),))
        # The pool starts processes on demand; one warm-up per worker starts them all (and builds their envs) at once.
        for future in [self.pool.submit(_pool_call, self.args, "warm") for _ in range(workers)]:
            unwrap(future.result())

    def calibrate(self, seq, steps):
        return unwrap(self.pool.submit(_pool_call, self.args, "calibrate", seq, steps).result())

    def run(self, items) -> Iterator[dict]:
        items = iter(items)
        running = set()
        while True:
            while len(running) < 2 * self.workers:
                nxt = next(items, None)
                if nxt is None:
                    break
                running.add(self.pool.submit(_pool_call, self.args, "run", *nxt))
            if not running:
                return
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield unwrap(future.result())

    def close(self):
        self.pool.shutdown(cancel_futures=True)


class RayActors:
    """One env per Ray actor; sequences are handed to whichever actor is free (ray.util.ActorPool)."""

    def __init__(self, worker_args: tuple, workers: int):
        import ray
        from ray.util import ActorPool

        actor = ray.remote(num_cpus=1)(EnvWorker)
        self.ray = ray
        # Actors beyond the cluster's CPUs would stay pending forever, and the sequences handed to them with them.
        self.workers = max(1, min(workers, int(ray.cluster_resources().get("CPU", workers))))
        self.actors = [actor.remote(*worker_args) for _ in range(self.workers)]
        for reply in ray.get([a.warm.remote() for a in self.actors]):
            unwrap(reply)
        self.pool = ActorPool(self.actors)

    def calibrate(self, seq, steps):
        return unwrap(self.ray.get(self.actors[0].calibrate.remote(seq, steps)))

    def run(self, items) -> Iterator[dict]:
        for reply in self.pool.map_unordered(lambda a, item: a.run.remote(*item), list(items)):
            yield unwrap(reply)

    def close(self):
        for a in self.actors:
            self.ray.kill(a)


@contextmanager
def ray_session(address: str | None, num_cpus: int):
    """Use the running Ray (or connect to `address`); start a local instance only when neither exists."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray needs ray: pip install 'oe-vla[ray]'") from None
    started = False
    if not ray.is_initialized():
        kwargs = {"address": address} if address else {"num_cpus": num_cpus, "include_dashboard": False}
        ray.init(log_to_driver=False, **kwargs)
        started = True
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()
