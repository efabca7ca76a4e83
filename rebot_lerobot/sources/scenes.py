"""Which episodes share a scene: one placement of the static cameras, read from what datasets record.

Registration fits one camera to several episodes of one scene when it knows them (more motion seen
from the same camera, so more evidence; :func:`rebot_lerobot.calibrate.register`), and checks the
joint camera on every episode before using it (:mod:`rebot_lerobot.calibrate.scenes`), so a wrong
grouping costs time, never a misplaced robot. The rules here only say what a dataset itself records:

* **Bridge V2** names every collection session's folder by its start time
  (``<scene>/<task>/00/2023-03-17_15-31-07/raw/traj_group0/traj12``); RLDS keeps that path in
  ``episode_metadata/file_path``. Episodes of one session share the folder up to that timestamp.
  Bridge V1's numpy paths (``.../toysink2_bww/<task>/val/out.npy``) hold no session, so they give no scene.
* **DROID** records each camera's extrinsics per episode, from the calibration in effect when it was
  recorded. Episodes whose static cameras' recorded poses agree to 1 mm and 1 mrad share a placement
  (a recalibration of the same placement splits it: a missed grouping, not a wrong one).
* **A user's file** (:func:`read_scene_file`) names the scenes outright.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.errors import SourceError

SESSION_FOLDER = re.compile(r"^\d{4}-\d{2}-\d{2}_\d{2}-\d{2}-\d{2}$")
"""A Bridge V2 collection session folder: its start time, ``YYYY-MM-DD_HH-MM-SS``."""

POSITION_TOLERANCE_M = 1e-3
ROTATION_TOLERANCE = 1e-3
"""Recorded camera poses within these (metres; rotation matrix entries, about radians) are one placement."""


def session_from_path(file_path: str | None) -> str | None:
    """The collection session of a recorded file: its path up to the timestamped session folder, or None.

    Args:
        file_path: The episode's original data path (RLDS ``episode_metadata/file_path``).
    """
    if not file_path:
        return None
    parts = Path(file_path).parts
    for i in range(len(parts) - 1, -1, -1):
        if SESSION_FOLDER.match(parts[i]):
            return str(Path(*parts[: i + 1]))
    return None


def scene_from_extrinsics(calibrations: Mapping[str, CameraCalibration]) -> str | None:
    """A scene id shared by episodes whose recorded static-camera poses agree, or None without any.

    The poses are quantised to :data:`POSITION_TOLERANCE_M` and :data:`ROTATION_TOLERANCE`, so
    episodes of one placement (identical recorded extrinsics) get the same id. Wrist cameras move
    with the robot and are left out.
    """
    static = {name: c for name, c in calibrations.items() if not name.startswith("wrist")}
    if not static:
        return None
    digest = hashlib.sha1()
    for name in sorted(static):
        pose = np.asarray(static[name].T_world_from_camera, dtype=np.float64)
        position = np.round(pose[:3, 3] / POSITION_TOLERANCE_M).astype(np.int64)
        rotation = np.round(pose[:3, :3] / ROTATION_TOLERANCE).astype(np.int64)
        digest.update(name.encode())
        digest.update(position.tobytes())
        digest.update(rotation.tobytes())
    return "extrinsics-" + digest.hexdigest()[:16]


def read_scene_file(path: str | Path) -> dict[int, str]:
    """Episode index -> scene name from a user's JSON file ``{"scene name": [episode indices], ...}``.

    Raises:
        SourceError: The file is missing or not such a mapping, or an episode is in two scenes.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SourceError(f"scene file {path} not found") from exc
    except (OSError, json.JSONDecodeError) as exc:
        raise SourceError(f"scene file {path}: not readable JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise SourceError(f'scene file {path}: expected {{"scene name": [episode indices]}}, got {type(data).__name__}')
    out: dict[int, str] = {}
    for scene, episodes in data.items():
        if not isinstance(episodes, list) or not all(isinstance(i, int) and i >= 0 for i in episodes):
            raise SourceError(f"scene file {path}: scene {scene!r} must list episode indices (integers >= 0)")
        for index in episodes:
            if index in out and out[index] != scene:
                raise SourceError(f"scene file {path}: episode {index} is in scenes {out[index]!r} and {scene!r}")
            out[index] = str(scene)
    return out


__all__ = ["read_scene_file", "scene_from_extrinsics", "session_from_path"]
