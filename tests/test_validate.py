"""Replay validation thresholds on hand-made trajectories."""

from __future__ import annotations

import numpy as np

from rebot_lerobot.replay.events import GraspEvents
from rebot_lerobot.replay.validate import ValidationConfig, fails_at, validate_replay, validation_window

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


def test_a_replay_cut_at_its_first_failing_frame_is_judged_alike() -> None:
    def first_failure(obj: np.ndarray, gripper: np.ndarray, config: ValidationConfig | None = None) -> int | None:
        hits = [t for t in range(len(obj)) if fails_at(t, obj[t], gripper[t], EVENTS, 0.0, config)]
        return hits[0] if hits else None

    obj, gripper = carried()
    assert first_failure(obj, gripper) is None  # an accepted replay never fails a frame
    pushed, still = obj.copy(), np.tile([0.0, 0.0, 0.02], (20, 1))
    pushed[:, 2] = 0.015
    assert first_failure(pushed, still) is None  # "not lifted" is decided at the window's end only
    dropped = obj.copy()
    dropped[8:, 2] = 0.015
    full = validate_replay(dropped, gripper, EVENTS, 0.0)
    t = first_failure(dropped, gripper)
    assert t is not None and f"at frame {t} " in full.reason
    cut = validate_replay(dropped[: t + 1], gripper[: t + 1], EVENTS, 0.0)
    assert not cut.accepted and f"left the gripper at frame {t} " in cut.reason and len(cut.distance_m) == t + 1
    assert validation_window(EVENTS) == slice(6, 14) and validation_window(GraspEvents(None, None, [])) is None
    # outside the window nothing fails but non-finite physics: a released object may fall anywhere
    assert not fails_at(18, np.array([0.0, 0.0, -1.0]), np.zeros(3), EVENTS, 0.0)
    assert fails_at(18, np.array([np.nan, 0.0, 0.0]), np.zeros(3), EVENTS, 0.0)
    assert fails_at(10, np.array([0.0, 0.0, -0.05]), np.array([0.0, 0.0, -0.05]), EVENTS, 0.0)  # sank
