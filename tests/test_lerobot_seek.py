"""A read that starts inside a video file (a conversion job's first frame) seeks to the keyframe before it instead
of decoding the file from its start, and gives the same pixels as a read from the start."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("av")  # the `lerobot` extra

from fixtures.generate_lerobot import LeRobotFixture, generate  # noqa: E402
from oe_data.sources.lerobot import LeRobotSource  # noqa: E402
from oe_data.sources.lerobot import video  # noqa: E402

TOP = "observation.images.top"


def test_a_read_inside_a_file_seeks_and_keeps_the_pixels(tmp_path, monkeypatch):
    # Episode 1 starts 24 frames (1.6 s at 15 fps) into the first mp4, which holds episodes 0 and 1.
    source = LeRobotSource(generate(tmp_path / "set", LeRobotFixture()))
    episode = source.episodes[1]
    assert episode.start / source.fps > video.SEEK_AHEAD_S
    frames = list(range(episode.start, episode.end + 1))
    whole = {f: a[TOP] for f, a in source.iter_frames(range(episode.end + 1), (TOP,))}
    decoded = []
    advance = video.VideoCursor._advance
    monkeypatch.setattr(video.VideoCursor, "_advance", lambda self, *a: decoded.append(1) or advance(self, *a))
    inside = dict(source.iter_frames(frames, (TOP,)))
    assert all(np.array_equal(inside[f][TOP], whole[f]) for f in frames)
    assert len(decoded) <= len(frames) + 4, len(decoded)  # from a keyframe at most a few frames back, not frame 0
