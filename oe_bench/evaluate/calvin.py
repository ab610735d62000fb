"""The real CALVIN simulator (calvin_env, imported lazily) and its task oracle, behind the rollout's env interface.

Built from the dataset's merged_config as CALVIN's evaluation builds it.
"""

from __future__ import annotations

import importlib.util
import contextlib
import gc
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oe_data.errors import ConfigError

INSTALL_HINT = ("calvin_env is not installed (it is not on the package index): git clone "
                "https://github.com/mees/calvin_env, then bash scripts/setup.sh --calvin-env PATH/calvin_env "
                "(README: The real simulator)")
MERGED_CONFIG = Path(".hydra") / "merged_config.yaml"
RENDERERS = ("auto", "egl", "cpu")
RENDER_WARNING = ("CALVIN scores differ between EGL and CPU (TinyRenderer) rendering; compare only results "
                  "rendered the same way (and the way the policy's training images were rendered)")
CAMERAS = ("static", "gripper")
CONFIG_SECTIONS = ("env", "cameras", "tasks")  # what build_env reads from the merged config


def require_calvin_env() -> None:
    if importlib.util.find_spec("calvin_env") is None:
        raise ConfigError(INSTALL_HINT)


def validation_dir(dataset: str | Path) -> Path:
    """The folder holding .hydra/merged_config.yaml: the dataset root's validation/ or the folder itself."""
    path = Path(dataset)
    for cand in (path, path / "validation"):
        if (cand / MERGED_CONFIG).is_file():
            return cand
    raise ConfigError(f"has no {MERGED_CONFIG} (the evaluation env is built from the original "
                      "validation/.hydra/merged_config.yaml; conversions that drop it cannot be evaluated)", path)


def check_merged_config(dataset: str | Path) -> Path:
    """The merged config's path, once it holds the sections the env and the oracle are built from."""
    import yaml

    path = validation_dir(dataset) / MERGED_CONFIG
    try:
        conf = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot be read as YAML ({type(exc).__name__})", path) from None
    missing = [k for k in CONFIG_SECTIONS if not isinstance(conf, dict) or not isinstance(conf.get(k), dict)]
    if missing:
        raise ConfigError(f"has no {', '.join(missing)} section (not a calvin_env merged config)", path)
    return path


def egl_available() -> bool:
    """A GPU and pybullet's EGL renderer plugin are both present."""
    has_gpu = any(Path("/dev").glob("nvidia[0-9]*"))
    return has_gpu and importlib.util.find_spec("eglRenderer") is not None


def resolve_render(render: str) -> str:
    """`auto` -> egl when a GPU and the EGL plugin are present, else cpu; an impossible `egl` is an error."""
    if render not in RENDERERS:
        raise ConfigError(f"unknown --render '{render}'; choose {', '.join(RENDERERS)}")
    if render == "auto":
        return "egl" if egl_available() else "cpu"
    if render == "egl" and not egl_available():
        raise ConfigError("--render egl needs a GPU and pybullet's eglRenderer plugin; use --render cpu")
    return render


@dataclass(frozen=True)
class CalvinEnvSpec:
    """How each worker builds its env: picklable, so every process (or Ray actor) builds exactly one."""

    dataset: str  # the folder holding .hydra/merged_config.yaml (the dataset's validation split)
    render: str = "cpu"  # egl | cpu (already resolved)
    cameras: tuple[str, ...] = CAMERAS  # cameras kept; others are dropped, which skips their rendering

    def check(self) -> None:
        """Fail early in the driver, before any worker starts."""
        require_calvin_env()
        check_merged_config(self.dataset)

    def describe(self) -> dict:
        return {"env": "calvin_env", "dataset": str(self.dataset), "render": self.render, "cameras": list(self.cameras),
                "warning": RENDER_WARNING}

    def __call__(self, action_space: str = "rel") -> tuple["CalvinEnv", object]:
        env, oracle = build_env(self.dataset, self.render, self.cameras)
        return CalvinEnv(env, action_space), oracle


def build_env(dataset: str | Path, render: str = "cpu", cameras: tuple[str, ...] = CAMERAS):
    """(PlayTableSimEnv, Tasks oracle) as calvin_env's get_env and CALVIN's evaluate_policy build them."""
    require_calvin_env()
    import hydra
    from omegaconf import OmegaConf

    path = check_merged_config(dataset)
    conf = OmegaConf.load(path)
    # get_env's obs_space filter: a camera left out is never rendered.
    for name in [k for k in conf.cameras.keys() if k not in cameras]:
        del conf.cameras[name]
    conf.env.use_egl = render == "egl"
    if render == "egl":
        _select_egl_device()
    if not hydra.core.global_hydra.GlobalHydra.instance().is_initialized():
        try:
            hydra.initialize(config_path=None, version_base=None)
        except TypeError:  # hydra < 1.2 has no version_base
            hydra.initialize(config_path=None)
    # get_env forces these; the saved config has use_scene_info false, and the oracle needs scene_info.
    env = hydra.utils.instantiate(conf.env, show_gui=False, use_vr=False, use_scene_info=True)
    # The merged config's tasks: section is the same Tasks config as calvin_models' new_playtable_tasks.yaml.
    oracle = hydra.utils.instantiate(conf.tasks)
    return env, oracle


def _select_egl_device() -> None:
    # calvin_env maps the CUDA device to its EGL id itself (egl_check/EGL_options.o); never set EGL_VISIBLE_DEVICES.
    try:
        import torch
        from calvin_env.utils.utils import set_egl_device

        set_egl_device(torch.device("cuda", 0))
    except Exception:  # noqa: BLE001 - without the helper pybullet picks the default EGL device
        pass


@dataclass
class CalvinEnv:
    """PlayTableSimEnv behind the rollout interface: flat observations, actions in the policy's space."""

    env: object
    action_space: str = "rel"
    renders: int = field(default=0, init=False)  # observations rendered with the cameras
    _world: "BulletWorld | None" = field(default=None, init=False, repr=False)
    _pressed: tuple = field(default=(), init=False, repr=False)

    def __post_init__(self) -> None:
        cid = getattr(self.env, "cid", -1)
        if cid >= 0:
            self._world = BulletWorld.of(cid)
        self._pressed = tuple(b.prev_is_pressed for b in getattr(getattr(self.env, "scene", None), "buttons", ()))

    def reset(self, robot_obs: np.ndarray, scene_obs: np.ndarray) -> dict:
        """Reset to the state; returns robot_obs and scene_obs only (the cameras render when they are looked at)."""
        self._clear_history(robot_obs)
        cameras, self.env.cameras = self.env.cameras, []
        try:
            obs = self.env.reset(robot_obs=np.asarray(robot_obs, float), scene_obs=np.asarray(scene_obs, float))
        finally:
            self.env.cameras = cameras
        return _flat(obs)

    def get_obs(self, render: bool = True) -> dict:
        """The observation; with `render` False only robot_obs and scene_obs (no camera is rendered)."""
        self.renders += int(render)
        return _flat(self.env.get_obs() if render else self.env.get_state_obs())

    def get_info(self) -> dict:
        return self.env.get_info()

    def step(self, action: np.ndarray, render: bool = True) -> dict:
        """One env step; with `render` False the cameras are skipped (physics is the same) and only the state comes
        back: the observation a policy sees is then taken with get_obs() when it looks."""
        action = self._env_action(np.asarray(action, np.float64))
        if render:
            self.renders += 1
            obs, _, _, _ = self.env.step(action)
            return _flat(obs)
        # PlayTableSimEnv.step renders every camera in env.cameras; an empty list for one step skips exactly that.
        cameras, self.env.cameras = self.env.cameras, []
        try:
            obs, _, _, _ = self.env.step(action)
        finally:
            self.env.cameras = cameras
        return _flat(obs)

    def _env_action(self, a: np.ndarray):
        # calvin_env asserts the gripper is exactly -1 or 1; binarise as CalvinEnvWrapper does (> 0 opens).
        gripper = 1 if a[6] > 0 else -1
        if self.action_space == "abs":
            # A raw 7-vector is always read as relative; absolute poses go as (pos, euler, int gripper).
            return a[:3].copy(), a[3:6].copy(), gripper
        # A fresh array: calvin_env scales the relative action in place.
        return np.concatenate([a[:6], [float(gripper)]])

    def _clear_history(self, robot_obs: np.ndarray) -> None:
        # Without this a sequence depends on what the worker ran before (up to ~1e-2 in the blocks' poses from the
        # reset on, measured on calvin_sim_mini): reset() restores poses but keeps base velocities, the broadphase's
        # pairs and contact manifolds (warm starts, point order), the robot's last gripper command and the button's
        # last press. With these cleared, a sequence's states are bit-identical whatever ran before it (tested).
        if self._world is not None:
            self._world.clear()
        robot = getattr(self.env, "robot", None)
        if robot is not None and hasattr(robot, "gripper_action"):
            robot.gripper_action = 1 if robot_obs[-1] > 0 else -1
        for button, pressed in zip(getattr(getattr(self.env, "scene", None), "buttons", ()), self._pressed):
            button.prev_is_pressed = pressed  # as a freshly built env has it

    def close(self) -> None:
        """Disconnect once; PlayTableSimEnv.__del__ would disconnect again and print pybullet's 'Not connected'."""
        env, self.env = self.env, None
        if env is None:
            return
        with contextlib.redirect_stdout(io.StringIO()):  # calvin_env prints "disconnecting id N from server"
            close = getattr(env, "close", None)
            if close is not None:
                close()
                # __del__ calls close() again, whenever the env is freed, and either branch of it prints: make
                # that call a no-op (something, a fixture say, may still hold the env, so it can come at exit).
                env.close = _closed
            del env
            gc.collect()  # the env sits in reference cycles: run its __del__ here, under the redirect


def _closed() -> None:
    """What a closed calvin_env env's close() becomes: nothing to disconnect, nothing to print."""


@dataclass
class BulletWorld:
    """A pybullet world whose history can be forgotten: what reset() leaves behind is cleared before each reset."""

    cid: int
    poses: dict  # body -> its base pose at build (the fixed bodies are never moved by calvin_env's reset)
    colliders: list  # (body, link, filter group, filter mask), in a fixed order

    @classmethod
    def of(cls, cid: int) -> "BulletWorld":
        import pybullet as p

        # calvin_env sets this before load()'s resetSimulation, which sets it back to 0: contact pairs are then
        # processed in the broadphase tree's order, which depends on the past.
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        bodies = [p.getBodyUniqueId(i, physicsClientId=cid) for i in range(p.getNumBodies(physicsClientId=cid))]
        poses = {u: p.getBasePositionAndOrientation(u, physicsClientId=cid) for u in bodies}
        colliders = []
        for u in bodies:
            for link in range(-1, p.getNumJoints(u, physicsClientId=cid)):
                # pybullet's URDF defaults (calvin_env sets no filters): static (mass 0) parts do not collide together
                static = p.getDynamicsInfo(u, link, physicsClientId=cid)[0] == 0
                colliders.append((u, link, 2, -3) if static else (u, link, 1, -1))
        return cls(cid, poses, colliders)

    def clear(self) -> None:
        """Zero base velocities and drop every contact pair and manifold, as in a freshly built world."""
        import pybullet as p

        cid = self.cid
        # Apart, no two bodies overlap: re-created broadphase proxies then start with no pairs at all.
        for i, body in enumerate(self.poses):
            p.resetBasePositionAndOrientation(body, [1000.0 * (i + 1), 0, 0], [0, 0, 0, 1], physicsClientId=cid)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        for body, link, group, mask in self.colliders:
            # Setting the filter re-creates the link's broadphase proxy, releasing its pairs and contact manifolds.
            p.setCollisionFilterGroupMask(body, link, group, mask, physicsClientId=cid)
        for body, (pos, orn) in self.poses.items():
            p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=cid)


def _flat(obs: dict) -> dict:
    """calvin_env's nested observation -> {rgb_static, rgb_gripper, robot_obs, scene_obs} as the trainer reads it."""
    out = dict(obs.get("rgb_obs", {}))
    out["robot_obs"] = np.asarray(obs["robot_obs"])
    out["scene_obs"] = np.asarray(obs["scene_obs"])
    return out
