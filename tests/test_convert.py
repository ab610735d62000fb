"""oe_data.convert: content of the lang / vdl / vgr subsets, determinism, crash safety, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.dataset as pads
import pytest

import oe_data.shards
from oe_data.config import ConvertConfig
from oe_data.convert import RunOptions, convert
from oe_data.errors import ShardError
from oe_data.sources.calvin import CalvinSplit
from oe_data.verify import verify
from tests.factories import make_split

BASIC = ConvertConfig(subsets=("lang", "vdl", "vgr"))


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def mini_shards(calvin_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("shards")
    convert(calvin_root, out, BASIC)
    return out


def test_root_gives_one_complete_set_per_split(mini_shards):
    for name in ("training", "validation"):
        ds = oe_data.shards.open(mini_shards / name)
        assert ds.manifest["source"]["split"] == name
        assert verify(mini_shards / name).frames == ds.manifest["counts"]["frames"]


def test_vgr_goal_is_the_segments_last_source_frame(calvin_root, mini_shards):
    split = CalvinSplit(calvin_root / "training")
    ds = oe_data.shards.open(mini_shards / "training")
    assert ds.num_samples("vgr") > 0
    for sample in ds.iter_samples("vgr"):
        assert sample.end_frame - sample.start_frame + 1 == 80
        episode = split.episode_of(sample.start_frame)
        assert episode.start <= sample.start_frame and sample.end_frame <= episode.end  # never crosses an episode
        assert [s.text for s in sample.instruction if s.text] == ["reach the goal state in "]
        assert sample.frames() == [sample.end_frame]
        goal = ds.frame(sample.end_frame).rgb_static.astype(int)
        source = split.read(sample.end_frame, ("rgb_static",))["rgb_static"].astype(int)
        assert np.abs(goal - source).mean() < 3.0  # JPEG q95


def test_vdl_references_four_uniform_frames(mini_shards):
    ds = oe_data.shards.open(mini_shards / "training")
    for sample in ds.iter_samples("vdl"):
        frames = sample.frames()
        assert len(frames) == 4 and frames[0] == sample.start_frame and frames[-1] == sample.end_frame
        gaps = np.diff(frames)
        assert gaps.max() - gaps.min() <= 1
        assert all(s.image is None for s in sample.instruction)  # references, never copies


def test_lang_text_equals_annotation(calvin_root, mini_shards):
    split = CalvinSplit(calvin_root / "validation")
    by_start = {(w.start, w.end): w for w in split.windows}
    ds = oe_data.shards.open(mini_shards / "validation")
    for sample in ds.iter_samples("lang"):
        w = by_start[(sample.start_frame, sample.end_frame)]
        assert [s.text for s in sample.instruction] == [w.text] and sample.task == w.task


def test_frames_hold_every_window_frame_and_source_vectors(calvin_root, mini_shards):
    split = CalvinSplit(calvin_root / "training")
    ds = oe_data.shards.open(mini_shards / "training")
    sample = ds.sample("lang", 0)
    rel = ds.vectors("rel_actions", sample.start_frame, sample.end_frame)
    expected = np.stack([split.read(f, ("rel_actions",))["rel_actions"] for f in range(sample.start_frame, sample.end_frame + 1)])
    np.testing.assert_array_equal(rel, expected)
    frame = ds.frame(sample.start_frame)
    assert frame.scene == split.scene_of(sample.start_frame)


def test_subset_counts_follow_fraction(tmp_path):
    src = make_split(tmp_path / "training", episodes=((0, 399), (400, 799)), window=40, step=10)
    n = len(CalvinSplit(src).windows)
    out = tmp_path / "out"
    config = ConvertConfig(subsets=("lang", "vdl", "vgr"), fractions={"lang": 0.5, "vdl": 0.25, "vgr": 0.1})
    m = convert(src, out, config)["training"]
    assert m["counts"]["samples"] == {"lang": round(0.5 * n), "vdl": round(0.25 * n), "vgr": round(0.1 * n)}
    assert sum(m["counts"]["tasks"]["lang"].values()) == round(0.5 * n)


def test_workers_and_reruns_give_identical_bytes(calvin_root, tmp_path):
    config = ConvertConfig(subsets=("lang", "vdl", "vgr"), shard_size=100)
    outs = []
    for name, workers in (("a", 1), ("b", 1), ("c", 2)):
        convert(calvin_root / "training", tmp_path / name, config, RunOptions(workers=workers))
        outs.append(tree_bytes(tmp_path / name))
    assert outs[0] == outs[1] == outs[2]
    assert len([k for k in outs[0] if k.startswith("frames/")]) == 5


def test_png_codec_is_lossless(calvin_root, tmp_path):
    config = ConvertConfig(subsets=("vgr",), image_codec="png", fractions={"vgr": 0.1})
    convert(calvin_root / "validation", tmp_path / "png", config)
    ds = oe_data.shards.open(tmp_path / "png")
    f = int(ds.frame_indices[3])
    source = CalvinSplit(calvin_root / "validation").read(f, ("rgb_static", "rgb_gripper"))
    np.testing.assert_array_equal(ds.frame(f).rgb_static, source["rgb_static"])
    np.testing.assert_array_equal(ds.frame(f).rgb_gripper, source["rgb_gripper"])


def test_opens_with_plain_pyarrow_dataset(mini_shards):
    frames = pads.dataset(str(mini_shards / "training" / "frames"), format="arrow").to_table()
    ds = oe_data.shards.open(mini_shards / "training")
    assert frames.num_rows == ds.manifest["counts"]["frames"]
    samples = pads.dataset(str(mini_shards / "training" / "samples" / "vdl"), format="arrow").to_table()
    assert samples.num_rows == ds.num_samples("vdl")
    assert samples.column("instruction")[0].as_py()[1]["frame"] == samples.column("start_frame")[0].as_py()


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "from cli.data import main; main()", *args]


def test_killed_conversion_resumes_to_identical_bytes(calvin_root, tmp_path):
    src = calvin_root / "training"
    args = ["convert", str(src), "--subsets", "lang,vdl,vgr", "--shard-size", "15"]
    subprocess.run(_cli(*args, "--out", str(tmp_path / "clean")), check=True, capture_output=True)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(_cli(*args, "--out", str(killed)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and len(list((killed / ".jobs").glob("job-*.json"))) < 3:
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "manifest.json").exists(), "the conversion finished before it could be killed"
    with pytest.raises(ShardError, match="has no manifest.json; not a complete shard set"):
        oe_data.shards.open(killed)
    again = subprocess.run(_cli(*args, "--out", str(killed)), capture_output=True, text=True)
    assert again.returncode == 2 and "--resume" in again.stderr
    subprocess.run(_cli(*args, "--out", str(killed), "--resume"), check=True, capture_output=True)
    assert tree_bytes(killed) == tree_bytes(tmp_path / "clean")
    subprocess.run(_cli(*args, "--out", str(killed), "--resume"), check=True, capture_output=True)
    assert tree_bytes(killed) == tree_bytes(tmp_path / "clean")  # a second --resume leaves no .jobs/, marker or lock


@pytest.mark.parametrize(
    "damage, message",
    [
        ("truncate", "episode_0000012.npz [12]: is corrupt or truncated"),
        ("annotations", "auto_lang_ann.npy: file is missing"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(tmp_path, damage, message):
    src = make_split(tmp_path / "training", episodes=((0, 59),), window=30, step=5)
    if damage == "truncate":
        p = src / "episode_0000012.npz"
        p.write_bytes(p.read_bytes()[:300])
    else:
        (src / "lang_annotations" / "auto_lang_ann.npy").unlink()
    out = tmp_path / "out"
    res = subprocess.run(_cli("convert", str(src), "--out", str(out), "--subsets", "lang,vdl", "--fraction", "1"),
                         capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (out / "manifest.json").exists()


def test_cli_empty_folder_and_unknown_subset(tmp_path):
    (tmp_path / "empty").mkdir()
    res = subprocess.run(_cli("convert", str(tmp_path / "empty"), "--out", str(tmp_path / "o")), capture_output=True, text=True)
    assert res.returncode == 2 and "neither a CALVIN split folder" in res.stderr
    src = make_split(tmp_path / "training", episodes=((0, 59),))
    res = subprocess.run(_cli("convert", str(src), "--out", str(tmp_path / "o2"), "--subsets", "lang,foo"),
                         capture_output=True, text=True)
    assert res.returncode == 2 and "unknown subset(s) foo" in res.stderr


def test_verify_catches_a_modified_shard(calvin_root, tmp_path):
    convert(calvin_root / "validation", tmp_path / "v", ConvertConfig(subsets=("lang",)))
    part = next((tmp_path / "v" / "frames").glob("*.arrow"))
    data = bytearray(part.read_bytes())
    data[len(data) // 2] ^= 0xFF
    part.write_bytes(bytes(data))
    res = subprocess.run(_cli("verify", str(tmp_path / "v")), capture_output=True, text=True)
    assert res.returncode == 2 and "checksum does not match" in res.stderr and "part-00000.arrow" in res.stderr


def test_an_empty_plan_fails_before_touching_the_output(calvin_root, tmp_path):
    from oe_data.errors import ConfigError

    config = ConvertConfig(subsets=("lang",), fractions={"lang": 0.0})
    with pytest.raises(ConfigError, match="the plan selects no samples"):
        convert(calvin_root / "validation", tmp_path / "never", config)
    assert not (tmp_path / "never").exists()


def test_verify_reads_back_an_mcap_only_set(calvin_root, tmp_path):
    config = ConvertConfig(subsets=("lang", "vdl"), format="mcap")
    m = convert(calvin_root / "validation", tmp_path / "m", config)["validation"]
    assert not (tmp_path / "m" / "frames").exists() and m["shards"]["mcap"]
    report = verify(tmp_path / "m")
    assert report.frames == m["counts"]["frames"] and report.samples == m["counts"]["samples"]
    assert report.images_decoded > 0
