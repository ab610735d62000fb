"""A corpus of bad inputs and faults: each gives exit code 2, one line on stderr naming the file, no changed user
file and no partial output that looks complete. Real faults where the OS allows: read-only and full tmpfs mounts
(root) or read-only permissions (not root); cases that need a mount skip where neither works."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.bench import app as bench_app
from cli.data import app as data_app
from cli.train import train_app
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.layout import MANIFEST
from tests.conftest import ROOT
from tests.factories import make_split

FIXTURE = ROOT / "fixtures" / "calvin_tiny"
VAL = FIXTURE / "validation"


# -- helpers ----------------------------------------------------------------------------------------

def digest(path: Path) -> dict[str, str]:
    """sha256 of every file under `path` (or of `path`), by relative name."""
    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path) if p != path else p.name): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def cli(app, *args, env: dict | None = None):
    return CliRunner().invoke(app, [str(a) for a in args], env=env)


def one_line(result, *names: object) -> str:
    """Exit code 2 and exactly one line on stderr, starting 'error: ' and naming each of `names`."""
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2, (result.exit_code, result.stderr, result.exception)
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ") and "Traceback" not in result.stderr
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


def nothing_complete(out: Path) -> None:
    """No manifest (the commit point of shard sets and suites) anywhere under `out`."""
    if out.exists():
        assert not list(out.rglob(MANIFEST)), list(out.rglob("*"))


def _mount(path: Path, options: str) -> bool:
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True).returncode == 0


@contextmanager
def read_only(path: Path, fill=None):
    """`path` as a read-only folder (after `fill(path)` wrote its content): a remounted tmpfs as root, chmod otherwise."""
    path.mkdir(parents=True)
    if os.geteuid() != 0:
        if fill:
            fill(path)
        for p in [path, *path.rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)
        try:
            yield path
        finally:
            for p in [path, *path.rglob("*")]:
                p.chmod(p.stat().st_mode | 0o200)
        return
    if not _mount(path, "size=16m"):
        pytest.skip("a read-only folder as root needs a tmpfs mount (CAP_SYS_ADMIN)")
    try:
        if fill:
            fill(path)
        subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)])


@contextmanager
def small_disk(path: Path, size: str, full: bool = False):
    """A tmpfs of `size` at `path` (root only); `full` fills it first so that the very first write fails."""
    path.mkdir(parents=True)
    if not _mount(path, f"size={size}"):
        pytest.skip("a full disk needs a tmpfs mount (root with CAP_SYS_ADMIN)")
    try:
        if full:
            try:
                with open(path / "filler", "wb") as f:
                    while True:
                        f.write(b"\0" * 4096)
                        f.flush()
            except OSError:
                pass
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)])


@pytest.fixture(scope="module", autouse=True)
def fixture_untouched():
    """No case may change the committed fixture."""
    before = digest(FIXTURE)
    yield
    assert digest(FIXTURE) == before


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("faults") / "shards"
    convert(VAL, out, ConvertConfig(subsets=("lang", "vos"), fractions={"lang": 0.2, "vos": 0.2}, objects_per_scene=2))
    return out


@pytest.fixture
def copy_of(shards, tmp_path):
    def make(name: str = "copy") -> Path:
        dst = tmp_path / name
        shutil.copytree(shards, dst)
        return dst
    return make


# -- options checked before anything exists ---------------------------------------------------------------

BAD_OPTIONS = {
    "oif-style": (["--subsets", "oif", "--oif-style", "fancy"], "--oif-style"),
    "detector": (["--subsets", "vos", "--detector", "yolo"], "--detector"),
    "vocabulary": (["--subsets", "vos", "--vocabulary", "{tmp}/missing.json"], "missing.json"),
    "seed": (["--seed", "-1"], "--seed"),
    "fraction-twice": (["--fraction", "lang=0.5,lang=0.1"], "'lang' is given twice"),
    "objects-per-scene": (["--subsets", "vos", "--objects-per-scene", "0"], "--objects-per-scene"),
    "segment-length": (["--subsets", "vgr", "--segment-length", "100000"], "--segment-length"),
    "vdl-frames": (["--subsets", "vdl", "--vdl-frames", "1000"], "--vdl-frames"),
    "hub-model-offline": (["--subsets", "vos", "--detector", "owlv2", "--detector-model", "nobody/no-model"], "nobody/no-model"),
}


@pytest.mark.parametrize("case", sorted(BAD_OPTIONS))
def test_bad_options_are_refused_before_the_output_exists(case, tmp_path):
    args, name = BAD_OPTIONS[case]
    out = tmp_path / "out"
    start = time.monotonic()
    result = cli(data_app, "convert", VAL, "--out", out, *[a.format(tmp=tmp_path) for a in args],
                 env={"HF_HUB_OFFLINE": "1"})
    line = one_line(result, name)
    assert not out.exists(), line  # the corrected command runs into a clean folder
    assert time.monotonic() - start < 20


def test_bad_seed_is_refused_by_every_command(shards, tmp_path):
    one_line(cli(data_app, "preview", shards, "--out", tmp_path / "p.png", "--seed", "-1"), "--seed")
    one_line(cli(bench_app, "build", FIXTURE, "--out", tmp_path / "suite", "--seed", "-1"), "--seed")
    one_line(cli(train_app, shards, "--out", tmp_path / "run", "--seed", "-1"), "--seed")
    assert not any((tmp_path / name).exists() for name in ("p.png", "suite", "run"))


def closed_port() -> int:
    """A local port nobody listens on."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_ray_address_fails_in_seconds(tmp_path):
    port = closed_port()
    start = time.monotonic()
    result = cli(data_app, "convert", VAL, "--out", tmp_path / "out", "--subsets", "lang", "--executor", "ray",
                 "--ray-address", f"127.0.0.1:{port}")
    one_line(result, f"127.0.0.1:{port}", "ray start --head")
    assert time.monotonic() - start < 15 and not (tmp_path / "out").exists()


def test_out_that_is_a_file(tmp_path, shards):
    target = tmp_path / "taken"
    target.write_text("mine")
    one_line(cli(data_app, "convert", VAL, "--out", target, "--subsets", "lang"), target)
    one_line(cli(bench_app, "build", FIXTURE, "--out", target, "--num-sequences", "1"), target)
    one_line(cli(train_app, shards, "--out", target, "--max-steps", "1"), target)
    assert target.read_text() == "mine"


# -- sources: the true reason ---------------------------------------------------------------------------

def _small_split(path: Path) -> Path:
    return make_split(path, episodes=((0, 29), (30, 59)), window=10, step=10)


def _edit_annotations(split: Path, edit) -> None:
    path = split / "lang_annotations" / "auto_lang_ann.npy"
    ann = np.load(path, allow_pickle=True).item()
    edit(ann)
    np.save(path, ann, allow_pickle=True)


def test_reversed_window_is_called_reversed(tmp_path):
    split = _small_split(tmp_path / "split")
    _edit_annotations(split, lambda ann: ann["info"]["indx"].__setitem__(1, (25, 15)))
    before = digest(split)
    line = one_line(cli(data_app, "convert", split, "--out", tmp_path / "out"), "auto_lang_ann.npy", "[1]")
    assert "reversed" in line and "outside" not in line
    assert digest(split) == before and not (tmp_path / "out").exists()


def test_episode_past_the_last_frame_names_the_episode_table(tmp_path):
    split = _small_split(tmp_path / "split")
    np.save(split / "ep_start_end_ids.npy", np.array([[0, 29], [30, 75]], np.int64))
    line = one_line(cli(data_app, "convert", split, "--out", tmp_path / "out"), "ep_start_end_ids.npy", "[1]")
    assert "episode_0000075.npz does not exist" in line and "scene_info" not in line


def test_single_frame_windows_convert_with_one_warning(tmp_path):
    split = _small_split(tmp_path / "split")
    _edit_annotations(split, lambda ann: ann["info"]["indx"].__setitem__(0, (3, 3)))
    result = cli(data_app, "convert", split, "--out", tmp_path / "out", "--subsets", "lang", "--fraction", "1")
    assert result.exit_code == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(warnings) == 1 and warnings[0].startswith("warning: ") and "1 of 4 annotation windows are a single frame" in warnings[0]


def test_info_on_a_set_whose_manifest_was_deleted(copy_of):
    root = copy_of()
    (root / MANIFEST).unlink()
    before = digest(root)
    for command in ("info", "verify"):
        line = one_line(cli(data_app, command, root), root)
        assert "no manifest.json" in line and "neither a CALVIN" not in line and "convert the source again" in line
    assert digest(root) == before


# -- shard sets: corrupt, MCAP only, resumed twice ------------------------------------------------------------

def test_corrupt_samples_shard(copy_of, tmp_path):
    root = copy_of()
    part = root / "samples" / "lang" / "part-00000.arrow"
    data = bytearray(part.read_bytes())
    data[len(data) // 3: len(data) // 3 + 64] = bytes(64)
    part.write_bytes(bytes(data))
    before = digest(root)
    one_line(cli(data_app, "preview", root, "--out", tmp_path / "p.png", "--subset", "lang"), part, "damaged")
    one_line(cli(train_app, root, "--out", tmp_path / "run", "--max-steps", "1", "--subsets", "lang=1"), part, "damaged")
    assert digest(root) == before and not (tmp_path / "p.png").exists()


def test_mcap_only_set_is_named_as_such(tmp_path):
    root = tmp_path / "mcap"
    convert(VAL, root, ConvertConfig(subsets=("lang",), fractions={"lang": 0.2}, format="mcap"))
    for result in (cli(train_app, root, "--out", tmp_path / "run", "--max-steps", "1"),
                   cli(data_app, "preview", root, "--out", tmp_path / "p.png")):
        line = one_line(result, root, "MCAP-only", "--format arrow")
        assert "has no samples" not in line
    assert not (tmp_path / "run").exists() and not (tmp_path / "p.png").exists()


def test_second_convert_with_resume(shards, tmp_path):
    out = tmp_path / "out"
    args = ("convert", VAL, "--out", out, "--subsets", "lang", "--fraction", "0.2")
    assert cli(data_app, *args).exit_code == 0
    before = digest(out)
    again = cli(data_app, *args, "--resume")
    assert again.exit_code == 0 and digest(out) == before, again.stderr
    one_line(cli(data_app, *args, "--resume", "--seed", "1"), out, "another --out")
    assert digest(out) == before


# -- the OS says no: read-only output, disk full -----------------------------------------------------------

def test_read_only_output_for_every_writing_command(shards, tmp_path):
    with read_only(tmp_path / "ro") as ro:
        cases = [
            (data_app, ("convert", VAL, "--out", ro / "out", "--subsets", "lang")),
            (data_app, ("preview", shards, "--out", ro / "p.png", "--subset", "lang")),
            (data_app, ("objects", "review", shards, "--out", ro / "sheet.png")),
            (bench_app, ("build", FIXTURE, "--out", ro / "suite", "--num-sequences", "1", "--subsets", "lang")),
            (train_app, (shards, "--out", ro / "run", "--max-steps", "1")),
        ]
        for app, args in cases:
            line = one_line(cli(app, *args), ro)
            assert "read-only" in line or "permission denied" in line, line
        assert list(ro.iterdir()) == []


def test_reject_in_a_read_only_shard_set(shards, tmp_path):
    with read_only(tmp_path / "ro", fill=lambda p: shutil.copytree(shards, p / "set")) as ro:
        from oe_data.objects.review import read_crops

        root = ro / "set"
        before = digest(root)
        first = read_crops(root)[0].crop_id
        line = one_line(cli(data_app, "objects", "reject", root, first), root)
        assert "read-only" in line or "permission denied" in line
        assert digest(root) == before and json.loads((root / MANIFEST).read_text())["kind"] == "oe-vla shard set"


def test_disk_full_during_convert(tmp_path):
    with small_disk(tmp_path / "disk", "256k") as disk:
        out = disk / "out"
        line = one_line(cli(data_app, "convert", VAL, "--out", out, "--subsets", "lang"), out)
        assert "no space left" in line.lower()
        nothing_complete(out)


def test_disk_full_during_build_and_train(shards, tmp_path):
    with small_disk(tmp_path / "disk", "1m", full=True) as disk:
        for app, args, out in [
            (bench_app, ("build", FIXTURE, "--out", disk / "suite", "--num-sequences", "1", "--subsets", "lang",
                         "--crop-frames", "1", "--allow-fallback"), disk / "suite"),
            (train_app, (shards, "--out", disk / "run", "--max-steps", "1", "--subsets", "lang=1"), disk / "run"),
        ]:
            line = one_line(cli(app, *args), out)
            assert "no space left" in line.lower(), line
            nothing_complete(out)
            assert not (out / "run.json").exists() or not list((out / "checkpoints").glob("*"))


def test_build_over_a_suite_with_a_folder_in_sequences(tmp_path):
    suite = tmp_path / "suite"
    args = ("build", FIXTURE, "--out", suite, "--num-sequences", "1", "--subsets", "lang", "--crop-frames", "1",
            "--allow-fallback")
    assert cli(bench_app, *args).exit_code == 0
    mine = suite / "sequences" / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    # --overwrite replaces only the files the old suite's manifest lists: the user's folder survives.
    assert cli(bench_app, *args, "--overwrite").exit_code == 0
    assert (mine / "notes.txt").read_text() == "keep me"
    nothing_complete(suite / ".tmp")


# -- the guard itself ------------------------------------------------------------------------------------

def test_debug_keeps_the_traceback_and_bugs_keep_theirs(tmp_path):
    from cli.failures import is_data_failure
    from oe_data.errors import ConfigError

    result = cli(data_app, "convert", VAL, "--out", tmp_path / "out", "--seed", "-1", "--debug")
    assert result.exit_code == 1 and isinstance(result.exception, ConfigError)
    with pytest.raises(OSError) as missing:
        np.load(tmp_path / "nothing.npy")
    assert is_data_failure(missing.value)
    with pytest.raises(ValueError) as negative:
        np.random.default_rng(-1)
    assert is_data_failure(negative.value)  # raised inside numpy: a bad value, not a bug of ours
    assert not is_data_failure(AttributeError("a bug"))
    assert not is_data_failure(ValueError("raised by our own code"))


def test_unknown_hub_model_for_the_trainer_fails_in_seconds(shards, tmp_path):
    start = time.monotonic()
    result = cli(train_app, shards, "--out", tmp_path / "run", "--model", "nobody/no-model", "--max-steps", "1",
                 env={"HF_HUB_OFFLINE": "1"})
    one_line(result, "--model nobody/no-model", "HF_HUB_OFFLINE")
    assert time.monotonic() - start < 20 and not (tmp_path / "run").exists()


def test_help_texts_keep_their_brackets():
    result = CliRunner().invoke(data_app, ["convert", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0 and "JSON file {object: [phrases]} extending" in result.output


def test_an_unreachable_hub_is_named_in_seconds(monkeypatch):
    from huggingface_hub import constants

    from oe_data.errors import ConfigError
    from oe_data.hub import check_hub_model

    port = closed_port()
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setattr(constants, "ENDPOINT", f"http://127.0.0.1:{port}")
    start = time.monotonic()
    with pytest.raises(ConfigError, match=r"not in the local Hugging Face cache and 127\.0\.0\.1 cannot be reached; "
                                          r"download it first \(hf download nobody/no-model\)"):
        check_hub_model("nobody/no-model", "--model")
    assert time.monotonic() - start < 5
