"""--on-error fail|skip on a copy of the committed fixture with one corrupt frame file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fixtures import CALVIN_TINY
from oe_data.config import ConvertConfig
from oe_data.convert import RunOptions, convert
from oe_data.errors import ConfigError, ShardError, SourceError
from oe_data.plan import make_plan
from oe_data.records import Sample, Segment
from oe_data.shards import open as open_shards
from oe_data.sources.calvin import open_calvin
from oe_data.subsets import Subset, register, unregister
from oe_data.verify import verify
from tests.safety import nothing_complete, one_line, run, snapshot

FIXTURE = CALVIN_TINY / "validation"
CONFIG = ConvertConfig(subsets=("lang", "vdl", "vgr"), segment_length=16, shard_size=60)


def corrupt_copy(out: Path, which: int) -> tuple[Path, int]:
    """A copy of the fixture's validation split with the file of one frame truncated: one that lang sample `which`
    (in plan order) covers."""
    split = open_calvin(FIXTURE)["validation"]
    lang = [it for it in make_plan(split, CONFIG).items if it.subset == "lang"][which]
    frame = lang.start + 2
    root = out / "validation"
    shutil.copytree(FIXTURE, root)
    path = root / f"episode_{frame:07d}.npz"
    path.write_bytes(path.read_bytes()[:300])
    return root, frame


@pytest.fixture(scope="module")
def corrupt(tmp_path_factory) -> tuple[Path, int]:
    """The first lang sample's frames hold the corrupt one."""
    return corrupt_copy(tmp_path_factory.mktemp("corrupt"), 0)


def referenced(shards, subset: str) -> set[int]:
    frames = set()
    for s in shards.iter_samples(subset):
        frames |= {*range(s.start_frame, s.end_frame + 1), *s.frames()}
    return frames


def test_fail_stops_with_one_line_naming_the_file(corrupt, tmp_path):
    root, frame = corrupt
    res = run("data", "convert", root, "--out", tmp_path / "out", "--subsets", "lang,vdl,vgr")
    one_line(res, f"episode_{frame:07d}.npz", f"[{frame}]", "corrupt or truncated")
    nothing_complete(tmp_path / "out")


def test_skip_leaves_the_frame_and_every_sample_referencing_it_out(corrupt, tmp_path):
    root, frame = corrupt
    res = run("data", "convert", root, "--out", tmp_path / "a", "--subsets", "lang,vdl,vgr", "--segment-length", "16",
              "--shard-size", "60", "--on-error", "skip")
    assert res.exit_code == 0, (res.stdout, res.stderr)
    assert "skipped" in res.stdout and "skipped_items" in res.stdout
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    items = manifest["skipped_items"]
    assert items[0] == {"what": "frame", "id": frame, "file": str(root / f"episode_{frame:07d}.npz"),
                        "reason": items[0]["reason"]} and "corrupt" in items[0]["reason"]
    dropped = [i for i in items[1:] if i["what"] == "sample"]
    assert dropped and all(f"skipped frame {frame}" in i["reason"] for i in dropped)
    assert manifest["skipped_items_count"] == {"frame": 1, "sample": len(dropped), "total": 1 + len(dropped)}

    shards = open_shards(tmp_path / "a")
    assert not shards.has_frame(frame) and shards.has_frame(frame - 1) and shards.has_frame(frame + 1)
    clean = convert(FIXTURE, tmp_path / "clean", CONFIG)["validation"]
    for subset in CONFIG.subsets:
        assert frame not in referenced(shards, subset)
        ids = {s.sample_id for s in shards.iter_samples(subset)}
        assert len(ids) == manifest["counts"]["samples"][subset]
        assert len(ids) + sum(i["id"].startswith(subset) for i in dropped) == clean["counts"]["samples"][subset]
    assert manifest["counts"]["frames"] == clean["counts"]["frames"] - 1
    # the frames around the hole hold exactly what the clean conversion holds
    np.testing.assert_array_equal(shards.frame(frame + 1).rgb_static, open_shards(tmp_path / "clean").frame(frame + 1).rgb_static)
    assert verify(tmp_path / "a").frames == clean["counts"]["frames"] - 1

    # the same run again (two workers) gives the same bytes
    convert(root, tmp_path / "b", CONFIG, RunOptions(workers=2, on_error="skip"))
    assert snapshot(tmp_path / "a") == snapshot(tmp_path / "b")

    manifest["skipped_items"][0]["id"] = frame + 1  # a list that names a frame the set holds is caught
    (tmp_path / "b" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ShardError, match=f"frame {frame + 1} is listed as skipped but has a frames row"):
        verify(tmp_path / "b")


def test_resume_under_another_mode_reruns_the_jobs_it_kept(tmp_path):
    """A conversion stopped by a corrupt frame, resumed with --on-error skip, ends as a skip run from scratch does
    (jobs done under fail lack what skip needs to drop the samples that reference a skipped frame)."""
    root, _frame = corrupt_copy(tmp_path, -1)  # in a late job: the jobs before it finish and are kept
    with pytest.raises(SourceError, match="corrupt or truncated"):
        convert(root, tmp_path / "r", CONFIG)
    assert list((tmp_path / "r").glob("**/job-*.json")), "the stopped run kept no job to resume"
    convert(root, tmp_path / "r", CONFIG, RunOptions(resume=True, on_error="skip"))
    convert(root, tmp_path / "s", CONFIG, RunOptions(on_error="skip"))
    assert snapshot(tmp_path / "r") == snapshot(tmp_path / "s")


def _fussy(item, rng, ctx) -> Sample:
    """A builder that finds bad data in every other window."""
    if item.window.index % 2:
        raise SourceError("has a window this builder cannot use", "annotations.npy", item.window.index)
    return Sample(item.sample_id, item.subset, item.window.task, item.window.text, item.start, item.end,
                  (Segment(text=item.window.text),))


def test_a_builder_data_error_is_skipped_and_a_bug_is_not(tmp_path):
    register(Subset("fussy", "Fussy", _fussy))
    try:
        config = ConvertConfig(subsets=("fussy",), fractions={"fussy": 1.0})
        with pytest.raises(SourceError, match="cannot use"):
            convert(FIXTURE, tmp_path / "fail", config)
        manifest = convert(FIXTURE, tmp_path / "skip", config, RunOptions(on_error="skip"))["validation"]
        items = manifest["skipped_items"]
        windows = open_calvin(FIXTURE)["validation"].windows
        assert {i["id"] for i in items} == {f"fussy-{w.index:07d}" for w in windows if w.index % 2}
        assert all(i["what"] == "sample" and i["file"] == "annotations.npy" for i in items)
        assert manifest["counts"]["samples"]["fussy"] == sum(1 for w in windows if not w.index % 2)
    finally:
        unregister("fussy")


def test_skip_needs_arrow_and_a_known_mode(tmp_path):
    with pytest.raises(ConfigError, match="needs --format arrow"):
        convert(FIXTURE, tmp_path / "o", ConvertConfig(format="both"), RunOptions(on_error="skip"))
    with pytest.raises(ConfigError, match="unknown --on-error 'ignore'"):
        convert(FIXTURE, tmp_path / "o", ConvertConfig(), RunOptions(on_error="ignore"))
    assert not (tmp_path / "o").exists()
