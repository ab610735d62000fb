"""VOS object images drawn at training time from the object's pool; review -> reject -> reconvert with --objects."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app as data_app
from oe_data import images
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.objects.pool import ObjectPool
from oe_data.shards.reader import ShardSet
from oe_data.subsets.phrases import load_vocabulary
from oe_train import checkpoint
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.data import ObjectDraws, ShardExamples

TINY = Path(__file__).resolve().parents[1] / "fixtures" / "calvin_tiny" / "training"
IDS = list(range(512, 768))

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def reviewed(tmp_path_factory):
    """The fixture converted (lang + vos), then reviewed: all pink-block crops but one and every red-block crop
    rejected."""
    root = tmp_path_factory.mktemp("objects")
    first = root / "first"
    convert(TINY, first, ConvertConfig(subsets=("lang", "vos"), fractions={"lang": 1.0, "vos": 1.0}))
    runner = CliRunner()
    sheet = runner.invoke(data_app, ["objects", "review", str(first), "--out", str(root / "sheet.png")])
    assert sheet.exit_code == 0, sheet.output
    crops = ObjectPool.from_shards(first).crops
    pink = [c for c in crops if c.object == "pink_block"]
    red = [c for c in crops if c.object == "red_block"]
    assert len(pink) >= 2 and len(red) >= 1
    rejected = [c.crop_id for c in pink[1:] + red]
    result = runner.invoke(data_app, ["objects", "reject", str(first), *rejected])
    assert result.exit_code == 0, result.output
    again = runner.invoke(data_app, ["convert", str(TINY), "--out", str(root / "again"), "--subsets", "lang,vos",
                                     "--fraction", "1", "--objects", str(first)])
    assert again.exit_code == 0, again.output
    return {"first": first, "again": root / "again", "kept_pink": pink[0], "rejected": set(rejected),
            "crops": {c.crop_id: c for c in crops}}


def vos_images(root: Path) -> list[tuple[str, bytes]]:
    vocab = load_vocabulary()
    out = []
    for s in ShardSet(root).iter_samples("vos"):
        objs = iter(m.object for m in vocab.find(s.source_text))
        out += [(next(objs), seg.image) for seg in s.instruction if seg.image is not None]
    return out


def test_reconversion_with_a_reviewed_bank_never_uses_rejected_crops(reviewed):
    rejected_bytes = {reviewed["crops"][cid].image for cid in reviewed["rejected"]}
    # The first conversion did use the crops rejected afterwards (else the test would prove nothing).
    assert rejected_bytes & {img for _, img in vos_images(reviewed["first"])}
    again = vos_images(reviewed["again"])
    assert again and not rejected_bytes & {img for _, img in again}
    assert {img for obj, img in again if obj == "pink_block"} == {reviewed["kept_pink"].image}
    # The red block has no usable crop left: its windows are skipped (the default --vos-fallback), counted.
    manifest = ShardSet(reviewed["again"]).manifest
    assert manifest["counts"]["skipped"]["vos"] == 2 and manifest["counts"]["samples"]["vos"] == 14
    # The reused bank keeps its review: same crops, same statuses.
    bank = ObjectPool.from_shards(reviewed["again"]).crops
    assert {c.crop_id: c.status for c in bank} == {cid: ("rejected" if cid in reviewed["rejected"] else c.status)
                                                   for cid, c in reviewed["crops"].items()}
    info = CliRunner().invoke(data_app, ["info", str(reviewed["again"])])
    n = len(reviewed["rejected"])
    assert info.exit_code == 0 and f"object bank: {len(bank)} crops ({len(bank) - n} ok, {n} rejected) of 8 objects" \
        in info.output
    assert f"from {reviewed['first']}" in info.output.replace("\n", "")


def test_missing_bank_is_a_one_line_error_before_any_output(tmp_path):
    lang_only = tmp_path / "lang"
    convert(TINY, lang_only, ConvertConfig(subsets=("lang",), fractions={"lang": 0.2}))
    out = tmp_path / "out"
    result = CliRunner().invoke(data_app, ["convert", str(TINY), "--out", str(out), "--subsets", "vos",
                                           "--objects", str(lang_only)])
    assert result.exit_code == 2 and "has no object bank to reuse" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not out.exists()


def draws_of(shard: ShardExamples, sample_id: str, numbers) -> list[list[str]]:
    row = next(i for i, s in enumerate(shard.ds.iter_samples("vos")) if s.sample_id == sample_id)
    t = int(shard.ds.samples("vos").column("start_frame")[row].as_py())
    return [shard.example_at("vos", row, t, n).meta["crops"] for n in numbers]


def test_training_draws_vary_per_step_and_never_pick_rejected_crops(reviewed):
    tok = ActionTokenizer.unit(IDS)
    # On the reviewed set itself: its samples still embed rejected crops, the trainer's draws never show them.
    shard = ShardExamples(reviewed["first"], ["vos"], tok, draws=ObjectDraws(seed=0))
    pink = draws_of(shard, "vos-0000000", range(30))
    assert {cid for d in pink for cid in d} == {reviewed["kept_pink"].crop_id}
    sliders = draws_of(shard, "vos-0000014", range(30))  # "grasp the door handle and move the door to the left"
    seen = Counter(cid for d in sliders for cid in d)
    assert all(reviewed["crops"][cid].object == "slider" for cid in seen)
    assert len(seen) >= 5  # two steps of one sample show different crops of the same object
    assert len({tuple(d) for d in sliders}) > 1
    # Each draw number always gives the same crops (what a resumed run relies on), and the pixels are the crop's.
    assert draws_of(shard, "vos-0000014", [7, 3]) == [sliders[7], sliders[3]]
    ex = shard.example("vos", 0, 5)
    shown = [p for p in ex.turns[0].prompt[3:] if not isinstance(p, str)]
    assert [im.tolist() for im in shown] == [images.decode(reviewed["crops"][c].image).tolist() for c in ex.meta["crops"]]
    # Another seed draws another sequence; fixed images (no draws) show the conversion's default crop.
    assert draws_of(ShardExamples(reviewed["first"], ["vos"], tok, draws=ObjectDraws(seed=1)), "vos-0000014",
                    range(30)) != sliders
    fixed = ShardExamples(reviewed["first"], ["vos"], tok)
    assert len({tuple(d) for d in draws_of(fixed, "vos-0000014", range(5))}) == 1


def test_same_scene_option_prefers_the_samples_scene(reviewed):
    shard = ShardExamples(reviewed["first"], ["vos"], ActionTokenizer.unit(IDS), draws=ObjectDraws(0, same_scene=True))
    row = next(i for i, s in enumerate(shard.ds.iter_samples("vos")) if s.sample_id == "vos-0000014")
    t = int(shard.ds.samples("vos").column("start_frame")[row].as_py())
    scene = shard.ds.frame(t).scene
    crops = {cid for n in range(30) for cid in shard.example_at("vos", row, t, n).meta["crops"]}
    assert crops and {reviewed["crops"][c].scene for c in crops} == {scene}


def test_a_resumed_run_draws_the_crops_of_an_uninterrupted_one(reviewed, tmp_path, monkeypatch):
    from oe_train.config import TrainConfig
    from oe_train.loop import train

    drawn: list[tuple[int, tuple[str, ...]]] = []
    original = ShardExamples.example_at

    def record(self, subset, row, t, draw=None):
        ex = original(self, subset, row, t, draw)
        if draw is not None:
            drawn.append((draw, tuple(ex.meta["crops"])))
        return ex

    monkeypatch.setattr(ShardExamples, "example_at", record)
    cfg = dict(shards=str(reviewed["first"]), subsets="vos=1", max_steps=6, batch_size=2, num_workers=0,
               log_every=1, save_every=3, eval_items=0)
    full = train(TrainConfig(out=str(tmp_path / "a"), **cfg))
    uninterrupted = dict(drawn)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(checkpoint.checkpoint_dir(tmp_path / "b", 6))
    drawn.clear()
    resumed = train(TrainConfig(out=str(tmp_path / "b"), resume=True, **cfg))
    assert sorted(dict(drawn)) == list(range(6, 12))  # draws 6..11: steps 4-6 of batch 2
    assert dict(drawn) == {n: uninterrupted[n] for n in range(6, 12)}
    assert any(c for c in dict(drawn).values())
    assert resumed.losses == full.losses[3:]
