"""A stand-in for calvin_env with the same interface: a TEST DOUBLE, not a simulator (no physics, no rendering).

It lets the chain logic, the statistics, the executors and the reports run where calvin_env is absent. A task
"succeeds" once the policy has pushed forward (action[0] > 0) on `need` steps since the subtask started, unless
the task is listed as impossible; images encode the step count so videos and observations can be checked.
`work_ms` burns CPU per rendered observation to stand in for rendering cost in benchmarks; `wait_ms` sleeps per
step instead (a simulator paced by something else), for tests that need a rollout running without a core spent on it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

DEFAULT_NEED = 10


@dataclass(frozen=True)
class StandInEnvSpec:
    need: dict = field(default_factory=dict)  # task -> forward steps it needs (default DEFAULT_NEED)
    impossible: tuple[str, ...] = ()  # tasks that never succeed
    work_ms: float = 0.0  # CPU time burnt per rendered observation (0 = free)
    wait_ms: float = 0.0  # wall time slept per step, using no CPU (0 = none)

    def check(self) -> None:
        pass

    def describe(self) -> dict:
        return {"env": "stand-in (test double)", "render": "none", "work_ms": self.work_ms, "wait_ms": self.wait_ms}

    def __call__(self, action_space: str = "rel") -> tuple["StandInEnv", "StandInOracle"]:
        return StandInEnv(self.work_ms, self.wait_ms), StandInOracle(dict(self.need), frozenset(self.impossible))


class StandInEnv:
    def __init__(self, work_ms: float = 0.0, wait_ms: float = 0.0):
        self.work_ms, self.wait_ms = work_ms, wait_ms
        self.robot_obs = np.zeros(15)
        self.scene_obs = np.zeros(24)
        self.t = 0
        self.forward = 0
        self.resets = 0
        self.renders = 0  # observations rendered (images drawn): what render-on-demand saves

    def reset(self, robot_obs: np.ndarray, scene_obs: np.ndarray) -> dict:
        self.robot_obs = np.array(robot_obs, dtype=np.float64)
        self.scene_obs = np.array(scene_obs, dtype=np.float64)
        self.t = 0
        self.forward = 0
        self.resets += 1
        return self.get_obs(render=False)

    def step(self, action: np.ndarray, render: bool = True) -> dict:
        action = np.asarray(action, dtype=np.float64)
        assert action.shape == (7,), action.shape
        if self.wait_ms > 0:
            time.sleep(self.wait_ms / 1000.0)
        self.t += 1
        self.forward += int(action[0] > 0)
        self.robot_obs[:3] += 0.02 * np.clip(action[:3], -1, 1)
        self.robot_obs[14] = 1.0 if action[6] > 0 else -1.0
        return self.get_obs(render)

    def get_obs(self, render: bool = True) -> dict:
        self.renders += int(render)
        if not render:
            return {"robot_obs": self.robot_obs.copy(), "scene_obs": self.scene_obs.copy()}
        if self.work_ms > 0:
            _burn(self.work_ms / 1000.0)
        static = np.zeros((200, 200, 3), np.uint8)
        static[..., 0] = self.t % 256
        static[..., 1] = self.forward % 256
        static[..., 2] = int(self.scene_obs[0] * 10) % 256
        gripper = np.full((84, 84, 3), (self.t * 7) % 256, np.uint8)
        return {"rgb_static": static, "rgb_gripper": gripper, "robot_obs": self.robot_obs.copy(),
                "scene_obs": self.scene_obs.copy()}

    def get_info(self) -> dict:
        return {"step": self.t, "forward": self.forward}


@dataclass
class StandInOracle:
    need: dict
    impossible: frozenset

    def get_task_info_for_set(self, start_info: dict, end_info: dict, tasks: set) -> set:
        return {t for t in tasks if t not in self.impossible
                and end_info["forward"] - start_info["forward"] >= self.need.get(t, DEFAULT_NEED)}


class ForwardPolicy:
    """A scripted stateless policy for the stand-in: always a chunk of forward pushes (test double, servable)."""

    action_space = "rel"

    def __init__(self, chunk: int = 5):
        self.chunk = chunk

    def reset(self) -> None:
        pass

    def act(self, observation: dict, instruction) -> np.ndarray:
        return np.tile([1.0, 0, 0, 0, 0, 0, 1.0], (self.chunk, 1))

    def act_batch(self, observations, instructions) -> list[np.ndarray]:
        return [self.act(o, i) for o, i in zip(observations, instructions)]


@dataclass(frozen=True)
class ForwardPolicyFactory:
    chunk: int = 5
    servable = True  # exercises the policy-server path as a model would

    def __call__(self) -> ForwardPolicy:
        return ForwardPolicy(self.chunk)

    def describe(self) -> str:
        return f"forward-stand-in(chunk={self.chunk})"


def _burn(seconds: float) -> None:
    # Busy work (not sleep), so parallel workers compete for cores as rendering processes do.
    end = time.perf_counter() + seconds
    x = 0.0
    while time.perf_counter() < end:
        x += sum(i * 0.5 for i in range(200))
