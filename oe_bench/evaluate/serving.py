"""A model policy served apart from the envs over the oe-vla policy protocol, batching every env worker's act calls.

Loaded once (on a GPU when there is one), in a local process or in a Ray actor.
"""

from __future__ import annotations

import multiprocessing as mp
from contextlib import contextmanager
from typing import Iterator

from oe_bench.evaluate.executors import unwrap
from oe_data.errors import ConfigError, OEError


def _serve_main(factory, max_batch: int, conn) -> None:
    from oe_bench.evaluate.protocol import PolicyServer

    try:
        server = PolicyServer(factory(), max_batch=max_batch)
    except OEError as exc:
        conn.send(("error", exc))
        return
    conn.send(("ok", server.url))
    server.serve_forever()


@contextmanager
def local_policy_server(factory, max_batch: int) -> Iterator[str]:
    """The model loaded once in its own process, served over the protocol on localhost; yields its URL."""
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_serve_main, args=(factory, max_batch, child), daemon=True)
    proc.start()
    try:
        while not parent.poll(0.2):
            if not proc.is_alive():
                raise ConfigError(f"the policy server process exited (code {proc.exitcode}) before serving")
        yield unwrap(parent.recv())
    finally:
        proc.terminate()
        proc.join(10)


class _PolicyActor:
    def __init__(self, factory, max_batch: int):
        self.factory, self.max_batch, self.server = factory, max_batch, None

    def start(self) -> tuple[str, object]:
        import ray

        from oe_bench.evaluate.protocol import PolicyServer

        try:
            self.server = PolicyServer(self.factory(), host="0.0.0.0", max_batch=self.max_batch).start()
        except OEError as exc:
            return "error", exc
        port = self.server.url.rsplit(":", 1)[1]
        return "ok", f"http://{ray.util.get_node_ip_address()}:{port}"


@contextmanager
def ray_policy_server(ray, factory, max_batch: int) -> Iterator[str]:
    """The model in one Ray actor (on a GPU when the cluster has one), served over the same protocol."""
    gpus = 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
    # It reserves no CPU, so it can never wait behind the env actors for a core.
    actor = ray.remote(num_cpus=0, num_gpus=gpus)(_PolicyActor).remote(factory, max_batch)
    try:
        yield unwrap(ray.get(actor.start.remote()))
    finally:
        ray.kill(actor)
