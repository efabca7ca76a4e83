"""Replay validation thresholds on hand-made trajectories."""

from __future__ import annotations

import numpy as np

from rebot_lerobot.replay.events import GraspEvents
from rebot_lerobot.replay.validate import ValidationConfig, validate_replay

EVENTS = GraspEvents(5, 15, [(5, 15)])


def carried(length: int = 20) -> tuple[np.ndarray, np.ndarray]:
    gripper = np.zeros((length, 3))
    gripper[:, 2] = 0.02
    gripper[5:15, 2] = np.linspace(0.02, 0.12, 10)
    obj = gripper.copy()
    obj[:5, 2] = obj[15:, 2] = 0.015
    obj[5:15, 2] -= 0.005
    return obj, gripper


def test_carried_object_is_accepted() -> None:
    obj, gripper = carried()
    result = validate_replay(obj, gripper, EVENTS, table_height_m=0.0)
    assert result.accepted and result.reason == "accepted"
    assert result.max_lift_m > 0.05 and result.max_distance_m < 0.01
    assert len(result.to_json()["distance_m"]) == 20


def test_object_left_behind_is_rejected_with_frame() -> None:
    obj, gripper = carried()
    obj[8:, 2] = 0.015  # dropped at frame 8
    result = validate_replay(obj, gripper, EVENTS, 0.0)
    assert not result.accepted and "left the gripper at frame" in result.reason


def test_object_pushed_but_not_lifted_is_rejected() -> None:
    obj, gripper = carried()
    gripper[:, 2] = 0.02
    obj[:, 2] = 0.015
    result = validate_replay(obj, gripper, EVENTS, 0.0)
    assert not result.accepted and "not lifted" in result.reason


def test_sinking_and_no_grasp_and_divergence() -> None:
    obj, gripper = carried()
    obj[10, 2] = -0.05
    assert "sank" in validate_replay(obj, gripper, EVENTS, 0.0, ValidationConfig(distance_threshold_m=1.0)).reason
    assert validate_replay(obj, gripper, GraspEvents(None, None, [], "no grasp: x"), 0.0).reason == "no grasp: x"
    obj[3, 0] = np.nan
    assert "diverged" in validate_replay(obj, gripper, EVENTS, 0.0).reason
