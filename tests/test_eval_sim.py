"""The evaluator against the real simulator (calvin_env) on calvin_sim_mini's validation split: the CLI replay
solves each window at exactly the step calvin_env's own replay does, chains succeed and stop at their first
failure, reports hold 0 % and 100 % rows, and rendering only when the policy looks changes nothing but the time.

One env per process (pybullet): this module builds one and shares it; the CLI run builds its own in pool workers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from oe_bench.evaluate.calvin import CalvinEnv, build_env
from oe_bench.evaluate.inputs import load_inputs
from oe_bench.evaluate.policy import ReplayFactory, ReplayPolicy
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, SubtaskSpec, run_sequence
from oe_bench.evaluate.runner import RunOptions, run_evaluation

pytestmark = pytest.mark.sim
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def real(sim_mini, calvin_env_installed):
    """(raw PlayTableSimEnv, calvin_env's task oracle, the split's replay windows by id), built once."""
    validation = sim_mini / "validation"
    raw, oracle = build_env(validation, "cpu")
    windows = {s.sequence_id: s for s in load_inputs(validation).sequences}
    yield raw, oracle, windows
    CalvinEnv(raw).close()


class KeptEnv(CalvinEnv):
    """The module's env behind the rollout interface; the module closes it, not each run."""

    def close(self) -> None:
        pass


def direct_replay(raw, oracle, seq: SequenceSpec) -> int | None:
    """calvin_env alone: reset to the window's first frame, step its recorded absolute actions, ask the oracle."""
    sub = seq.subtasks[0]
    cameras, raw.cameras = raw.cameras, []  # no images are needed here; they do not change the physics
    try:
        raw.reset(robot_obs=seq.robot_obs, scene_obs=seq.scene_obs)
        start = raw.get_info()
        for t, a in enumerate(sub.demo):
            _, _, _, info = raw.step((a[:3], a[3:6], 1 if a[6] > 0 else -1))
            if oracle.get_task_info_for_set(start, info, {sub.task}):
                return t + 1
        return None
    finally:
        raw.cameras = cameras


def test_cli_replay_solves_every_window_at_calvin_envs_own_step(real, sim_mini, tmp_path):
    raw, oracle, windows = real
    direct = {i: direct_replay(raw, oracle, seq) for i, seq in windows.items()}
    assert len(direct) == 8 and None not in direct.values()  # EVAL_RECIPE: 8/8 by absolute poses
    out = tmp_path / "r"
    res = subprocess.run([sys.executable, "-m", "cli.bench", "eval", str(sim_mini / "validation"), "--policy", "replay",
                          "--render", "cpu", "--workers", "2", "--out", str(out)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    report = json.loads((out / "results.json").read_text())
    got = {s["sequence_id"]: s["subtasks"][0]["steps"] for s in report["sequences"] if s["completed"] == 1}
    assert got == direct
    assert report["summary"]["lang"]["lh"][0] == 1.0 and (out / "results.png").stat().st_size > 10_000
    table = (out / "results.md").read_text().splitlines()
    assert sum(line.startswith("| Lang |") for line in table) == 1  # the per-task table's header is "| Task | Lang |"
    assert "Not connected to physics server" not in res.stderr and "disconnecting id" not in res.stdout
    timing = json.loads((out / "timing.json").read_text())
    assert timing["render_every_step"] is False and timing["estimate"]["subtasks"] == 1


def chain(windows, ids, task_of=None) -> SequenceSpec:
    """Reset to the first window's first frame; then one subtask per window (its demo, its task unless renamed)."""
    first = windows[ids[0]]
    subs = tuple(SubtaskSpec((task_of or {}).get(k, windows[i].subtasks[0].task), windows[i].subtasks[0].instruction,
                             windows[i].subtasks[0].demo) for k, i in enumerate(ids))
    return SequenceSpec(0, "lang", first.robot_obs, first.scene_obs, subs)


def test_a_chain_succeeds_and_one_stops_at_its_first_failure(real):
    raw, oracle, windows = real
    env = KeptEnv(raw, "abs")
    # close_drawer, turn_on_led, move_slider_left, one after another without a reset: each solves in its own subtask.
    ok = run_sequence(env, oracle, ReplayPolicy(), chain(windows, (6, 0, 2)), RolloutConfig(max_steps=120))
    assert ok.completed == 3 and ok.failure is None and all(s.success for s in ok.subtasks)
    # turn_on_led, then close_drawer (already closed after the led demo: not solvable), then move_slider_left.
    bad = run_sequence(env, oracle, ReplayPolicy(), chain(windows, (0, 6, 2)), RolloutConfig(max_steps=60))
    assert bad.completed == 1 and len(bad.subtasks) == 2  # nothing after the failure runs
    assert bad.failure == {"subtask": 1, "task": "close_drawer", "steps": 60}


LOOKING_RUN = """
import json, sys
import numpy as np
from oe_bench.evaluate.calvin import CalvinEnvSpec
from oe_bench.evaluate.inputs import load_inputs
from oe_bench.evaluate.policy import ReplayPolicy
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, run_sequence

class LookingReplay(ReplayPolicy):
    # Replays, and reads the static image on every third call (what a learned policy's looks cost).
    seen = []
    def act(self, observation, instruction):
        if self._t % 3 == 0:
            self.seen.append(float(np.asarray(observation["rgb_static"], float).mean()))
        return super().act(observation, instruction)

validation, every = sys.argv[1], sys.argv[2] == "every"
w = {s.sequence_id: s for s in load_inputs(validation).sequences}
seq = SequenceSpec(0, "lang", w[6].robot_obs, w[6].scene_obs, (w[6].subtasks[0], w[0].subtasks[0]))
env, oracle = CalvinEnvSpec(validation, "cpu")("abs")
policy = LookingReplay()
r = run_sequence(env, oracle, policy, seq, RolloutConfig(max_steps=80, render_every_step=every))
state = env.get_obs(render=False)
print(json.dumps({"result": r.to_dict(), "seen": policy.seen, "renders": env.renders,
                  "state": np.concatenate([state["robot_obs"], state["scene_obs"]]).tolist()}))
env.close()
"""


def test_rendering_every_step_changes_nothing_but_the_time(real, sim_mini, tmp_path):
    """Each mode in a fresh process (pybullet carries contact state across resets, so runs in one env would differ
    by their history): the same outcome, the same images seen by the policy, the same final state."""
    script = tmp_path / "looking.py"
    script.write_text(LOOKING_RUN)
    runs = {}
    for mode in ("lazy", "every"):
        res = subprocess.run([sys.executable, str(script), str(sim_mini / "validation"), mode], cwd=tmp_path,
                             capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert res.returncode == 0, res.stderr[-2000:]
        assert "Not connected to physics server" not in res.stderr  # closed once, not again by __del__
        runs[mode] = json.loads(next(line for line in res.stdout.splitlines() if line.startswith("{")))
    lazy, every = runs["lazy"], runs["every"]
    assert lazy["result"] == every["result"] and lazy["result"]["completed"] == 2
    assert lazy["seen"] == every["seen"] and len(lazy["seen"]) > 10  # the same images at the same steps
    assert lazy["state"] == every["state"]
    steps = lazy["result"]["env_steps"]
    # Renders: every step (and each subtask start) against only the policy's looks (one call in three).
    assert every["renders"] >= steps and lazy["renders"] == len(lazy["seen"]) < steps / 2


def test_a_report_with_0_and_100_percent_rows_from_the_real_env(real, tmp_path):
    raw, oracle, windows = real
    lang = [windows[i] for i in (0, 2, 6)]
    # The same demos under a task they do not achieve: every chain fails.
    wrong = {0: "turn_off_led", 2: "move_slider_right", 6: "open_drawer"}
    vos = [SequenceSpec(i, "vos", s.robot_obs, s.scene_obs, (SubtaskSpec(wrong[i], s.subtasks[0].instruction,
                                                                           s.subtasks[0].demo),))
           for i, s in zip((0, 2, 6), lang)]
    report = run_evaluation(lang + vos, ["lang", "vos"], lambda space: (KeptEnv(raw, space), oracle), ReplayFactory(),
                            tmp_path, RolloutConfig(max_steps=90), RunOptions(calibrate_steps=0))
    assert report["summary"]["lang"]["lh"][0] == 1.0 and report["summary"]["vos"]["lh"][0] == 0.0
    assert report["average"]["avg_len"] == 0.5  # lang and one open-ended type: the mean of both
    assert {p.name for p in tmp_path.iterdir()} >= {"results.json", "results.md", "results.png", "timing.json"}
    text = (tmp_path / "results.md").read_text()
    assert "| Lang | 100.0% (43.9–100.0) |" in text and "| VOS | 0.0% (0.0–56.1) |" in text


def test_a_closed_env_prints_nothing_when_it_is_freed_later(sim_mini, calvin_env_installed):
    """calvin_env's __del__ prints "disconnecting id N from server": an env closed through CalvinEnv stays silent
    even when something still holds it and it is freed at exit (as a module fixture's env is)."""
    code = ("from oe_bench.evaluate.calvin import CalvinEnv, build_env\n"
            f"raw, oracle = build_env({str(sim_mini / 'validation')!r}, 'cpu')\n"
            "CalvinEnv(raw).close()\n"
            "print('closed', flush=True)\n")  # `raw` is still held here, and freed only as the interpreter exits
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "closed", res.stdout[-500:]
    assert "Not connected to physics server" not in res.stderr
