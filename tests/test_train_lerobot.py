"""oe-train on a LeRobot dataset written by LeRobot itself: converted, trained (tiny model, a few steps), and
OEVLAPolicy.act giving (5, action_dim) in the dataset's units."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
pytest.importorskip("av")  # the `lerobot` extra

from fixtures import LEROBOT_WRITTEN  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import convert  # noqa: E402
from oe_data.sources.lerobot import LeRobotSource  # noqa: E402
from oe_train import OEVLAPolicy, checkpoint  # noqa: E402
from oe_train.action_tokenizer import N_BINS  # noqa: E402
from oe_train.data import ShardExamples  # noqa: E402
from oe_train.loop import train  # noqa: E402
from tests.factories import overfit_config  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")
WRITTEN = LEROBOT_WRITTEN / "video"
CAMERAS = ("observation.images.front", "observation.images.wrist")


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot") / "shards"
    convert(WRITTEN, out, ConvertConfig(subsets=("lang", "vdl"), fractions={"lang": 1.0, "vdl": 1.0}, vdl_frames=4))
    return out


@pytest.fixture(scope="module")
def run(shards, tmp_path_factory) -> Path:
    """The tiny model overfitted on one lang item, with every camera of the dataset (the default)."""
    out = tmp_path_factory.mktemp("lerobot-run") / "run"
    result = train(overfit_config(shards, out, subsets="lang=1", max_steps=60))
    assert np.mean(result.losses[-5:]) < 0.1 * np.mean(result.losses[:5])
    return out


def test_the_run_follows_the_datasets_action_and_cameras(run, shards):
    stats = json.loads((shards / "manifest.json").read_text())["stats"]["action"]
    saved = json.loads((checkpoint.latest(run) / checkpoint.ACTION_TOKENIZER).read_text())
    assert saved["action"] == "action" and saved["source"] == "stats:action"
    assert saved["low"] == stats["min"] and saved["high"] == stats["max"] and len(saved["low"]) == 4
    policy = OEVLAPolicy.load(run)
    assert policy.action_dim == 4 and policy.cameras == CAMERAS


def test_act_gives_five_actions_in_the_datasets_units(run, shards):
    policy = OEVLAPolicy.load(run)
    examples = ShardExamples(shards, ["lang"], policy.action_tokenizer, policy.options)
    row, t = examples.locate("lang", 0)
    source = LeRobotSource(WRITTEN)
    frame = source.read(t, CAMERAS + ("action",))  # the observation as LeRobot stores it
    instruction = [seg.text for seg in examples.ds.sample("lang", row).instruction]
    example = examples.example("lang", 0)
    episode_end = source.episode_of(t).end
    target = [source.read(f, ("action",))["action"] for f in range(t, min(t + 5, episode_end + 1))]
    np.testing.assert_array_equal(example.meta["actions"][: len(target)], np.stack(target))  # stored = LeRobot's
    np.testing.assert_array_equal(example.meta["actions"][0], frame["action"])
    actions = policy.act({c: frame[c] for c in CAMERAS}, instruction)
    assert actions.shape == (5, 4) and actions.dtype == np.float64
    tok = policy.action_tokenizer
    half_bin = (np.array(tok.high) - np.array(tok.low)) / N_BINS / 2
    real = example.meta["action_mask"]
    # Overfitted: the learnt chunk decodes to the item's own actions within half a bin (JPEG frames in training vs
    # the source's decode here differ slightly, so the check is on the trained item's first action only).
    assert (np.abs(actions[0] - example.meta["actions"][0]) <= half_bin + 1e-9).all() and real[0]
