"""CALVIN's cameras: pybullet's view/projection conventions, the static camera and the wrist camera."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from oe_data.sources.calvin.names import facts, scene_name

# -- cameras -----------------------------------------------------------------------------------


def look_at(eye, target, up) -> np.ndarray:
    """Row-major 4x4 view matrix, as pybullet computeViewMatrix builds it (camera looks down -z)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """Row-major 4x4 OpenGL projection, as pybullet computeProjectionMatrixFOV builds it (vertical fov)."""
    f = 1.0 / np.tan(np.radians(fov_deg) / 2)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = f / aspect, f
    proj[2, 2] = (far + near) / (near - far)
    proj[2, 3] = 2 * far * near / (near - far)
    proj[3, 2] = -1.0
    return proj


def euler_to_matrix(euler) -> np.ndarray:
    """Rotation matrix of pybullet euler angles (x, y, z): R = Rz @ Ry @ Rx."""
    x, y, z = (float(a) for a in euler)
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def quaternion_to_matrix(xyzw) -> np.ndarray:
    x, y, z, w = (float(a) for a in xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class Camera:
    """A pinhole camera as calvin_env uses it: row-major view/projection, image size, clip planes."""

    view: np.ndarray  # (4, 4) world -> camera (looks down -z)
    projection: np.ndarray  # (4, 4) camera -> clip
    width: int
    height: int
    near: float
    far: float

    def to_camera(self, points_xyz) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points."""
        p = np.asarray(points_xyz, dtype=np.float64)
        return p @ self.view[:3, :3].T + self.view[:3, 3]

    def depth(self, points_xyz) -> np.ndarray:
        """Metric distance along the optical axis (what CALVIN's depth images hold)."""
        return -self.to_camera(points_xyz)[..., 2]

    def project(self, points_xyz) -> np.ndarray:
        """(..., 3) world points -> (..., 2) continuous pixel coordinates (u = column, v = row)."""
        cam = self.to_camera(points_xyz)
        clip = cam @ self.projection[:3, :3].T + self.projection[:3, 3]
        w = -cam[..., 2]  # the projection's last row is (0, 0, -1, 0)
        u = (clip[..., 0] / w + 1) / 2 * self.width
        v = (1 - (clip[..., 1] / w + 1) / 2) * self.height
        return np.stack([u, v], axis=-1)


@lru_cache(maxsize=None)
def _static_camera() -> Camera:
    cam = facts()["static_camera"]
    return Camera(
        view=np.asarray(cam["view"], dtype=np.float64).reshape(4, 4).T,
        projection=np.asarray(cam["projection"], dtype=np.float64).reshape(4, 4).T,
        width=int(cam["width"]),
        height=int(cam["height"]),
        near=float(cam["near"]),
        far=float(cam["far"]),
    )


def static_camera(scene: str) -> Camera:
    """The static camera of `scene` (identical in A-D, as calvin_env's static.yaml and the renders show)."""
    scene_name(scene)
    return _static_camera()


def gripper_camera(robot_obs) -> Camera:
    """The wrist camera at the tcp pose of `robot_obs` (link gripper_cam = tcp pose composed with T_tcp_cam)."""
    cfg = facts()["gripper_camera"]
    robot_obs = np.asarray(robot_obs, dtype=np.float64)
    r_tcp = euler_to_matrix(robot_obs[3:6])
    t = cfg["T_tcp_cam"]
    eye = robot_obs[:3] + r_tcp @ np.asarray(t["position"])
    r_cam = r_tcp @ quaternion_to_matrix(t["orientation_xyzw"])
    return Camera(
        view=look_at(eye, eye + r_cam[:, 1], -r_cam[:, 2]),
        projection=perspective(cfg["fov_deg"], cfg["aspect"], cfg["near"], cfg["far"]),
        width=int(cfg["width"]),
        height=int(cfg["height"]),
        near=float(cfg["near"]),
        far=float(cfg["far"]),
    )


def project(points_xyz, scene: str) -> np.ndarray:
    """World points (..., 3) -> continuous pixel coordinates (..., 2) of `scene`'s 200x200 static image."""
    return static_camera(scene).project(points_xyz)
