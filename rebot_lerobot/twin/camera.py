"""Built-in cameras for the twin: SimplerEnv's Bridge camera, DROID's exterior guesses, look-at cameras.

The camera model itself (:class:`~rebot_lerobot.camera.CameraCalibration`, ``camera.json``) lives
beside the record in :mod:`rebot_lerobot.camera`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rebot_lerobot.camera import CameraCalibration, CameraError


def simplerenv_bridge_camera(params_path: str | Path) -> CameraCalibration:
    """SimplerEnv's Bridge third-person camera (Logitech C920, 640x480) relative to the WidowX base.

    Args:
        params_path: ``bridge_camera_params.json`` as shipped in ``../shared/data/simplerenv``.
    """
    data = json.loads(Path(params_path).read_text())
    setup = data["WidowXBridgeDatasetCameraSetupConfig"]
    camera = CameraCalibration.from_sapien_pose(
        np.array(setup["p"]), np.array(setup["q_wxyz"]), np.array(data["intrinsic_K_640x480"]), 640, 480
    )
    camera.extra["preset"] = "simplerenv_bridge"
    return camera


# SimplerEnv's calibrated approximation of the Bridge third-person Logitech C920 (640x480), relative
# to the WidowX base (ManiSkill2_real2sim, agents/configs/widowx/defaults.py, Apache-2.0):
# WidowXBridgeDatasetCameraSetupConfig. Kept here so the twin works without ../shared.
_SIMPLERENV_BRIDGE_K = [[623.588, 0.0, 319.501], [0.0, 623.588, 239.545], [0.0, 0.0, 1.0]]
_SIMPLERENV_BRIDGE_P = [0.00, -0.16, 0.336]
_SIMPLERENV_BRIDGE_Q_WXYZ = [0.909182, -0.0819809, 0.347277, 0.214629]


def look_at_camera(
    eye: np.ndarray, target: np.ndarray, width: int, height: int, fovy_degrees: float, up: np.ndarray | None = None
) -> CameraCalibration:
    """A centred pinhole camera at ``eye`` (m) looking at ``target`` (m), world z up by default."""
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, down, forward], axis=1)
    T[:3, 3] = eye
    focal = 0.5 * height / np.tan(np.radians(fovy_degrees) / 2)
    K = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1]])
    return CameraCalibration(width, height, K, T)


def camera_preset(name: str) -> CameraCalibration:
    """A built-in camera: ``"simplerenv_bridge"`` (Bridge third-person view) or ``"droid_exterior_{1,2}"``.

    The DROID presets are generic guesses (cameras about 1 m to the left / right of the Panda, looking
    at its workspace), starting points for registration, not calibrations: their ``extra`` says
    ``guess: true`` (see :func:`is_guess`).
    """
    if name == "simplerenv_bridge":
        camera = CameraCalibration.from_sapien_pose(
            np.array(_SIMPLERENV_BRIDGE_P),
            np.array(_SIMPLERENV_BRIDGE_Q_WXYZ),
            np.array(_SIMPLERENV_BRIDGE_K),
            640,
            480,
        )
    elif name in ("droid_exterior", "droid_exterior_1"):
        camera = look_at_camera(np.array([0.45, 0.75, 0.55]), np.array([0.5, 0.0, 0.1]), 320, 192, 55.0)
    elif name == "droid_exterior_2":
        camera = look_at_camera(np.array([0.45, -0.75, 0.55]), np.array([0.5, 0.0, 0.1]), 320, 192, 55.0)
    else:
        raise CameraError(
            f"unknown camera preset {name!r}; known: simplerenv_bridge, droid_exterior_1, droid_exterior_2"
        )
    camera.extra["preset"] = name
    if name != "simplerenv_bridge":
        camera.extra["guess"] = True
    return camera


def is_guess(camera: CameraCalibration) -> bool:
    """Whether ``camera`` is only a generic guess (a DROID preset), not a calibration of a real camera."""
    return bool(camera.extra.get("guess", False))
