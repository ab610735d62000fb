"""The committed golden shard set and suite (tests/golden/) rebuilt from the fixture: every data file byte for
byte, the manifests equal once machine-specific fields are blanked. A failure here is a format change: if it is
meant, run `python -m tests.golden.regenerate` and commit the new files with the reason."""

from __future__ import annotations

import json

import pyarrow.ipc
import pytest

from tests.golden import regenerate as golden

HOW = "a format change? if meant: python -m tests.golden.regenerate, then commit tests/golden/ with the reason"


@pytest.fixture(scope="module", params=list(golden.MAKERS))
def rebuilt(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("golden") / request.param
    golden.MAKERS[request.param](out)
    return request.param, out


def test_data_files_are_byte_identical(rebuilt):
    name, out = rebuilt
    committed = golden.GOLDEN / name
    assert golden.data_files(out) == golden.data_files(committed), HOW
    for rel in golden.data_files(out):
        assert (out / rel).read_bytes() == (committed / rel).read_bytes(), f"{name}/{rel} differs: {HOW}"


def test_manifests_are_equal_but_for_machine_fields(rebuilt):
    name, out = rebuilt
    fresh = golden.normalise(json.loads((out / "manifest.json").read_text()))
    committed = json.loads((golden.GOLDEN / name / "manifest.json").read_text())
    changed = sorted(k for k in fresh.keys() | committed.keys() if fresh.get(k) != committed.get(k))
    assert not changed, f"{name}/manifest.json differs in {', '.join(changed)}: {HOW}"


def test_the_golden_files_hold_what_they_claim():
    """Content, not only bytes: one sample of every subset, each frame reference inside the frames table, and a
    suite of 2 chains per type on the fallback path."""
    shards = golden.GOLDEN / "shards"
    manifest = json.loads((shards / "manifest.json").read_text())
    assert manifest["kind"] and set(manifest["shards"]["samples"]) == set(golden.SUBSETS)
    with pyarrow.ipc.open_file(shards / "frames" / "part-00000.arrow") as f:
        frames = set(f.read_all().column("frame_index").to_pylist())
    for subset in golden.SUBSETS:
        with pyarrow.ipc.open_file(shards / "samples" / subset / "part-00000.arrow") as f:
            table = f.read_all()
        assert table.num_rows == 1
        row = table.to_pylist()[0]
        assert {row["start_frame"], row["end_frame"]} <= frames
    assert sum(p.stat().st_size for p in golden.GOLDEN.rglob("*") if p.is_file()) < 1.6e6
    suite = json.loads((golden.GOLDEN / "suite" / "manifest.json").read_text())
    assert suite["config"]["num_sequences"] == 2 and suite["config"]["allow_fallback"] is True
    assert {t: c["sequences"] for t, c in suite["counts"].items()} == {t: 2 for t in suite["types"]}
    assert suite["no_simulator"] == golden.BLANK  # goals are dataset frames, marked approximate
    assert suite["assets"]["approximate_goals"]["vgr"] >= 1


def test_regenerate_refuses_an_unknown_set(capsys):
    assert golden.main(["nope"]) == 2
    assert capsys.readouterr().err.strip() == "error: unknown golden set(s) nope; choose shards, suite"
