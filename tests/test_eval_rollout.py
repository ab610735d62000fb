"""The chain logic on the stand-in env (a test double with calvin_env's interface), resume, the process pool,
suite / split inputs, videos, and the CLI's one-line errors."""

from __future__ import annotations

import json
import sys

import cv2
import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from oe_bench.evaluate import runner
from oe_bench.evaluate.calvin import INSTALL_HINT, CalvinEnvSpec
from oe_bench.evaluate.inputs import Selection, load_inputs, parse_range
from oe_bench.evaluate.policy import PolicyError, ReplayFactory
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, SubtaskSpec, run_sequence
from oe_bench.evaluate.runner import RunOptions, run_evaluation
from oe_bench.evaluate.standin import ForwardPolicy, StandInEnvSpec
from oe_bench.evaluate.video import VideoRecorder
from oe_data import images
from oe_data.errors import ConfigError

FORWARD = np.tile([1.0, 0, 0, 0, 0, 0, 1.0], (40, 1))
TYPES = ["lang", "vos"]


def chain(seq_id: int, tasks: str, type_: str = "lang") -> SequenceSpec:
    """A chain of one-letter tasks; 'X' is impossible in the stand-in below."""
    return SequenceSpec(seq_id, type_, np.zeros(15), np.full(24, seq_id / 10),
                        tuple(SubtaskSpec(t, (f"do {t}",), FORWARD) for t in tasks))


ENDING_5_3_0_1 = [chain(0, "abcde"), chain(1, "abcXe"), chain(2, "Xbcde"), chain(3, "aXcde")]


class CountingPolicy(ForwardPolicy):
    def __init__(self, chunk=5):
        super().__init__(chunk)
        self.resets = self.calls = 0

    def reset(self):
        self.resets += 1

    def act(self, observation, instruction):
        self.calls += 1
        assert observation["rgb_static"].shape == (200, 200, 3) and observation["rgb_gripper"].shape == (84, 84, 3)
        return super().act(observation, instruction)


def test_chains_stop_at_the_first_failure():
    env, oracle = StandInEnvSpec(need={"b": 4}, impossible=("X",))()
    policy = CountingPolicy()
    results = [run_sequence(env, oracle, policy, s, RolloutConfig(max_steps=30)) for s in ENDING_5_3_0_1]
    assert [r.completed for r in results] == [5, 3, 0, 1]
    assert env.resets == 4  # once per sequence, never between subtasks
    full = results[0]
    # Each subtask succeeds on the step its forward count since *its own start* reaches `need`: b needs only 4,
    # so its reference info is taken at the subtask's start (with the sequence start it would pass at once).
    assert [s.steps for s in full.subtasks] == [10, 4, 10, 10, 10]
    assert [s.policy_calls for s in full.subtasks] == [2, 1, 2, 2, 2]  # chunks of 5 executed whole
    assert full.failure is None and full.env_steps == 44
    assert results[1].failure == {"subtask": 3, "task": "X", "steps": 30}
    assert [s.task for s in results[1].subtasks] == ["a", "b", "c", "X"]  # nothing after the failure runs
    assert results[2].subtasks[0].success is False and results[2].subtasks[0].policy_calls == 6
    assert policy.resets == sum(len(r.subtasks) for r in results)  # model.reset() at every subtask start


def test_execute_steps_replans_within_a_chunk():
    env, oracle = StandInEnvSpec()()
    policy = CountingPolicy(chunk=5)
    r = run_sequence(env, oracle, policy, chain(0, "a"), RolloutConfig(max_steps=30, execute_steps=2))
    assert r.subtasks[0].steps == 10 and r.subtasks[0].policy_calls == 5


def test_a_wrong_action_shape_names_sequence_subtask_and_step():
    class Bad(ForwardPolicy):
        def act(self, observation, instruction):
            if observation["rgb_static"][0, 0, 0] == 5:
                return np.zeros((5, 6))
            return super().act(observation, instruction)

    env, oracle = StandInEnvSpec(need={"a": 2})()
    with pytest.raises(PolicyError) as err:
        run_sequence(env, oracle, Bad(chunk=3), chain(7, "ab", "vos"), RolloutConfig(max_steps=30))
    # a succeeds after 2 steps; b asks at its step 0 (t = 2) for a chunk of 3 and again at its step 3, when the
    # stand-in paints t = 5 into the image and the policy answers with the wrong shape.
    line = str(err.value)
    assert "\n" not in line
    assert line == ("[vos sequence 7, subtask 1 (b), step 3]: policy returned actions of shape (5, 6); "
                    "expected (7,) or (T, 7)")


@pytest.mark.parametrize("bad", [np.zeros((0, 7)), np.zeros((2, 3, 7)), np.full(7, np.nan), "left"])
def test_other_bad_replies_are_policy_errors(bad):
    class Bad(ForwardPolicy):
        def act(self, observation, instruction):
            return bad

    env, oracle = StandInEnvSpec()()
    with pytest.raises(PolicyError, match=r"\[lang sequence 0, subtask 0 \(a\), step 0\]"):
        run_sequence(env, oracle, Bad(), chain(0, "a"))


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_videos_show_the_rollout(tmp_path, fmt):
    env, oracle = StandInEnvSpec(need={"a": 6, "b": 6})()
    path = tmp_path / f"v.{fmt}"
    rec = VideoRecorder(path, "Lang #0", ["a", "b"], fmt)
    run_sequence(env, oracle, ForwardPolicy(), chain(0, "ab"), RolloutConfig(max_steps=20), rec)
    assert rec.close() == path and path.is_file() and not list(tmp_path.glob(".*tmp*"))
    if fmt == "mp4":
        cap = cv2.VideoCapture(str(path))
        frames = []
        ok, frame = cap.read()
        while ok:
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            ok, frame = cap.read()
        assert len(frames) == 14  # (1 start + 6 steps) per subtask
    else:
        gif = Image.open(path)
        frames = []
        for i in range(gif.n_frames):
            gif.seek(i)
            frames.append(np.asarray(gif.convert("RGB")))
        assert len(frames) == 6  # every third of t = 0..6, twice
    # The stand-in paints the step count t into the static view's red channel: the last frame shows t = 12.
    h, w = frames[-1].shape[:2]
    assert (h, w) == (222, 400)
    assert abs(int(frames[-1][120, 100, 0]) - 12) <= 3
    assert frames[-1][120, 100, 0] > frames[0][120, 100, 0]
    assert frames[0][5, 5].min() > 200  # white caption bar


# -- the runner: report, resume, pool -------------------------------------------------------------------------------


def sequences():
    rng = np.random.default_rng(3)
    out = []
    for t in TYPES:
        for i in range(6):
            out.append(chain(i, "".join("X" if rng.random() < 0.25 else c for c in "abcde"), t))
    return out


def evaluate(out, seqs=None, options=RunOptions(), policy=ReplayFactory()):
    return run_evaluation(seqs or sequences(), TYPES, StandInEnvSpec(impossible=("X",)), policy, out,
                          RolloutConfig(max_steps=15), options, {"fingerprint": "fixed"})


def report_bytes(out) -> dict:
    return {n: (out / n).read_bytes() for n in ("results.json", "results.md", "results.png")}


class InterruptingFactory(ReplayFactory):
    """Replay policies that stop the whole evaluation (Ctrl-C) on their 40th act call."""

    calls = 0

    def __call__(self):
        policy = super().__call__()
        act = policy.act

        def interrupting(obs, instruction):
            InterruptingFactory.calls += 1
            if InterruptingFactory.calls == 40:
                raise KeyboardInterrupt
            return act(obs, instruction)

        policy.act = interrupting
        return policy

    def describe(self):
        return "replay"


def test_a_resumed_evaluation_gives_the_same_report(tmp_path):
    whole = tmp_path / "whole"
    evaluate(whole)
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        evaluate(part, policy=InterruptingFactory(), options=RunOptions(calibrate_steps=0))
    logged = (part / "sequences.jsonl").read_text().splitlines()
    assert 0 < len(logged) < 12 and not (part / "results.json").exists()
    first = json.loads(logged[0])
    assert "type" not in first
    first["type"] = first.pop("subset")  # a log written before the rename says "type": it resumes the same
    logged[0] = json.dumps(first)
    (part / "sequences.jsonl").write_text("\n".join(logged) + "\n")
    with open(part / "sequences.jsonl", "a") as f:  # a line half written when the process died
        f.write('{"subset": "vos", "sequence_id": 5, "tas')
    evaluate(part, options=RunOptions(resume=True))
    assert json.loads((part / "timing.json").read_text())["sequences_run"] == 12 - len(logged)
    assert report_bytes(part) == report_bytes(whole)
    rep = evaluate(part, options=RunOptions(resume=True))  # nothing left to run: the report is rewritten as is
    assert json.loads((part / "timing.json").read_text())["sequences_run"] == 0
    assert report_bytes(part) == report_bytes(whole) and len(rep["sequences"]) == 12


def test_an_old_folder_is_refused_without_resume_and_resume_checks_the_settings(tmp_path):
    evaluate(tmp_path, sequences()[:2])
    with pytest.raises(ConfigError, match="pass --resume"):
        evaluate(tmp_path, sequences()[:2])
    with pytest.raises(ConfigError, match="differs .* in policy"):
        evaluate(tmp_path, sequences()[:2], RunOptions(resume=True), ReplayFactory("rel"))


class _SixWide(ForwardPolicy):
    def act(self, observation, instruction):
        return np.zeros((2, 6)) if observation["rgb_static"][0, 0, 0] >= 3 else super().act(observation, instruction)


def test_a_failed_rollout_leaves_no_video(tmp_path):
    from oe_bench.evaluate.executors import EnvWorker

    worker = EnvWorker(StandInEnvSpec(), _SixWide, RolloutConfig(max_steps=15), str(tmp_path / "videos"), "mp4")
    status, err = worker.run(chain(0, "abcde"), record=True)
    assert status == "error" and isinstance(err, PolicyError) and "step 5" in str(err)
    assert list((tmp_path / "videos").iterdir()) == []  # neither a final nor a temporary file


def test_a_corrupt_run_description_is_refused_on_resume(tmp_path):
    evaluate(tmp_path, sequences()[:2])
    for text in ("{not json", "[1, 2]"):
        (tmp_path / runner.RUN_JSON).write_text(text)
        with pytest.raises(ConfigError, match="cannot be read as a run description"):
            evaluate(tmp_path, sequences()[:2], RunOptions(resume=True))


def test_the_process_pool_gives_the_in_process_report(tmp_path):
    evaluate(tmp_path / "one")
    events = []
    run_evaluation(sequences(), TYPES, StandInEnvSpec(impossible=("X",)), ReplayFactory(), tmp_path / "pool",
                   RolloutConfig(max_steps=15), RunOptions(workers=2), {"fingerprint": "fixed"},
                   lambda e, d: events.append((e, d)))
    assert report_bytes(tmp_path / "pool") == report_bytes(tmp_path / "one")
    kinds = [e for e, _ in events]
    assert kinds[:2] == ["plan", "estimate"] and kinds.count("sequence") == 12 and kinds[-1] == "done"
    est = dict(events)["estimate"]["estimate"]
    assert est.sequences == 12 and est.workers == 2 and est.worst_s > est.realistic_s > 0
    last = [d for e, d in events if e == "sequence" and d["subset"] == "vos"][-1]
    assert last["done"] == 6 and last["lh"] == json.loads((tmp_path / "one" / "results.json").read_text())[
        "summary"]["vos"]["lh"]


def test_first_n_sequences_of_each_subset_get_videos(tmp_path):
    evaluate(tmp_path, options=RunOptions(videos=2, video_format="gif"))
    names = sorted(p.name for p in (tmp_path / "videos").iterdir())
    assert names == ["lang-00000.gif", "lang-00001.gif", "vos-00000.gif", "vos-00001.gif"]


# -- inputs ---------------------------------------------------------------------------------------------------------


def write_suite(path, version=1):
    from oe_bench import suite
    from oe_data.records import Segment

    red = np.zeros((32, 48, 3), np.uint8)
    red[..., 0] = 220
    seqs = []
    for i in (0, 1, 2):
        subs = [suite.Subtask(t, f"do {t}", (Segment(text="grasp the "), Segment(image=images.encode(red, "png"))))
                for t in ("open_drawer", "turn_on_led", "move_slider_left", "close_drawer", "turn_off_led")]
        seqs.append(suite.SuiteSequence(i, "vos", {"led": 0}, np.arange(15.0), np.arange(24.0) + i, subs))
    entry = suite.write_sequences(path, "vos", seqs)
    manifest = {"kind": suite.KIND, "format_version": version, "level": "base", "seed": 0, "types": ["vos"],
                "files": [{"type": "vos", **entry}], "source": {"path": "/nowhere/calvin"}}
    suite.write_manifest(path, manifest)
    return path


def test_suite_sequences_are_decoded_and_selected(tmp_path):
    inputs = load_inputs(write_suite(tmp_path / "suite"), Selection(start=1, stop=None, limit=5))
    assert [s.sequence_id for s in inputs.sequences] == [1, 2] and inputs.subsets == ["vos"]
    seq = inputs.sequences[0]
    assert seq.tasks[:2] == ["open_drawer", "turn_on_led"] and seq.scene_obs[0] == 1.0
    text, image = seq.subtasks[0].instruction
    assert text == "grasp the " and image.shape == (32, 48, 3) and tuple(image[5, 5]) == (220, 0, 0)
    assert inputs.dataset == "/nowhere/calvin" and inputs.meta["level"] == "base"
    assert parse_range("0:50") == (0, 50) and parse_range("7") == (7, 8) and parse_range(":3") == (None, 3)
    with pytest.raises(ConfigError, match="START:STOP"):
        parse_range("a:b")


def test_suite_fallbacks_reach_the_results(tmp_path):
    from oe_bench.evaluate.inputs import fallback_of

    assert fallback_of({"fallback": "lang"}) == "lang" and fallback_of({"scene": "D"}) is None
    assert fallback_of({"objects": [{"object": "red block", "fallback": "text"}, {"object": "drawer"}]}) == \
        "object text"
    seq = SequenceSpec(0, "vgr", np.zeros(15), np.zeros(24),
                       (SubtaskSpec("a", ("x",)), SubtaskSpec("X", ("y",), fallback="lang"), SubtaskSpec("c", ("z",))))
    env, oracle = StandInEnvSpec(impossible=("X",))()
    r = run_sequence(env, oracle, ForwardPolicy(), seq, RolloutConfig(max_steps=12))
    assert r.fallbacks == [None, "lang", None] and r.completed == 1


def test_a_calvin_split_becomes_replay_sequences(tmp_path):
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from factories import make_split

    split = make_split(tmp_path / "validation", episodes=((0, 59),), window=20, step=20)
    inputs = load_inputs(split, Selection(limit=2))
    assert [s.sequence_id for s in inputs.sequences] == [0, 1]
    first = np.load(split / "episode_0000020.npz")
    seq = inputs.sequences[1]
    np.testing.assert_array_equal(seq.robot_obs, first["robot_obs"])
    demo = seq.subtasks[0].demo
    assert demo.shape == (40, 7)  # from the window's start to its episode's end: replays run past the window
    np.testing.assert_array_equal(demo[0], first["actions"])
    assert seq.subtasks[0].instruction == ("push the sliding door to the left side",)


# -- the command line -----------------------------------------------------------------------------------------------


def cli():
    from cli.bench_eval import eval_command

    app = typer.Typer()
    app.command("eval")(eval_command)
    app.command("other")(lambda: None)  # two commands, so `eval` is a subcommand as under oe-bench
    return app


def test_cli_missing_calvin_env_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "calvin_env", None)  # as if not installed: find_spec then answers None
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from factories import make_split

    split = make_split(tmp_path / "validation", episodes=((0, 59),), window=20, step=20)
    (split / ".hydra").mkdir()
    (split / ".hydra" / "merged_config.yaml").write_text("env: {}\n")
    res = CliRunner().invoke(cli(), ["eval", str(split), "--policy", "replay", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2
    assert res.output.strip() == f"error: {INSTALL_HINT}"


def test_cli_unknown_suite_version_is_one_line(tmp_path):
    write_suite(tmp_path / "suite", version=99)
    args = ["eval", str(tmp_path / "suite"), "--policy", "replay", "--out", str(tmp_path / "r")]
    res = CliRunner().invoke(cli(), args)
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "format version 99" in lines[0] and lines[0].startswith("error: ")


def test_cli_replays_a_split_on_the_stand_in(tmp_path, monkeypatch):
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from factories import make_split

    split = make_split(tmp_path / "validation", episodes=((0, 59),), window=20, step=20)
    monkeypatch.setattr(runner, "make_env_factory", lambda dataset, render: StandInEnvSpec(need={}))
    res = CliRunner().invoke(cli(), ["eval", str(split), "--policy", "replay", "--out", str(tmp_path / "r"),
                                     "--sequences", "0:2", "--max-steps", "40"])
    assert res.exit_code == 0, res.output
    assert "| Subset | LH-1 |" in res.output
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    assert [s["sequence_id"] for s in data["sequences"]] == [0, 1] and data["policy"] == "replay"
    assert data["source"]["kind"] == "calvin-split"


def test_calvin_env_spec_fails_early_without_calvin_env(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "calvin_env", None)
    with pytest.raises(ConfigError, match="scripts/setup.sh --calvin-env"):
        CalvinEnvSpec(str(tmp_path)).check()


@pytest.mark.parametrize("text, missing", [("env: {}\ntasks: {}\n", "cameras"), ("cameras: {}\n", "env, tasks"),
                                           ("[1, 2]\n", "env, cameras, tasks")])
def test_a_merged_config_without_its_sections_is_one_line(tmp_path, text, missing):
    from oe_bench.evaluate.calvin import check_merged_config

    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "merged_config.yaml").write_text(text)
    with pytest.raises(ConfigError) as err:
        check_merged_config(tmp_path)
    assert str(err.value) == (f"{tmp_path / '.hydra' / 'merged_config.yaml'}: has no {missing} section "
                              "(not a calvin_env merged config)")
