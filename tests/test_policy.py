"""OEVLAPolicy: load a run, act on raw observations and interleaved instructions, reproduce what it learned."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

from oe_data.errors import ConfigError
from oe_train import OEVLAPolicy, checkpoint
from oe_train.data import ShardExamples
from oe_train.loop import train
from tests.factories import overfit_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def shards(fixture_shards):
    return fixture_shards


@pytest.fixture(scope="module")
def run(shards, tmp_path_factory):
    """The tiny model overfitted on one VOS (or lang) item: the policy must give its actions back."""
    subset = "vos" if "vos" in json.loads((shards / "training" / "manifest.json").read_text())["counts"]["samples"] else "lang"
    out = tmp_path_factory.mktemp("policy") / "run"
    train(overfit_config(shards / "training", out, subsets=f"{subset}=1", max_steps=100))
    return out, subset


def raw_inputs(shards, subset: str, item: int):
    """The item's observation and instruction as the evaluator would pass them (raw arrays and strings)."""
    from oe_train.action_tokenizer import ActionTokenizer

    # Only the raw actions of the example are used: the policy's own tokenizer encodes them below.
    ex_source = ShardExamples(shards / "training", [subset], ActionTokenizer.unit(list(range(256))))
    row, t = ex_source.locate(subset, item)
    ds = ex_source.ds
    frame = ds.frame(t)
    instruction = []
    for seg in ds.sample(subset, row).instruction:
        if seg.text is not None:
            instruction.append(seg.text)
        elif seg.image is not None:
            instruction.append(seg.image)  # encoded bytes are accepted too
        else:
            instruction.append(ds.frame(seg.frame).rgb_static)
    return {"rgb_static": frame.rgb_static, "rgb_gripper": frame.rgb_gripper}, instruction, ex_source.example(subset, item)


def test_act_reproduces_the_overfitted_chunk(run, shards):
    out, subset = run
    policy = OEVLAPolicy.load(out)
    obs, instruction, example = raw_inputs(shards, subset, 0)
    tokens = policy.act_tokens(obs, instruction)
    assert tokens.shape == (5, 7)
    assert set(tokens.ravel().tolist()) <= set(policy.action_tokenizer.token_ids)  # generation stays in the action vocab
    expected = policy.action_tokenizer.encode(example.meta["actions"])
    real = example.meta["action_mask"]
    np.testing.assert_array_equal(tokens[real], expected[real])
    actions = policy.act(obs, instruction)
    assert actions.shape == (5, 7) and actions.dtype == np.float64
    half_bin = (np.array(policy.action_tokenizer.high) - np.array(policy.action_tokenizer.low)) / 256 / 2
    err = np.abs(actions - example.meta["actions"])[real]
    assert (err[:, :6] <= half_bin[:6] + 1e-9).all()
    assert (actions[:, 6] == example.meta["actions"][:, 6]).all()  # gripper exactly ±1


def test_reloaded_checkpoint_gives_the_same_actions(run, shards):
    out, subset = run
    obs, instruction, _ = raw_inputs(shards, subset, 3)
    a = OEVLAPolicy.load(out).act(obs, instruction)
    b = OEVLAPolicy.load(checkpoint.latest(out)).act(obs, instruction)
    np.testing.assert_array_equal(a, b)
    # A different instruction or observation is a different prompt (the policy does not ignore its inputs).
    policy = OEVLAPolicy.load(out)
    noisy = {k: np.random.default_rng(0).integers(0, 255, v.shape, dtype=np.uint8) for k, v in obs.items()}
    tokens = policy.act_tokens(noisy, ["go push the pink block right"])
    assert set(tokens.ravel().tolist()) <= set(policy.action_tokenizer.token_ids)


def test_act_batch_matches_act(run, shards):
    out, subset = run
    policy = OEVLAPolicy.load(out)
    pairs = [raw_inputs(shards, subset, i)[:2] for i in (0, 5)]
    pairs.append(({k: v[::-1].copy() for k, v in pairs[0][0].items()}, ["a much longer instruction " * 3]))
    batch = policy.act_batch([o for o, _ in pairs], [i for _, i in pairs])
    assert len(batch) == 3
    for (o, i), a in zip(pairs, batch):
        np.testing.assert_array_equal(a, policy.act(o, i))  # left padding does not change the answer


def test_bad_inputs(run, tmp_path):
    out, _ = run
    policy = OEVLAPolicy.load(out)
    with pytest.raises(ConfigError, match="rgb_gripper"):
        policy.act({"rgb_static": np.zeros((200, 200, 3), np.uint8)}, ["x"])
    with pytest.raises(ConfigError, match="does not exist"):
        OEVLAPolicy.load(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="holds no checkpoint"):
        OEVLAPolicy.load(tmp_path / "empty")
    # A stage-1 (grounding) checkpoint has no action tokenizer and cannot act.
    fake = tmp_path / "g"
    fake.mkdir()
    (fake / checkpoint.TRAINER_STATE).write_text(json.dumps({"step": 1, "stage": "grounding"}))
    with pytest.raises(ConfigError, match="does not act"):
        OEVLAPolicy.load(fake)
