"""VOS on a LeRobot source: the object vocabulary from the task texts or --vocabulary, crops from an open-vocabulary
detector (tiny random Grounding DINO / OWLv2 built offline: their boxes are random, so the tests assert on structure,
pixels and determinism, not on what they find), and VOS skipped with a reason when no detector can run."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing is ever downloaded
pytest.importorskip("av")  # the `lerobot` extra

from cli.data import app  # noqa: E402
from fixtures.generate_lerobot import LeRobotFixture, generate  # noqa: E402
from oe_data import images  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import RunOptions, convert  # noqa: E402
from oe_data.objects import filters  # noqa: E402
from oe_data.objects.bank import bank_camera, bank_vocabulary  # noqa: E402
from oe_data.objects.extract import extract_vocabulary, noun_phrases  # noqa: E402
from oe_data.shards.files import sha256  # noqa: E402
from oe_data.shards.reader import ShardSet  # noqa: E402
from oe_data.sources.lerobot import LeRobotSource  # noqa: E402
from oe_data.verify import verify  # noqa: E402

TOP = "observation.images.top"
# 128 px top camera: the tiny detectors' random boxes are mostly under PoolConfig.min_side at 64 px.
FIXTURE = LeRobotFixture(cameras={TOP: (128, 128), "observation.images.wrist": (48, 64)})
VOS = dict(subsets=("lang", "vos"), fractions={"lang": 1.0, "vos": 1.0}, objects_per_scene=16)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return generate(tmp_path_factory.mktemp("lerobot") / "set", FIXTURE)


@pytest.fixture(scope="module")
def dino(dataset, tiny_detector_dirs, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dino") / "shards"
    dino_model = str(tiny_detector_dirs["grounding-dino"])
    convert(dataset, out, ConvertConfig(detector="grounding-dino", detector_model=dino_model, **VOS))
    return out


def test_noun_phrases_and_the_extracted_vocabulary():
    assert noun_phrases("Put the blue cup into a bowl, then close the drawer.") == ["blue cup", "bowl", "drawer"]
    assert noun_phrases("push the red block to the left") == ["red block"]  # "the left" is a place
    texts = ["pick up the red block", "open the drawer", "close the drawer", "wipe the table"]
    # drawer recurs in two texts, red block pairs a colour with a noun; the table appears once.
    assert extract_vocabulary(texts) == {"drawer": ("drawer",), "red_block": ("red block",)}
    assert extract_vocabulary(reversed(texts)) == extract_vocabulary(texts)


def test_bank_reads_the_first_camera_and_the_tasks_vocabulary(dataset, tmp_path):
    source = LeRobotSource(dataset)
    assert bank_camera(source) == TOP
    assert bank_vocabulary(source, ConvertConfig()).objects == ["drawer", "red_block"]
    user = tmp_path / "vocab.json"
    user.write_text(json.dumps({"cube": ["red block", "block"]}))
    assert bank_vocabulary(source, ConvertConfig(vocabulary=str(user))).phrases == {"cube": ("red block", "block")}
    assert bank_camera(LeRobotSource(dataset, cameras=["observation.images.wrist"])) == "observation.images.wrist"


def test_info_prints_the_extracted_vocabulary(dataset):
    result = CliRunner().invoke(app, ["info", str(dataset)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "VOS objects (from the task texts): drawer, red_block" in result.output


def test_crops_are_pixels_of_sampled_frames(dino, dataset):
    ds = ShardSet(dino)
    crops = ds.objects.to_pylist()
    assert crops and {c["object"] for c in crops} <= {"drawer", "red_block"}
    assert all(c["detector"] == "grounding-dino" and c["status"] == "ok" and c["scene"] == "" for c in crops)
    source = LeRobotSource(dataset)
    for c in crops:
        frame = source.read(c["frame_index"], (TOP,))[TOP]  # crops come from the source's decode, exactly (PNG)
        x0, y0, x1, y1 = filters.crop_bounds(tuple(c["box"]), 128, 128, filters.PoolConfig())
        assert np.array_equal(images.decode(c["image"]), frame[y0:y1, x0:x1])
    entry = ds.manifest["shards"]["objects"][0]
    assert sum(entry["objects"].values()) == len(crops) and entry["settings"]["detector"] == "grounding-dino"
    report = verify(dino)
    assert report.samples["vos"] == len(list(ds.iter_samples("vos"))) and report.images_decoded > 0


def test_vos_samples_show_the_bank_crops_for_the_task_phrases(dino):
    ds = ShardSet(dino)
    objects_of: dict[bytes, set] = {}  # random boxes: one box may be both objects' crop in a frame
    for c in ds.objects.to_pylist():
        objects_of.setdefault(c["image"], set()).add(c["object"])
    samples = list(ds.iter_samples("vos"))
    assert len(samples) == len(list(ds.iter_samples("lang")))
    shown = 0
    for s in samples:
        mentioned = {"drawer" if "drawer" in s.source_text else "red_block"}
        pieces = [seg.text for seg in s.instruction if seg.image is None]
        crops = [seg.image for seg in s.instruction if seg.image is not None]
        assert all(mentioned <= objects_of[image] for image in crops)  # a crop of the object the phrase names
        assert "".join(pieces) in {s.source_text.replace(p, "") for p in ("drawer", "red block")} | {s.source_text}
        shown += len(crops)
    assert shown > 0


def test_same_bank_and_samples_whatever_the_worker_count(dino, dataset, tiny_detector_dirs, tmp_path):
    out = tmp_path / "two"
    dino_model = str(tiny_detector_dirs["grounding-dino"])
    convert(dataset, out, ConvertConfig(detector="grounding-dino", detector_model=dino_model, **VOS),
            RunOptions(workers=2))
    files = sorted(p.relative_to(dino) for p in dino.rglob("*.arrow"))
    assert files and files == sorted(p.relative_to(out) for p in out.rglob("*.arrow"))
    assert all(sha256(dino / f) == sha256(out / f) for f in files)


def test_owlv2_bank_is_built_and_judged(dataset, tiny_detector_dirs, tmp_path):
    out = tmp_path / "owl"
    convert(dataset, out, ConvertConfig(detector="owlv2", detector_model=str(tiny_detector_dirs["owlv2"]), **VOS))
    ds = ShardSet(out)
    entry = ds.manifest["shards"]["objects"][0]
    # Every box the random model returned was judged (kept or filtered with a reason); VOS falls back to the text.
    assert sum(entry["filtered"].values()) + len(ds.objects) > 0
    assert "vos" not in ds.manifest.get("not_built", {})
    counts = ds.manifest["counts"]
    assert counts["samples"]["vos"] + counts["skipped"]["vos"] == len(LeRobotSource(dataset).windows)


@pytest.mark.parametrize("options", [[], ["--detector", "owlv2", "--detector-model", "nobody/not-cached"]])
def test_without_weights_vos_is_skipped_with_a_reason(dataset, tmp_path, options):
    out = tmp_path / "shards"
    result = CliRunner().invoke(app, ["convert", str(dataset), "--out", str(out), "--subsets", "lang,vos", *options])
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    why = manifest["not_built"]["vos"]
    assert ("scene model" in why) if not options else ("no owlv2 weights" in why and "nobody/not-cached" in why)
    assert "\n" not in why and not ShardSet(out).manifest["shards"].get("objects")
