"""oe-data convert / info / verify on LeRobot datasets: the ones LeRobot wrote itself, and the generated v2.1 layout."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

pytest.importorskip("av")  # the `lerobot` extra

from cli.data import app  # noqa: E402
from fixtures import LEROBOT_WRITTEN as WRITTEN  # noqa: E402
from fixtures.generate_lerobot import LeRobotFixture, generate  # noqa: E402
from oe_data import images  # noqa: E402
from oe_data.config import SUBSETS, ConvertConfig  # noqa: E402
from oe_data.convert import RunOptions, convert  # noqa: E402
from oe_data.shards.mcap_reader import read_mcap  # noqa: E402
from oe_data.shards.reader import ShardSet  # noqa: E402
from oe_data.sources.registry import open_source  # noqa: E402
from oe_data.verify import verify  # noqa: E402

CAMERAS = ["observation.images.front", "observation.images.wrist"]
EPISODES = [(0, 13, "push the red block to the left"), (14, 22, "open the drawer"), (23, 33, "push the red block to the left")]
# Every window and segment drawn; VGR segments of 8 frames (the episodes hold 9-14 frames).
ALL = ConvertConfig(fractions={s: 1.0 for s in SUBSETS}, segment_length=8, shard_size=20)
# Frames are stored as JPEG q95. The tolerance asserted: a stored frame decodes to exactly what JPEG q95 makes of
# LeRobot's own decode (so the decode before encoding is LeRobot's, bit for bit), and lies within a mean absolute
# error of 5 of it (these 48x64 / 32x32 pictures of sharp squares measure 1.5-4.1 here; PNG frames are exact).
JPEG_MEAN = 5.0


def _parquet(root: Path, column: str) -> np.ndarray:
    table = pq.read_table(sorted((root / "data").rglob("*.parquet"))[0], columns=[column])
    return np.stack(table.column(column).to_numpy(zero_copy_only=False))


@pytest.fixture(scope="module", params=["video", "image"])
def converted(request, tmp_path_factory) -> tuple[str, ShardSet]:
    out = tmp_path_factory.mktemp(request.param) / "shards"
    with pytest.warns(UserWarning, match="vos is not built: the scene-state detector needs a simulator scene model"):
        manifests = convert(WRITTEN / request.param, out, ALL)
    assert list(manifests) == [request.param]  # one shard set at --out
    return request.param, ShardSet(out)


def test_one_window_per_episode_with_its_task(converted):
    _, ds = converted
    lang = sorted((s.start_frame, s.end_frame, s.source_text) for s in ds.iter_samples("lang"))
    assert lang == EPISODES
    assert all(s.instruction[0].text == s.source_text for s in ds.iter_samples("lang"))
    vdl = {s.start_frame: s for s in ds.iter_samples("vdl")}
    assert sorted(vdl) == [0, 14, 23] and vdl[14].frames() == [14, 17, 19, 22]
    # VGR: 8-frame segments from each episode's start, never across one; the goal is the last frame.
    assert sorted((s.start_frame, s.end_frame) for s in ds.iter_samples("vgr")) == [(0, 7), (14, 21), (23, 30)]
    assert ds.manifest["source"]["fps"] == 10


def test_frames_equal_lerobots_decode_and_vectors_the_parquet(converted):
    mode, ds = converted
    ref = np.load(WRITTEN / mode / "lerobot_decoded.npz")
    assert ds.frame_indices.tolist() == list(range(34))  # LeRobot's global index is the frame_index
    for j, fid in enumerate(ref["index"].tolist()):
        frame = ds.frame(fid)
        assert frame.episode == int(ref["episode_index"][j]) and frame.scene == ""
        for cam in CAMERAS:
            theirs = ref[cam][j]
            assert np.array_equal(frame.images[cam], images.decode(images.encode(theirs, "jpeg", 95))), (cam, fid)
            assert np.abs(frame.images[cam].astype(int) - theirs.astype(int)).mean() < JPEG_MEAN
        for key in ("observation.state", "action"):
            assert np.array_equal(frame.vectors[key], ref[key][j])
    for key in ("observation.state", "action"):  # every frame, exactly the parquet's values
        np.testing.assert_array_equal(ds.vectors(key, 0, 33), _parquet(WRITTEN / mode, key).astype(np.float64))


def test_manifest_describes_the_source_and_vos_not_built(converted):
    mode, ds = converted
    m = ds.manifest
    src = m["source"]
    assert src["kind"] == "lerobot" and src["name"] == mode and src["episodes"] == 3 and src["windows"] == 3
    assert [c["name"] for c in src["cameras"]] == CAMERAS and [c["storage"] for c in src["cameras"]] == [mode] * 2
    assert [(v["name"], v["dim"]) for v in src["vectors"]] == [("observation.state", 5), ("action", 4)]
    assert src["action"] == "action" and src["state"] == "observation.state" and src["action_bounds"] is None
    assert set(m["stats"]) == {"observation.state", "action"}  # one entry per vector
    action = _parquet(WRITTEN / mode, "action")
    np.testing.assert_allclose(m["stats"]["action"]["mean"], action.astype(np.float64).mean(0), rtol=1e-12)
    assert "vos" not in m["config"]["subsets"] and "scene model" in m["not_built"]["vos"]
    report = verify(ds.root)
    assert report.frames == 34 and report.samples == {"lang": 3, "oif": 3, "vdl": 3, "vgr": 3}


def test_camera_selection_is_part_of_the_conversion(tmp_path):
    config = ConvertConfig(subsets=("lang",), fractions={"lang": 1.0}, cameras=("observation.images.wrist",), image_codec="png")
    convert(WRITTEN / "image", tmp_path / "wrist", config)
    ds = ShardSet(tmp_path / "wrist")
    ref = np.load(WRITTEN / "image" / "lerobot_decoded.npz")
    for j, fid in enumerate(ref["index"].tolist()):  # lossless frames: exactly LeRobot's decode
        assert np.array_equal(ds.frame(fid).images["observation.images.wrist"], ref["observation.images.wrist"][j])
    assert ds.camera_names == ["observation.images.wrist"] and ds.manifest["config"]["cameras"] == ["observation.images.wrist"]
    assert list(ds.frame(0).images) == ["observation.images.wrist"]
    assert "observation.images.front" not in ds.frame_row(0)


def test_same_bytes_whatever_the_worker_count(tmp_path):
    config = ConvertConfig(subsets=("lang", "oif", "vdl", "vgr"), segment_length=8, shard_size=10, format="both")
    digests = []
    for name, workers in (("one", 1), ("two", 2)):
        m = convert(WRITTEN / "video", tmp_path / name, config, RunOptions(workers=workers))["video"]
        digests.append([(e["path"], e["sha256"]) for kind in ("frames", "mcap") for e in m["shards"][kind]])
    assert digests[0] == digests[1] and len(digests[0]) == 8
    ds = ShardSet(tmp_path / "one")  # the recordings hold the same frames and vectors as the Arrow shards
    rec = read_mcap(ds.root / ds.manifest["shards"]["mcap"][1]["path"], ds.manifest["source"])
    assert list(rec.images) == CAMERAS and list(rec.vectors) == ["observation.state", "action"]
    for pos, fid in enumerate(rec.frame_index.tolist()):
        row = ds.frame_row(fid)
        assert all(rec.images[cam][pos] == row[cam] for cam in CAMERAS)
        np.testing.assert_array_equal(rec.vectors["action"][pos], row["action"])
    assert rec.metadata["fps"] == "10"


def test_generated_v21_layout_converts(tmp_path):
    root = generate(tmp_path / "v21", LeRobotFixture(layout="v2.1", episodes=((("reach", 10),), (("push", 6), ("pull", 6)))))
    out = tmp_path / "shards"
    result = CliRunner().invoke(app, ["convert", str(root), "--out", str(out), "--subsets", "lang,vdl,vgr",
                                      "--segment-length", "6", "--fraction", "1"])
    assert result.exit_code == 0, result.output
    ds = ShardSet(out)
    assert sorted((s.start_frame, s.end_frame, s.source_text) for s in ds.iter_samples("lang")) == [
        (0, 9, "reach"), (10, 15, "push"), (16, 21, "pull")]
    assert ds.manifest["source"]["fps"] == 15 and ds.manifest["source"]["vectors"][1] == {"name": "action", "dim": 3, "names": ["a0", "a1", "a2"]}
    assert CliRunner().invoke(app, ["verify", str(out)]).exit_code == 0
    info = CliRunner().invoke(app, ["info", str(root)])
    assert info.exit_code == 0 and "lerobot: frames 22 in 2 episodes" in info.output and "action 3" in info.output


@pytest.mark.parametrize("case", ["unknown camera", "no dataset", "no codebase_version", "missing video"])
def test_bad_input_is_one_line_exit_2(tmp_path, case):
    src = Path(shutil.copytree(WRITTEN / "video", tmp_path / "video"))
    args, expect = [], ""
    if case == "unknown camera":
        args, expect = ["--cameras", "observation.images.side"], "camera 'observation.images.side' is not a camera of the dataset (observation.images.front, observation.images.wrist)"
    elif case == "no dataset":
        src, expect = tmp_path / "empty", "is not a dataset oe-data reads"
        src.mkdir()
    elif case == "no codebase_version":
        info = json.loads((src / "meta" / "info.json").read_text())
        del info["codebase_version"]
        (src / "meta" / "info.json").write_text(json.dumps(info))
        expect = "codebase_version"
    else:
        next((src / "videos").rglob("*.mp4")).unlink()
        expect = ".mp4"
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["convert", str(src), "--out", str(out), "--segment-length", "8", *args])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and expect in lines[0], result.output
    assert not out.exists() or not (out / "manifest.json").exists()


def test_preview_of_the_shards_and_of_the_source(converted, tmp_path):
    from oe_data.preview import _window_row, preview, sample_row

    mode, ds = converted
    sample = next(s for s in ds.iter_samples("vdl") if s.start_frame == 14)
    row = sample_row(ds, sample)
    np.testing.assert_array_equal(row.static, ds.frame(14).images[CAMERAS[0]])
    np.testing.assert_array_equal(row.gripper, ds.frame(14).images[CAMERAS[1]])
    np.testing.assert_array_equal(row.actions, ds.vectors("action", 14, 22))
    source = open_source(WRITTEN / mode).splits[mode]
    window = _window_row(source, source.windows[1])
    np.testing.assert_array_equal(window.actions, _parquet(WRITTEN / mode, "action")[14:23])
    assert window.title.startswith(f"{mode} window 1 · open the drawer · frames 14–22 (9)")
    written = preview(WRITTEN / mode, tmp_path / "src.png", n=2) + preview(ds.root, tmp_path / "s.png", subset="lang", n=2)
    assert [p.name for p in written] == ["src.png", "s.png"] and all(p.stat().st_size > 1000 for p in written)
