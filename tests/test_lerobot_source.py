"""LeRobot v3 source: key mapping, round trip through the sink, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.errors import SourceError
from rebot_lerobot.geometry import rpy_to_matrix
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.sources.lerobot import LeRobotKeyMap, LeRobotSource, normalise_robot_type
from rebot_lerobot.sources.samples import SamplesSource
from rebot_lerobot.sources.scenes import scene_from_extrinsics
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
        assert all(f.flags.c_contiguous for f in decoded)  # not the decoder's planar memory order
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


def _droid_port(root: Path, poses: list[np.ndarray], steps: int = 5) -> Path:
    """A small dataset laid out like LeRobot's port of DROID (``examples/port_datasets/port_droid.py``).

    Nested ``{"axes": [...]}`` names, joints in ``observation.state.joint_position``, the camera's
    extrinsics repeated on every frame as ``camera_extrinsics.exterior_1_left``.
    """
    from lerobot.datasets import LeRobotDataset

    joints = [f"joint_{i}" for i in range(7)]
    features = {
        "observation.state": {"dtype": "float32", "shape": (8,), "names": {"axes": [*joints, "gripper"]}},
        "observation.state.joint_position": {"dtype": "float32", "shape": (7,), "names": {"axes": joints}},
        "observation.state.cartesian_position": {
            "dtype": "float32", "shape": (6,), "names": {"axes": ["x", "y", "z", "roll", "pitch", "yaw"]},
        },
        "observation.images.exterior_1_left": {
            "dtype": "video", "shape": (48, 64, 3), "names": ["height", "width", "channels"],
        },
        "camera_extrinsics.exterior_1_left": {
            "dtype": "float32", "shape": (6,), "names": {"axes": ["x", "y", "z", "roll", "pitch", "yaw"]},
        },
        "action": {"dtype": "float32", "shape": (8,), "names": {"axes": [*joints, "gripper"]}},
    }  # fmt: skip
    dataset = LeRobotDataset.create(
        repo_id="local/droid_port", fps=15, features=features, root=root, robot_type="Franka", use_videos=True
    )
    rng = np.random.default_rng(3)
    for pose in poses:
        for t in range(steps):
            joint = rng.normal(size=7).astype(np.float32)
            gripper = np.float32(t / (steps - 1))
            dataset.add_frame(
                {
                    "observation.state": np.append(joint, gripper),
                    "observation.state.joint_position": joint,
                    "observation.state.cartesian_position": rng.normal(size=6).astype(np.float32),
                    "observation.images.exterior_1_left": rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
                    "camera_extrinsics.exterior_1_left": pose.astype(np.float32),
                    "action": np.append(joint, gripper),
                    "task": "put the marker in the cup",
                }
            )
        dataset.save_episode()
    dataset.finalize()
    return root


def test_lerobot_droid_port_loads_with_its_extrinsics(tmp_path: Path) -> None:
    pose = np.array([0.15, 0.55, 0.42, -2.1, 0.05, -0.6])
    root = _droid_port(tmp_path / "droid", [pose, np.zeros(6)])
    source = LeRobotSource(root)
    assert source.robot_type == "franka_panda_robotiq_2f85"
    assert source.key_map.gripper == "observation.state[-1]"  # found through the nested names
    assert source.key_map.joint_positions == "observation.state.joint_position"
    assert source.key_map.ee_pose == "observation.state.cartesian_position"
    episode = source.load(0)
    np.testing.assert_allclose(episode.joint_positions, episode.state[:, :7])
    np.testing.assert_allclose(episode.gripper, np.linspace(0, 1, 5), atol=1e-6)
    camera = episode.calibration["exterior_1_left"]
    np.testing.assert_allclose(camera.T_world_from_camera[:3, 3], pose[:3], atol=1e-6)
    np.testing.assert_allclose(camera.T_world_from_camera[:3, :3], rpy_to_matrix(pose[3:]), atol=1e-6)
    assert (camera.width, camera.height) == (64, 48) and camera.extra["refine"] is True
    assert camera.extra["origin"] == "camera_extrinsics.exterior_1_left"
    # The port fills unknown extrinsics with zeros: no calibration rather than a camera at the base.
    assert source.load(1).calibration == {}
    # The recorded extrinsics name the camera placement (sources/scenes.py); none when they are unknown.
    assert episode.scene_id == scene_from_extrinsics(episode.calibration) and episode.scene_id is not None
    assert source.load(1).scene_id is None


def test_a_selection_opens_only_its_episodes_files(bridge_samples: Path, tmp_path: Path) -> None:
    """Two episodes of a dataset whose episodes lie in files of their own: the other files are never
    opened (they are overwritten with garbage here, which any read of them would fail on)."""
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.datasets.aggregate import aggregate_datasets

    samples = SamplesSource(bridge_samples)
    sink = LeRobotSink(tmp_path / "unused", video=VideoSettings("h264", crf=18))
    for index in samples.episode_indices():
        sink.write(samples.load(index), index)
    root = tmp_path / "multi"
    shards = [sink.shard_dir(order) for order in sink.finished_orders()]
    # Files far smaller than one episode: lerobot starts a new data and video file for every episode.
    aggregate_datasets(repo_ids=["local/multi"] * len(shards), aggr_repo_id="local/multi", roots=shards,
                       aggr_root=root, data_files_size_in_mb=1e-9, video_files_size_in_mb=1e-9)  # fmt: skip
    meta = LeRobotDatasetMetadata("local/multi", root=root)
    files = {
        i: {meta.get_data_file_path(i), meta.get_video_file_path(i, "observation.images.image_0")} for i in range(4)
    }
    assert len(set().union(*files.values())) == 8  # one data file and one video file per episode
    for index in (0, 2):
        for relative in files[index]:
            (root / relative).write_bytes(b"not a parquet or mp4 file")
    source = LeRobotSource(root, episodes=[1, 3])
    assert source.episode_indices() == [1, 3]
    for index in (1, 3):
        episode, original = source.load(index), samples.load(index)
        np.testing.assert_allclose(episode.action, original.action, atol=1e-6)
        np.testing.assert_allclose(episode.state, original.state, atol=1e-6)
        assert episode.instruction == original.instruction
        frames = np.stack(list(episode.cameras["image_0"]))
        assert psnr(frames, np.stack(list(original.cameras["image_0"]))) > 30
    with pytest.raises(Exception, match="episode_0"):
        source.load(0)  # not selected, and its files are garbage: reading it fails, naming it
