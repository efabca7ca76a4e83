"""Episode validation: every error names the episode and the field."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.errors import EpisodeError
from rebot_lerobot.frames import ArrayFrames
from tests.helpers import moving_square_frames


def make_episode(length: int = 6, **overrides: object) -> Episode:
    fields: dict[str, object] = {
        "episode_id": "test/episode_7",
        "cameras": {"image_0": ArrayFrames(moving_square_frames(length))},
        "action": np.zeros((length, 7)),
        "state": np.zeros((length, 7)),
        "gripper": np.linspace(0, 1, length),
        "instruction": "pick up the carrot",
        "fps": 5.0,
        "robot_type": "widowx_250s",
        "provenance": Provenance("test", 7, "samples"),
    }
    fields.update(overrides)
    return Episode(**fields)  # type: ignore[arg-type]


def test_valid_episode_converts_to_float32_and_names_dimensions() -> None:
    episode = make_episode()
    assert episode.length == 6 and len(episode) == 6
    assert episode.action.dtype == np.float32 and episode.state.dtype == np.float32
    assert episode.action_names == [f"action_{i}" for i in range(7)]
    assert episode.warnings == []


def test_nan_action_names_episode_field_and_frame() -> None:
    action = np.zeros((6, 7))
    action[4, 2] = np.nan
    with pytest.raises(EpisodeError) as info:
        make_episode(action=action)
    assert info.value.episode == "test/episode_7" and info.value.field == "action"
    assert "frame 4, dim 2" in str(info.value)


def test_inf_state_is_rejected() -> None:
    state = np.zeros((6, 7))
    state[0, 0] = np.inf
    with pytest.raises(EpisodeError, match=r"observation\.state"):
        make_episode(state=state)


def test_mismatched_lengths_list_every_length() -> None:
    with pytest.raises(EpisodeError) as info:
        make_episode(state=np.zeros((5, 7)))
    assert "action=6" in str(info.value) and "observation.state=5" in str(info.value)


def test_camera_length_must_match() -> None:
    with pytest.raises(EpisodeError) as info:
        make_episode(cameras={"image_0": ArrayFrames(moving_square_frames(9))})
    assert info.value.field == "observation.images.image_0"


def test_unknown_robot_type_lists_known_types() -> None:
    with pytest.raises(EpisodeError) as info:
        make_episode(robot_type="ur5")
    assert info.value.field == "robot_type" and "widowx_250s" in str(info.value)


def test_gripper_outside_unit_range_is_an_error_but_noise_is_clipped() -> None:
    with pytest.raises(EpisodeError, match="gripper"):
        make_episode(gripper=np.full(6, 1.5))
    episode = make_episode(gripper=np.array([-0.01, 0, 0.5, 1, 1.02, 1]))
    assert episode.gripper.min() == 0.0 and episode.gripper.max() == 1.0


def test_empty_instruction_is_allowed_and_reported() -> None:
    episode = make_episode(instruction="   ")
    assert episode.instruction == ""
    assert any("empty instruction" in w for w in episode.warnings)


def test_names_must_match_dimensions() -> None:
    with pytest.raises(EpisodeError, match="3 names for 7 dimensions"):
        make_episode(action_names=["a", "b", "c"])


def test_ee_pose_needs_six_columns() -> None:
    with pytest.raises(EpisodeError, match="ee_pose"):
        make_episode(ee_pose=np.zeros((6, 3)))


def test_calibration_for_unknown_camera_is_rejected() -> None:
    camera = CameraCalibration(64, 48, np.diag([50.0, 50.0, 1.0]), np.eye(4))
    with pytest.raises(EpisodeError, match="calibration"):
        make_episode(calibration={"wrist": camera})


def test_scene_id_is_a_name_or_none() -> None:
    assert make_episode().scene_id is None
    assert make_episode(scene_id="kitchen/2023-03-17_15-31-07").scene_id == "kitchen/2023-03-17_15-31-07"
    for bad in ("", "  ", 3):
        with pytest.raises(EpisodeError, match=r"test/episode_7.*scene_id"):
            make_episode(scene_id=bad)


def test_no_frames_is_rejected() -> None:
    with pytest.raises(EpisodeError):
        make_episode(length=0, cameras={"image_0": ArrayFrames(np.zeros((0, 4, 4, 3), np.uint8))})
