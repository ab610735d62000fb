"""CALVIN's chain logic, env-agnostic: reset once, five subtasks of up to 360 steps each, stop at the first failure."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable, Protocol, Sequence, Union

import numpy as np

from oe_bench.evaluate.observation import LazyObservation
from oe_bench.evaluate.policy import Policy, as_chunk

EP_LEN = 360  # CALVIN's step budget per subtask (12 s at 30 Hz)
HORIZON = 5  # subtasks per chain

Part = Union[str, np.ndarray]  # an instruction segment: text or an (H, W, 3) uint8 image


class RolloutEnv(Protocol):
    """What the rollout needs from an env (PlayTableSimEnv behind oe_bench.evaluate.calvin, or a stand-in)."""

    def reset(self, robot_obs: np.ndarray, scene_obs: np.ndarray) -> dict: ...  # the state only, unrendered

    def get_obs(self, render: bool = True) -> dict: ...  # render False: robot_obs and scene_obs only

    def get_info(self) -> dict: ...

    def step(self, action: np.ndarray, render: bool = True) -> dict: ...  # the same physics either way


class TaskOracle(Protocol):
    """calvin_env.envs.tasks.Tasks: the set of `tasks` achieved between two info dicts."""

    def get_task_info_for_set(self, start_info: dict, end_info: dict, tasks: set) -> set: ...


@dataclass(frozen=True)
class SubtaskSpec:
    task: str  # CALVIN task name, checked by the oracle
    instruction: tuple[Part, ...]  # what the policy is told, in order
    # Recorded actions for the scripted replay policy (T, 7); learned policies never see them.
    demo: np.ndarray | None = None
    fallback: str | None = None  # how the suite fell back for this instruction (its provenance), None if it did not


@dataclass(frozen=True)
class SequenceSpec:
    """One chain to roll out: the state to reset to and its subtasks."""

    sequence_id: int
    subset: str  # the suite's subset (lang, vos, oif, vgr, vdl, ...)
    robot_obs: np.ndarray  # (15,)
    scene_obs: np.ndarray  # (24,)
    subtasks: tuple[SubtaskSpec, ...]

    @property
    def key(self) -> tuple[str, int]:
        return (self.subset, self.sequence_id)

    @property
    def tasks(self) -> list[str]:
        return [s.task for s in self.subtasks]


@dataclass(frozen=True)
class RolloutConfig:
    max_steps: int = EP_LEN  # env steps per subtask before it counts as failed
    # Actions of each returned chunk executed before the policy is asked again; None = the whole chunk.
    execute_steps: int | None = None
    # Render the cameras after every step (the old behaviour), not only when the policy reads an image or a video
    # frame is due; outcomes are identical, only slower.
    render_every_step: bool = False


@dataclass
class SubtaskResult:
    task: str
    success: bool
    steps: int  # env steps taken (the step that succeeded included)
    policy_calls: int


@dataclass
class SequenceResult:
    """What one chain reached; `completed` is CALVIN's per-sequence result (0..5)."""

    subset: str
    sequence_id: int
    tasks: list[str]
    completed: int
    subtasks: list[SubtaskResult] = field(default_factory=list)
    failure: dict | None = None  # {"subtask": i, "task": name, "steps": n} of the subtask that failed
    fallbacks: list = field(default_factory=list)  # per subtask of the chain: its fallback or None ([] if none)

    @property
    def key(self) -> tuple[str, int]:
        return (self.subset, self.sequence_id)

    @property
    def env_steps(self) -> int:
        return sum(s.steps for s in self.subtasks)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["env_steps"] = self.env_steps
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SequenceResult":
        subs = [SubtaskResult(**s) for s in d["subtasks"]]
        subset = d["subset"] if "subset" in d else d["type"]  # "type": logs written before the rename
        return cls(subset, int(d["sequence_id"]), list(d["tasks"]), int(d["completed"]), subs, d.get("failure"),
                   list(d.get("fallbacks", [])))


# Called with (subtask index, step within the subtask, observation) at every subtask start and after every step
# (only on the steps its optional `wants(step)` accepts, when it has one: the others are not rendered for it).
Observer = Callable[[int, int, dict], None]


def run_sequence(env: RolloutEnv, oracle: TaskOracle, policy: Policy, seq: SequenceSpec,
                 config: RolloutConfig = RolloutConfig(), observer: Observer | None = None) -> SequenceResult:
    """Roll out one chain as CALVIN's evaluate_sequence does; a policy error names the sequence, subtask and step."""
    env.reset(seq.robot_obs, seq.scene_obs)
    result = SequenceResult(seq.subset, seq.sequence_id, seq.tasks, 0)
    if any(s.fallback for s in seq.subtasks):
        result.fallbacks = [s.fallback for s in seq.subtasks]
    for index, sub in enumerate(seq.subtasks):
        outcome = _run_subtask(env, oracle, policy, seq, index, sub, config, observer)
        result.subtasks.append(outcome)
        if not outcome.success:
            result.failure = {"subtask": index, "task": sub.task, "steps": outcome.steps}
            break
        result.completed += 1
    return result


def _run_subtask(env, oracle, policy, seq: SequenceSpec, index: int, sub: SubtaskSpec, config: RolloutConfig,
                 observer: Observer | None) -> SubtaskResult:
    # CALVIN: observation, model.reset() and the reference info are taken at each subtask's start (the env is not
    # reset between subtasks), so a task counts only if it is achieved during its own subtask.
    look = _Looks(env, config, observer)
    obs = look.at(index, 0, env.get_obs(look.wanted(0)))
    start_subtask(policy, sub)
    start_info = env.get_info()
    instruction = list(sub.instruction)
    plan: list[np.ndarray] = []
    calls = 0
    for step in range(config.max_steps):
        if not plan:
            where = f"{seq.subset} sequence {seq.sequence_id}, subtask {index} ({sub.task}), step {step}"
            chunk = as_chunk(policy.act(obs, instruction), where)
            calls += 1
            plan = list(chunk[: config.execute_steps] if config.execute_steps else chunk)
        obs.expire()
        obs = look.at(index, step + 1, env.step(plan.pop(0), look.wanted(step + 1)))
        if oracle.get_task_info_for_set(start_info, env.get_info(), {sub.task}):
            return SubtaskResult(sub.task, True, step + 1, calls)
    return SubtaskResult(sub.task, False, config.max_steps, calls)


def start_subtask(policy: Policy, sub: SubtaskSpec) -> None:
    """What CALVIN does to the policy at each subtask's start: reset it (and hand a scripted one its demo)."""
    policy.reset()
    prepare = getattr(policy, "prepare", None)
    if prepare is not None:
        prepare(sub)


class _Looks:
    """Which steps render: every one with render_every_step, else those the observer wants; the policy's own looks
    render lazily (LazyObservation), so a policy that never reads an image never renders."""

    def __init__(self, env, config: RolloutConfig, observer: Observer | None):
        self.env, self.every, self.observer = env, config.render_every_step, observer
        self.wants = getattr(observer, "wants", lambda step: True) if observer else (lambda step: False)

    def wanted(self, step: int) -> bool:
        return self.every or self.wants(step)

    def at(self, index: int, step: int, obs: dict) -> LazyObservation:
        rendered = self.wanted(step)
        if rendered and self.observer:
            self.observer(index, step, obs)
        return LazyObservation(obs, self.env.get_obs, rendered)


def sequence_order(subsets: Sequence[str]) -> Callable[[tuple[str, int]], tuple[int, int]]:
    """Sort key for (subset, sequence_id): subsets in the given order, then sequence id (the report's order)."""
    rank = {t: i for i, t in enumerate(subsets)}
    return lambda key: (rank.get(key[0], len(rank)), key[1])
