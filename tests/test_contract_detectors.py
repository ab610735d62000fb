"""Every registered detector against one contract, on frames of the committed fixture: one list per image, at
most one box per queried object, boxes inside the image, scores in [0, 1], labels only from the query, the same
answer twice and from a second instance. Open-vocabulary detectors are tiny random models built offline."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing is ever downloaded

import numpy as np
import pytest

from oe_data.detect.base import Detection, FrameContext
from oe_data.detect.registry import DETECTORS, OPEN_VOCABULARY, make_detector
from oe_data.sources.calvin import CalvinSplit

from tests.conftest import FIXTURE

QUERY = ["red_block", "blue_block", "drawer", "slider", "led"]


@pytest.fixture(scope="module")
def frames():
    """Three fixture frames of different scenes and states, with their scene/robot state."""
    split = CalvinSplit(FIXTURE / "training")
    picks = [split.windows[0].start, split.windows[len(split.windows) // 2].end, split.windows[-1].end]
    out = []
    for f in picks:
        a = split.read(f, ("rgb_static", "scene_obs", "robot_obs"))
        out.append((a["rgb_static"], FrameContext(f, split.scene_of(f), a["scene_obs"], a["robot_obs"])))
    return out


@pytest.fixture(scope="module")
def build(tiny_detector_dirs):
    """name -> a function building a fresh detector of that name (tiny saved models for the open-vocabulary ones)."""

    def make(name: str):
        if name not in OPEN_VOCABULARY:
            return make_detector(name)
        det = make_detector(name, str(tiny_detector_dirs[name]), device="cpu")
        det.threshold = 0.0  # a random model's scores mean nothing: keep every best box, so there is a box to check
        return det

    return make


def check_contract(results, frames, query) -> None:
    assert len(results) == len(frames)
    for dets, (image, _) in zip(results, frames):
        h, w = image.shape[:2]
        assert all(isinstance(d, Detection) for d in dets)
        labels = [d.object for d in dets]
        assert len(labels) == len(set(labels)) and set(labels) <= set(query)
        for d in dets:
            x0, y0, x1, y1 = d.box
            assert 0 <= x0 <= x1 <= w and 0 <= y0 <= y1 <= h, d
            assert 0.0 <= d.score <= 1.0 and np.isfinite(d.score), d


@pytest.mark.parametrize("name", list(DETECTORS))
def test_every_detector_keeps_the_contract(name, build, frames):
    det = build(name)
    assert det.name == name
    images, contexts = [im for im, _ in frames], [c for _, c in frames]
    first = det.detect(images, QUERY, contexts)
    check_contract(first, frames, QUERY)
    assert sum(len(d) for d in first) >= 1  # something was found, so the checks above checked boxes
    assert det.detect(images, QUERY, contexts) == first  # the same call, the same answer
    same(build(name).detect(images, QUERY, contexts), first)  # and from a second instance


def same(results, expected) -> None:
    """The same labels, and boxes and scores up to float noise (batched matrix products may round differently)."""
    assert len(results) == len(expected)
    for a, b in zip(results, expected):
        assert [x.object for x in a] == [x.object for x in b]
        np.testing.assert_allclose([x.box for x in a], [x.box for x in b], atol=1e-3)
        np.testing.assert_allclose([x.score for x in a], [x.score for x in b], atol=1e-4)


@pytest.mark.parametrize("name", list(DETECTORS))
def test_labels_follow_the_query(name, build, frames):
    det = build(name)
    images, contexts = [im for im, _ in frames], [c for _, c in frames]
    few = QUERY[:2]
    results = det.detect(images, few, contexts)
    check_contract(results, frames, few)
    same(det.detect(images[:1], few, contexts[:1]), results[:1])  # an image's answer does not depend on its batch
    assert det.detect([], QUERY, []) == []
