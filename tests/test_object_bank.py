"""The object bank on real CALVIN renders: what the crops show, the filters, provenance, determinism, pools, review."""

from __future__ import annotations

import json
import re
from collections import Counter

import numpy as np
import pyarrow as pa
import pytest
from typer.testing import CliRunner

from oe_data import images, layout
from oe_data.config import ConvertConfig
from oe_data.errors import ConfigError, ShardError
from oe_data.objects import filters
from oe_data.objects.pool import ObjectPool
from oe_data.detect.base import Detection
from oe_data.objects.bank import Crop, build_bank, detect_crops, load_bank, read_objects, sample_frames, scene_frames
from oe_data.objects.filters import PoolConfig
from oe_data.schema import OBJECTS, crop_from_row
from oe_data.shards.files import sha256
from oe_data.sources.calvin import scene as calvin_scene
from oe_data.sources.calvin import CalvinSplit

CONFIG = ConvertConfig(subsets=("lang", "vos"))
COLOURS = ("red", "blue", "pink")


def colour_fractions(rgb: np.ndarray) -> dict[str, float]:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    masks = {"red": (r > 120) & (g < 60) & (b < 60), "blue": (b > 120) & (r < 60) & (g < 60),
             "pink": (r > 120) & (b > 120) & (g < 80)}
    return {k: float(m.mean()) for k, m in masks.items()}


@pytest.fixture(scope="module")
def split(calvin_root):
    return CalvinSplit(calvin_root / "training")


@pytest.fixture(scope="module")
def bank_dir(split, tmp_path_factory):
    out = tmp_path_factory.mktemp("bank")
    files = build_bank(split, out, CONFIG)
    return out, files


@pytest.fixture(scope="module")
def crops(bank_dir):
    out, _ = bank_dir
    return [crop_from_row(r) for r in read_objects(out / layout.objects_part(0)).to_pylist()]


def test_table_and_provenance(bank_dir, crops, split):
    out, files = bank_dir
    rel = layout.objects_part(0)
    entry = files[rel]
    table = read_objects(out / rel)
    assert table.schema.equals(OBJECTS)
    assert entry["rows"] == table.num_rows == len(crops) and entry["sha256"] == sha256(out / rel)
    assert set(entry["objects"]) == {c.object for c in crops} == set(calvin_scene.BLOCKS + calvin_scene.ARTICULATED)
    ids = [c.crop_id for c in crops]
    assert len(set(ids)) == len(ids)
    for c in crops:
        assert re.fullmatch(rf"{c.object}-{c.frame_index:06d}-0", c.crop_id)
        assert c.detector == "scene-state" and c.status == "ok" and c.score == 1.0
        assert c.scene == split.scene_of(c.frame_index)
        assert c.image[:8] == b"\x89PNG\r\n\x1a\n"
        x0, y0, x1, y1 = c.box
        assert 0 <= x0 < x1 <= 200 and 0 <= y0 < y1 <= 200
        # The crop is the padded box of the frame's own pixels.
        rgb = split.read(c.frame_index, ("rgb_static",))["rgb_static"]
        bx0, by0, bx1, by1 = filters.crop_bounds(c.box, 200, 200, PoolConfig())
        np.testing.assert_array_equal(images.decode(c.image), rgb[by0:by1, bx0:bx1])


def test_frames_are_a_seeded_sample_of_each_scene(split, crops):
    for scene in split.scenes:
        frames = sample_frames(split, scene, CONFIG.objects_per_scene, CONFIG.seed)
        assert len(frames) == CONFIG.objects_per_scene == len(set(frames))
        assert all(split.scene_of(f) == scene for f in frames)
        assert {c.frame_index for c in crops if c.scene == scene} <= set(frames)
    assert sample_frames(split, "calvin_scene_B", 24, 0) == sample_frames(split, "calvin_scene_B", 24, 0)
    assert sample_frames(split, "calvin_scene_B", 24, 0) != sample_frames(split, "calvin_scene_B", 24, 1)
    ids = np.load(split.path / "ep_start_end_ids.npy")
    every = [f for a, b in ids for f in range(int(a), int(b) + 1) if split.scene_of(f) == "calvin_scene_B"]
    assert sample_frames(split, "calvin_scene_B", 1000, 0) == every  # fewer frames than asked: all


def test_only_frames_of_the_splits_episodes(calvin_root):
    val = CalvinSplit(calvin_root / "validation")  # ids jump between episodes: no frame of a gap is ever drawn
    ids = sorted((int(a), int(b)) for a, b in np.load(val.path / "ep_start_end_ids.npy"))
    gaps = [(end, start) for (_, end), (start, _) in zip(ids, ids[1:]) if start > end + 1]
    assert gaps
    frames = scene_frames(val, "calvin_scene_D")
    drawn = sample_frames(val, "calvin_scene_D", 300, 0)
    assert len(frames) == val.num_frames and len(drawn) == min(300, val.num_frames)
    for lo, hi in gaps:
        assert not np.any((frames > lo) & (frames < hi)) and not any(lo < f < hi for f in drawn)


def test_block_crops_are_dominated_by_their_colour(crops):
    blocks = [c for c in crops if c.object.endswith("_block")]
    assert {c.object for c in blocks} == {"red_block", "blue_block", "pink_block"}
    for c in blocks:
        own = c.object.split("_")[0]
        fr = colour_fractions(images.decode(c.image))
        assert fr[own] >= 0.15, (c.crop_id, fr)
        assert all(fr[own] > fr[other] for other in COLOURS if other != own), (c.crop_id, fr)


def test_drawer_crop_lies_over_the_drawer(crops, split):
    drawers = [c for c in crops if c.object == "drawer"]
    assert drawers
    for c in drawers:
        a = split.read(c.frame_index, ("scene_obs",))
        u, v = calvin_scene.project(calvin_scene.anchor(c.scene, a["scene_obs"], "drawer_handle"), c.scene)
        x0, y0, x1, y1 = c.box
        assert x0 <= u <= x1 and y0 <= v <= y1  # the drawer handle is inside the box
        bx0, by0, _, _ = filters.crop_bounds(c.box, 200, 200, PoolConfig())
        pixel = images.decode(c.image)[int(v) - by0, int(u) - bx0].astype(int)
        assert pixel.max() < 90 and pixel.max() - pixel.min() < 12, pixel  # the handle's dark grey


def test_filters_removed_occluded_cut_and_duplicate_crops(bank_dir, crops, split):
    _, files = bank_dir
    filtered = files[layout.objects_part(0)]["filtered"]
    # The arm works over these objects in calvin_root, and static objects repeat from frame to frame.
    assert filtered["gripper"] > 0 and filtered["occluded"] > 0 and filtered["duplicate"] > 0
    cfg = PoolConfig()
    for c in crops:
        a = split.read(c.frame_index, ("scene_obs", "robot_obs", "depth_static"))
        ref = calvin_scene.object_boxes(c.scene, a["scene_obs"], a["robot_obs"])[c.object]
        assert ref.gripper_overlap <= cfg.max_gripper_overlap and not ref.hidden
        assert filters.inside_fraction(ref) >= cfg.min_inside
        near = calvin_scene.static_camera(c.scene).depth(calvin_scene.object_extents(c.scene, a["scene_obs"])[c.object]).min()
        assert filters.occluded_fraction(a["depth_static"], c.box, near, cfg.occlusion_margin) <= cfg.max_occlusion
        assert not filters.crowded(c.box, c.object, calvin_scene.object_boxes(c.scene, a["scene_obs"], a["robot_obs"]), cfg)
    by_object: dict[str, list] = {}
    for c in crops:
        by_object.setdefault(c.object, []).append(filters.thumbnail(images.decode(c.image), cfg))
    for thumbs in by_object.values():
        for i, t in enumerate(thumbs):
            assert not filters.is_duplicate(t, thumbs[:i], cfg)


def test_occluded_fraction_counts_pixels_in_front():
    depth = np.full((20, 20), 4.0, np.float32)
    depth[:5, :] = 3.0  # something 1 m in front covers the top quarter
    assert filters.occluded_fraction(depth, (0, 0, 20, 20), near=3.9, margin=0.02) == pytest.approx(0.25)
    assert filters.occluded_fraction(np.zeros((20, 20)), (0, 0, 20, 20), 3.9, 0.02) == 0.0  # no depth recorded


def test_cut_by_border():
    cfg = PoolConfig()
    half_out = calvin_scene.Box(0.0, 0.0, 10.0, 10.0, raw=(-10.0, 0.0, 10.0, 10.0), clipped=True)
    assert filters.inside_fraction(half_out) == pytest.approx(0.5)
    assert filters.cut_by_border(half_out.as_tuple(), 200, 200, half_out, cfg)
    mostly_in = calvin_scene.Box(0.0, 0.0, 10.0, 10.0, raw=(-2.0, 0.0, 10.0, 10.0), clipped=True)
    assert not filters.cut_by_border(mostly_in.as_tuple(), 200, 200, mostly_in, cfg)
    # Without a scene-state box (not a CALVIN object), touching the border counts as cut.
    assert filters.cut_by_border((0.5, 50, 30, 80), 200, 200, None, cfg)
    assert not filters.cut_by_border((20, 50, 30, 80), 200, 200, None, cfg)
    assert filters.too_small((10, 10, 17, 40), cfg) and not filters.too_small((10, 10, 18, 18), cfg)


def test_crowded_rejects_a_crop_shared_with_a_neighbour():
    cfg = PoolConfig()
    box = lambda *b: calvin_scene.Box(*b, raw=b)  # noqa: E731
    # calvin_root frame 291: the blue block covers half of the pink block's box (the crop showed more blue than pink).
    pink = (53.1, 53.5, 70.9, 68.5)
    refs = {"pink_block": box(*pink), "blue_block": box(61.8, 47.4, 86.4, 70.3),
            "slider": box(58.3, 19.1, 158.2, 85.6),  # much larger: not a neighbour of comparable size
            "table": box(0.0, 75.4, 200.0, 125.1)}
    assert filters.crowded(pink, "pink_block", refs, cfg)
    assert not filters.crowded(pink, "pink_block", {k: v for k, v in refs.items() if k != "blue_block"}, cfg)
    # A part lying inside the box (the drawer's handle) does not crowd it.
    drawer = (47.7, 120.2, 167.0, 169.2)
    assert not filters.crowded(drawer, "drawer", {"drawer_handle": box(69.7, 131.1, 135.9, 159.1)}, cfg)


def test_build_is_deterministic(split, bank_dir, tmp_path):
    out, files = bank_dir
    again = build_bank(split, tmp_path, CONFIG)
    rel = layout.objects_part(0)
    assert again == files
    assert (tmp_path / rel).read_bytes() == (out / rel).read_bytes()
    other = build_bank(split, tmp_path / "seed1", ConvertConfig(subsets=("vos",), seed=1))
    assert other[rel]["sha256"] != files[rel]["sha256"]


def crop(obj: str, scene: str, status: str, n: int) -> Crop:
    return Crop(f"{obj}-{n:06d}-0", obj, n, scene, (0.0, 0.0, 10.0, 10.0), bytes([n]), "scene-state", 1.0, status)


def test_pools_ok_first_then_flagged_never_rejected():
    bank = ObjectPool([
        crop("red_block", "A", "ok", 1), crop("red_block", "B", "ok", 2), crop("red_block", "A", "flagged", 3),
        crop("red_block", "A", "rejected", 4), crop("drawer", "A", "flagged", 5), crop("drawer", "B", "flagged", 6),
        crop("led", "A", "rejected", 7),
    ])
    assert [c.frame_index for c in bank.pool("red_block", "A")] == [1]  # same scene, ok
    assert [c.frame_index for c in bank.pool("red_block", "C")] == [1, 2]  # no crop of C: any scene
    assert [c.frame_index for c in bank.pool("drawer", "B")] == [6]  # no ok crop at all: flagged ones
    assert [c.frame_index for c in bank.pool("drawer")] == [5, 6]
    assert bank.pool("led") == [] and not bank.has("led") and bank.objects == ["drawer", "red_block"]
    draws = {bank.draw("red_block", np.random.default_rng(s)).image for s in range(40)}
    assert draws == {bytes([1]), bytes([2])}  # never the flagged or rejected one while ok ones exist
    a = [bank.draw("red_block", np.random.default_rng(7)) for _ in range(3)]
    b = [bank.draw("red_block", np.random.default_rng(7)) for _ in range(3)]
    assert a == b
    with pytest.raises(LookupError):
        bank.draw("led", np.random.default_rng(0))


def test_load_bank(bank_dir, tmp_path):
    out, _ = bank_dir
    bank = load_bank(out, CONFIG)
    assert set(bank.objects) == set(calvin_scene.BLOCKS + calvin_scene.ARTICULATED)
    assert bank.vocabulary.find("the red block")[0].object == "red_block"
    with pytest.raises(ShardError, match="object bank is missing"):
        load_bank(tmp_path, CONFIG)


# -- review and reject on a converted shard set -------------------------------------------------------


@pytest.fixture()
def shards(calvin_root, tmp_path):
    from oe_data.convert import convert

    out = tmp_path / "shards"
    convert(calvin_root / "training", out, ConvertConfig(subsets=("vos",), objects_per_scene=8))
    return out


def test_contact_sheet(shards, tmp_path):
    from oe_data.objects.review import contact_sheet, read_crops

    sheet = tmp_path / "sheet.png"
    summary = contact_sheet(shards, sheet)
    crops = read_crops(shards)
    assert sum(sum(c.values()) for c in summary.values()) == len(crops)
    rgb = images.decode(sheet.read_bytes())
    assert rgb.shape[1] > 800 and rgb.shape[0] > 300
    # Every crop has an "ok" (green) border; the first crop's pixels are on the sheet, scaled up.
    green = np.all(rgb == (46, 160, 67), axis=-1).sum()
    assert green >= len(crops) * 4 * 100
    only = contact_sheet(shards, tmp_path / "blocks.png", objects=["red_block"])
    assert list(only) == ["red_block"]
    with pytest.raises(ConfigError, match="unknown status"):
        contact_sheet(shards, tmp_path / "x.png", statuses=["good"])


def test_reject_rewrites_part_and_manifest(shards):
    from oe_data.objects.review import read_crops, reject
    from oe_data.verify import verify

    crops = read_crops(shards)
    reds = [c.crop_id for c in crops if c.object == "red_block"]
    assert len(reds) >= 2
    assert reject(shards, reds[:1]) == reds[:1]
    assert reject(shards, reds[:1]) == []  # idempotent
    after = {c.crop_id: c.status for c in read_crops(shards)}
    assert after[reds[0]] == "rejected" and sum(s == "rejected" for s in after.values()) == 1
    manifest = json.loads((shards / layout.MANIFEST).read_text())
    entry = manifest["shards"]["objects"][0]
    path = shards / entry["path"]
    assert entry["sha256"] == sha256(path) and entry["bytes"] == path.stat().st_size and entry["rows"] == len(crops)
    verify(shards)  # checksums and schemas still hold
    bank = ObjectPool.from_shards(shards)
    assert reds[0] not in {c.crop_id for c in bank.pool("red_block")}
    assert {bank.draw("red_block", np.random.default_rng(s)).image for s in range(50)}.isdisjoint(
        {c.image for c in crops if c.crop_id == reds[0]})
    with pytest.raises(ConfigError, match="unknown crop id 'red_block-999999-0'"):
        reject(shards, ["red_block-999999-0"])


def test_cli_review_and_reject(shards, tmp_path):
    from cli.data_objects import objects_app

    runner = CliRunner()
    sheet = tmp_path / "sheet.png"
    result = runner.invoke(objects_app, ["review", str(shards), "--out", str(sheet)])
    assert result.exit_code == 0, result.output
    assert sheet.exists() and "crops" in result.output
    crop_id = pa.ipc.open_file(str(shards / layout.objects_part(0))).read_all().column("crop_id")[0].as_py()
    result = runner.invoke(objects_app, ["reject", str(shards), crop_id])
    assert result.exit_code == 0 and "rejected 1 crop(s)" in result.output
    result = runner.invoke(objects_app, ["reject", str(shards), "nope-000001-0"])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "unknown crop id 'nope-000001-0'" in lines[0]
    result = runner.invoke(objects_app, ["review", str(tmp_path / "not_shards"), "--out", str(sheet)])
    assert result.exit_code == 2


def test_one_pool_config_and_the_suite_differs_only_where_it_says():
    from dataclasses import asdict

    from oe_bench.assets import SUITE_OCCLUSION, SUITE_POOL

    bank = asdict(PoolConfig())
    changed = lambda cfg: {k for k, v in asdict(cfg).items() if bank[k] != v}  # noqa: E731
    assert SUITE_POOL.min_inside == 0.7 and changed(SUITE_POOL) == set()  # the light bulb needs <= 0.75
    assert changed(SUITE_OCCLUSION) == {"max_occlusion", "occlusion_margin"}
    assert SUITE_OCCLUSION.max_occlusion < PoolConfig().max_occlusion


def test_the_pool_serves_suite_images_as_it_serves_bank_crops():
    from oe_bench.assets import ObjectImage

    def image(obj, n, scene=None):
        return ObjectImage(obj, np.full((4, 4, 3), n, np.uint8), None,
                           {"source": "folder" if scene is None else "frame", "n": n, **({"scene": scene} if scene else {})})

    user = ObjectPool([image("red_block", 1), image("red_block", 2)])
    crops = ObjectPool([image("red_block", 3, "calvin_scene_A"), image("drawer", 4, "calvin_scene_B")])
    merged = user.merged(crops, ["drawer"])  # the folder covers red_block; drawer comes from the crops
    assert [i.provenance["n"] for i in merged.items("red_block")] == [1, 2] and merged.objects == ["drawer", "red_block"]
    assert merged.draw("drawer", np.random.default_rng(0)).provenance["n"] == 4
    assert {merged.draw("red_block", np.random.default_rng(s)).provenance["n"] for s in range(30)} == {1, 2}
    summary = merged.summary()
    assert summary["drawer"]["scenes"] == ["calvin_scene_B"] and summary["red_block"]["source"] == "folder"
    assert crops.draw("red_block", np.random.default_rng(0), "calvin_scene_B").provenance["n"] == 3  # no B crop: any
    assert merged.crop_of(b"no such png") is None


class _FixedBoxes:
    """An open-vocabulary stand-in: one box per object per image, wherever the image is."""

    name = "owlv2"

    def detect(self, images, objects, contexts):
        return [[Detection(obj, (40.0 + 30 * k, 60.0, 100.0 + 30 * k, 120.0), 0.9) for k, obj in enumerate(objects)]
                for _ in images]


def test_a_scene_without_facts_gets_the_image_tests_only(split, monkeypatch):
    """A CALVIN split naming a scene that scene_geometry has no facts for: crops are still cut, judged by the
    image tests alone (no scene-state cross-check), instead of the conversion stopping."""
    frames = scene_frames(split, split.scenes[0])[:2]
    monkeypatch.setattr(split, "scene_of", lambda frame: "calvin_scene_X")
    assert not split.scene_model.knows("calvin_scene_X") and split.scene_model.knows(split.scenes[0])
    filtered: Counter = Counter()
    objects = ["red_block", "drawer"]
    crops = detect_crops(split, frames, objects, _FixedBoxes(), PoolConfig(), {o: [] for o in objects}, filtered)
    assert {c.scene for c in crops} == {"calvin_scene_X"} and {c.object for c in crops} <= set(objects)
    assert crops and all(c.frame_index in frames for c in crops)
    assert not filtered.keys() & {"gripper", "crowded", "occluded"}  # the scene-model tests never ran
