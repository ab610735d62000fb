"""Where jobs run: in this process, a local process pool, or Ray. Output never depends on which.

One abstraction for convert, `oe-bench build` and `oe-bench eval`. Every executor has
- `call(fn, *args, gpus=0.0)`: one task (on Ray, on a node with `gpus` free GPUs);
- `map_unordered(fn, items)`: (item, result) pairs as jobs finish, at most 2 x workers in flight (bounded memory);
- `map(fn, items)`: the results in the items' order, with the same bound;
- `warm()`: start every worker now (and build its state), so that a bad setting fails before any job.
With `state` (a picklable factory), each worker builds the value once, on first use, and keeps it for every job
it runs: jobs are then called as fn(value, *args). That is how an eval worker keeps its env (pybullet allows one
per process) and a build worker its prepared kit. Pool workers die with the driver (oe_data/lifetime.py) and
relay progress to it (oe_data/progress.py); on Ray, stateful workers are actors.
"""

from __future__ import annotations

import itertools
import os
import socket
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import ExitStack, contextmanager
from typing import Any, Callable, Iterable, Iterator

import multiprocessing as mp

from oe_data.errors import ConfigError, OEError
from oe_data.lifetime import die_with_parent
from oe_data.progress import forward, relayed

EXECUTORS = ("local", "ray")
Factory = Callable[[], Any]


class Given:
    """A factory that returns a value built in the driver (pickled once per worker): `state=Given(kit)`."""

    def __init__(self, value: Any):
        self.value = value

    def __call__(self) -> Any:
        return self.value


# -- in a worker process ---------------------------------------------------------------------------------------


_FACTORY: Factory | None = None
_STATE: Any = None
_BUILT = False


def _init_worker(driver_pid: int | None = None, progress_queue=None, factory: Factory | None = None,
                 forked: bool = False) -> None:
    global _FACTORY, _STATE, _BUILT
    if driver_pid is not None:
        die_with_parent(driver_pid)  # a killed driver must not leave its workers running
    if progress_queue is not None:
        forward(progress_queue)  # frames done inside jobs reach the driver's progress bar as they happen
    _FACTORY, _STATE, _BUILT = factory, None, False
    if forked:
        return  # a forked copy must not touch the thread pools it inherited (OpenCV's deadlocks on it)
    # One job per core: keep libraries from spawning their own thread pools inside each worker.
    # torch (detectors, model policies) reads these when it is first imported;
    # importing it here would cost seconds per worker for jobs that never need it.
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    import cv2

    cv2.setNumThreads(1)


def _worker_state() -> Any:
    """This worker's state, built by its factory on first use (a failed build is tried again by the next job)."""
    global _STATE, _BUILT
    if not _BUILT:
        _STATE, _BUILT = _FACTORY(), True
    return _STATE


def _with_state(fn: Callable, *args):
    return fn(_worker_state(), *args)


def _touch(state: Any, _item: Any = None) -> None:
    """A job that only makes sure the worker's state is built."""


# -- the executors -----------------------------------------------------------------------------------------------


def bounded_map(submit: Callable, wait_some: Callable, result: Callable, items: Iterable, window: int,
                ordered: bool = False) -> Iterator:
    """Keep at most `window` items in flight or waiting to be yielded; yield (item, result) as they finish, or in
    the items' order (`ordered`: a finished item waits for those before it, and counts against the window)."""
    numbered = enumerate(items)
    running: dict = {}
    finished: dict[int, tuple] = {}
    following = 0  # the next index an ordered map yields
    while True:
        for index, item in itertools.islice(numbered, window - len(running) - len(finished)):
            running[submit(item)] = (index, item)
        if not running:
            return
        for handle in wait_some(list(running)):
            index, item = running.pop(handle)
            finished[index] = (item, result(handle))
        if not ordered:
            yield from finished.values()
            finished.clear()
        while following in finished:
            yield finished.pop(following)
            following += 1


class SerialExecutor:
    """Every job in this process, one after the other; a state is built once, here."""

    def __init__(self, state: Factory | None = None):
        self.factory, self.workers = state, 1
        self._state, self._built = None, False

    def _args(self, args: tuple) -> tuple:
        if self.factory is None:
            return args
        if not self._built:
            self._state, self._built = self.factory(), True
        return (self._state, *args)

    def call(self, fn: Callable, *args, gpus: float = 0.0):
        """Run one task here (a local run has no GPU placement)."""
        return fn(*self._args(args))

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator:
        for item in items:
            yield item, fn(*self._args((item,)))

    def map(self, fn: Callable, items: Iterable) -> Iterator:
        return (result for _item, result in self.map_unordered(fn, items))

    def warm(self) -> None:
        self._args(())

    def close(self) -> None:
        close = getattr(self._state, "close", None) if self._built and not isinstance(self.factory, Given) else None
        self._state, self._built = None, False
        if close is not None:
            close()  # what the factory built here (an env, a policy connection) goes with the executor


class _BoundedMaps:
    """map and map_unordered over an executor's `_bounded(fn, items, ordered)`."""

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator:
        return self._bounded(fn, items, False)

    def map(self, fn: Callable, items: Iterable) -> Iterator:
        return (result for _item, result in self._bounded(fn, items, True))


class PoolExecutor(_BoundedMaps, SerialExecutor):
    """A process pool with at most 2 x workers jobs in flight; each process builds its state once.

    Processes are spawned (a fresh interpreter) unless start="fork": then they begin as copies of the driver, with
    its state as it is (no pickling), which a state that cannot be rebuilt identically elsewhere needs.
    """

    def __init__(self, workers: int, state: Factory | None = None, start: str = "spawn"):
        context = mp.get_context(start)
        queue = context.Queue()
        self.factory, self.workers = state, workers
        self.pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                        initargs=(os.getpid(), queue, state, start == "fork"))
        self.window = 2 * workers
        self._relay = ExitStack()
        self._relay.enter_context(relayed(queue))

    def _submit(self, fn: Callable, *args):
        if self.factory is None:
            return self.pool.submit(fn, *args)
        return self.pool.submit(_with_state, fn, *args)

    def call(self, fn: Callable, *args, gpus: float = 0.0):
        return self._submit(fn, *args).result()

    def _bounded(self, fn: Callable, items: Iterable, ordered: bool) -> Iterator:
        return bounded_map(lambda item: self._submit(fn, item),
                           lambda futures: wait(futures, return_when=FIRST_COMPLETED)[0],
                           lambda future: future.result(), items, self.window, ordered)

    def warm(self) -> None:
        # The pool starts processes on demand: one job per worker, submitted together, starts them all at once.
        for future in [self._submit(_touch, None) for _ in range(self.workers)]:
            future.result()

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)
        self._relay.close()


class RayExecutor(_BoundedMaps):
    """The same jobs as Ray tasks, or (with a state) handed to one actor per worker; ray is imported only here."""

    def __init__(self, workers: int, address: str | None, state: Factory | None = None):
        self._session = ExitStack()
        self.ray = self._session.enter_context(ray_session(address, workers))
        self.window = 2 * max(workers, 1)
        self.workers, self.actors = workers, []
        if state is not None:
            # Actors beyond the cluster's CPUs would stay pending forever, and the jobs handed to them with them.
            self.workers = max(1, min(workers, int(self.ray.cluster_resources().get("CPU", workers))))
            actor = self.ray.remote(num_cpus=1)(_RayWorker)
            self.actors = [actor.remote(state) for _ in range(self.workers)]

    def call(self, fn: Callable, *args, gpus: float = 0.0):
        """Run one task on the cluster, on a node with `gpus` free GPUs when asked (detector inference)."""
        if self.actors:
            return _unwrap(self.ray.get(self.actors[0].run.remote(fn, *args)))
        return _unwrap(self.ray.get(self.ray.remote(num_cpus=1, num_gpus=gpus)(_run_in_ray).remote(fn, *args)))

    def _bounded(self, fn: Callable, items: Iterable, ordered: bool) -> Iterator:
        wait_one = lambda refs: self.ray.wait(refs, num_returns=1)[0]
        if not self.actors:
            remote = self.ray.remote(num_cpus=1)(_run_in_ray)
            return bounded_map(lambda item: remote.remote(fn, item), wait_one,
                               lambda ref: _unwrap(self.ray.get(ref)), items, self.window, ordered)
        idle, owner = list(self.actors), {}

        def submit(item):
            actor = idle.pop()
            ref = actor.run.remote(fn, item)
            owner[ref] = actor
            return ref

        def result(ref):
            idle.append(owner.pop(ref))
            return _unwrap(self.ray.get(ref))

        # One job per actor at a time: the window is the actor count, so a submit always finds an idle actor.
        return bounded_map(submit, wait_one, result, items, len(self.actors), ordered)

    def warm(self) -> None:
        for reply in self.ray.get([a.run.remote(_touch) for a in self.actors]):
            _unwrap(reply)

    def close(self) -> None:
        for actor in self.actors:
            self.ray.kill(actor)
        self.actors = []
        self._session.close()


class _RayWorker:
    """A Ray actor holding one worker state (built on first use) for every job it runs."""

    def __init__(self, factory: Factory):
        _init_worker(factory=factory)

    def run(self, fn: Callable, *args):
        return _reply(_with_state, fn, *args)


def _run_in_ray(fn: Callable, *args):
    _init_worker()
    return _reply(fn, *args)


def _reply(fn: Callable, *args) -> tuple[str, Any]:
    """("ok", fn(*args)), or ("error", the OEError): the one-line user error crosses the Ray boundary intact."""
    try:
        return "ok", fn(*args)
    except OEError as exc:
        return "error", exc


def _unwrap(reply: tuple[str, Any]) -> Any:
    status, value = reply
    if status == "error":
        raise value
    return value


@contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator[Any]:
    """Use the running Ray (or connect to `address`, failing fast when nothing answers); start a local instance only
    when neither exists, and shut down only what was started here. Yields the ray module."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray needs ray: pip install 'oe-vla[ray]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs = {"address": address} if address else {"num_cpus": num_cpus, "include_dashboard": False}
        if address:
            _check_reachable(address)  # ray.init would retry for minutes
        # Ray tries the GCS once a second for this many seconds (20 by default); a user's own setting wins.
        wait_s = os.environ.setdefault("RAY_gcs_server_port_wait_time_s", "5") if address else None
        try:
            ray.init(log_to_driver=False, **kwargs)
        except ConnectionError as exc:
            raise ConfigError(f"--ray-address {address}: {exc} (no Ray head answered within {wait_s} s); start the "
                              "cluster (ray start --head) or fix the address") from None
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _check_reachable(address: str, timeout: float = 3.0) -> None:
    """A HOST:PORT (or ray://HOST:PORT) address must accept a TCP connection within `timeout` seconds."""
    if address in ("auto", "local"):
        return
    host, _, port = address.split("://", 1)[-1].rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--ray-address '{address}' is not HOST:PORT (e.g. 10.0.0.1:6379) or auto")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(f"--ray-address {address}: cannot connect within {timeout:.0f} s ({reason}); start the cluster "
                          "(ray start --head) or fix the address") from None


def in_fresh_process(fn: Callable, *args):
    """fn(*args) in a newly spawned worker process (one that dies with the driver): nothing run here before affects it."""
    executor = PoolExecutor(1)
    try:
        return executor.call(fn, *args)
    finally:
        executor.close()


def check_options(kind: str, workers: int) -> None:
    """One-line errors for an unknown executor kind or a worker count below one."""
    if kind not in EXECUTORS:
        raise ConfigError(f"unknown executor '{kind}'; choose from {', '.join(EXECUTORS)}")
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")


@contextmanager
def make_executor(kind: str = "local", workers: int = 1, address: str | None = None, state: Factory | None = None,
                  start: str = "spawn") -> Iterator[SerialExecutor | PoolExecutor | RayExecutor]:
    """The executor for `kind` (local: in this process for one worker, else a process pool started by `start`;
    ray), closed after."""
    check_options(kind, workers)
    if kind == "ray":
        executor = RayExecutor(workers, address, state)
    elif workers == 1:
        executor = SerialExecutor(state)
    else:
        executor = PoolExecutor(workers, state, start)
    try:
        yield executor
    finally:
        executor.close()
