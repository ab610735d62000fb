"""The source registry: every registered source, opened on its committed fixture, satisfies one contract."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from fixtures import CALVIN_TINY, LEROBOT_WRITTEN as WRITTEN
from oe_data.errors import SourceError
from oe_data.sources.protocol import METADATA_KEYS, Source, missing_members
from oe_data.sources.registry import SOURCES, SourceRef, detect, open_source

# One committed fixture per registered kind: (path, split names, whether the path is a root).
FIXTURES = {
    "calvin": (CALVIN_TINY, ["training", "validation"], True),
    "lerobot": (WRITTEN / "video", ["video"], False),
}
CONTRACT = {"kind", "path", "name", "fingerprint", "frames", "episodes", "windows", "scenes", "fps", "cameras",
            "vectors", "action", "action_bounds", "state"}  # COMMON.md's contract, written out


def test_every_registered_source_has_a_fixture():
    assert set(FIXTURES) == set(SOURCES) and set(METADATA_KEYS) == CONTRACT


def _needs(kind: str) -> None:
    if kind == "lerobot":
        pytest.importorskip("av")  # the `lerobot` extra


@pytest.mark.parametrize("kind", sorted(SOURCES))
def test_source_contract(kind):
    _needs(kind)
    path, names, is_root = FIXTURES[kind]
    assert detect(path) == kind
    opened = open_source(path)
    assert opened.kind == kind and list(opened.splits) == names and opened.is_root == is_root
    for source in opened.splits.values():
        assert isinstance(source, Source) and missing_members(source) == []
        meta = json.loads(json.dumps(source.metadata()))  # plain data
        assert list(meta)[: len(METADATA_KEYS)] == list(METADATA_KEYS) and meta["kind"] == kind
        assert meta["frames"] == source.num_frames and meta["windows"] == len(source.windows)
        assert [c["name"] for c in meta["cameras"]] == [c.name for c in source.cameras]
        assert [v["dim"] for v in meta["vectors"]] == [v.dim for v in source.vectors]
        assert meta["action"] in [v.name for v in source.vectors]
        frames = [source.episodes[0].start, source.episodes[0].start + 3, source.episodes[-1].end]
        streamed = dict(source.iter_frames(frames))
        assert list(streamed) == frames
        for frame in frames:
            arrays = source.read(frame)
            assert set(arrays) >= {c.name for c in source.cameras} | {v.name for v in source.vectors}
            for camera in source.cameras:
                assert arrays[camera.name].shape == camera.shape and arrays[camera.name].dtype == np.uint8
                assert np.array_equal(streamed[frame][camera.name], arrays[camera.name])
            for vector in source.vectors:
                assert arrays[vector.name].shape == (vector.dim,)
                assert np.array_equal(streamed[frame][vector.name], arrays[vector.name])
        for w in source.windows:  # every annotated window lies inside one episode, with its text
            episode = source.episode_of(w.start)
            assert episode.index == w.episode and w.end <= episode.end and w.text.strip()


@pytest.mark.parametrize("kind", sorted(SOURCES))
def test_reference_reopens_the_same_split_in_a_worker(kind):
    _needs(kind)
    path, names, _ = FIXTURES[kind]
    source = open_source(path).splits[names[-1]]
    ref = pickle.loads(pickle.dumps(SourceRef.of(source)))
    again = ref.open()
    assert again is ref.open()  # cached per process
    assert again.fingerprint == source.fingerprint and again.metadata() == source.metadata()


def test_unknown_input_names_the_path_and_what_was_looked_for(tmp_path):
    with pytest.raises(SourceError) as err:
        open_source(tmp_path)
    text = str(err.value)
    assert str(tmp_path) in text and "CALVIN split folder" in text and "meta/info.json" in text
    with pytest.raises(SourceError, match="does not exist"):
        open_source(tmp_path / "nope")


def test_frame_record_names_cameras_and_vectors():
    from oe_data.records import Frame

    frame = Frame(3, 0, "", {"top": np.zeros((2, 2, 3), np.uint8)}, {"action": np.arange(4.0)})
    assert frame.top.shape == (2, 2, 3) and frame.action.tolist() == [0, 1, 2, 3]
    assert [img.shape for img in frame.observation] == [(2, 2, 3)]
    again = pickle.loads(pickle.dumps(frame))
    assert again.frame_index == 3 and np.array_equal(again.action, frame.action)
    with pytest.raises(AttributeError, match="no camera or vector 'rgb_static'"):
        frame.rgb_static  # noqa: B018


def test_calvin_frames_schema_is_format_2s():
    """The frames schema built from CALVIN's specs is exactly the one format 2 fixed by hand (so shards stay byte-identical)."""
    import pyarrow as pa

    from oe_data.schema import frames_schema
    from oe_data.sources.calvin import shapes

    binary = [pa.field(n, pa.binary(), nullable=False) for n in ("rgb_static", "rgb_gripper")]
    crcs = [pa.field(f"{n}_crc32", pa.uint32(), nullable=False) for n in ("rgb_static", "rgb_gripper")]
    vectors = [pa.field(n, pa.list_(pa.float64(), d), nullable=False)
               for n, d in (("actions", 7), ("rel_actions", 7), ("robot_obs", 15), ("scene_obs", 24))]
    expected = pa.schema([pa.field("frame_index", pa.int64(), nullable=False), pa.field("episode", pa.int32(), nullable=False),
                          pa.field("scene", pa.string(), nullable=False), *binary, *crcs, *vectors])
    assert frames_schema(shapes.CAMERAS, shapes.VECTORS).equals(expected, check_metadata=True)
