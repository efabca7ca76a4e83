"""LeRobot v3 source: key mapping, round trip through the sink, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.errors import SourceError
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.sources.lerobot import LeRobotKeyMap, LeRobotSource, normalise_robot_type
from rebot_lerobot.sources.samples import SamplesSource
from tests.helpers import psnr


@pytest.fixture
def dataset(bridge_samples: Path, tmp_path: Path) -> Path:
    source = SamplesSource(bridge_samples, episodes=[0, 1])
    sink = LeRobotSink(tmp_path / "ds", video=VideoSettings("h264", crf=18))
    for order, index in enumerate(source.episode_indices()):
        sink.write(source.load(index), order)
    return sink.finalize()


def test_round_trip_defaults(dataset: Path, bridge_samples: Path) -> None:
    source = LeRobotSource(dataset)
    assert len(source) == 2 and source.robot_type == "widowx_250s"
    for index in range(2):
        copy, original = source.load(index), SamplesSource(bridge_samples).load(index)
        np.testing.assert_array_equal(copy.action, original.action)
        np.testing.assert_array_equal(copy.gripper, original.gripper)
        np.testing.assert_array_equal(copy.ee_pose, original.ee_pose)
        assert copy.instruction == original.instruction and copy.state_names == original.state_names
        frames = copy.cameras["image_0"]
        decoded = list(frames)
        assert len(decoded) == original.length
        assert all(psnr(a, b) > 30 for a, b in zip(decoded, original.cameras["image_0"], strict=True))
        np.testing.assert_array_equal(frames[3], decoded[3])


def test_explicit_gripper_column_is_normalised(dataset: Path) -> None:
    # Bridge's own state column 6 is 1 = open, 0 = closed: map it explicitly.
    source = LeRobotSource(
        dataset, key_map=LeRobotKeyMap(gripper="observation.state[6]", gripper_open=1.0, gripper_closed=0.0)
    )
    episode = source.load(0)
    np.testing.assert_array_equal(episode.gripper, 1.0 - episode.state[:, 6])


def test_unknown_keys_and_paths_are_clear_errors(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="action feature 'act' not in the dataset"):
        LeRobotSource(dataset, key_map=LeRobotKeyMap(action="act"))
    with pytest.raises(SourceError, match="not a LeRobot dataset"):
        LeRobotSource(tmp_path)
    with pytest.raises(SourceError, match="neither a folder nor a Hub repo id"):
        LeRobotSource(tmp_path / "missing" / "deeper")


def test_robot_type_aliases() -> None:
    assert normalise_robot_type("WidowX") == "widowx_250s"
    assert normalise_robot_type("franka") == "franka_panda_robotiq_2f85"
    assert normalise_robot_type("so100") == "so100"
