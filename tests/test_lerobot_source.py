"""The LeRobot source: generator sets (v3.0 video / images, v2.1) and datasets written by LeRobot itself."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import typer

pytest.importorskip("av")  # the `lerobot` extra

from cli.common import guarded  # noqa: E402
from fixtures import CALVIN_TINY, LEROBOT_WRITTEN as WRITTEN  # noqa: E402
from fixtures.generate_lerobot import LeRobotFixture, generate, source_frame, vectors, write_video  # noqa: E402
from oe_data.errors import ConfigError, OEError, SourceError  # noqa: E402
from oe_data.sources.calvin import CalvinSplit  # noqa: E402
from oe_data.sources.lerobot import LeRobotSource, is_lerobot_root, open_lerobot  # noqa: E402
from oe_data.sources.protocol import NO_SCENE, Source, missing_members  # noqa: E402

CFG = LeRobotFixture()
CAMERAS = list(CFG.cameras)
TOP = "observation.images.top"


@pytest.fixture(scope="module")
def sets(tmp_path_factory) -> dict[str, Path]:
    """One generated dataset per layout (module-scoped: AV1 encoding is the slow part)."""
    base = tmp_path_factory.mktemp("lerobot")
    out = {layout: generate(base / layout, LeRobotFixture(layout=layout)) for layout in ("v3-video", "v3-image", "v2.1")}
    out["v3-h264"] = generate(base / "v3-h264", LeRobotFixture(codec="libx264"))  # h264 / hevc datasets exist too
    out["v2.1-hevc"] = generate(base / "v2.1-hevc", LeRobotFixture(layout="v2.1", codec="libx265"))
    return out


def copy(sets, layout: str, tmp_path: Path) -> Path:
    return Path(shutil.copytree(sets[layout], tmp_path / layout))


def square_centre(img: np.ndarray) -> np.ndarray:
    """Centroid (row, col) of the generator's moving square: the only pixels with little blue."""
    rows, cols = np.nonzero(img[..., 2] < 60)
    return np.array([rows.mean(), cols.mean()])


def mean_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(int) - b.astype(int)).mean())


# -- content ------------------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["v3-video", "v3-image", "v2.1"])
def test_windows_follow_task_runs_with_global_indices(sets, layout):
    src = LeRobotSource(sets[layout])
    got = [(w.start, w.end, w.text, w.task, w.episode, w.scene) for w in src.windows]
    assert got == [
        (0, 23, "pick up the red block", "pick up the red block", 0, NO_SCENE),
        (24, 35, "open the drawer", "open the drawer", 1, NO_SCENE),  # the episode's task changes at frame 36
        (36, 45, "close the drawer", "close the drawer", 1, NO_SCENE),
        (46, 65, "pick up the red block", "pick up the red block", 2, NO_SCENE),
    ]
    assert [(e.index, e.start, e.end) for e in src.episodes] == [(0, 0, 23), (1, 24, 45), (2, 46, 65)]
    assert src.num_frames == 66 and src.fps == 15 and src.scenes == [] and src.scene_of(30) == NO_SCENE


@pytest.mark.parametrize("layout", ["v3-video", "v3-image", "v2.1", "v3-h264", "v2.1-hevc"])
def test_frames_match_the_encoded_pictures_and_vectors_are_exact(sets, layout):
    src = LeRobotSource(sets[layout])
    seen = []
    for fid, arrays in src.iter_frames(range(src.num_frames)):
        episode = src.episode_of(fid)
        t = fid - episode.start
        for c, cam in enumerate(src.cameras):
            h, w = cam.shape[:2]
            got = arrays[cam.name]
            assert got.shape == (h, w, 3) and got.dtype == np.uint8
            own = mean_error(got, source_frame(0, c, episode.index, t, h, w))
            if layout == "v3-image":
                assert own == 0.0  # PNG is lossless
            else:
                assert own < 6.0  # crf 30 (AV1 ~4 at most, h264 / hevc ~5)
                # the moving square sits where this frame drew it, nearer than where its neighbours did
                centre = square_centre(got)
                dist = {u: np.linalg.norm(centre - square_centre(source_frame(0, c, episode.index, u, h, w)))
                        for u in (t - 1, t, t + 1) if 0 <= u < len(episode)}
                assert dist[t] < 2.0 and dist[t] == min(dist.values()), (fid, cam.name, dist)
        for name, dim in (("observation.state", 6), ("action", 3)):
            expected = vectors(0, episode.index, len(episode), dim, name)[t]
            assert arrays[name].dtype == np.float32 and np.array_equal(arrays[name], expected)
        seen.append(fid)
    assert seen == list(range(66))


def test_sparse_frames_seek_and_equal_the_sequential_decode(sets):
    src = LeRobotSource(sets["v3-video"])
    full = {fid: a[TOP] for fid, a in src.iter_frames(range(src.num_frames), (TOP,))}
    picks = [3, 40, 41, 44, 60, 65]  # 3 -> 40 jumps over 2 s (a seek), 40 -> 41 decodes on, 44 -> 60 crosses files
    sparse = dict(src.iter_frames(picks, (TOP, "action")))
    assert list(sparse) == picks
    for fid in picks:
        assert np.array_equal(sparse[fid][TOP], full[fid])
    assert np.array_equal(src.read(41)[TOP], full[41])
    assert set(src.read(41, ("action",), optional=("timestamp", "depth"))) == {"action", "timestamp"}


def test_camera_selection_order_and_metadata(sets):
    src = LeRobotSource(sets["v2.1"], cameras=["observation.images.wrist"])
    assert [c.name for c in src.cameras] == ["observation.images.wrist"]
    assert set(src.read(0)) == {"observation.images.wrist", "observation.state", "action"}
    every = LeRobotSource(sets["v2.1"])
    assert [c.name for c in every.cameras] == CAMERAS and [c.shape for c in every.cameras] == [(64, 64, 3), (48, 64, 3)]
    meta = every.metadata()
    assert meta["kind"] == "lerobot" and meta["codebase_version"] == "v2.1" and meta["fps"] == 15
    assert meta["vectors"] == [{"name": "observation.state", "dim": 6, "names": [f"q{i}" for i in range(6)]},
                               {"name": "action", "dim": 3, "names": ["a0", "a1", "a2"]}]
    assert [c["storage"] for c in meta["cameras"]] == ["video", "video"]
    with pytest.raises(ConfigError, match="camera 'observation.images.side' is not a camera"):
        LeRobotSource(sets["v2.1"], cameras=["observation.images.side"])


def test_protocol_and_open(sets):
    src = open_lerobot(sets["v3-image"])["v3-image"]
    assert isinstance(src, Source) and missing_members(src) == []
    assert is_lerobot_root(sets["v3-image"]) and not is_lerobot_root(sets["v3-image"] / "meta")
    calvin = CalvinSplit(CALVIN_TINY / "training")
    assert missing_members(calvin) == []
    assert len({LeRobotSource(sets[k]).fingerprint for k in ("v3-video", "v3-image", "v2.1")}) == 3


def test_generator_is_deterministic(tmp_path):
    cfg = LeRobotFixture(layout="v2.1", episodes=((("reach", 6),),), cameras={"cam": (32, 32)})
    a, b = generate(tmp_path / "a", cfg), generate(tmp_path / "b", cfg)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


# -- written by LeRobot itself ------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["video", "image"])
def test_dataset_written_by_lerobot(mode):
    root = WRITTEN / mode
    ref = np.load(root / "lerobot_decoded.npz")
    src = LeRobotSource(root)
    assert [(w.start, w.end, w.text, w.episode) for w in src.windows] == [
        (0, 13, "push the red block to the left", 0), (14, 22, "open the drawer", 1), (23, 33, "push the red block to the left", 2)]
    assert [c.storage for c in src.cameras] == [mode, mode]
    frames = dict(src.iter_frames(ref["index"].tolist()))
    for j, fid in enumerate(ref["index"].tolist()):
        assert src.windows[src.episode_of(fid).index].text == str(ref["task"][j])
        for cam in ("observation.images.front", "observation.images.wrist"):
            got, theirs = frames[fid][cam], ref[cam][j]
            assert got.shape == theirs.shape
            diff = np.abs(got.astype(int) - theirs.astype(int))
            assert diff.mean() < 1.0 and diff.max() <= 8  # same libdav1d / PNG decode: equal in practice
        for key in ("observation.state", "action"):
            assert np.array_equal(frames[fid][key], ref[key][j])


# -- bad input: one line naming the file --------------------------------------------------------


def one_line(exc: OEError, path: Path) -> str:
    line = exc.line()
    assert "\n" not in line and line.startswith(str(path)), line
    return line


def edit_info(root: Path, change) -> Path:
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    change(info)
    path.write_text(json.dumps(info))
    return path


@pytest.mark.parametrize("change, problem", [
    (lambda info: info.pop("codebase_version"), "has no codebase_version"),
    (lambda info: info.update(codebase_version="v1.6"), "codebase_version 'v1.6' is not supported"),
])
def test_bad_codebase_version(sets, tmp_path, change, problem):
    root = copy(sets, "v3-image", tmp_path)
    info = edit_info(root, change)
    with pytest.raises(SourceError) as err:
        LeRobotSource(root)
    assert problem in one_line(err.value, info)
    with pytest.raises(typer.Exit) as exit_:
        guarded(lambda: LeRobotSource(root))
    assert exit_.value.exit_code == 2


def test_feature_absent_from_parquet(sets, tmp_path):
    root = copy(sets, "v3-video", tmp_path)
    edit_info(root, lambda info: info["features"].update({"observation.velocity": {"dtype": "float32", "shape": [6], "names": None}}))
    with pytest.raises(SourceError) as err:
        LeRobotSource(root)
    line = one_line(err.value, root / "data" / "chunk-000" / "file-000.parquet")
    assert "feature 'observation.velocity' named in meta/info.json is absent" in line


@pytest.mark.parametrize("layout, rel, problem", [
    ("v2.1", "videos/chunk-000/observation.images.wrist/episode_000001.mp4", "video file of episode 1 is missing"),
    ("v3-video", "videos/observation.images.top/chunk-000/file-001.mp4", "video file of episode 2 is missing"),
    ("v3-image", "data/chunk-000/file-001.parquet", "data file of episode 2 is missing"),
])
def test_missing_file(sets, tmp_path, layout, rel, problem):
    root = copy(sets, layout, tmp_path)
    (root / rel).unlink()
    with pytest.raises(SourceError) as err:
        LeRobotSource(root)
    assert problem in one_line(err.value, root / rel)


def test_video_shorter_than_its_timestamps(sets, tmp_path):
    root = copy(sets, "v3-video", tmp_path)
    video = root / "videos" / TOP / "chunk-000" / "file-001.mp4"  # episode 2 only (frames 46..65)
    write_video(video, [source_frame(0, 0, 2, t, 64, 64) for t in range(17)], CFG.fps)
    src = LeRobotSource(root)  # a short video is found while decoding
    assert sum(1 for _ in src.iter_frames(range(46, 63), (TOP,))) == 17
    with pytest.raises(SourceError) as err:
        list(src.iter_frames(range(40, 66), (TOP,)))
    line = one_line(err.value, video)
    assert "[63]" in line and "video is shorter than its timestamps" in line and "needs 1.1333 s" in line


def test_episode_index_gap_v3(sets, tmp_path):
    root = copy(sets, "v3-image", tmp_path)
    path = root / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    table = table.set_column(table.schema.get_field_index("episode_index"), "episode_index", pa.array([0, 1, 3], pa.int64()))
    pq.write_table(table, path)
    with pytest.raises(SourceError) as err:
        LeRobotSource(root)
    assert "episode index 3 follows 1 (episode index gap)" in one_line(err.value, path.parents[1])


def test_episode_index_gap_v21(sets, tmp_path):
    root = copy(sets, "v2.1", tmp_path)
    path = root / "meta" / "episodes.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows if r["episode_index"] != 1))
    with pytest.raises(SourceError) as err:
        LeRobotSource(root)
    assert "episode index 2 follows 0 (episode index gap)" in one_line(err.value, path)


def test_rows_disagreeing_with_the_episode_table(sets, tmp_path):
    root = copy(sets, "v2.1", tmp_path)
    path = root / "meta" / "episodes.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    rows[0]["length"] = 20
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(SourceError) as err:
        LeRobotSource(root)
    assert "episode 0 rows cover frames (0, 23), its table says (0, 19)" in one_line(err.value, root / "data")


def test_the_current_plan_reads_it_unchanged(sets):
    """plan.make_plan only needs episodes, windows and scene_of: a LeRobot source already plans."""
    from oe_data.config import ConvertConfig
    from oe_data.plan import make_plan

    src = LeRobotSource(sets["v3-video"])
    plan = make_plan(src, ConvertConfig(subsets=("lang", "vgr"), fractions={"lang": 1.0, "vgr": 1.0}, segment_length=20))
    windows = {(w.start, w.end) for w in src.windows}
    assert {(i.start, i.end) for i in plan.items if i.subset == "lang"} == windows
    for item in plan.items:
        episode = src.episode_of(item.start)
        assert item.end <= episode.end and item.episode == episode.index and item.scene == NO_SCENE
    assert plan.count("vgr") == 3  # one 20-frame segment in each of the 24-, 22- and 20-frame episodes
