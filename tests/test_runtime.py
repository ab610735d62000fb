"""The runtime layer: every executor kind runs the same jobs with the same results (a contract over the kinds),
per-worker state is built once per worker, the ordered map stays bounded, atomic writes leave nothing partial,
the output-folder identity helper refuses a differing folder in one line, and the one name=value parser."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest

from oe_data import outdir
from oe_data.errors import ConfigError, OEError, ShardError
from oe_data.executors import Given, bounded_map, in_fresh_process, make_executor
from oe_data.pairs import parse_pairs
from oe_data.shards.files import TMP_SUFFIX, atomic, commit, write_json
from tests.runtime_jobs import Counter, fail_on_three, make_counter, square, with_state

KINDS = [
    pytest.param("local", 1, id="serial"),
    pytest.param("local", 2, id="pool-2"),
    # Ray starts a local instance (~10 s on 2 cores): kept out of the default run; tests/test_eval_ray.py and
    # tests/test_executors.py run eval and convert on Ray there.
    pytest.param("ray", 2, id="ray-2", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("kind,workers", KINDS)
def test_every_executor_gives_the_serial_results(kind, workers):
    items = list(range(12))
    with make_executor(kind, workers) as ex:
        unordered = dict(ex.map_unordered(square, items))
        ordered = list(ex.map(square, items))
        called = ex.call(square, 7)
    assert unordered == {x: x * x for x in items}
    assert ordered == [x * x for x in items]  # map keeps the items' order whatever finishes first
    assert called == 49


@pytest.mark.parametrize("kind,workers", KINDS)
def test_a_user_error_crosses_the_worker_boundary_as_one_line(kind, workers):
    with make_executor(kind, workers) as ex:
        with pytest.raises(OEError) as err:
            list(ex.map(fail_on_three, range(6)))
    assert err.value.line() == "items.txt [3]: three is not allowed"


@pytest.mark.parametrize("kind,workers", KINDS)
def test_worker_state_is_built_once_per_worker(kind, workers):
    from functools import partial

    items = list(range(10))
    with make_executor(kind, workers, state=partial(make_counter, 5)) as ex:
        ex.warm()
        results = list(ex.map(with_state, items))
        assert [r[0] for r in results] == [x + 5 for x in items]
    # One state per process that ran jobs: never one per job.
    states = {(pid, ident) for _, pid, ident in results}
    pids = {pid for _, pid, _ in results}
    assert len(states) == len(pids) <= workers
    if kind == "local" and workers == 1:
        assert pids == {os.getpid()}  # serial: the state lives here


def test_a_given_value_is_the_state_of_every_worker():
    with make_executor("local", 2, state=Given(Counter(40))) as ex:
        assert [r[0] for r in ex.map(with_state, [1, 2, 3])] == [41, 42, 43]


def test_in_fresh_process_runs_elsewhere():
    assert in_fresh_process(os.getpid) != os.getpid()


def test_the_ordered_map_holds_at_most_its_window():
    """Finished jobs that wait for an earlier one count against the window: memory stays bounded."""
    import itertools

    submitted, yielded, peak = [], [], [0]
    handles = itertools.count()
    running: dict[int, int] = {}

    def submit(item):
        h = next(handles)
        running[h] = item
        submitted.append(item)
        peak[0] = max(peak[0], len(submitted) - len(yielded))
        return h

    def wait_some(hs):  # item 0 finishes last of whatever is in flight
        return [max(hs)] if 0 in (running[h] for h in hs) and len(hs) > 1 else hs[:1]

    for item, result in bounded_map(submit, wait_some, lambda h: running[h] * 10, range(20), window=4, ordered=True):
        yielded.append(item)
        assert result == item * 10
    assert yielded == list(range(20)) and peak[0] <= 4


def test_executor_options_are_one_line_errors():
    for kind, workers, msg in (("dask", 1, "unknown executor 'dask'"), ("local", 0, "--workers must be at least 1")):
        with pytest.raises(ConfigError, match=msg) as err:
            with make_executor(kind, workers):
                pass
        assert "\n" not in str(err.value)


# -- atomic writes --------------------------------------------------------------------------------------------------


def test_atomic_write_leaves_nothing_when_the_writer_raises(tmp_path):
    target = tmp_path / "out" / "table.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic(target) as tmp:
            tmp.write_text('{"a": 2, "half')
            raise RuntimeError("the data went wrong mid-way")
    assert json.loads(target.read_text()) == {"a": 1}  # the old file is untouched
    assert sorted(p.name for p in target.parent.iterdir()) == ["table.json"]  # and no temporary is left


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path):
    target = tmp_path / "x.json"
    with pytest.raises(ShardError) as err:
        with atomic(target) as tmp:
            tmp.write_text("partial")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert err.value.line() == f"{target}: cannot be written (No space left on device); free space or choose another --out"
    assert list(tmp_path.iterdir()) == []


def test_commit_moves_a_whole_folder_into_place(tmp_path):
    old = tmp_path / "step-1"
    old.mkdir()
    (old / "stale.bin").write_bytes(b"old")
    new = tmp_path / ("step-1" + TMP_SUFFIX)
    (new / "sub").mkdir(parents=True)
    (new / "model.bin").write_bytes(b"weights")
    (new / "sub" / "state.json").write_text("{}")
    commit(new, old)
    assert not new.exists()
    assert sorted(str(p.relative_to(old)) for p in old.rglob("*")) == ["model.bin", "sub", "sub/state.json"]
    assert (old / "model.bin").read_bytes() == b"weights"


# -- the output-folder identity helper -------------------------------------------------------------------------------


def test_the_identity_helper_refuses_a_differing_folder_in_one_line(tmp_path):
    out = tmp_path / "out"
    with outdir.claim(out, "oe-test", "test set") as claim:
        claim.start({"seed": 1, "env": {"numpy": "2.0"}})
    with outdir.claim(out, "oe-test", "test set") as claim:
        assert claim.state == "interrupted"
        with pytest.raises(ShardError) as err:
            claim.resume({"seed": 1, "env": {"numpy": "2.1"}}, resume=True, run="test run")
        assert claim.resume({"seed": 1, "env": {"numpy": "2.0"}}, resume=True, run="test run") is False
    line = err.value.line()
    assert "\n" not in line and line.startswith(str(out))
    assert "differs in env.numpy ('2.0' -> '2.1')" in line and "cannot --resume" in line
    with outdir.claim(out, "oe-test", "test set") as claim:
        with pytest.raises(ShardError, match="interrupted test run; pass --resume"):
            claim.resume({"seed": 1}, resume=False, run="test run")
    # Complete: found again on --resume with the same identity, refused (naming the difference) otherwise.
    write_json(out / "manifest.json", {"kind": "oe-test", "identity": {"seed": 1}})
    with outdir.claim(out, "oe-test", "test set") as claim:
        assert claim.resume({"seed": 1}, resume=True, run="test run") is True
        with pytest.raises(ShardError, match=r"complete test set that differs in seed \(1 -> 2\)"):
            claim.resume({"seed": 2}, resume=True, run="test run")


def test_run_folder_identity_helpers(tmp_path):
    run_json = tmp_path / "run.json"
    run_json.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="cannot be read as a run description .not a JSON object") as err:
        outdir.read_identity(run_json, "run description")
    assert "\n" not in str(err.value)
    write_json(run_json, {"policy": "a", "env": {"render": "cpu"}})
    before = outdir.read_identity(run_json, "run description")
    outdir.refuse_differences(outdir.identity_diff(before, {"policy": "a", "env": {"render": "cpu"}}), run_json, "x")
    with pytest.raises(ConfigError, match=r"--resume: this run differs .* in env.render \('cpu' -> 'egl'\)"):
        outdir.refuse_differences(outdir.identity_diff(before, {"policy": "a", "env": {"render": "egl"}}), run_json,
                                  "this run")
    assert outdir.is_empty(tmp_path / "missing") and not outdir.is_empty(tmp_path)
    (tmp_path / "empty").mkdir()
    assert outdir.is_empty(tmp_path / "empty") and not outdir.is_empty(run_json)


# -- name=value lists ------------------------------------------------------------------------------------------------


def test_one_name_value_parser():
    assert parse_pairs("lang=1, vos=0.5,,", "--fraction") == {"lang": 1.0, "vos": 0.5}
    assert parse_pairs("0.25, vdl=1", "--fraction") == {"*": 0.25, "vdl": 1.0}  # a bare number: every name
    assert parse_pairs("lang, vdl=2", "--subsets", bare="name") == {"lang": 1.0, "vdl": 2.0}  # a bare name: 1
    assert parse_pairs(None, "--fraction") == {} == parse_pairs(" ", "--fraction")
    for text, kw, msg in (("lang=x", {}, "--fraction: 'lang=x' is not NAME=NUMBER"),
                          ("lang=1,lang=2", {}, "--fraction: 'lang' is given twice"),
                          ("0.1,0.2", {}, "a bare number is given twice"),
                          ("vos=?", {"value": "WEIGHT"}, "'vos=\\?' is not NAME=WEIGHT")):
        with pytest.raises(ConfigError, match=msg) as err:
            parse_pairs(text, "--fraction", **kw)
        assert "\n" not in str(err.value)


def test_a_forked_pool_starts_after_opencv_used_its_threads():
    """A forked worker inherits OpenCV's thread pool in a state it must not touch (it hung in setNumThreads)."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import cv2, numpy as np
        from oe_data.executors import Given, make_executor
        from tests.runtime_jobs import with_state, Counter
        img = np.zeros((1500, 1500, 3), np.uint8)
        for _ in range(3):
            cv2.GaussianBlur(cv2.resize(img, (2500, 2500)), (31, 31), 0)  # OpenCV's worker threads now exist
        if __name__ == "__main__":
            with make_executor("local", 2, state=Given(Counter(1)), start="fork") as ex:
                print([r[0] for r in ex.map(with_state, range(4))])
    """)
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[1, 2, 3, 4]"
