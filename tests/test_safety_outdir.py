"""Output folders: --overwrite replaces only our own suite, stopped runs never look complete nor block the
rerun, a lock names the holder, disk full leaves nothing, --resume refuses another environment."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pytest

import oe_data.shards
from oe_data import outdir
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.verify import verify
from tests.factories import make_split
from tests.safety import nothing_complete, one_line, run, snapshot

ROOT = Path(__file__).resolve().parents[1]
BUILD = ("--num-sequences", 2, "--subsets", "lang")


@pytest.fixture(scope="module")
def src(tmp_path_factory) -> Path:
    return make_split(tmp_path_factory.mktemp("safety-outdir") / "training", episodes=((0, 59),), window=20, step=10)


@pytest.fixture(scope="module")
def shard_set(src, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("safety-shards") / "shards"
    convert(src, out, ConvertConfig(subsets=("lang",)))
    return out


# -- oe-bench build --overwrite ------------------------------------------------------------------------------------


def test_overwrite_never_replaces_a_shard_set(shard_set, calvin_root):
    before = snapshot(shard_set)
    res = run("bench", "build", calvin_root, "--out", shard_set, "--overwrite", *BUILD)
    one_line(res, str(shard_set), "kind 'oe-vla shard set'", "not a suite", "never replaced")
    assert snapshot(shard_set) == before
    verify(shard_set)


def test_overwrite_keeps_user_files_and_subfolders(calvin_root, tmp_path):
    out = tmp_path / "suite"
    assert run("bench", "build", calvin_root, "--out", out, *BUILD).exit_code == 0
    (out / "sequences" / "mine.arrow").write_bytes(b"the user's own file")
    (out / "sequences" / "sub").mkdir()
    (out / "sequences" / "sub" / "notes.txt").write_text("keep me")
    old_lang = (out / "sequences" / "lang.arrow").read_bytes()
    res = run("bench", "build", calvin_root, "--out", out, "--overwrite", "--num-sequences", 3, "--subsets", "lang")
    assert res.exit_code == 0, res.stderr
    assert (out / "sequences" / "mine.arrow").read_bytes() == b"the user's own file"
    assert (out / "sequences" / "sub" / "notes.txt").read_text() == "keep me"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["counts"]["lang"]["sequences"] == 3 and (out / "sequences" / "lang.arrow").read_bytes() != old_lang
    assert not (out / outdir.PENDING).exists() and not (out / outdir.LOCK).exists()


def test_build_refuses_a_foreign_folder(calvin_root, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    before = snapshot(out)
    one_line(run("bench", "build", calvin_root, "--out", out, "--overwrite", *BUILD), "holds no suite of this tool")
    assert snapshot(out) == before


def test_killed_build_leaves_nothing_complete_and_does_not_block_the_rerun(calvin_root, tmp_path):
    out = tmp_path / "suite"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = ["build", str(calvin_root), "--out", str(out), "--num-sequences", "40", "--subsets", "oif"]
    proc = subprocess.Popen([sys.executable, "-c", "from cli.bench import main; main()", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / outdir.PENDING).exists():
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists(), "the build finished before it could be killed"
    (out / "sequences").mkdir(exist_ok=True)
    (out / "sequences" / "oif.arrow.tmp").write_bytes(b"half")  # what a kill inside a write leaves
    with pytest.raises(Exception, match="manifest"):
        from oe_bench.suite import open_suite

        open_suite(out)
    res = run("bench", "build", calvin_root, "--out", out, *BUILD)  # no --overwrite needed: nothing was complete
    assert res.exit_code == 0, res.stderr
    assert f"warning: {out}: took over the stale lock of pid {proc.pid}" in res.stderr
    assert not list(out.rglob("*.tmp")) and not (out / outdir.PENDING).exists()


# -- convert: lock, interrupted runs, disk full, environment ------------------------------------------------------


def test_a_second_convert_into_the_same_out_names_the_holder(src, tmp_path):
    out = tmp_path / "out"
    with outdir.claim(out, "oe-vla shard set", "shard set"):  # this process holds the folder, as a running convert
        line = one_line(run("data", "convert", src, "--out", out, "--subsets", "lang"), "is in use by another run",
                        f"pid {os.getpid()}", "since ")
        assert os.uname().nodename in line
        one_line(run("data", "convert", src, "--out", out, "--subsets", "lang", "--resume"), "is in use")
    nothing_complete(out)


def test_a_stale_lock_is_taken_over_with_a_note(src, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / outdir.LOCK).write_text(json.dumps({"pid": 999999, "host": "gone", "started": "yesterday",
                                                "command": "oe-data convert"}))
    with pytest.warns(UserWarning, match="took over the stale lock of pid 999999 on gone"):
        convert(src, out, ConvertConfig(subsets=("lang",)))
    verify(out)
    assert not (out / outdir.LOCK).exists()


def test_interrupted_convert_needs_resume_and_foreign_folders_are_refused(src, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    one_line(run("data", "convert", src, "--out", out, "--subsets", "lang", "--resume"), "holds no shard set of this tool")
    assert (out / "notes.txt").read_text() == "mine" and sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    other = tmp_path / "interrupted"
    other.mkdir()
    (other / outdir.PENDING).write_text(json.dumps({"kind": "oe-vla shard set", "identity": {}}))
    one_line(run("data", "convert", src, "--out", other, "--subsets", "lang"), "interrupted conversion", "--resume")


def test_resume_refuses_another_environment(src, tmp_path):
    out = tmp_path / "out"
    config = ConvertConfig(subsets=("lang",))
    convert(src, out, config)
    manifest = json.loads((out / "manifest.json").read_text())
    env = manifest["identity"]["environment"]
    assert {"numpy", "opencv", "opencv_jpeg", "pillow", "pillow_jpeg", "matplotlib", "freetype", "fonts",
            "pyarrow"} <= set(env)
    # Make it an interrupted run recorded under another OpenCV: --resume must refuse it, saying what differs.
    (out / "manifest.json").unlink()
    identity = {**manifest["identity"], "environment": {**env, "opencv": "0.0.1"}}
    (out / outdir.PENDING).write_text(json.dumps({"kind": "oe-vla shard set", "identity": identity}))
    before = snapshot(out)
    res = run("data", "convert", src, "--out", out, "--subsets", "lang", "--resume")
    one_line(res, "differs in environment.opencv ('0.0.1' -> ", "cannot --resume")
    assert snapshot(out) == before


def test_mcap_compression_is_recorded(src, tmp_path):
    from oe_data.shards.mcap_writer import compression_name

    manifest = convert(src, tmp_path / "m", ConvertConfig(subsets=("lang",), format="mcap"))["training"]
    assert manifest["identity"]["environment"]["mcap_compression"] == compression_name() == "zstd"


def test_a_finished_set_found_with_leftovers_is_tidied_by_resume(src, shard_set, tmp_path):
    out = tmp_path / "out"
    import shutil

    shutil.copytree(shard_set, out)
    clean = snapshot(out)
    (out / ".jobs").mkdir()
    (out / ".jobs" / "job-00000.json").write_text("{}")  # a run killed between its commit and its clean-up
    (out / outdir.PENDING).write_text("{}")
    res = run("data", "convert", src, "--out", out, "--subsets", "lang", "--resume")
    assert res.exit_code == 0, res.stderr
    assert snapshot(out) == clean


class _FullDisk:
    """A file whose writes fail with ENOSPC after `room` bytes, as on a full disk."""

    def __init__(self, path, mode, room=4096):
        self.f, self.room = open(path, mode), room

    def write(self, data):
        self.room -= len(data)
        if self.room < 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_disk_full_leaves_no_temporary_and_nothing_complete(src, tmp_path, monkeypatch):
    out = tmp_path / "out"
    monkeypatch.setattr(pa, "OSFile", lambda path, mode: pa.PythonFile(_FullDisk(path, mode), mode="w"))
    res = run("data", "convert", src, "--out", out, "--subsets", "lang")
    one_line(res, "part-00000.arrow", "cannot be written (No space left on device)")
    nothing_complete(out)
    monkeypatch.undo()
    res = run("data", "convert", src, "--out", out, "--subsets", "lang", "--resume")  # space freed: it finishes
    assert res.exit_code == 0, res.stderr
    verify(out)
