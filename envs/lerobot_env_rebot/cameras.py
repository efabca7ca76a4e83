"""SimplerEnv's real-evaluation cameras for the WidowX scenes, relative to the robot base.

SimplerEnv (ManiSkill2_real2sim, ``agents/configs/widowx/defaults.py``, Apache-2.0) mounts its
third-person camera on the WidowX base. Two setups match its real backgrounds:

* ``widowx_real_eval`` (``bridge_real_eval_1.png``): position (0, -0.16, 0.36) m, looking along
  (1, 0.553, -1.085) with world z up (SAPIEN's ``look_at``), 623.588 px focal length at 640x480;
* ``widowx_sink`` (``bridge_sink.png``): position (-0.003, -0.21, 0.39) m, quaternion
  (-0.907313, 0.0782, -0.36434, -0.194741) (w, x, y, z; SAPIEN camera axes).

Both are read from ``bridge_camera_params.json`` when it is present and fall back to these
transcribed values otherwise, so the envs work without ``../shared``. The DROID-like setup
``droid_exterior`` uses the project's generic exterior presets (``droid_exterior_1/2``).
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.twin.camera import camera_preset

SIMPLER_K_640x480 = np.array([[623.588, 0.0, 319.501], [0.0, 623.588, 239.545], [0.0, 0.0, 1.0]])
REAL_EVAL_POSITION_M = (0.0, -0.16, 0.36)
REAL_EVAL_LOOK_DIRECTION = (1.0, 0.553, -1.085)
SINK_POSITION_M = (-0.00300001, -0.21, 0.39)
SINK_Q_WXYZ = (-0.907313, 0.0782, -0.36434, -0.194741)
CAMERA_SETUPS = ("widowx_real_eval", "widowx_sink", "droid_exterior")


def sapien_look_at_quat(direction: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """SAPIEN's ``look_at(...).q``: (w, x, y, z) of a camera (x forward, y left, z up) looking along ``direction``."""
    forward = np.asarray(direction, dtype=np.float64)
    forward = forward / np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    left = np.cross(up, forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([forward, left, up], axis=1).ravel())
    return quat


def simpler_camera(setup: str, params_path: Path | None = None) -> CameraCalibration:
    """The 640x480 camera of one SimplerEnv setup (:data:`CAMERA_SETUPS`), world = WidowX base frame.

    Args:
        setup: ``"widowx_real_eval"`` or ``"widowx_sink"``.
        params_path: ``bridge_camera_params.json`` to read the pose from (its values win), or ``None``.
    """
    K = SIMPLER_K_640x480
    if setup == "widowx_real_eval":
        position, quat = np.array(REAL_EVAL_POSITION_M), sapien_look_at_quat(np.array(REAL_EVAL_LOOK_DIRECTION))
    elif setup == "widowx_sink":
        position, quat = np.array(SINK_POSITION_M), np.array(SINK_Q_WXYZ)
        if params_path is not None and params_path.is_file():
            sink = json.loads(params_path.read_text()).get("WidowXSinkCameraSetupConfig", {})
            position, quat = np.array(sink.get("p", position)), np.array(sink.get("q_wxyz", quat))
    else:
        raise ValueError(f"unknown SimplerEnv camera setup {setup!r}; known: {', '.join(CAMERA_SETUPS)}")
    if params_path is not None and params_path.is_file():
        K = np.array(json.loads(params_path.read_text()).get("intrinsic_K_640x480", K))
    camera = CameraCalibration.from_sapien_pose(position, quat, K, 640, 480)
    camera.extra["preset"] = f"simplerenv_{setup}"
    return camera


def setup_cameras(setup: str, names: tuple[str, ...], params_path: Path | None = None) -> dict[str, CameraCalibration]:
    """Camera name -> calibration of a setup, at its native size.

    Args:
        setup: One of :data:`CAMERA_SETUPS`.
        names: The interface's camera names (one for the WidowX setups, two for ``droid_exterior``).
        params_path: ``bridge_camera_params.json`` for the SimplerEnv setups, or ``None``.
    """
    if setup == "droid_exterior":
        return {name: camera_preset(f"droid_exterior_{1 + i % 2}") for i, name in enumerate(names)}
    return {names[0]: simpler_camera(setup, params_path)}
