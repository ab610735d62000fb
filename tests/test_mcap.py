"""MCAP recordings: Foxglove channels, round trip against the Arrow shards, deterministic bytes, bad files."""

from __future__ import annotations

import importlib.util
import json
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader

from oe_data import images
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.errors import ShardError
from oe_data.records import Sample, Segment
from oe_data.shards.mcap_reader import read_mcap
from oe_data.shards.mcap_writer import frame_time, write_mcap
from oe_data.shards.reader import ShardSet
from oe_data.sources.calvin import shapes
from oe_data.sources.calvin.model import CalvinSceneModel
from oe_data.sources.calvin.scene import block_slots
from oe_data.sources.protocol import camera_entry

# What write_mcap needs of a source (its specs, fps, scene model), and what read_mcap needs back (camera names).
CALVIN = SimpleNamespace(cameras=shapes.CAMERAS, vectors=shapes.VECTORS, fps=shapes.FPS, scene_model=CalvinSceneModel())
CALVIN_META = {"cameras": [camera_entry(c) for c in shapes.CAMERAS]}

SUBSETS = ("lang", "vdl", "vgr") + (("oif",) if importlib.util.find_spec("oe_data.subsets.oif") else ())
NS = 1_000_000_000


@pytest.fixture(scope="module")
def converted(calvin_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "shards"
    config = ConvertConfig(subsets=SUBSETS, format="both", shard_size=200)
    convert(calvin_root / "training", out, config)
    return ShardSet(out)


def _summary(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def _raw(path, topic):
    with open(path, "rb") as f:
        return [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def _png(rgb):
    return images.encode(np.asarray(rgb, np.uint8), "png")


def _synthetic(n=3, first=10, scene="calvin_scene_A"):
    rng = np.random.default_rng(7)
    cols = {"frame_index": list(range(first, first + n)), "episode": [0] * n, "scene": [scene] * n}
    cols["rgb_static"] = [images.encode(rng.integers(0, 255, (200, 200, 3), dtype=np.uint8)) for _ in range(n)]
    cols["rgb_gripper"] = [images.encode(rng.integers(0, 255, (84, 84, 3), dtype=np.uint8)) for _ in range(n)]
    for key, dim in (("actions", 7), ("rel_actions", 7), ("robot_obs", 15), ("scene_obs", 24)):
        cols[key] = [rng.normal(size=dim) for _ in range(n)]
    red, blue = _png(np.full((20, 30, 3), (255, 0, 0))), _png(np.full((16, 16, 3), (0, 0, 255)))
    vos = Sample("vos-0000001", "vos", "stack_block", "stack the red block on the blue one", first, first + n - 1,
                 (Segment(text="grasp the "), Segment(image=red), Segment(text=" and put it into "), Segment(image=blue)))
    vdl = Sample("vdl-0000001", "vdl", "stack_block", "stack", first + 1, first + 99,
                 (Segment(text="perform the demonstrated actions in "), Segment(frame=first + 1), Segment(text=" "),
                  Segment(frame=first + 99)))
    return cols, [vdl, vos], red, blue


def test_round_trip_equals_arrow(converted):
    parts = converted.manifest["shards"]["mcap"]
    assert len(parts) == 3  # one recording per frame shard (473 frames, 200 per job)
    seen_frames, seen_samples = [], {}
    for part in parts:
        rec = read_mcap(converted.root / part["path"], converted.manifest["source"])
        assert part["rows"] == len(rec.frame_index)
        for pos, fid in enumerate(rec.frame_index.tolist()):
            row = converted.frame_row(fid)
            assert rec.images["rgb_static"][pos] == row["rgb_static"]
            assert rec.images["rgb_gripper"][pos] == row["rgb_gripper"]
            for key in ("actions", "rel_actions", "robot_obs", "scene_obs"):
                np.testing.assert_array_equal(rec.vectors[key][pos], np.asarray(row[key]))
            assert (rec.episode[pos], rec.scene[pos]) == (row["episode"], row["scene"])
        for fid in rec.frame_index[::50].tolist():  # decoded pixels, spot-checked
            a, b = rec.frame(fid), converted.frame(fid)
            np.testing.assert_array_equal(a.rgb_static, b.rgb_static)
            np.testing.assert_array_equal(a.rgb_gripper, b.rgb_gripper)
        for sample in rec.samples:
            assert rec.frame_index[0] <= sample.start_frame <= rec.frame_index[-1]
            seen_samples[sample.sample_id] = sample
        seen_frames.extend(rec.frame_index.tolist())
    assert seen_frames == converted.frame_indices.tolist()
    arrow = {s.sample_id: s for subset in converted.subsets for s in converted.iter_samples(subset)}
    assert seen_samples == arrow
    if "oif" in SUBSETS:
        assert any(seg.image for s in arrow.values() for seg in s.instruction)


def test_foxglove_channels_and_times(converted):
    path = converted.root / converted.manifest["shards"]["mcap"][0]["path"]
    summary = _summary(path)
    topics = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    for cam in ("/camera/static", "/camera/gripper"):
        encoding, schema = topics[cam]
        assert (encoding, schema.name, schema.encoding) == ("protobuf", "foxglove.CompressedImage", "protobuf")
    for topic in ("/actions", "/rel_actions", "/robot_obs", "/scene_obs", "/instruction"):
        assert topics[topic][0] == "json" and topics[topic][1].encoding == "jsonschema"
    assert {i.compression for i in summary.chunk_indexes} == {"zstd"} and len(summary.chunk_indexes) > 1
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/camera/static"] == counts["/rel_actions"] == 200

    with open(path, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages(topics=["/camera/static"]):
            assert msg.log_time == frame_time(msg.sequence)
            assert abs(msg.log_time - msg.sequence * NS / 30) < 1
    rel = _raw(path, "/rel_actions")
    t, first = rel[0]
    assert t == 0 and list(first)[:3] == ["frame_index", "episode", "scene"]
    assert [first[k] for k in ("x", "y", "z", "euler_x", "euler_y", "euler_z", "gripper")] == \
        converted.frame_row(0)["rel_actions"]
    instr = _raw(path, "/instruction")
    assert instr and all(t == frame_time(m["start_frame"]) for t, m in instr)
    assert [m["start_frame"] for _, m in instr] == sorted(m["start_frame"] for _, m in instr)
    vdl = next(m for _, m in instr if m["subset"] == "vdl")
    assert vdl["text"] == "perform the demonstrated actions in <img> <img> <img> <img>"
    assert [s["kind"] for s in vdl["segments"]] == ["text", "frame", "text", "frame", "text", "frame", "text", "frame"]
    assert vdl["segments"][1]["topic"] == "/instruction/image/0" and vdl["task"]


def test_scene_obs_blocks_named_by_colour(converted):
    # Scene A's block slots are pink, blue, red (not the documented red, blue, pink).
    path = converted.root / converted.manifest["shards"]["mcap"][0]["path"]
    msg = next(m for _, m in _raw(path, "/scene_obs") if m["scene"] == "calvin_scene_A")
    obs = np.asarray(converted.frame_row(msg["frame_index"])["scene_obs"])
    for colour, sl in block_slots("calvin_scene_A").items():
        assert [msg[f"{colour}_block_{p}"] for p in ("x", "y", "z")] == obs[sl][:3].tolist()
    assert msg["drawer"] == obs[1] and msg["lightbulb"] == obs[4]


def test_same_input_same_bytes(calvin_root, tmp_path):
    config = ConvertConfig(subsets=("lang", "vdl", "vgr"), format="mcap")
    digests = []
    for name in ("a", "b"):
        manifest = convert(calvin_root / "validation", tmp_path / name, config)["validation"]
        digests.append([(e["path"], e["sha256"]) for e in manifest["shards"]["mcap"]])
    assert digests[0] == digests[1] and digests[0]
    cols, samples, _, _ = _synthetic()
    write_mcap(tmp_path / "x.mcap", cols, samples, CALVIN, config.image_codec, config.digest())
    write_mcap(tmp_path / "y.mcap", cols, samples, CALVIN, config.image_codec, config.digest())
    assert (tmp_path / "x.mcap").read_bytes() == (tmp_path / "y.mcap").read_bytes()


def test_instruction_pictures_round_trip(tmp_path):
    cols, samples, red, blue = _synthetic()
    path = tmp_path / "mcap" / "part-00000.mcap"
    write_mcap(path, cols, samples, CALVIN, "jpeg", ConvertConfig(format="mcap").digest())
    assert not list(path.parent.glob("*.tmp"))
    rec = read_mcap(path, CALVIN_META)
    assert rec.samples == sorted(samples, key=lambda s: s.start_frame)
    np.testing.assert_array_equal(rec.vectors["scene_obs"], np.stack(cols["scene_obs"]))
    assert rec.metadata["fps"] == "30" and rec.metadata["frames"] == "3"

    msgs = {m["sample_id"]: m for _, m in _raw(path, "/instruction")}
    vos, vdl = msgs["vos-0000001"], msgs["vdl-0000001"]
    assert vos["text"] == "grasp the <img> and put it into <img>"
    assert [s.get("topic") for s in vos["segments"]] == [None, "/instruction/image/0", None, "/instruction/image/1"]
    assert vdl["segments"][1]["topic"] == "/instruction/image/0"  # frame 11 lies in this file: its picture is shown
    assert "topic" not in vdl["segments"][3] and vdl["segments"][3]["frame"] == 109  # frame 109 does not
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    with open(path, "rb") as f:
        pics = {CompressedImage.FromString(m.data).frame_id: (c.topic, CompressedImage.FromString(m.data), m.log_time)
                for _, c, m in make_reader(f).iter_messages() if c.topic.startswith("/instruction/image/")}
    topic, pic, t = pics["vos-0000001#3"]
    assert topic == "/instruction/image/1" and pic.format == "png" and t == frame_time(10)
    assert images.decode(pic.data)[0, 0].tolist() == [0, 0, 255]
    assert pics["vdl-0000001#1"][1].data == cols["rgb_static"][1] and pics["vdl-0000001#1"][1].format == "jpeg"
    write_mcap(path, cols, samples[:1], CALVIN, "jpeg", ConvertConfig(format="mcap").digest())  # rewriting replaces the file
    assert [s.sample_id for s in read_mcap(path, CALVIN_META).samples] == ["vdl-0000001"]


def test_bad_files_are_one_line_shard_errors(tmp_path):
    with pytest.raises(ShardError, match="missing"):
        read_mcap(tmp_path / "none.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(ShardError, match="cannot be read as MCAP") as err:
        read_mcap(tmp_path / "junk.mcap")
    assert "\n" not in str(err.value) and "junk.mcap" in str(err.value)
    cols, samples, _, _ = _synthetic()
    write_mcap(tmp_path / "ok.mcap", cols, samples, CALVIN, "jpeg", ConvertConfig(format="mcap").digest())
    data = (tmp_path / "ok.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(ShardError, match="cut.mcap"):
        read_mcap(tmp_path / "cut.mcap")
