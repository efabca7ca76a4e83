"""The json+mp4 sample layout: real Bridge/DROID samples and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.errors import EpisodeError, SourceError
from rebot_lerobot.sources.samples import SamplesSource
from tests.conftest import shared_path


def test_real_bridge_samples_align_actions_with_frames() -> None:
    root = shared_path("data", "bridge_v2")
    source = SamplesSource(root, "bridge")
    assert len(source) == 4
    for index in source.episode_indices():
        episode = source.load(index)
        annotation = json.loads((root / f"episode_{[0, 1, 3, 6][index]}" / "annotation.json").read_text())
        length = len(annotation["state"])
        assert episode.length == length == len(episode.cameras["image_0"])
        np.testing.assert_allclose(episode.action[:-1], np.asarray(annotation["action"], np.float32))
        np.testing.assert_array_equal(episode.action[-1, :6], 0.0)  # padded frame holds still
        assert episode.action[-1, 6] == np.float32(annotation["action"][-1][6])
        assert episode.provenance.extra["padded_action_frames"] == [length - 1]
        assert episode.robot_type == "widowx_250s" and episode.instruction
        assert episode.gripper.max() > 0.5 and episode.gripper[0] < 0.1  # grasps, starts open


def test_real_droid_samples_take_every_third_raw_sample() -> None:
    root = shared_path("data", "droid")
    source = SamplesSource(root, "droid")
    assert len(source) == 7
    episode = source.load(1)
    annotation = json.loads((root / "episode_1" / "annotation.json").read_text())
    assert set(episode.cameras) == {"exterior_1_left", "exterior_2_left", "wrist_left"}
    assert episode.length == annotation["video_length"]
    # the file's own 5 Hz states equal the raw samples 3t we take
    np.testing.assert_allclose(episode.ee_pose, np.asarray(annotation["states"], np.float32)[:, :6], atol=1e-6)
    joints = np.asarray(annotation["observation.state.joint_position"], np.float32)[::3][: episode.length]
    np.testing.assert_allclose(episode.state[:, :7], joints)
    assert episode.state_names[-1] == "gripper"
    assert SamplesSource(root, "droid").load(0).warnings  # empty instruction reported


def test_missing_path_and_unknown_preset(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="not found"):
        SamplesSource(tmp_path / "missing")
    (tmp_path / "episode_0").mkdir()
    with pytest.raises(SourceError, match="unknown preset"):
        SamplesSource(tmp_path, "aloha")


def _edit(root: Path, episode: int, change) -> None:  # type: ignore[no-untyped-def]
    path = root / f"episode_{episode}" / "annotation.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_lengths_that_disagree_name_the_field(bridge_samples: Path) -> None:
    _edit(bridge_samples, 2, lambda d: d["action"].pop())
    with pytest.raises(EpisodeError) as info:
        SamplesSource(bridge_samples).load(2)
    assert info.value.episode.endswith("episode_2") and info.value.field == "action"


def test_state_rows_must_match_video_frames(bridge_samples: Path) -> None:
    _edit(bridge_samples, 1, lambda d: d["state"].append(d["state"][-1]))
    with pytest.raises(EpisodeError, match="state"):
        SamplesSource(bridge_samples).load(1)


def test_nan_actions_name_episode_and_field(bridge_samples: Path) -> None:
    def poison(data: dict) -> None:
        data["action"][3][1] = float("nan")

    _edit(bridge_samples, 0, poison)
    with pytest.raises(EpisodeError) as info:
        SamplesSource(bridge_samples).load(0)
    assert info.value.field == "action" and "frame 3, dim 1" in str(info.value)


def test_missing_gripper_channel(bridge_samples: Path) -> None:
    _edit(bridge_samples, 3, lambda d: d.pop("continuous_gripper_state"))
    with pytest.raises(EpisodeError) as info:
        SamplesSource(bridge_samples).load(3)
    assert info.value.field == "continuous_gripper_state" and "missing" in str(info.value)


def test_missing_instruction_is_reported_not_fatal(bridge_samples: Path) -> None:
    _edit(bridge_samples, 0, lambda d: d.pop("texts"))
    episode = SamplesSource(bridge_samples).load(0)
    assert episode.instruction == "" and episode.warnings


def test_corrupt_annotation_and_missing_video(bridge_samples: Path) -> None:
    (bridge_samples / "episode_0" / "annotation.json").write_text("{not json")
    with pytest.raises(EpisodeError, match=r"annotation\.json"):
        SamplesSource(bridge_samples).load(0)
    (bridge_samples / "episode_1" / "rgb.mp4").unlink()
    with pytest.raises(EpisodeError, match=r"observation\.images\.image_0"):
        SamplesSource(bridge_samples).load(1)


def test_selection_out_of_range(bridge_samples: Path) -> None:
    with pytest.raises(SourceError, match="out of range"):
        SamplesSource(bridge_samples, episodes=[0, 9]).episode_indices()
    shutil.rmtree(bridge_samples / "episode_3")
    assert len(SamplesSource(bridge_samples)) == 3
