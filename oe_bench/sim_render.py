"""Rendering states in calvin_env: one env per scene (built on first use, reused), the static camera or a moved one."""

from __future__ import annotations

import contextlib
import gc
import importlib.util
import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from oe_bench.build_config import EVAL_SCENE
from oe_bench.evaluate.calvin import INSTALL_HINT, MERGED_CONFIG, CalvinEnv, check_merged_config, validation_dir
from oe_data.errors import ConfigError

NEEDS_SIM = ("goal rendering needs calvin_env, as do the hard level's demo replays and object renders; "
             + INSTALL_HINT + "; pass --allow-fallback to keep dataset-frame goals (marked approximate) and demos")
# Documented hard camera moves (drawn uniformly, sign at random): orbit about the look-at point.
AZIMUTH_DEG = (8.0, 20.0)  # about the world z axis through the look-at point
ELEVATION_DEG = (3.0, 10.0)  # about the horizontal axis across the view
DISTANCE_SCALE = (0.85, 1.15)  # eye distance to the look-at point, times this


def sim_available() -> bool:
    """calvin_env can be imported (it is installed separately, not from the package index)."""
    return importlib.util.find_spec("calvin_env") is not None


def open_renderer(dataset: str | Path, allow_fallback: bool) -> tuple["SimRenderer | None", str | None]:
    """(the dataset's renderer, None), or with --allow-fallback (None, why) where calvin_env is absent or the
    dataset's merged config cannot build it (e.g. fixtures/calvin_tiny, drawn scenes without a robot or tasks)."""
    if not sim_available():
        if not allow_fallback:
            raise ConfigError(NEEDS_SIM)
        return None, "calvin_env is not installed"
    sim = SimRenderer(dataset)
    try:
        sim.check()
    except ConfigError as exc:
        if not allow_fallback:
            raise ConfigError(f"{exc.problem}; pass --allow-fallback to build without calvin_env "
                              "(dataset-frame goals, marked approximate, and dataset demos)", exc.path) from None
        return None, f"calvin_env cannot be built from the dataset: {exc.line()}"
    return sim, None


@dataclass(frozen=True)
class CameraMove:
    """A move of the evaluation's static camera: orbit (degrees) and zoom; the identity is the evaluation camera."""

    azimuth_deg: float = 0.0
    elevation_deg: float = 0.0
    distance_scale: float = 1.0

    def to_dict(self) -> dict:
        return {k: round(v, 4) for k, v in asdict(self).items()}

    @property
    def is_identity(self) -> bool:
        return self == CameraMove()


def draw_move(rng: np.random.Generator) -> CameraMove:
    """A hard-level camera move: azimuth, elevation and distance each changed, by the documented ranges."""
    sign = rng.choice([-1.0, 1.0], size=2)
    return CameraMove(round(float(sign[0] * rng.uniform(*AZIMUTH_DEG)), 4),
                      round(float(sign[1] * rng.uniform(*ELEVATION_DEG)), 4),
                      round(float(rng.uniform(*DISTANCE_SCALE)), 4))


def _rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    a = np.radians(degrees)
    return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * axis.dot(v) * (1 - np.cos(a))


def moved_pose(look_from, look_at, up, move: CameraMove) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eye, target, up) after `move`: the eye orbits the look-at point, the up vector turns with it."""
    target = np.asarray(look_at, float)
    offset, up = np.asarray(look_from, float) - target, np.asarray(up, float)
    z = np.array([0.0, 0.0, 1.0])
    offset, up = _rotate(offset, z, move.azimuth_deg), _rotate(up, z, move.azimuth_deg)
    across = np.cross(offset, z)
    offset, up = _rotate(offset, across, move.elevation_deg), _rotate(up, across, move.elevation_deg)
    return target + offset * move.distance_scale, target, up


_DUMMY: dict[str, int] = {}  # "cid" -> the placeholder client 0 this module connected, "envs" -> envs open


def _own_base_cylinder(env) -> None:
    # calvin_env draws the robot's base pedestal into pybullet's default client (id 0) whatever env it builds, so
    # an env on another client renders without it: draw one into the env's own client (the same shape).
    import pybullet as p

    robot = env.robot
    pos = np.array(robot.base_position, dtype=float)
    yaw = p.getEulerFromQuaternion(robot.base_orientation)[2]
    centre = [pos[0] - 0.05 * np.cos(yaw), pos[1] - 0.05 * np.sin(yaw), pos[2] / 2]
    shape = p.createVisualShape(shapeType=p.GEOM_CYLINDER, rgbaColor=[1, 1, 1, 1], radius=0.13, length=pos[2],
                                visualFramePosition=centre, physicsClientId=env.cid)
    p.createMultiBody(baseVisualShapeIndex=shape, physicsClientId=env.cid)


def _root_cause(exc: BaseException) -> str:
    """The innermost error of hydra's nested InstantiationExceptions, as one line."""
    while exc.__cause__ is not None:
        exc = exc.__cause__
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")


class SimRenderer:
    """calvin_env envs of a dataset, one per scene, with the task oracle; renders and reads info of given states."""

    def __init__(self, dataset: str | Path):
        self.dataset = Path(dataset)
        self._camera = None
        self._envs: dict[str, object] = {}
        self._wrapped: dict[str, CalvinEnv] = {}
        self._oracle = None

    def __getstate__(self) -> dict:
        return {"dataset": self.dataset}  # a worker process builds its own envs

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["dataset"])

    def check(self) -> None:
        """The dataset holds a merged config with the sections calvin_env and its oracle are built from (a
        ConfigError naming the file if not)."""
        check_merged_config(self.dataset)

    def _conf(self):
        from omegaconf import OmegaConf

        return OmegaConf.load(validation_dir(self.dataset) / MERGED_CONFIG)

    def env(self, scene: str):
        """The env of `scene` (the dataset's own config with that scene, as calvin_env's get_env(scene=...))."""
        if scene not in self._envs:
            self._envs[scene] = self._build(scene)
            # Wrapped as built: CalvinEnv's reset then forgets whatever this env simulated before.
            self._wrapped[scene] = CalvinEnv(self._envs[scene], "abs")
            _DUMMY["envs"] = _DUMMY.get("envs", 0) + 1
        if self._camera is None:
            self._camera = dict(self._conf().cameras.static)
        return self._envs[scene]

    def _build(self, scene: str):
        if not sim_available():
            raise ConfigError(NEEDS_SIM)
        import calvin_env
        import hydra
        from hydra.errors import InstantiationException
        from omegaconf import OmegaConf

        conf = self._conf()
        for name in list(conf.cameras.keys()):
            del conf.cameras[name]  # rendered here, from the static camera's settings or a moved copy
        if scene != EVAL_SCENE:
            conf.scene = OmegaConf.load(Path(calvin_env.__file__).parents[1] / "conf" / "scene" / f"{scene}.yaml")
        conf.env.use_egl = False
        if not hydra.core.global_hydra.GlobalHydra.instance().is_initialized():
            hydra.initialize(config_path=None, version_base=None)
        import pybullet as p

        if not p.isConnected(0):  # a placeholder client 0, so that every env here is built the same way
            _DUMMY["cid"] = p.connect(p.DIRECT)
        before = p.getNumBodies(physicsClientId=0)
        error = None
        try:
            env = hydra.utils.instantiate(conf.env, show_gui=False, use_vr=False, use_scene_info=True)
        except InstantiationException as exc:  # a section calvin_env's classes cannot be built from
            error = ConfigError(f"calvin_env cannot build scene {scene} from it ({_root_cause(exc)})",
                                validation_dir(self.dataset) / MERGED_CONFIG)
        if error is not None:
            # The half-built env's __del__ disconnects its client and prints "disconnecting id N": run it now,
            # silenced, rather than after the one-line error when the process exits.
            with contextlib.redirect_stdout(io.StringIO()):
                gc.collect()
            raise error
        for index in reversed(range(before, p.getNumBodies(physicsClientId=0))):  # calvin_env's stray pedestal
            p.removeBody(p.getBodyUniqueId(index, physicsClientId=0), physicsClientId=0)
        _own_base_cylinder(env)
        return env

    @property
    def oracle(self):
        """calvin_env's Tasks oracle built from the dataset's tasks: section."""
        if self._oracle is None:
            import hydra

            self._oracle = hydra.utils.instantiate(self._conf().tasks)
        return self._oracle

    def close(self) -> None:
        """Disconnect this renderer's envs (and the placeholder client once no env is left)."""
        import pybullet as p

        for wrapped in self._wrapped.values():
            wrapped.close()
        _DUMMY["envs"] = _DUMMY.get("envs", 0) - len(self._envs)
        self._envs.clear()
        self._wrapped.clear()
        if _DUMMY.get("cid") is not None and _DUMMY["envs"] <= 0:
            p.disconnect(physicsClientId=_DUMMY.pop("cid"))

    def reset(self, scene: str, robot_obs, scene_obs):
        """Reset `scene`'s env to a state (scene_obs in that scene's slot order), as the evaluator resets."""
        env = self.env(scene)
        # CalvinEnv's reset drops velocities, contact pairs and manifolds, the last gripper command and button
        # presses first: the physics after it does not depend on what ran before.
        self._wrapped[scene].reset(np.asarray(robot_obs, float), np.asarray(scene_obs, float))
        return env

    def render(self, scene: str, robot_obs, scene_obs, move: CameraMove = CameraMove()) -> np.ndarray:
        """(200, 200, 3) uint8 static-camera image of the state in `scene`, the camera moved by `move`."""
        import pybullet as p

        env = self.env(scene)
        # Poses only, no physics step: a step's result depends on the solver's cache of what ran before.
        env.scene.reset(np.asarray(scene_obs, float))
        env.robot.reset(np.asarray(robot_obs, float))
        cam = self._camera
        eye, target, up = moved_pose(cam["look_from"], cam["look_at"], cam["up_vector"], move)
        view = p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist())
        proj = p.computeProjectionMatrixFOV(fov=cam["fov"], aspect=cam["aspect"], nearVal=cam["nearval"],
                                            farVal=cam["farval"])
        image = p.getCameraImage(cam["width"], cam["height"], view, proj, physicsClientId=env.cid)
        rgba = np.reshape(np.asarray(image[2], dtype=np.uint8), (cam["height"], cam["width"], 4))
        return np.ascontiguousarray(rgba[:, :, :3])

    def info(self, scene: str, robot_obs, scene_obs, hold_steps: int = 0) -> dict:
        """env.get_info() after a reset to the state and `hold_steps` env steps holding the tcp pose and gripper
        command of robot_obs (a closed gripper keeps squeezing, as it does while a policy holds a block)."""
        env = self.reset(scene, robot_obs, scene_obs)
        for _ in range(hold_steps):
            env.step(hold_action(robot_obs))
        return env.get_info()


def hold_action(robot_obs) -> tuple:
    """An absolute action that keeps the tcp where robot_obs has it, with robot_obs's gripper command."""
    r = np.asarray(robot_obs, float)
    return r[:3].copy(), r[3:6].copy(), 1 if r[14] > 0 else -1
