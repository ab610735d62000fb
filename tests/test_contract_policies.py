"""Every kind of `--policy` (parse_policy's specs: replay, replay:rel, a run directory, an http:// server) against
one contract on a stand-in observation: (T, 7) finite actions in a known action space, the same answer after
reset() and from a second policy of the same factory. The run is a tiny OE-VLA trained 2 steps on the fixture."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

from oe_bench.evaluate.oevla import load_run_policy
from oe_bench.evaluate.policy import ACTION_DIM, ACTION_SPACES, action_space_of, as_chunk, parse_policy
from oe_bench.evaluate.protocol import PolicyServer
from oe_bench.evaluate.rollout import SubtaskSpec
from oe_bench.evaluate.standin import StandInEnv
from oe_data.sources.calvin import CalvinSplit

from tests.conftest import FIXTURE

KINDS = ("replay", "replay:rel", "run", "http")
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run_dir(fixture_shards, tmp_path_factory):
    from oe_train.config import TrainConfig
    from oe_train.loop import train

    out = tmp_path_factory.mktemp("policy-contract") / "run"
    train(TrainConfig(shards=str(fixture_shards / "training"), out=str(out), max_steps=2, batch_size=2,
                      num_workers=0, save_every=1000, eval_items=1))
    return out


@pytest.fixture(scope="module")
def factories(run_dir):
    """kind -> its policy factory, as `oe-bench eval --policy SPEC` builds it (the http one served from here)."""
    server = PolicyServer(load_run_policy(str(run_dir), "cpu")).start()
    yield {"replay": parse_policy("replay"), "replay:rel": parse_policy("replay:rel"),
           "run": parse_policy(str(run_dir), "cpu"), "http": parse_policy(server.url)}
    server.close()


@pytest.fixture(scope="module")
def subtask():
    """A fixture window as a subtask: its sentence as the instruction, its recorded actions as the demo."""
    split = CalvinSplit(FIXTURE / "validation")
    w = split.windows[0]
    demo = np.stack([split.read(f, ("actions",))["actions"] for f in range(w.start, w.end + 1)])
    return SubtaskSpec(w.task, (w.text,), demo)


def observation(t: int = 3) -> dict:
    env = StandInEnv()
    env.reset(np.zeros(15), np.zeros(24))
    for _ in range(t):
        env.step(np.full(ACTION_DIM, 0.5))
    return env.get_obs(render=True)


def first_chunks(policy, subtask, n: int = 2) -> list[np.ndarray]:
    if hasattr(policy, "prepare"):
        policy.prepare(subtask)
    policy.reset()
    return [as_chunk(policy.act(observation(i), list(subtask.instruction)), f"{subtask.task} step {i}")
            for i in range(n)]


@pytest.mark.parametrize("kind", KINDS)
def test_every_policy_kind_keeps_the_contract(kind, factories, subtask):
    policy = factories[kind]()
    assert action_space_of(policy) in ACTION_SPACES
    chunks = first_chunks(policy, subtask)
    for chunk in chunks:
        assert chunk.ndim == 2 and chunk.shape[0] >= 1 and chunk.shape[1] == ACTION_DIM and np.isfinite(chunk).all()
    again = first_chunks(policy, subtask)  # reset() starts the subtask over
    second = first_chunks(factories[kind](), subtask)  # and a second policy of the factory answers the same
    for a, b, c in zip(chunks, again, second):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


def test_the_kinds_answer_as_they_should(factories, subtask):
    """Replay gives the recorded actions; the model policies (in process and served) give the same chunk."""
    abs_chunk = first_chunks(factories["replay"](), subtask, 1)[0]
    np.testing.assert_array_equal(abs_chunk, subtask.demo[:1])
    rel = first_chunks(factories["replay:rel"](), subtask, 1)[0]
    assert factories["replay:rel"]().action_space == "rel" and rel.shape == (1, ACTION_DIM)
    run, http = (first_chunks(factories[k](), subtask, 1)[0] for k in ("run", "http"))
    assert run.shape == (5, ACTION_DIM) and set(np.unique(run[:, 6])) <= {-1.0, 1.0}
    np.testing.assert_array_equal(run, http)
