"""Which episodes share a scene: Bridge session folders, DROID's recorded extrinsics, a user's file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.errors import SourceError
from rebot_lerobot.sources.scenes import read_scene_file, scene_from_extrinsics, session_from_path

BRIDGE_V2 = "/data/bridge_data_v2/datacol2_toykitchen2/put_pot_in_sink/00/2023-03-17_15-31-07/raw/traj_group0/traj12"


def test_bridge_session_is_the_path_up_to_the_timestamped_folder() -> None:
    assert (
        session_from_path(BRIDGE_V2)
        == "/data/bridge_data_v2/datacol2_toykitchen2/put_pot_in_sink/00/2023-03-17_15-31-07"
    )
    other_trajectory = BRIDGE_V2.replace("traj12", "traj3")
    assert session_from_path(other_trajectory) == session_from_path(BRIDGE_V2)
    assert session_from_path(BRIDGE_V2.replace("15-31-07", "16-02-44")) != session_from_path(BRIDGE_V2)
    # Bridge V1's numpy files group a task over many sessions: no scene.
    assert session_from_path("/nfs/bridge_data_v1/berkeley/toysink2_bww/put_carrot_on_plate/val/out.npy") is None
    assert session_from_path("/droid/success/2023-07-07/Fri_Jul__7_09:42:23_2023/trajectory.h5") is None
    assert session_from_path(None) is None and session_from_path("") is None


def _camera(x_m: float, yaw_rad: float = 0.0) -> CameraCalibration:
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw_rad), -np.sin(yaw_rad), 0.0], [np.sin(yaw_rad), np.cos(yaw_rad), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x_m, 0.5, 0.4]
    return CameraCalibration(320, 180, np.array([[130.0, 0, 160], [0, 130.0, 90], [0, 0, 1]]), T)


def test_recorded_extrinsics_name_a_placement() -> None:
    placement = {"exterior_1_left": _camera(0.3), "exterior_2_left": _camera(-0.2, 1.0)}
    same = scene_from_extrinsics(placement)
    assert same is not None and same.startswith("extrinsics-")
    assert scene_from_extrinsics(dict(reversed(placement.items()))) == same
    # The wrist camera moves with the robot: it does not decide the scene.
    assert scene_from_extrinsics({**placement, "wrist_left": _camera(0.9)}) == same
    assert scene_from_extrinsics({**placement, "exterior_1_left": _camera(0.303)}) != same  # 3 mm
    assert scene_from_extrinsics({**placement, "exterior_2_left": _camera(-0.2, 1.005)}) != same  # 5 mrad
    assert scene_from_extrinsics({"exterior_1_left": _camera(0.3)}) != same  # one camera fewer
    assert scene_from_extrinsics({}) is None and scene_from_extrinsics({"wrist_left": _camera(0.3)}) is None


def test_scene_file_and_its_errors(tmp_path: Path) -> None:
    path = tmp_path / "scenes.json"
    path.write_text(json.dumps({"kitchen_monday": [0, 1, 4], "kitchen_tuesday": [2]}))
    assert read_scene_file(path) == {
        0: "kitchen_monday",
        1: "kitchen_monday",
        4: "kitchen_monday",
        2: "kitchen_tuesday",
    }
    with pytest.raises(SourceError, match="not found"):
        read_scene_file(tmp_path / "missing.json")
    path.write_text("{not json")
    with pytest.raises(SourceError, match="not readable JSON"):
        read_scene_file(path)
    path.write_text(json.dumps([0, 1]))
    with pytest.raises(SourceError, match="expected"):
        read_scene_file(path)
    path.write_text(json.dumps({"a": [0, "1"]}))
    with pytest.raises(SourceError, match="scene 'a' must list episode indices"):
        read_scene_file(path)
    path.write_text(json.dumps({"a": [0, 3], "b": [3]}))
    with pytest.raises(SourceError, match="episode 3 is in scenes 'a' and 'b'"):
        read_scene_file(path)
