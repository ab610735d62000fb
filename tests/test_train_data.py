"""Training samples from the fixture shards: observation image, instruction order, 5-step chunks, mixing, grounding."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from functools import partial

import numpy as np
import pytest

from oe_data.errors import ConfigError
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.data import SampleOptions, ShardExamples, chunk_targets, observation_images, parse_weights
from oe_train.grounding import BankGroundingExamples, MGroundingExamples, box_text
from oe_train.sampling import BLOCK, ExampleDataset, MixStream, StreamSampler

IDS = list(range(512, 768))


@pytest.fixture(scope="module")
def shards(fixture_shards):
    return fixture_shards


@pytest.fixture(scope="module")
def source():
    """The CALVIN root the shards were converted from (the committed fixture)."""
    from tests.conftest import FIXTURE

    return FIXTURE


@pytest.fixture(scope="module")
def examples(shards):
    return ShardExamples(shards / "training", None, ActionTokenizer.unit(IDS))


def npz(source, frame: int):
    return np.load(source / "training" / f"episode_{frame:07d}.npz")


def images_of(example):
    return [p for p in example.turns[0].prompt if not isinstance(p, str)]


def test_observation_concat_resizes_the_gripper_view():
    static = np.zeros((200, 200, 3), np.uint8)
    static[..., 0] = 255
    gripper = np.zeros((84, 84, 3), np.uint8)
    gripper[..., 2] = 255
    (img,) = observation_images([static, gripper])
    assert img.shape == (200, 400, 3) and img.dtype == np.uint8
    assert img[100, 50].tolist() == [255, 0, 0] and img[100, 350].tolist() == [0, 0, 255]
    assert [a.shape for a in observation_images([static, gripper], "separate")] == [(200, 200, 3), (84, 84, 3)]


def test_observation_concat_of_any_number_of_cameras():
    """Each view is resized to the first one's height, keeping its aspect, and placed left to right."""
    first = np.full((60, 80, 3), (255, 0, 0), np.uint8)
    wide = np.full((30, 90, 3), (0, 255, 0), np.uint8)  # 2x taller -> 180 wide
    tall = np.full((120, 40, 3), (0, 0, 255), np.uint8)  # half as tall -> 20 wide
    (img,) = observation_images([first, wide, tall])
    assert img.shape == (60, 80 + 180 + 20, 3)
    assert img[30, 40].tolist() == [255, 0, 0] and img[30, 170].tolist() == [0, 255, 0]
    assert img[30, 270].tolist() == [0, 0, 255]
    (only,) = observation_images([wide])
    assert only is wide  # one camera: its image as it is
    assert [a.shape for a in observation_images([first, wide, tall], "separate")] == [(60, 80, 3), (30, 90, 3),
                                                                                        (120, 40, 3)]


def test_chunk_padding_masks_steps_past_the_window():
    acts = np.arange(14, dtype=float).reshape(2, 7)
    padded, keep = chunk_targets(acts, 5, "mask")
    assert padded.shape == (5, 7) and (padded[2:] == acts[-1]).all()
    assert keep.tolist() == [True, True, False, False, False]
    assert chunk_targets(acts, 5, "repeat")[1].all()
    with pytest.raises(ConfigError):
        SampleOptions(pad="zero")


def test_every_subset_is_indexed(examples, shards):
    import oe_data.shards

    ds = oe_data.shards.open(shards / "training")
    assert set(examples.subsets) == set(ds.subsets) >= {"lang", "vdl", "vgr"}
    for s in examples.subsets:
        table = ds.samples(s)
        spans = (np.asarray(table.column("end_frame")) - np.asarray(table.column("start_frame")) + 1).sum()
        assert examples.count(s) == spans  # one item per frame t of every sample, end frame included


def test_lang_example_matches_the_calvin_source(examples, source):
    row, t = examples.locate("lang", 3)
    ex = examples.example("lang", 3)
    sample = examples.ds.sample("lang", row)
    assert t == sample.start_frame + 3
    # Target: rel_actions of frames t..t+4, read without decoding any image, equal to the npz values.
    expected = np.stack([npz(source, f)["rel_actions"] for f in range(t, t + 5)])
    np.testing.assert_allclose(ex.meta["actions"], expected, rtol=0, atol=1e-12)
    assert ex.meta["action_mask"].all()
    # Observation: the static view on the left, the gripper view resized to 200 px on the right (JPEG q95).
    (obs,) = images_of(ex)
    src = npz(source, t)
    assert obs.shape == (200, 400, 3)
    assert np.abs(obs[:, :200].astype(int) - src["rgb_static"]).mean() < 3
    grip = observation_images([src["rgb_static"], src["rgb_gripper"]])[0][:, 200:]
    assert np.abs(obs[:, 200:].astype(int) - grip).mean() < 3
    # Prompt and target tokens.
    prompt = ex.turns[0].prompt
    assert prompt[0] == "Given observation " and prompt[2] == ": " and prompt[3] == sample.source_text
    np.testing.assert_array_equal(ex.turns[0].target_ids, examples.action_tokenizer.encode(expected).ravel())


def test_window_end_is_padded_and_masked(examples, source):
    sample = examples.ds.sample("lang", 0)
    item = sample.end_frame - sample.start_frame  # t = end frame (inclusive)
    ex = examples.example("lang", item)
    assert ex.meta["t"] == sample.end_frame
    assert ex.meta["action_mask"].tolist() == [True, False, False, False, False]
    last = npz(source, sample.end_frame)["rel_actions"]
    assert (ex.meta["actions"] == last).all()
    assert ex.turns[0].target_mask.reshape(5, 7)[1:].sum() == 0


def test_vdl_example_holds_the_demo_frames_in_order(examples, source):
    ex = examples.example("vdl", 0)
    sample = examples.ds.sample("vdl", 0)
    frames = sample.frames()
    imgs = images_of(ex)
    assert len(imgs) == 1 + len(frames) == 5
    for img, f in zip(imgs[1:], frames):
        assert img.shape == (200, 200, 3)
        assert np.abs(img.astype(int) - npz(source, f)["rgb_static"]).mean() < 3
    texts = [p for p in ex.turns[0].prompt if isinstance(p, str)]
    assert texts[2] == "perform the demonstrated actions in "


def test_image_segments_are_decoded_in_place(examples):
    for subset in ("vos", "oif"):
        if subset not in examples.subsets:
            continue
        sample = examples.ds.sample(subset, 0)
        ex = examples.example(subset, 0)
        stored = [examples.ds.decode_image(s.image) for s in sample.instruction if s.image is not None]
        imgs = images_of(ex)[1:]
        assert len(imgs) == len(stored) > 0
        for a, b in zip(imgs, stored):
            np.testing.assert_array_equal(a, b)


def test_parse_weights():
    present = ["lang", "vdl", "vgr"]
    assert parse_weights(None, present) == {"lang": 1.0, "vdl": 1.0, "vgr": 1.0}
    assert parse_weights("lang=2, vdl=0.5,vgr=0", present) == {"lang": 2.0, "vdl": 0.5}
    for bad, msg in [("lang=1,vos=1", "unknown subset 'vos'"), ("lang=x", "NAME=WEIGHT"),
                     ("lang=-1", ">= 0"), ("lang=0", "every weight is zero")]:
        with pytest.raises(ConfigError, match=msg) as err:
            parse_weights(bad, present)
        assert "\n" not in str(err.value)


def test_mix_stream_follows_the_weights_and_resumes_exactly():
    counts = {"lang": 100, "vdl": 50, "vgr": 10}
    stream = MixStream(counts, {"lang": 2.0, "vdl": 1.0, "vgr": 1.0}, seed=0)
    draws = list(stream.draws(0, 8000))
    share = {s: sum(d[0] == s for d in draws) / len(draws) for s in counts}
    assert abs(share["lang"] - 0.5) < 0.03 and abs(share["vdl"] - 0.25) < 0.03 and abs(share["vgr"] - 0.25) < 0.03
    assert all(0 <= i < counts[s] for s, i in draws)
    assert {s for s, _ in draws[:40]} == set(counts)  # every subset contributes from the start
    # Draw n is a function of (seed, n): a resumed run continues exactly, across block boundaries too.
    assert list(stream.draws(37, 8000)) == draws[37:]
    assert list(stream.draws(BLOCK - 3, BLOCK + 3)) == draws[BLOCK - 3:BLOCK + 3]
    assert list(MixStream(counts, {"lang": 2.0, "vdl": 1.0, "vgr": 1.0}, seed=1).draws(0, 50)) != draws[:50]
    # The per-subset tally a run reports counts exactly those draws, without walking them.
    assert stream.tally(37, 8000) == {s: sum(d[0] == s for d in draws[37:]) for s in counts}


def test_worker_processes_give_the_same_batches(examples):
    import torch

    from oe_train import model as models
    from oe_train.prompt import Encoder, collate

    enc = Encoder(models.load("tiny").processor)
    sources = {s: partial(examples.example, s) for s in examples.subsets}
    stream = MixStream(examples.counts(), {s: 1.0 for s in examples.subsets}, seed=0)
    dataset = ExampleDataset(sources, enc.encode, examples.counts())

    def batches(workers):
        loader = torch.utils.data.DataLoader(dataset, batch_size=4, sampler=StreamSampler(stream, 0, 12),
                                             num_workers=workers, collate_fn=partial(collate, pad_id=0))
        return list(loader)

    a, b = batches(0), batches(2)
    assert len(a) == len(b) == 3
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            assert torch.equal(x[k], y[k])


# -- stage-1 grounding data ------------------------------------------------------------------


def test_box_text_uses_the_0_1000_grid():
    assert box_text((50, 20, 150, 200), 200, 200) == "<|box_start|>(250,100),(750,1000)<|box_end|>"
    assert box_text((-5, 0, 500, 10), 100, 100) == "<|box_start|>(0,0),(1000,100)<|box_end|>"


def _write_png(path, colour):
    from PIL import Image

    Image.fromarray(np.full((16, 24, 3), colour, np.uint8)).save(path)


def test_mgrounding_reader(tmp_path):
    (tmp_path / "imgs").mkdir()
    _write_png(tmp_path / "imgs" / "a.png", (255, 0, 0))
    _write_png(tmp_path / "imgs" / "b.png", (0, 255, 0))
    entries = [
        {"id": "e0", "images": ["imgs/a.png", "imgs/b.png"], "type": "gg_train",
         "conversations": [
             {"from": "human", "value": "<image>\n<image>\nGive the bounding box of <|object_ref_start|>a cup<|object_ref_end|>."},
             {"from": "gpt", "value": "It's in the second image. <|box_start|>(1,2),(300,400)<|box_end|>"},
             {"from": "human", "value": "And the plate?"},
             {"from": "gpt", "value": "<|box_start|>(5,6),(7,8)<|box_end|>"}]},
        {"id": "e1", "images": ["imgs/missing.png"],
         "conversations": [{"from": "human", "value": "<image> where?"}, {"from": "gpt", "value": "here"}]},
        {"id": "e2", "images": ["imgs/a.png", "imgs/torn.png"],
         "conversations": [{"from": "human", "value": "<image><image> where?"}, {"from": "gpt", "value": "here"}]},
    ]
    _write_png(tmp_path / "imgs" / "whole.png", (0, 0, 255))
    whole = (tmp_path / "imgs" / "whole.png").read_bytes()
    (tmp_path / "imgs" / "torn.png").write_bytes(whole[: len(whole) // 2])  # "OSError: Truncated File Read"
    path = tmp_path / "mg.json"
    path.write_text(json.dumps(entries))
    reader = MGroundingExamples(path)
    # Entries with a missing or a corrupted image are skipped and counted, in one summary.
    assert len(reader) == 1 and reader.skipped == {"e1": "missing", "e2": "corrupted"}
    assert reader.skipped_summary() == "2 entries (1 with corrupted images, 1 with missing images)"
    ex = reader.example(0)
    assert len(ex.turns) == 2
    first = ex.turns[0].prompt
    assert [type(p).__name__ for p in first] == ["ndarray", "str", "ndarray", "str"]
    assert first[0][0, 0].tolist() == [255, 0, 0] and first[2][0, 0].tolist() == [0, 255, 0]
    assert first[1] == "\n" and first[3].startswith("\nGive the bounding box")
    assert ex.turns[0].target_text.endswith("(1,2),(300,400)<|box_end|>")
    assert ex.turns[1].prompt == ["And the plate?"]

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"images": ["imgs/a.png"], "conversations": [{"from": "human", "value": "no placeholder"},
                                                                            {"from": "gpt", "value": "x"}]}]))
    with pytest.raises(ConfigError, match=r"\[0\]: 0 <image> placeholders for 1 images"):
        MGroundingExamples(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        MGroundingExamples(tmp_path / "none.json")
    for n, entry in enumerate([{"images": "imgs/a.png", "conversations": []},
                               {"conversations": ["hello", "there"]},
                               {"conversations": [{"from": "human"}, {"from": "gpt", "value": "x"}]}]):
        bad.write_text(json.dumps([entry]))
        with pytest.raises(ConfigError, match=r"bad.json \[0\]: ") as err:  # a message, not a traceback
            MGroundingExamples(bad)
        assert ("'images'" if n == 0 else "human/gpt pair") in str(err.value)


def test_object_bank_generator(shards):
    import oe_data.shards

    bank = BankGroundingExamples(shards / "training", seed=0)
    ds = oe_data.shards.open(shards / "training")
    if ds.objects is None or ds.objects.num_rows == 0:
        assert len(bank) == 0
        pytest.skip("the fixture shard set has no object bank")
    assert len(bank) > 0
    ex = bank.example(0)
    crop, frame = [p for p in ex.turns[0].prompt if not isinstance(p, str)]
    query_id, target_id = ex.meta["sample_id"].split("->")
    rows = {r["crop_id"]: r for r in ds.objects.to_pylist()}
    np.testing.assert_array_equal(crop, ds.decode_image(rows[query_id]["image"]))
    target = rows[target_id]
    assert target["object"] == rows[query_id]["object"]
    assert frame.shape == (200, 200, 3)
    assert ex.turns[0].target_text == box_text(tuple(target["box"]), 200, 200)
    assert [p for p in ex.turns[0].prompt if isinstance(p, str)] == ["find ", " in "]
