"""The whole job on the committed fixture alone (no ../shared; calvin_env optional): convert -> verify -> train
(tiny model, a few steps) -> a suite build -> eval of the trained run. The fixture's drawn scenes cannot build
calvin_env, so the suite takes the fallback path and the rollouts run on the stand-in env, with or without it."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.bench import app as bench_app
from cli.data import app as data_app
from cli.train import train_app
from oe_bench import sim_render
from oe_bench.evaluate import runner
from oe_bench.evaluate.standin import StandInEnvSpec
from oe_bench.suite import open_suite
from oe_data import images, shards
from oe_data.sources.calvin import CalvinSplit

from tests.conftest import ROOT

FIXTURE = ROOT / "fixtures" / "calvin_tiny"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def cli(app, *args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """The fixture converted (every subset, arrow + mcap), a tiny run trained on it and its base suite built."""
    root = tmp_path_factory.mktemp("e2e")
    cli(data_app, "convert", FIXTURE, "--out", root / "shards", "--fraction", "0.25", "--format", "both")
    cli(train_app, root / "shards", "--out", root / "run", "--model", "tiny", "--max-steps", 3, "--batch-size", 2,
        "--num-workers", 0, "--save-every", 1000, "--eval-items", 2, "--log-every", 1)
    built = cli(bench_app, "build", FIXTURE, "--out", root / "suite", "--num-sequences", 2, "--allow-fallback")
    return root, built


def test_convert_keeps_the_fixtures_text_actions_and_pixels(job):
    root, _ = job
    for split in ("training", "validation"):
        source, ds = CalvinSplit(FIXTURE / split), shards.open(root / "shards" / split)
        for subset in ("lang", "vos", "oif", "vdl", "vgr"):
            assert ds.num_samples(subset) >= 1, (split, subset)
        texts: dict[tuple[int, int], set[str]] = {}
        for w in source.windows:
            texts.setdefault((w.start, w.end), set()).add(w.text)
        for i in range(ds.num_samples("lang")):
            sample = ds.sample("lang", i)
            assert sample.instruction[0].text in texts[(sample.start_frame, sample.end_frame)]
        sample = ds.sample("vdl", 0)
        recorded = source.read(sample.start_frame, ("rel_actions", "rgb_static"))
        np.testing.assert_array_equal(ds.vectors("rel_actions", sample.start_frame, sample.start_frame)[0],
                                      recorded["rel_actions"])
        decoded = ds.frame(sample.start_frame).rgb_static.astype(int)
        other = source.read(sample.end_frame, ("rgb_static",))["rgb_static"].astype(int)
        own = np.abs(decoded - recorded["rgb_static"].astype(int)).mean()
        assert own < 4.0 and own < np.abs(decoded - other).mean()  # JPEG q95 of this frame, not of another


def test_verify_passes_and_finds_a_changed_byte(job, tmp_path):
    root, _ = job
    out = cli(data_app, "verify", root / "shards")
    assert "training" in out and "validation" in out
    import shutil

    copy = tmp_path / "v"
    shutil.copytree(root / "shards" / "validation", copy)
    part = next((copy / "samples" / "lang").glob("*.arrow"))
    data = bytearray(part.read_bytes())
    data[len(data) // 2] ^= 0xFF
    part.write_bytes(bytes(data))
    result = CliRunner().invoke(data_app, ["verify", str(copy)])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1 and part.name in result.output


def test_the_trained_run_acts_on_a_fixture_frame(job):
    from oe_train import OEVLAPolicy

    root, _ = job
    run = json.loads((root / "run" / "run.json").read_text())
    assert run["config"]["model"] == "tiny"
    ds = shards.open(root / "shards" / "validation")
    frame = ds.frame(ds.sample("lang", 0).start_frame)
    policy = OEVLAPolicy.load(root / "run")
    actions = policy.act({"rgb_static": frame.rgb_static, "rgb_gripper": frame.rgb_gripper},
                         [ds.sample("lang", 0).instruction[0].text])
    assert actions.shape == (5, 7) and np.isfinite(actions).all() and np.all(np.abs(actions) <= 1.0 + 1e-6)


def test_the_suite_takes_the_fallback_path_with_dataset_frame_goals(job):
    root, built = job
    suite = open_suite(root / "suite")
    manifest = json.loads((root / "suite" / "manifest.json").read_text())
    assert {t: c["sequences"] for t, c in manifest["counts"].items()} == {t: 2 for t in ("lang", "vos", "oif", "vgr",
                                                                                             "vdl")}
    why = ("cannot be built from the dataset" if sim_render.sim_available() else "calvin_env is not installed")
    assert why in manifest["no_simulator"] and f"without the simulator: {manifest['no_simulator']}" in built
    splits = {name: CalvinSplit(FIXTURE / name) for name in ("training", "validation")}
    goals = 0
    for seq in suite.sequences("vgr"):
        for sub in seq.subtasks:
            if sub.images:  # a dataset-frame goal: the window's last frame of the fixture, marked approximate
                assert sub.provenance["goal"] == {"method": "dataset-frame", "approximate": True}
                (frame,) = sub.provenance["frames"]
                recorded = splits[sub.provenance["split"]].read(frame, ("rgb_static",))["rgb_static"]
                assert np.abs(images.decode(sub.images[0]).astype(int) - recorded.astype(int)).mean() < 4.0
                goals += 1
    assert goals >= 1


def test_a_build_that_needs_the_simulator_says_why_in_one_line(tmp_path):
    result = CliRunner().invoke(bench_app, ["build", str(FIXTURE), "--out", str(tmp_path / "s"), "--num-sequences",
                                            "1", "--subsets", "vgr"])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    assert "--allow-fallback" in result.output and not (tmp_path / "s" / "manifest.json").exists()


def test_the_suite_is_the_same_with_or_without_calvin_env(job, tmp_path, monkeypatch):
    root, _ = job
    installed = sim_render.sim_available()
    monkeypatch.setattr(sim_render, "sim_available", lambda: not installed)  # the other case than this machine's
    cli(bench_app, "build", FIXTURE, "--out", tmp_path / "other", "--num-sequences", 2, "--allow-fallback")
    for part in sorted((root / "suite" / "sequences").iterdir()):
        assert part.read_bytes() == (tmp_path / "other" / "sequences" / part.name).read_bytes(), part.name


def test_eval_runs_the_trained_run_on_the_fixture_suite(job, tmp_path, monkeypatch):
    root, _ = job
    if sim_render.sim_available():  # the real env refuses the fixture's config in one line, exit 2
        result = CliRunner().invoke(bench_app, ["eval", str(root / "suite"), "--policy", str(root / "run"),
                                                "--out", str(tmp_path / "real")])
        assert result.exit_code == 2 and "merged_config.yaml" in result.output
    monkeypatch.setattr(runner, "make_env_factory", lambda dataset, render: StandInEnvSpec(need={}))
    out = cli(bench_app, "eval", root / "suite", "--policy", root / "run", "--out", tmp_path / "r", "--subsets",
              "lang,vgr", "--sequences", "0:1", "--max-steps", 5, "--device", "cpu")
    assert "| Subset | LH-1 |" in out
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert results["policy"] == str(root / "run")
    assert sorted((s["subset"], s["sequence_id"]) for s in results["sequences"]) == [("lang", 0), ("vgr", 0)]
    assert results["env"]["env"] == "stand-in (test double)"
    suite_tasks = {seq.subset: [t.task for t in seq.subtasks] for seq in open_suite(root / "suite").sequences()
                   if seq.sequence_id == 0}
    for seq in results["sequences"]:  # the suite's own chains ran, each step an action the policy returned
        assert seq["tasks"] == suite_tasks[seq["subset"]] and 0 < seq["env_steps"] <= 5 * len(seq["tasks"])


def test_a_merged_config_calvin_env_cannot_build_is_one_line(calvin_env_installed, tmp_path):
    """Sections present but a robot without its parameters (the fixture's own, plus a tasks: section): calvin_env's
    TypeError becomes one line naming the config, exit 2, also with --allow-fallback (the config claims to work)."""
    import yaml

    root = tmp_path / "calvin"
    (root / "validation" / ".hydra").mkdir(parents=True)
    (root / "training").symlink_to(FIXTURE / "training")
    for entry in (FIXTURE / "validation").iterdir():
        if entry.name != ".hydra":
            (root / "validation" / entry.name).symlink_to(entry)
    conf = yaml.safe_load((FIXTURE / "validation" / ".hydra" / "merged_config.yaml").read_text())
    conf["tasks"] = {"_target_": "calvin_env.envs.tasks.Tasks", "tasks": {}}
    config = root / "validation" / ".hydra" / "merged_config.yaml"
    config.write_text(yaml.safe_dump(conf))
    result = CliRunner().invoke(bench_app, ["build", str(root), "--out", str(tmp_path / "s"), "--num-sequences", "1",
                                            "--subsets", "vgr", "--allow-fallback"])
    # calvin_env's import prints gym's and hydra's warnings first (harmless, ../shared/vendor/README.md)
    lines = [line for line in result.output.strip().splitlines() if line.startswith("error: ")]
    assert result.exit_code == 2 and len(lines) == 1 and result.output.strip().endswith(lines[0]), result.output
    assert lines[0].startswith(f"error: {config}: calvin_env cannot build scene calvin_scene_D from it (TypeError: ")
    assert "missing 10 required positional arguments" in lines[0]
    import pybullet

    # The half-built env's physics client is gone now, not at exit (where its __del__ would print after the error).
    assert [cid for cid in range(1, 16) if pybullet.isConnected(cid)] == []
