"""Action tokenizer: exact inverses up to half a bin, clipping, gripper, token-id choice (by id, never via text)."""

from __future__ import annotations

import numpy as np
import pytest

from oe_data.errors import ConfigError
from oe_train.action_tokenizer import N_BINS, ActionTokenizer, least_used_ids

IDS = list(range(1000, 1000 + N_BINS))
STATS = {"rel_actions": {"min": [-1.0, -0.72, -0.84, -0.29, -0.29, -1.0, -1.0],
                         "max": [1.0, 1.0, 0.71, 0.42, 0.6, 1.0, 1.0],
                         "mean": [0.0] * 7, "std": [0.2] * 6 + [1.0]}}  # the gripper: ±1, half of each


@pytest.fixture
def tok() -> ActionTokenizer:
    return ActionTokenizer.from_stats(STATS, IDS)


def test_round_trip_is_exact_up_to_half_a_bin(tok):
    rng = np.random.default_rng(0)
    low, high = np.array(tok.low), np.array(tok.high)
    actions = rng.uniform(low, high, size=(2000, 7))
    actions[:, 6] = rng.choice([-1.0, 1.0], size=2000)
    back = tok.decode(tok.encode(actions))
    half_bin = (high - low) / N_BINS / 2
    assert np.all(np.abs(back[:, :6] - actions[:, :6]) <= half_bin[:6] + 1e-12)
    # The binary gripper decodes to exactly the command it was given.
    np.testing.assert_array_equal(back[:, 6], actions[:, 6])


def test_encode_of_decode_is_identity(tok):
    ids = np.array(IDS).reshape(-1, 1).repeat(7, axis=1)  # every bin in every dimension
    again = tok.encode(tok.decode(ids))
    np.testing.assert_array_equal(again[:, :6], ids[:, :6])
    # Gripper: the two extreme bins (what ±1 encodes to) survive; middle bins snap to one of them.
    assert set(again[:, 6].tolist()) == {IDS[0], IDS[-1]}


def test_bins_are_uniform_and_clipped(tok):
    unit = ActionTokenizer.unit(IDS)
    edges = np.array([[-1.0] * 7, [1.0] * 7, [0.0] * 7, [-5.0] * 7, [5.0] * 7])
    bins = unit.bins(edges)
    assert bins[0].tolist() == [0] * 7
    assert bins[1].tolist() == [N_BINS - 1] * 7  # the upper edge belongs to the last bin
    assert bins[2].tolist() == [N_BINS // 2] * 7
    assert bins[3].tolist() == [0] * 7 and bins[4].tolist() == [N_BINS - 1] * 7  # clipped to [-1, 1]
    # Stats normalisation: the manifest's min maps to bin 0 and max to the last bin in every dimension.
    assert tok.bins(np.array(STATS["rel_actions"]["min"])).tolist() == [0] * 7
    assert tok.bins(np.array(STATS["rel_actions"]["max"])).tolist() == [N_BINS - 1] * 7
    # One bin is 1/256 of each dimension's range.
    x = np.array(STATS["rel_actions"]["min"]) + 1.5 * (np.array(tok.high) - np.array(tok.low)) / N_BINS
    assert tok.bins(x)[:6].tolist() == [1] * 6


def test_token_ids_map_one_to_one(tok):
    ids = tok.encode(np.zeros((3, 7)))
    assert set(ids.ravel().tolist()) <= set(IDS)
    assert tok.bin_of(np.array([1000, 1255, 999, 5])).tolist() == [0, 255, -1, -1]
    with pytest.raises(ConfigError, match="not an action token"):
        tok.decode(np.full((1, 7), 5))


def test_constant_dimension_keeps_unit_range():
    stats = {"rel_actions": {"min": [0.0] * 7, "max": [0.0] * 6 + [1.0]}}
    tok = ActionTokenizer.from_stats(stats, IDS)
    assert tok.low[:6] == (-1.0,) * 6 and tok.high[:6] == (1.0,) * 6


@pytest.mark.parametrize("dim", [3, 12])
def test_any_dimension_with_non_unit_stats_round_trips_in_the_datasets_units(dim, tmp_path):
    """Actions of another size and scale (e.g. LeRobot's "action" in metres and degrees), with a 0/1 gripper."""
    rng = np.random.default_rng(dim)
    actions = rng.normal(rng.uniform(-30, 30, dim), rng.uniform(0.01, 20, dim), size=(4000, dim))
    actions[:, 1] = rng.choice([0.0, 1.0], size=4000)
    stats = {"action": {"min": actions.min(0).tolist(), "max": actions.max(0).tolist(),
                        "mean": actions.mean(0).tolist(), "std": actions.std(0).tolist()}}
    tok = ActionTokenizer.from_stats(stats, IDS, "action")
    assert (tok.dim, tok.action, tok.binary_dims) == (dim, "action", (1,))
    back = tok.decode(tok.encode(actions))
    width = (actions.max(0) - actions.min(0)) / N_BINS  # one bin, in the dataset's units
    continuous = [d for d in range(dim) if d != 1]
    assert (np.abs(back - actions)[:, continuous] <= width[continuous] / 2 + 1e-9).all()
    np.testing.assert_array_equal(back[:, 1], actions[:, 1])  # exactly 0 or 1
    tok.save(tmp_path / "a.json")
    again = ActionTokenizer.load(tmp_path / "a.json")
    assert again == tok
    np.testing.assert_array_equal(again.decode(again.encode(actions)), back)
    with pytest.raises(ConfigError, match=f"actions have 7 dimensions, the tokenizer {dim}"):
        tok.encode(np.zeros((1, 7)))


def test_declared_bounds_and_a_checkpoint_from_before_the_action_was_recorded():
    tok = ActionTokenizer.from_bounds(IDS, (0.0, 10.0), 3, "effort")
    assert tok.low == (0.0,) * 3 and tok.high == (10.0,) * 3 and tok.binary_dims == ()
    half = 10 / 256 / 2  # bin centres
    np.testing.assert_allclose(tok.decode(tok.encode(np.array([[0.0, 5.0, 10.0]]))), [[half, 5 + half, 10 - half]])
    old = {k: v for k, v in ActionTokenizer.unit(IDS).to_dict().items() if k != "action"}
    assert ActionTokenizer.from_dict(old).action == "rel_actions"  # every earlier checkpoint is CALVIN's
    with pytest.raises(ConfigError, match="outside the 3 action dims"):
        ActionTokenizer.from_bounds(IDS, (-1.0, 1.0), 3, "action", binary_dims=(6,))


def test_save_and_load(tmp_path, tok):
    tok.save(tmp_path / "a.json")
    again = ActionTokenizer.load(tmp_path / "a.json")
    assert again == tok
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 7))
    np.testing.assert_array_equal(again.encode(actions), tok.encode(actions))


def test_bad_configs():
    with pytest.raises(ConfigError, match="256 token ids"):
        ActionTokenizer.unit(IDS[:10])
    with pytest.raises(ConfigError, match="distinct"):
        ActionTokenizer.unit([7] * N_BINS)
    with pytest.raises(ConfigError, match="no min/max"):
        ActionTokenizer.from_stats({}, IDS)


def test_a_corrupt_saved_config_is_a_one_line_error(tmp_path):
    (tmp_path / "torn.json").write_text('{"low": [0.0')
    (tmp_path / "partial.json").write_text('{"low": [-1.0], "high": [1.0]}')
    for name in ("torn.json", "partial.json"):
        with pytest.raises(ConfigError, match="is not an action tokenizer config") as err:
            ActionTokenizer.load(tmp_path / name)
        assert name in str(err.value) and "\n" not in str(err.value)


def test_least_used_ids_are_the_tail_of_the_base_vocabulary():
    ids = least_used_ids(151643, special_ids=[151642, 151640], n=256)
    assert len(ids) == 256 and 151642 not in ids and 151640 not in ids
    assert ids[-1] == 151641 and ids[0] == 151643 - 258
    with pytest.raises(ConfigError):
        least_used_ids(100, [], 256)


def test_tiny_vocabulary_tail_is_never_produced_by_text():
    from oe_train import model as models
    from oe_train.tiny import CORPUS

    loaded = models.load("tiny")
    ids = models.action_token_ids(loaded, "least-used")
    tok = loaded.tokenizer
    assert ids == list(range(tok.vocab_size - N_BINS, tok.vocab_size))
    assert not set(ids) & set(tok.all_special_ids)
    # Chosen by id: ordinary text (the corpus, digits, odd bytes) never encodes to an action id.
    text = " ".join(CORPUS) + " xyzzy ÄÖÜ 你好 <|reserved_000|>"
    assert not set(tok(text, add_special_tokens=False)["input_ids"]) & set(ids)


def test_added_action_tokens_grow_the_vocabulary():
    from oe_train import model as models

    loaded = models.load("tiny")
    before = loaded.model.get_input_embeddings().num_embeddings
    ids = models.action_token_ids(loaded, "added")
    assert len(set(ids)) == N_BINS and min(ids) >= before
    assert loaded.model.get_input_embeddings().num_embeddings == before + N_BINS
    assert loaded.tokenizer.convert_ids_to_tokens(ids[:2]) == ["<act_000>", "<act_001>"]
    # Asking again reuses the tokens instead of adding another 256.
    assert models.action_token_ids(loaded, "added") == ids
    with pytest.raises(ConfigError, match="unknown action-token mode"):
        models.action_token_ids(loaded, "bogus")
