"""Detectors: the registry, tiny OWLv2 / Grounding DINO built offline from configs, and the scene-state cross-check."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing is ever downloaded

from collections import Counter

import numpy as np
import pytest

from oe_data.config import ConvertConfig
from oe_data.detect.base import Detection, FrameContext
from oe_data.detect.registry import OPEN_VOCABULARY, make_detector, resolve_model
from oe_data.errors import ConfigError
from oe_data.objects.bank import build_crops
from oe_data.objects.filters import PoolConfig
from oe_data.sources.calvin import scene as calvin_scene
from oe_data.sources.calvin import CalvinSplit

OBJECTS = ["red_block", "drawer", "led", "slider"]


@pytest.fixture(scope="module")
def frames(calvin_root):
    split = CalvinSplit(calvin_root / "training")
    out = []
    for f in (0, 100, 200):
        a = split.read(f, ("rgb_static", "scene_obs", "robot_obs"))
        out.append((a["rgb_static"], FrameContext(f, split.scene_of(f), a["scene_obs"], a["robot_obs"])))
    return out


def test_unknown_detector_and_missing_model_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown detector 'yolo'"):
        make_detector("yolo")
    for name in OPEN_VOCABULARY:
        with pytest.raises(ConfigError, match="model path does not exist") as err:
            make_detector(name, str(tmp_path / "no_such_model"))
        assert str(tmp_path / "no_such_model") in err.value.line()
        with pytest.raises(ConfigError, match="does not exist"):
            make_detector(name, "./models/nowhere")
    (tmp_path / "weights.bin").write_bytes(b"x")
    with pytest.raises(ConfigError, match="not a folder"):
        make_detector("owlv2", str(tmp_path / "weights.bin"))
    with pytest.raises(ConfigError, match="takes no model"):
        make_detector("scene-state", "google/owlv2-base-patch16-ensemble")
    assert resolve_model(None, "org/model") == "org/model"
    assert resolve_model("org/model", "x") == "org/model"  # a hub id, loaded (or refused) by transformers


def test_folder_that_is_not_a_model_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot load model") as err:
        make_detector("owlv2", str(tmp_path), device="cpu")
    assert "\n" not in err.value.line()


def test_cli_unknown_detector_exits_2(tmp_path):
    from typer.testing import CliRunner

    from cli.data import app
    from tests.factories import make_split

    src = make_split(tmp_path / "src", episodes=((0, 59),), window=20, step=20)
    result = CliRunner().invoke(app, ["convert", str(src), "--out", str(tmp_path / "out"), "--subsets", "vos",
                                      "--detector", "yolo"])
    assert result.exit_code == 2 and "unknown detector 'yolo'" in result.output


def check_structure(results, n_images: int, objects: list[str]) -> None:
    assert len(results) == n_images
    for dets in results:
        assert all(isinstance(d, Detection) for d in dets)
        names = [d.object for d in dets]
        assert len(names) == len(set(names)) and set(names) <= set(objects)  # at most one box per object
        for d in dets:
            x0, y0, x1, y1 = d.box
            assert 0 <= x0 <= x1 <= 200 and 0 <= y0 <= y1 <= 200
            assert 0.0 <= d.score <= 1.0


@pytest.mark.parametrize("name", OPEN_VOCABULARY)
def test_tiny_open_vocabulary_detector(name, tiny_detector_dirs, frames):
    det = make_detector(name, str(tiny_detector_dirs[name]), device="cpu")
    assert det.name == name and det.device == "cpu"
    det.threshold = 0.0  # a random model's scores are meaningless: keep every best box
    images = [im for im, _ in frames]
    contexts = [c for _, c in frames]
    det.batch_size = 8
    whole = det.detect(images, OBJECTS, contexts)
    check_structure(whole, 3, OBJECTS)
    assert all(len(d) >= 1 for d in whole)
    # Batching does not change the answer.
    det.batch_size = 2
    split_batches = det.detect(images, OBJECTS, contexts)
    for a, b in zip(whole, split_batches):
        assert [x.object for x in a] == [x.object for x in b]
        np.testing.assert_allclose([x.box for x in a], [x.box for x in b], atol=1e-3)
        np.testing.assert_allclose([x.score for x in a], [x.score for x in b], atol=1e-4)
    # A high threshold keeps nothing.
    det.threshold = 1.01
    assert det.detect(images, OBJECTS, contexts) == [[], [], []]


def test_scene_state_detector_boxes(frames):
    det = make_detector("scene-state")
    results = det.detect([im for im, _ in frames], OBJECTS, [c for _, c in frames])
    check_structure(results, 3, OBJECTS)
    for (image, ctx), dets in zip(frames, results):
        ref = calvin_scene.object_boxes(ctx.scene, ctx.scene_obs, ctx.robot_obs)
        for d in dets:
            assert d.score == 1.0
            np.testing.assert_allclose(d.box, ref[d.object].as_tuple(), atol=1e-6)


class Shifted:
    """A stand-in open-vocabulary detector: scene-state boxes, the blue block's moved far off its object."""

    name = "owlv2"

    def detect(self, images, objects, contexts):
        out = make_detector("scene-state").detect(images, objects, contexts)
        moved = []
        for dets in out:
            row = []
            for d in dets:
                if d.object == "blue_block":
                    x0, y0, x1, y1 = d.box
                    w, h = x1 - x0, y1 - y0
                    nx0 = 0.0 + 40 if x0 > 100 else 150.0  # the other half of the image
                    d = Detection(d.object, (nx0, y0, nx0 + w, y1), 0.9)
                row.append(d)
            moved.append(row)
        return moved


def test_cross_check_flags_low_iou_boxes(calvin_root):
    split = CalvinSplit(calvin_root / "training")
    cfg = PoolConfig()
    crops, _ = build_crops(split, ConvertConfig(subsets=("vos",), objects_per_scene=10), detector=Shifted(), cfg=cfg)
    statuses = Counter((c.object, c.status) for c in crops)
    assert statuses[("blue_block", "flagged")] >= 1 and statuses[("blue_block", "ok")] == 0
    assert statuses[("red_block", "ok")] >= 1 and statuses[("red_block", "flagged")] == 0
    for c in crops:
        a = split.read(c.frame_index, ("scene_obs", "robot_obs"))
        ref = calvin_scene.object_boxes(c.scene, a["scene_obs"], a["robot_obs"])[c.object]
        iou = calvin_scene.Box(*c.box, raw=c.box).iou(ref)
        assert (c.status == "flagged") == (iou < cfg.min_iou), c.crop_id
        assert c.detector == "owlv2"


def test_tiny_owlv2_bank_structure(calvin_root, tiny_detector_dirs):
    """The whole bank path with a real (tiny) OWLv2: every kept crop is cross-checked (ok or flagged)."""
    split = CalvinSplit(calvin_root / "training")
    det = make_detector("owlv2", str(tiny_detector_dirs["owlv2"]), device="cpu")
    det.threshold = 0.0
    crops, filtered = build_crops(split, ConvertConfig(subsets=("vos",), objects_per_scene=3), detector=det)
    kept = len(crops) + sum(filtered.values())
    assert kept >= 3  # boxes were produced and judged
    assert all(c.detector == "owlv2" and c.status in ("ok", "flagged") for c in crops)
