"""Tests of :class:`RLDSSource` on the shared Bridge RLDS sample and on synthetic DROID-layout shards."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rebot_lerobot.errors import EpisodeError, SourceError
from rebot_lerobot.geometry import rpy_to_matrix
from rebot_lerobot.sources.rlds import RLDSSource
from rebot_lerobot.sources.rlds_features import load_feature_specs
from rebot_lerobot.sources.rlds_presets import RLDS_PRESETS, RLDSPreset, get_preset
from rebot_lerobot.sources.tfrecord import TFRecordReader, encode_example, parse_example, write_tfrecord

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
BRIDGE_DIR = SHARED / "data" / "bridge_rlds_debug" / "bridge_dataset" / "1.0.0"
BRIDGE_TRAIN = "bridge_dataset-train.tfrecord-00000-of-00001"


@pytest.fixture(scope="module")
def bridge_dir() -> Path:
    if not (BRIDGE_DIR / "dataset_info.json").is_file():
        pytest.skip(f"shared Bridge RLDS sample not found at {BRIDGE_DIR}")
    return BRIDGE_DIR


@pytest.fixture(scope="module")
def bridge_episodes(bridge_dir: Path) -> list:
    return list(RLDSSource(bridge_dir, preset="bridge", split="train"))


def _copy_bridge(bridge_dir: Path, tmp_path: Path) -> Path:
    target = tmp_path / "bridge_dataset" / "1.0.0"
    target.mkdir(parents=True)
    for name in ("dataset_info.json", "features.json", BRIDGE_TRAIN):
        shutil.copyfile(bridge_dir / name, target / name)
    return target


# --------------------------------------------------------------------------------------------------
# Bridge (real data)
# --------------------------------------------------------------------------------------------------


def test_bridge_train_episodes(bridge_dir: Path, bridge_episodes: list) -> None:
    source = RLDSSource(bridge_dir)
    assert source.num_episodes() == 25 and len(bridge_episodes) == 25
    assert source.name == str(bridge_dir) and source.source_format == "rlds"
    for index, episode in enumerate(bridge_episodes):
        assert episode.episode_id == f"bridge_dataset/train/{index}"
        assert episode.length == 10
        assert episode.state.shape == (10, 7) and episode.action.shape == (10, 7)
        assert episode.robot_type == "widowx_250s" and episode.fps == 5.0
        assert episode.state_names[:3] == ["x", "y", "z"] and len(episode.action_names) == 7
        np.testing.assert_array_equal(episode.ee_pose, episode.state[:, :6])
        assert episode.joint_positions is None
        assert episode.gripper.min() >= 0.0 and episode.gripper.max() <= 1.0
        assert isinstance(episode.instruction, str) and episode.instruction
        assert episode.provenance.source_format == "rlds" and episode.provenance.episode_index == index
        assert episode.provenance.extra["split"] == "train"
        assert str(episode.provenance.extra["file_path"]).endswith("out.npy")
        assert episode.scene_id is None  # Bridge V1 paths (<scene>/<task>/val/out.npy) name no session
    first = bridge_episodes[0].cameras["image_0"]
    assert (first.height, first.width) == (64, 64)
    assert first[0].shape == (64, 64, 3) and first[9].dtype == np.uint8
    assert bridge_episodes[0].instruction == "put cup from counter or drying rack into sink"


def test_bridge_black_camera_dropped(bridge_dir: Path, bridge_episodes: list) -> None:
    example = parse_example(TFRecordReader(bridge_dir / BRIDGE_TRAIN)[0])
    padding = [cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR) for b in example["steps/observation/image_3"]]
    assert max(int(frame.max()) for frame in padding) == 0  # image_3 is black padding
    for episode in bridge_episodes:
        assert sorted(episode.cameras) == ["image_0", "image_1", "image_2"]
        assert all(int(episode.cameras[name][0].max()) > 100 for name in episode.cameras)
        # The sample's has_image_N flags are all False even for real cameras: kept, with a warning.
        assert any("flagged as missing" in warning for warning in episode.warnings)


def test_bridge_gripper_direction(bridge_episodes: list) -> None:
    """Raw state[6] is an opening (1 = open): ~1.0 at every episode start, falling after a close command."""
    closing = 0
    for episode in bridge_episodes:
        opening, command = 1.0 - episode.gripper, episode.action[:, 6]
        assert episode.state[0, 6] > 0.99  # raw value, e.g. 1.001, 0.994
        assert episode.gripper[0] < 0.01  # so episodes start open
        np.testing.assert_allclose(opening, np.clip(episode.state[:, 6], 0, 1), atol=1e-6)
        moved = np.flatnonzero(episode.state[:, 6] < 0.95)
        if moved.size:
            closing += 1
            # The command (1 = open, 0 = close; continuous) drops before the fingers move, then they close.
            assert command[: moved[0]].min() < 0.9
            assert episode.gripper[-1] > 0.1
    assert closing >= 10


def test_bridge_val_and_all_splits(bridge_dir: Path) -> None:
    assert RLDSSource(bridge_dir, split="val").num_episodes() == 25
    both = RLDSSource(bridge_dir, split=None, episodes=[24, 25])
    assert len(both) == 2
    last_train, first_val = list(both)
    assert last_train.episode_id == "bridge_dataset/train/24" and first_val.episode_id == "bridge_dataset/val/0"
    assert first_val.provenance.episode_index == 25 and first_val.provenance.extra["split"] == "val"


def test_bridge_selection_order(bridge_dir: Path) -> None:
    ids = [episode.episode_id for episode in RLDSSource(bridge_dir, episodes=[3, 1])]
    assert ids == ["bridge_dataset/train/3", "bridge_dataset/train/1"]
    with pytest.raises(SourceError, match="out of range"):
        RLDSSource(bridge_dir).load(25)


def test_bridge_unknown_split(bridge_dir: Path) -> None:
    with pytest.raises(SourceError, match=r"no split 'test'; splits: train, val"):
        RLDSSource(bridge_dir, split="test")


def test_bridge_parent_folder_hint(bridge_dir: Path) -> None:
    with pytest.raises(SourceError, match=r"did you mean .*1\.0\.0"):
        RLDSSource(bridge_dir.parent)


def test_bridge_features_json(bridge_dir: Path) -> None:
    specs = load_feature_specs(bridge_dir / "features.json")
    assert specs["steps/observation/state"].shape == (7,) and specs["steps/observation/state"].per_step
    assert specs["steps/observation/image_0"].kind == "image" and specs["steps/observation/image_0"].shape == (
        64,
        64,
        3,
    )
    assert specs["steps/language_instruction"].kind == "text"
    assert not specs["episode_metadata/file_path"].per_step


def test_bridge_reencoded_record_roundtrips(bridge_dir: Path) -> None:
    data = TFRecordReader(bridge_dir / BRIDGE_TRAIN)[0]
    original = parse_example(data)
    again = parse_example(encode_example(original))
    assert again.keys() == original.keys()
    for key, value in original.items():
        if isinstance(value, list):
            assert again[key] == value
        else:
            np.testing.assert_array_equal(again[key], value)


def test_bridge_wrong_state_size_names_field(bridge_dir: Path, tmp_path: Path) -> None:
    target = _copy_bridge(bridge_dir, tmp_path)
    records = list(TFRecordReader(target / BRIDGE_TRAIN))
    broken = parse_example(records[2])
    broken["steps/observation/state"] = broken["steps/observation/state"][:-1]  # 69 floats for 10 x 7
    records[2] = encode_example(broken)
    write_tfrecord(target / BRIDGE_TRAIN, records)
    source = RLDSSource(target)
    source.load(1)  # the neighbours still load
    with pytest.raises(EpisodeError, match=r"69 values, expected 10 steps x 7 = 70") as info:
        source.load(2)
    assert info.value.field == "steps/observation/state"
    assert info.value.episode == "bridge_dataset/train/2"
    assert f"{BRIDGE_TRAIN} record 2" in str(info.value)


def test_bridge_truncated_shard_names_file(bridge_dir: Path, tmp_path: Path) -> None:
    target = _copy_bridge(bridge_dir, tmp_path)
    shard = target / BRIDGE_TRAIN
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    source = RLDSSource(target)  # opening reads only the JSON files
    with pytest.raises(SourceError, match=rf"{BRIDGE_TRAIN}: record \d+: file truncated") as info:
        source.load(0)
    assert str(shard) in str(info.value)


# --------------------------------------------------------------------------------------------------
# DROID (synthetic shards written with the module's own encoder)
# --------------------------------------------------------------------------------------------------

_TFDS = "tensorflow_datasets.core.features."
DROID_SIZE = (24, 32)  # frame height, width in pixels


def _tensor(*shape: int, dtype: str = "float64") -> dict:
    dims = {"dimensions": [str(d) for d in shape]} if shape else {}
    return {
        "pythonClassName": _TFDS + "tensor_feature.Tensor",
        "tensor": {"shape": dims, "dtype": dtype, "encoding": "none"},
    }


def _image() -> dict:
    return {
        "pythonClassName": _TFDS + "image_feature.Image",
        "image": {"shape": {"dimensions": [str(DROID_SIZE[0]), str(DROID_SIZE[1]), "3"]}, "dtype": "uint8"},
    }


def _text() -> dict:
    return {"pythonClassName": _TFDS + "text_feature.Text", "text": {}}


def _dict(features: dict) -> dict:
    return {"pythonClassName": _TFDS + "features_dict.FeaturesDict", "featuresDict": {"features": features}}


def _droid_features(with_action_dict: bool) -> dict:
    steps = {
        "observation": _dict(
            {
                "exterior_image_1_left": _image(),
                "exterior_image_2_left": _image(),
                "wrist_image_left": _image(),
                "cartesian_position": _tensor(6),
                "gripper_position": _tensor(1),
                "joint_position": _tensor(7),
            }
        ),
        "action": _tensor(7),
        "is_first": _tensor(dtype="bool"),
        "is_last": _tensor(dtype="bool"),
        "language_instruction": _text(),
        "language_instruction_2": _text(),
        "language_instruction_3": _text(),
    }
    if with_action_dict:
        steps["action_dict"] = _dict(
            {"joint_position": _tensor(7), "gripper_position": _tensor(1), "cartesian_velocity": _tensor(6)}
        )
    return _dict(
        {
            "steps": {
                "pythonClassName": _TFDS + "dataset_feature.Dataset",
                "sequence": {"feature": _dict(steps), "length": "-1"},
            },
            "episode_metadata": _dict(
                {
                    "file_path": _text(),
                    "recording_folderpath": _text(),
                    "extrinsics_exterior_cam_1": _tensor(6),
                    "extrinsics_exterior_cam_2": _tensor(6),
                }
            ),
        }
    )


def _jpeg(frame: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return encoded.tobytes()


def _droid_episode(rng: np.random.Generator, steps: int, index: int) -> dict:
    height, width = DROID_SIZE
    ramp = np.linspace(40, 220, width)[None, None, :, None]  # [1, 1, W, 1], bright enough to not be padding
    colour = rng.uniform(0.3, 1.0, size=(steps, 1, 1, 3))
    frames = (colour * ramp * np.ones((1, height, 1, 1))).astype(np.uint8)  # [T, H, W, 3]
    return {
        "frames": frames,
        "joint": rng.normal(size=(steps, 7)),
        "gripper": np.linspace(0.0, 1.0, steps)[:, None],
        "cartesian": rng.normal(size=(steps, 6)),
        "action_joint": rng.normal(size=(steps, 7)),
        "action_gripper": rng.uniform(size=(steps, 1)),
        "action": rng.normal(size=(steps, 7)),
        # Episode 1 has its instruction only in the second annotation, as some DROID episodes do.
        "instructions": ["", f"task {index}", ""] if index == 1 else [f"task {index}", "other", ""],
        # Camera pose in the base frame, [x, y, z, roll, pitch, yaw]; episode 2's is unknown (zeros);
        # episode 4 was filmed from episode 3's placement.
        "extrinsics": np.zeros(6) if index == 2 else np.array([0.1 * min(index, 3), 0.5, 0.4, -2.0, 0.1, -0.5]),
    }


def _droid_record(episode: dict, with_action_dict: bool) -> dict:
    steps = len(episode["joint"])
    black = _jpeg(np.zeros((*DROID_SIZE, 3), np.uint8))
    images = [_jpeg(frame) for frame in episode["frames"]]
    first, second, third = episode["instructions"]
    record = {
        "steps/observation/exterior_image_1_left": images,
        "steps/observation/exterior_image_2_left": [black] * steps,  # camera missing: black padding
        "steps/observation/wrist_image_left": images[::-1],
        "steps/observation/joint_position": episode["joint"],
        "steps/observation/gripper_position": episode["gripper"],
        "steps/observation/cartesian_position": episode["cartesian"],
        "steps/action": episode["action"],
        "steps/is_first": np.arange(steps) == 0,
        "steps/is_last": np.arange(steps) == steps - 1,
        "steps/language_instruction": [first] * steps,
        "steps/language_instruction_2": [second] * steps,
        "steps/language_instruction_3": [third] * steps,
        "episode_metadata/file_path": f"/droid/success/episode_{len(images)}/trajectory.h5",
        "episode_metadata/recording_folderpath": "/droid/recordings",
        "episode_metadata/extrinsics_exterior_cam_1": episode["extrinsics"],
        "episode_metadata/extrinsics_exterior_cam_2": episode["extrinsics"] + 1.0,
    }
    if with_action_dict:
        record["steps/action_dict/joint_position"] = episode["action_joint"]
        record["steps/action_dict/gripper_position"] = episode["action_gripper"]
        record["steps/action_dict/cartesian_velocity"] = np.zeros((steps, 6))
    return record


def _write_droid(
    root: Path, with_action_dict: bool = True, shard_lengths: tuple[int, ...] = (3, 2), packed: bool = True
) -> tuple[Path, list[dict]]:
    """Write a TFDS version folder with DROID-layout shards; returns it and the episodes' ground truth."""
    folder = root / "droid" / "1.0.0"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(7)
    episodes = [_droid_episode(rng, steps=4 + i, index=i) for i in range(sum(shard_lengths))]
    start = 0
    for shard, length in enumerate(shard_lengths):
        records = [
            encode_example(_droid_record(episode, with_action_dict), packed=packed)
            for episode in episodes[start : start + length]
        ]
        write_tfrecord(folder / f"droid-train.tfrecord-{shard:05d}-of-{len(shard_lengths):05d}", records)
        start += length
    info = {
        "name": "droid",
        "fileFormat": "tfrecord",
        "version": "1.0.0",
        "splits": [
            {
                "name": "train",
                "filepathTemplate": "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}",
                "shardLengths": [str(n) for n in shard_lengths],
            }
        ],
    }
    (folder / "dataset_info.json").write_text(json.dumps(info))
    (folder / "features.json").write_text(json.dumps(_droid_features(with_action_dict)))
    return folder, episodes


@pytest.mark.parametrize("packed", [True, False])
def test_droid_roundtrip(tmp_path: Path, packed: bool) -> None:
    folder, truth = _write_droid(tmp_path, packed=packed)
    source = RLDSSource(folder, preset="droid")
    assert source.num_episodes() == 5
    episodes = list(source)
    for index, (episode, expected) in enumerate(zip(episodes, truth, strict=True)):
        steps = len(expected["joint"])
        assert episode.episode_id == f"droid/train/{index}" and episode.length == steps
        assert episode.robot_type == "franka_panda_robotiq_2f85" and episode.fps == 15.0
        assert sorted(episode.cameras) == ["exterior_1_left", "wrist_left"]  # black exterior_2 dropped
        exterior = episode.cameras["exterior_1_left"]
        assert (exterior.height, exterior.width) == DROID_SIZE
        for step in (0, steps - 1):
            error = np.abs(exterior[step].astype(int) - expected["frames"][step].astype(int)).mean()
            assert error < 4, f"JPEG roundtrip of step {step} differs by {error:.1f} grey levels"
        np.testing.assert_allclose(episode.cameras["wrist_left"][0], exterior[steps - 1])
        np.testing.assert_allclose(
            episode.state, np.concatenate([expected["joint"], expected["gripper"]], axis=1), rtol=1e-6, atol=1e-6
        )
        np.testing.assert_allclose(
            episode.action,
            np.concatenate([expected["action_joint"], expected["action_gripper"]], axis=1),
            rtol=1e-6,
            atol=1e-6,
        )
        np.testing.assert_allclose(episode.gripper, expected["gripper"][:, 0], atol=1e-6)
        np.testing.assert_allclose(episode.ee_pose, expected["cartesian"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(episode.joint_positions, expected["joint"], rtol=1e-6, atol=1e-6)
        assert episode.state_names == [*(f"joint_{i}" for i in range(1, 8)), "gripper"]
        assert episode.action_names == episode.state_names
        assert episode.instruction == f"task {index}"
        assert episode.provenance.extra["file_path"] == f"/droid/success/episode_{steps}/trajectory.h5"
        # The dataset's extrinsics become the exterior camera's calibration (none for the dropped
        # camera, none where the release has zeros), with ZED 2 intrinsics, marked for refinement.
        if index == 2:
            assert episode.calibration == {}
        else:
            assert sorted(episode.calibration) == ["exterior_1_left"]
            camera = episode.calibration["exterior_1_left"]
            np.testing.assert_allclose(camera.T_world_from_camera[:3, 3], expected["extrinsics"][:3], atol=1e-6)
            np.testing.assert_allclose(
                camera.T_world_from_camera[:3, :3], rpy_to_matrix(expected["extrinsics"][3:]), atol=1e-6
            )
            assert (camera.width, camera.height) == (DROID_SIZE[1], DROID_SIZE[0])
            assert camera.K[0, 0] == pytest.approx(523.0 * DROID_SIZE[1] / 1280)
            assert camera.extra["refine"] is True
            assert camera.extra["origin"] == "episode_metadata/extrinsics_exterior_cam_1"
    # Identical recorded extrinsics are one scene; DROID's file paths hold no session folder.
    scenes = [e.scene_id for e in episodes]
    assert scenes[2] is None and scenes[3] == scenes[4] is not None
    assert len({scenes[0], scenes[1], scenes[3]}) == 3
    # Episode 3 is the first record of the second shard.
    assert episodes[3].provenance.extra["shard"] == "droid-train.tfrecord-00001-of-00002"
    assert episodes[3].provenance.extra["record"] == 0
    assert source.load(3).episode_id == "droid/train/3"


def test_droid_action_falls_back_to_steps_action(tmp_path: Path) -> None:
    folder, truth = _write_droid(tmp_path, with_action_dict=False, shard_lengths=(2,))
    episode = RLDSSource(folder, preset="droid").load(1)
    np.testing.assert_allclose(episode.action, truth[1]["action"], rtol=1e-6, atol=1e-6)
    assert episode.action_names == [*(f"action_{i}" for i in range(6)), "gripper"]


def test_droid_wrong_float_count_names_field(tmp_path: Path) -> None:
    folder, truth = _write_droid(tmp_path, shard_lengths=(2,))
    shard = folder / "droid-train.tfrecord-00000-of-00001"
    record = _droid_record(truth[0], with_action_dict=True)
    record["steps/observation/joint_position"] = truth[0]["joint"].reshape(-1)[:-3]
    write_tfrecord(shard, [encode_example(record), *list(TFRecordReader(shard))[1:]])
    source = RLDSSource(folder, preset="droid")
    with pytest.raises(EpisodeError, match=r"25 values, expected 4 steps x 7 = 28") as info:
        source.load(0)
    assert info.value.field == "steps/observation/joint_position"
    assert "droid-train.tfrecord-00000-of-00001 record 0" in str(info.value)
    assert source.load(1).length == 5


def test_droid_missing_feature_in_record(tmp_path: Path) -> None:
    folder, truth = _write_droid(tmp_path, shard_lengths=(1,))
    record = _droid_record(truth[0], with_action_dict=True)
    del record["steps/observation/cartesian_position"]
    write_tfrecord(folder / "droid-train.tfrecord-00000-of-00001", [encode_example(record)])
    with pytest.raises(EpisodeError, match="feature missing from the record") as info:
        RLDSSource(folder, preset="droid").load(0)
    assert info.value.field == "steps/observation/cartesian_position"


def test_droid_truncated_shard_names_file(tmp_path: Path) -> None:
    folder, _ = _write_droid(tmp_path)
    shard = folder / "droid-train.tfrecord-00001-of-00002"
    shard.write_bytes(shard.read_bytes()[:-7])
    source = RLDSSource(folder, preset="droid")
    assert source.load(0).length == 4  # the intact first shard still reads
    with pytest.raises(SourceError, match=r"droid-train\.tfrecord-00001-of-00002: record 1: file truncated"):
        source.load(3)


def test_shard_length_mismatch(tmp_path: Path) -> None:
    folder, _ = _write_droid(tmp_path, shard_lengths=(2,))
    info_path = folder / "dataset_info.json"
    info = json.loads(info_path.read_text())
    info["splits"][0]["shardLengths"] = ["3"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(SourceError, match=r"holds 2 records but dataset_info\.json says 3"):
        RLDSSource(folder, preset="droid").load(0)


def test_missing_shard(tmp_path: Path) -> None:
    folder, _ = _write_droid(tmp_path)
    (folder / "droid-train.tfrecord-00001-of-00002").unlink()
    with pytest.raises(SourceError, match="shard 1 of split 'train' is missing"):
        RLDSSource(folder, preset="droid")


def test_preset_needs_feature_the_dataset_lacks(tmp_path: Path) -> None:
    folder, _ = _write_droid(tmp_path, shard_lengths=(1,))
    with pytest.raises(SourceError, match=r"preset 'bridge' needs feature 'steps/observation/state'"):
        RLDSSource(folder, preset="bridge")


def test_unknown_preset_lists_known() -> None:
    with pytest.raises(SourceError, match=r"unknown RLDS preset 'rt1'; known presets: bridge, droid"):
        get_preset("rt1")
    with pytest.raises(SourceError, match="known presets: bridge, droid"):
        RLDSSource("/nonexistent", preset="rt1")
    assert get_preset(RLDS_PRESETS["droid"]) is RLDS_PRESETS["droid"]
    assert isinstance(RLDS_PRESETS["bridge"], RLDSPreset)


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="RLDS dataset folder not found"):
        RLDSSource(tmp_path / "absent")
