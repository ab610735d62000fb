"""The VOS builder: phrases -> crops drawn from the object's pool, text kept verbatim, fallbacks, a full convert."""

from __future__ import annotations

import numpy as np
import pytest

from oe_data import images, layout
from oe_data.config import ConvertConfig
from oe_data.objects.bank import Crop
from oe_data.objects.pool import ObjectPool
from oe_data.subsets import vos
from oe_data.subsets.base import BuildContext, PlanItem
from oe_data.records import Window


def crop(obj: str, scene: str, n: int) -> Crop:
    return Crop(f"{obj}-{n:06d}-0", obj, n, scene, (0.0, 0.0, 9.0, 9.0), f"{obj}@{scene}#{n}".encode(), "scene-state", 1.0, "ok")


BANK = ObjectPool([crop("red_block", "A", 1), crop("red_block", "B", 2), crop("drawer", "B", 3), crop("drawer", "B", 4)])


def item(text: str, scene: str = "A") -> PlanItem:
    return PlanItem("vos", 10, 74, 0, scene, Window(3, 10, 74, "some_task", text, 0, scene))


def ctx(fallback: str = "skip") -> BuildContext:
    return BuildContext(ConvertConfig(subsets=("vos",), vos_fallback=fallback), {"objects": BANK})


def test_phrases_become_images_and_text_stays_verbatim():
    s = vos.build(item("grasp the red block and put it into the drawer"), np.random.default_rng(0), ctx())
    kinds = [("img" if seg.image is not None else seg.text) for seg in s.instruction]
    assert kinds == ["grasp the ", "img", " and put it into the ", "img"]
    assert s.instruction[1].image in (b"red_block@A#1", b"red_block@B#2")  # the object's pool: every scene
    assert s.instruction[3].image in (b"drawer@B#3", b"drawer@B#4")
    assert (s.sample_id, s.subset, s.task, s.source_text, s.start_frame, s.end_frame) == (
        "vos-0000003", "vos", "some_task", "grasp the red block and put it into the drawer", 10, 74)


def test_phrase_without_crops_stays_text():
    s = vos.build(item("push the button, then open the drawer"), np.random.default_rng(0), ctx())
    assert [seg.text for seg in s.instruction[:1]] == ["push the button, then open the "]  # no button crops
    assert s.instruction[1].image is not None and len(s.instruction) == 2


def test_no_phrase_falls_back():
    text = "stack the blocks"
    assert vos.build(item(text), np.random.default_rng(0), ctx("skip")) is None
    s = vos.build(item(text), np.random.default_rng(0), ctx("lang"))
    assert [seg.text for seg in s.instruction] == [text] and s.subset == "vos"


def test_same_rng_same_crops():
    draws = lambda seed: [vos.build(item("push the drawer, the drawer and the drawer"), np.random.default_rng(seed), ctx()).instruction
                          for _ in range(2)]
    a, b = draws(3)
    assert a == b
    images_seen = {seg.image for seed in range(20) for seg in draws(seed)[0] if seg.image is not None}
    assert images_seen == {b"drawer@B#3", b"drawer@B#4"}  # each phrase draws at random from the pool
    reds = {vos.segments("the red block", BANK, np.random.default_rng(seed))[1].image for seed in range(20)}
    assert reds == {b"red_block@A#1", b"red_block@B#2"}  # not only the window's scene (A)
    # The same-scene preference is an option of the bank: scene A first.
    assert {vos.segments("the red block", BANK, np.random.default_rng(seed), "A")[1].image for seed in range(20)} \
        == {b"red_block@A#1"}


# -- a full conversion of the real renders ------------------------------------------------------------


def convert_sim(sim_mini, out, **kw):
    from oe_data.convert import convert

    config = ConvertConfig(subsets=("lang", "vos"), fractions={"lang": 0.4, "vos": 1.0}, **kw)
    return convert(sim_mini / "training", out, config)["training"]


@pytest.fixture(scope="module")
def converted(sim_mini, tmp_path_factory):
    out = tmp_path_factory.mktemp("vos")
    return out, convert_sim(sim_mini, out)


def test_convert_writes_vos_samples(converted):
    from oe_data.subsets.phrases import load_vocabulary
    from oe_data.shards.reader import ShardSet

    out, manifest = converted
    ds = ShardSet(out)
    assert manifest["counts"]["samples"]["vos"] == 12 and manifest["counts"]["skipped"]["vos"] == 0
    bank = ObjectPool.from_table(ds.objects)
    vocab = load_vocabulary()
    n_images = 0
    for s in ds.iter_samples("vos"):
        matches = vocab.find(s.source_text)
        assert matches, s.source_text
        # Put each image back as the phrase it replaced: the source text comes back exactly.
        rebuilt, k = "", 0
        for seg in s.instruction:
            if seg.image is None:
                rebuilt += seg.text
                continue
            match = matches[k]
            k += 1
            rebuilt += match.text
            assert seg.image in {c.image for c in bank.pool(match.object)}  # a crop of the named object
            assert bank.crop_of(seg.image).object == match.object  # the image is a reference to the object's pool
            rgb = images.decode(seg.image)
            assert rgb.ndim == 3 and rgb.shape[2] == 3 and min(rgb.shape[:2]) >= 8
            n_images += 1
        assert k == len(matches) and rebuilt == s.source_text
        assert not any(a.text is not None and b.text is not None for a, b in zip(s.instruction, s.instruction[1:]))
    assert n_images >= 12


def test_door_phrases_in_scene_a(converted):
    from oe_data.shards.reader import ShardSet

    out, _ = converted
    s = next(x for x in ShardSet(out).iter_samples("vos") if x.sample_id == "vos-0000008")
    assert s.source_text == "grasp the door handle and slide the door to the right"
    assert [seg.text for seg in s.instruction if seg.text is not None] == ["grasp the ", " handle and slide the ", " to the right"]


def test_two_conversions_are_byte_identical(converted, sim_mini, tmp_path):
    out, manifest = converted
    again = convert_sim(sim_mini, tmp_path)
    for rel in (layout.sample_part("vos", 0), layout.objects_part(0)):
        assert (tmp_path / rel).read_bytes() == (out / rel).read_bytes(), rel
    assert again["shards"] == manifest["shards"]
