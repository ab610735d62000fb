"""The trainer on actions and cameras that are not CALVIN's: the manifest's action vector and size, stats
normalisation in the dataset's units, chosen cameras, all the way to OEVLAPolicy.act."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

from tests.factories import overfit_config
from tests.generic_shards import convert_fixture, declare_action
from oe_data.errors import ConfigError
from oe_train import OEVLAPolicy, checkpoint
from oe_train.action_tokenizer import N_BINS, ActionTokenizer
from oe_train.config import TrainConfig
from oe_train.data import SampleOptions, ShardExamples
from oe_train.loop import train
from oe_train.spec import CALVIN_CAMERAS, binary_dims, dataset_spec

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def generic(tmp_path_factory):
    """The fixture converted (lang, vdl), its manifest declaring robot_obs (15 dims, no bounds) as the actions."""
    root = tmp_path_factory.mktemp("generic")
    return declare_action(convert_fixture(root / "calvin"), root / "generic")


def cfg(shards, out, **kw) -> TrainConfig:
    return overfit_config(shards, out, **{"cameras": "rgb_gripper", "subsets": "lang=1", "max_steps": 100, **kw})


@pytest.fixture(scope="module")
def run(generic, tmp_path_factory):
    """The tiny model overfitted on one lang item, seeing only the gripper camera."""
    out = tmp_path_factory.mktemp("generic-run") / "run"
    result = train(cfg(generic, out))
    assert np.mean(result.losses[-5:]) < 0.05 * np.mean(result.losses[:5])
    return out


def first_item(shards, policy: OEVLAPolicy):
    """Item 0 of lang (what overfit=1 trains on): raw observation, instruction, the example built from it, its frame
    and the shard set it is read from."""
    examples = ShardExamples(shards, ["lang"], policy.action_tokenizer, policy.options)
    row, t = examples.locate("lang", 0)
    frame = examples.ds.frame(t)
    instruction = [seg.text for seg in examples.ds.sample("lang", row).instruction]
    return {"rgb_gripper": frame.rgb_gripper}, instruction, examples.example("lang", 0), t, examples.ds


def test_the_checkpoint_records_the_action_vector_its_range_and_the_cameras(run, generic):
    stats = json.loads((generic / "manifest.json").read_text())["stats"]["robot_obs"]
    ckpt = checkpoint.latest(run)
    saved = json.loads((ckpt / checkpoint.ACTION_TOKENIZER).read_text())
    assert saved["action"] == "robot_obs" and saved["source"] == "stats:robot_obs"
    assert saved["low"] == stats["min"] and saved["high"] == stats["max"]  # 15 dims, metres and radians
    assert max(saved["high"]) > 1.0 and saved["binary_dims"] == [14]  # the gripper state (±1) is the last one
    assert checkpoint.read_state(ckpt)["sample_options"]["cameras"] == ["rgb_gripper"]
    policy = OEVLAPolicy.load(run)
    assert policy.cameras == ("rgb_gripper",) and policy.action_dim == 15


def test_act_gives_the_learnt_chunk_in_the_datasets_units(run, generic):
    policy = OEVLAPolicy.load(run)
    obs, instruction, example, t, ds = first_item(generic, policy)
    # The target is robot_obs of frames t..t+4, as stored.
    np.testing.assert_array_equal(example.meta["actions"], ds.vectors("robot_obs", t, t + 4))
    tokens = policy.act_tokens(obs, instruction)
    real = example.meta["action_mask"]
    np.testing.assert_array_equal(tokens[real], policy.action_tokenizer.encode(example.meta["actions"])[real])
    actions = policy.act(obs, instruction)
    assert actions.shape == (5, 15) and actions.dtype == np.float64
    tok = policy.action_tokenizer
    half_bin = (np.array(tok.high) - np.array(tok.low)) / N_BINS / 2
    err = np.abs(actions - example.meta["actions"])[real]
    assert (err[:, :14] <= half_bin[:14] + 1e-9).all()
    np.testing.assert_array_equal(actions[real, 14], example.meta["actions"][real, 14])  # exactly ±1


def test_the_observation_must_hold_the_trained_camera(run):
    policy = OEVLAPolicy.load(run)
    with pytest.raises(ConfigError, match="camera 'rgb_gripper'") as err:
        policy.act({"rgb_static": np.zeros((200, 200, 3), np.uint8)}, ["x"])
    assert "\n" not in str(err.value)


def test_offline_metrics_and_baselines_follow_the_manifest(run, generic):
    from oe_train.evaluate import evaluate_run

    report = evaluate_run(run, generic, per_subset=2)
    overall = report["overall"]
    assert len(overall["l1_per_dim"]) == 15 and overall["gripper_acc"] is not None
    for name, b in overall["baselines"].items():
        assert len(b["l1_per_dim"]) == 15, name
    fitted = json.loads((checkpoint.latest(run) / "baselines.json").read_text())["actions"]
    assert {len(v) for v in fitted.values()} == {15}
    assert {v[14] for v in fitted.values()} <= {-1.0, 1.0}


def test_options_that_do_not_fit_the_shard_set_are_one_line_errors(generic, run, tmp_path):
    from oe_bench.evaluate.oevla import load_run_policy

    cases = [({"action_range": "bounds"}, "declares no bounds for its actions 'robot_obs'"),
             ({"cameras": "wrist"}, "unknown camera 'wrist'")]
    for n, (options, message) in enumerate(cases):
        with pytest.raises(ConfigError, match=message) as err:
            train(cfg(generic, tmp_path / f"r{n}", **options))
        assert "\n" not in str(err.value) and not (tmp_path / f"r{n}").exists()
    with pytest.raises(ConfigError, match="acts in 'robot_obs' \\(15 dims\\)"):
        load_run_policy(str(run))  # the CALVIN simulator takes rel_actions only
    # The run's tokenizer on the same frames whose manifest keeps CALVIN's actions.
    with pytest.raises(ConfigError, match="'rel_actions' \\(7 dims\\) here, the action tokenizer's 'robot_obs'"):
        ShardExamples(generic.parent / "calvin", ["lang"], OEVLAPolicy.load(run).action_tokenizer)


@pytest.mark.parametrize("dim", [3, 12])
def test_an_untrained_policy_acts_in_any_action_dim_and_camera_set(dim):
    """act() = decode(act_tokens()): (chunk, dim) float64 inside the stats range, the binary dim exactly ±2."""
    from oe_train import model as models

    rng = np.random.default_rng(dim)
    low = -rng.uniform(0.1, 50.0, dim)
    high = rng.uniform(0.1, 50.0, dim)
    low[-1], high[-1] = -2.0, 2.0
    loaded = models.load("tiny")
    tok = ActionTokenizer(tuple(low), tuple(high), tuple(models.action_token_ids(loaded)), binary_dims=(dim - 1,),
                          source="stats:action", action="action")
    policy = OEVLAPolicy(loaded, tok, SampleOptions(chunk=3, cameras=("top", "wrist")), "plain", "cpu")
    obs = {"top": rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
           "wrist": rng.integers(0, 255, (24, 24, 3), dtype=np.uint8), "state": np.zeros(4)}
    tokens = policy.act_tokens(obs, ["pick up the cup"])
    actions = policy.act(obs, ["pick up the cup"])
    assert tokens.shape == (3, dim) and actions.shape == (3, dim) and actions.dtype == np.float64
    np.testing.assert_array_equal(actions, tok.decode(tokens))
    assert ((actions >= low) & (actions <= high)).all()
    assert set(actions[:, -1].tolist()) <= {-2.0, 2.0}
    with pytest.raises(ConfigError, match="camera 'wrist'"):
        policy.act({"top": obs["top"]}, ["x"])


def test_the_spec_of_a_manifest():
    calvin = dataset_spec({"source": {"kind": "calvin"}, "stats": {}})  # format 2: no action named
    assert (calvin.action, calvin.action_dim, calvin.action_bounds, calvin.cameras) == ("rel_actions", 7, (-1.0, 1.0),
                                                                                        CALVIN_CAMERAS)
    source = {"kind": "lerobot", "action": "action", "action_bounds": None, "state": "observation.state",
              "cameras": [{"name": "observation.images.top", "shape": [480, 640, 3], "storage": "video"},
                          {"name": "observation.images.wrist", "shape": [240, 320, 3], "storage": "video"}],
              "vectors": [{"name": "observation.state", "dim": 6, "names": None}, {"name": "action", "dim": 6,
                                                                                   "names": None}]}
    spec = dataset_spec({"source": source, "stats": {}})
    assert (spec.action, spec.action_dim, spec.action_bounds) == ("action", 6, None)
    assert spec.cameras == ("observation.images.top", "observation.images.wrist")
    assert spec.choose_cameras("observation.images.wrist") == ("observation.images.wrist",)
    with pytest.raises(ConfigError, match="not one of its vectors"):
        dataset_spec({"source": {**source, "action": "effort"}}, "shards/x")
    with pytest.raises(ConfigError, match="shards/x: manifest's action_bounds"):
        dataset_spec({"source": {**source, "action_bounds": [1, -1]}}, "shards/x")


def test_binary_dimensions_are_read_from_the_stats():
    """Every value at the min or the max <=> variance (max - mean)(mean - min) (Bhatia-Davis)."""
    values = np.array([[0.3, -1.0, 0.0, 5.0], [0.1, 1.0, 1.0, 5.0], [-0.2, 1.0, 1.0, 5.0], [0.9, 1.0, 0.0, 5.0]])
    entry = {"min": values.min(0).tolist(), "max": values.max(0).tolist(), "mean": values.mean(0).tolist(),
             "std": values.std(0).tolist()}
    assert binary_dims(entry) == (1, 2)  # a ±1 command and a 0/1 one; a constant dimension is not binary
    assert binary_dims(entry, low=[-1.0] * 4, high=[1.0] * 4) == (1,)  # the 0/1 one is not at [-1, 1]'s ends
    assert binary_dims({"min": [0.0], "max": [1.0]}) == ()  # no mean/std: nothing is assumed


def test_calvin_keeps_its_tokenizer(generic):
    """A CALVIN manifest (no action named): rel_actions by its min/max, the gripper (dim 6) binary; declared bounds
    (--action-range bounds, formerly unit) are the identity on [-1, 1], as ActionTokenizer.unit."""
    from oe_train.prepare import make_action_tokenizer

    calvin = generic.parent / "calvin"
    manifest = json.loads((calvin / "manifest.json").read_text())
    spec = dataset_spec(manifest, calvin)
    ids = list(range(1000, 1000 + N_BINS))
    by_stats = make_action_tokenizer(cfg(calvin, "-", cameras=None), spec, ids)
    stats = manifest["stats"]["rel_actions"]
    assert (by_stats.action, by_stats.low, by_stats.high) == ("rel_actions", tuple(stats["min"]), tuple(stats["max"]))
    assert by_stats.binary_dims == (6,)
    for name in ("bounds", "unit"):
        assert make_action_tokenizer(cfg(calvin, "-", action_range=name), spec, ids) == ActionTokenizer.unit(ids)
