"""The pinhole camera an :class:`~rebot_lerobot.episode.Episode` carries, and ``camera.json``.

Conventions:
    * ``K`` is the 3x3 intrinsic matrix in pixels for an image of ``width`` x ``height``.
    * ``T_world_from_camera`` is a 4x4 rigid transform whose camera axes are OpenCV's: x right,
      y down, z forward. The world frame is the robot base frame the dataset's poses are given in.

This sits beside the record (below every stage) because sources read cameras from datasets and every
later stage uses them. Built-in presets and look-at cameras for the twin are in
:mod:`rebot_lerobot.twin.camera`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rebot_lerobot.errors import RebotError
from rebot_lerobot.geometry import quat_wxyz_to_matrix, rpy_to_matrix


class CameraError(RebotError, ValueError):
    """A camera calibration is malformed."""


# Columns are the OpenCV camera axes (x right, y down, z forward) written in SAPIEN's camera axes
# (x forward, y left, z up): x_cv = -y_sapien, y_cv = -z_sapien, z_cv = x_sapien.
_SAPIEN_FROM_OPENCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass
class CameraCalibration:
    """Intrinsics and extrinsics of one pinhole camera.

    Attributes:
        width: Image width in pixels.
        height: Image height in pixels.
        K: ``(3, 3)`` intrinsic matrix in pixels.
        T_world_from_camera: ``(4, 4)`` camera pose in the world (robot base) frame, OpenCV axes.
        extra: Additional fields kept on save (fit quality, end-effector offset, time offset, ...).
    """

    width: int
    height: int
    K: np.ndarray
    T_world_from_camera: np.ndarray
    extra: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64)
        self.T_world_from_camera = np.asarray(self.T_world_from_camera, dtype=np.float64)
        if self.K.shape != (3, 3) or not np.isfinite(self.K).all() or self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise CameraError(f"K must be a finite 3x3 matrix with positive focal lengths, got {self.K.tolist()}")
        if self.T_world_from_camera.shape != (4, 4) or not np.isfinite(self.T_world_from_camera).all():
            raise CameraError("T_world_from_camera must be a finite 4x4 matrix")
        rotation = self.T_world_from_camera[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
            raise CameraError("T_world_from_camera's rotation is not a proper rotation matrix")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CameraError(f"image size must be positive, got {self.width}x{self.height}")
        self.width, self.height = int(self.width), int(self.height)

    @property
    def fovy_degrees(self) -> float:
        """Vertical field of view in degrees (what a MuJoCo camera takes)."""
        return float(np.degrees(2.0 * np.arctan(0.5 * self.height / self.K[1, 1])))

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Project world points ``(N, 3)`` in metres to pixels ``(N, 2)``; points behind give NaN."""
        points = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
        T_camera_from_world = np.linalg.inv(self.T_world_from_camera)
        camera = points @ T_camera_from_world[:3, :3].T + T_camera_from_world[:3, 3]
        pixels = camera @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = pixels[:, :2] / pixels[:, 2:3]
        uv[camera[:, 2] <= 0] = np.nan
        return uv

    def scaled(self, width: int, height: int) -> CameraCalibration:
        """The same camera for an image resized to ``width`` x ``height``."""
        scale = np.diag([width / self.width, height / self.height, 1.0])
        return CameraCalibration(width, height, scale @ self.K, self.T_world_from_camera.copy(), dict(self.extra))

    def to_json(self) -> dict[str, object]:
        return {
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "T_world_from_camera": self.T_world_from_camera.tolist(),
            **self.extra,
        }

    @classmethod
    def from_json(cls, data: dict[str, object]) -> CameraCalibration:
        missing = [key for key in ("width", "height", "K", "T_world_from_camera") if key not in data]
        if missing:
            raise CameraError(f"camera calibration lacks {', '.join(missing)}")
        extra = {k: v for k, v in data.items() if k not in ("width", "height", "K", "T_world_from_camera")}
        return cls(data["width"], data["height"], data["K"], data["T_world_from_camera"], extra)  # type: ignore[arg-type]

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> CameraCalibration:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CameraError(f"cannot read camera file {path}: {exc}") from exc
        return cls.from_json(data)

    @classmethod
    def from_sapien_pose(
        cls, position: np.ndarray, q_wxyz: np.ndarray, K: np.ndarray, width: int, height: int
    ) -> CameraCalibration:
        """Build from a camera pose in SAPIEN's camera axes (x forward, y left, z up)."""
        T = np.eye(4)
        T[:3, :3] = quat_wxyz_to_matrix(q_wxyz) @ _SAPIEN_FROM_OPENCV
        T[:3, 3] = position
        return cls(width, height, K, T)


ZED2_FOCAL_PX_AT_1280 = 523.0
"""Focal length (pixels) of a ZED 2 recording at 1280x720, DROID's exterior cameras (fx ≈ fy)."""


def zed2_intrinsics(width: int, height: int) -> np.ndarray:
    """``K`` (3x3) of a ZED 2 frame recorded at 1280x720 and resized, without cropping, to ``width`` x ``height``.

    DROID's exterior cameras. The shared 320x192 frames and the LeRobot port's 320x180 frames are both
    such resizes, so ``fx = 523 W / 1280`` and ``fy = 523 H / 720``; the principal point is the centre.
    A starting point: registration refines the focal length.
    """
    fx, fy = ZED2_FOCAL_PX_AT_1280 * width / 1280.0, ZED2_FOCAL_PX_AT_1280 * height / 720.0
    return np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fy, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def camera_from_pose6(
    pose6: np.ndarray, K: np.ndarray, width: int, height: int, extra: dict[str, object] | None = None
) -> CameraCalibration:
    """A camera from DROID's extrinsics: the camera's pose in the robot base frame as a 6-vector.

    Args:
        pose6: ``[x, y, z, roll, pitch, yaw]``: position in metres and static x-y-z Euler angles in
            radians (:func:`rpy_to_matrix`, scipy's ``from_euler("xyz")``) of the camera in the
            robot base frame, OpenCV camera axes (x right, y down, z forward). This is DROID's
            ``camera_extrinsics.<camera>`` / ``extrinsics_exterior_cam_<n>``.
        K: ``(3, 3)`` intrinsics for ``width`` x ``height``.
        width: Image width, pixels.
        height: Image height, pixels.
        extra: Stored in the calibration's ``extra``.

    Raises:
        CameraError: ``pose6`` is not six finite numbers, or is all zeros (a release's "unknown").
    """
    pose = np.asarray(pose6, dtype=np.float64).reshape(-1)
    if pose.shape != (6,) or not np.isfinite(pose).all():
        raise CameraError(f"camera pose must be 6 finite numbers [x, y, z, roll, pitch, yaw], got {pose.tolist()}")
    if not np.any(pose):
        raise CameraError("camera pose is all zeros: the dataset does not know this camera's extrinsics")
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(pose[3:6])
    T[:3, 3] = pose[:3]
    return CameraCalibration(width, height, K, T, dict(extra or {}))


def droid_camera(pose6: np.ndarray, width: int, height: int, origin: str) -> CameraCalibration | None:
    """A DROID exterior camera from the dataset's own extrinsics and ZED 2 intrinsics, or None if unknown.

    DROID's released extrinsics are known to be noisy, and its releases carry no intrinsics, so the
    calibration is marked ``refine: true``: ``--calibration auto`` registers from it (a local fit,
    not a global search) and keeps the dataset's camera when that fit is not confident.

    Args:
        pose6: The dataset's ``[x, y, z, roll, pitch, yaw]`` (see :func:`camera_from_pose6`).
        width: Frame width, pixels.
        height: Frame height, pixels.
        origin: Where the pose came from (stored as ``extra["origin"]``), e.g. the feature key.

    Returns:
        The calibration, or None where the pose is missing, zero or not finite (DROID fills unknown
        extrinsics with zeros).
    """
    try:
        return camera_from_pose6(
            pose6, zed2_intrinsics(width, height), width, height,
            {"origin": origin, "intrinsics": "zed2_nominal", "refine": True},
        )  # fmt: skip
    except CameraError:
        return None


def pose_error(found: CameraCalibration, truth: CameraCalibration) -> tuple[float, float, float]:
    """How far ``found`` is from ``truth``: camera position (m), rotation (degrees), focal (fraction of truth's).

    The focal error compares ``fx`` after scaling ``found`` to ``truth``'s frame size.
    """
    a, b = found.T_world_from_camera, truth.T_world_from_camera
    position_m = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    cosine = np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    fx = found.scaled(truth.width, truth.height).K[0, 0]
    return position_m, float(np.degrees(np.arccos(cosine))), float(fx / truth.K[0, 0] - 1.0)


def perturbed_camera(
    camera: CameraCalibration,
    translation_m: float,
    rotation_degrees: float,
    rng: np.random.Generator,
    focal_factor: float = 1.0,
) -> CameraCalibration:
    """``camera`` moved by exactly ``translation_m`` and turned by exactly ``rotation_degrees`` (random directions).

    The rotation is about a random axis through the camera centre; the focal lengths are multiplied by
    ``focal_factor``. Used to start registration from a known distance to the truth.
    """
    direction = rng.normal(size=3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(rotation_degrees)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross
    T = camera.T_world_from_camera.copy()
    T[:3, :3] = turn @ T[:3, :3]
    T[:3, 3] += translation_m * direction / np.linalg.norm(direction)
    K = camera.K.copy()
    K[0, 0] *= focal_factor
    K[1, 1] *= focal_factor
    return CameraCalibration(camera.width, camera.height, K, T)
