"""The convert CLI end to end: real samples, interruption and resume, bad invocations."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from rebot_lerobot.convert import main
from rebot_lerobot.sinks.lerobot import SHARD_MARKER, is_lerobot_dataset, staging_dir_for
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.sources.samples import SamplesSource
from tests.conftest import shared_path
from tests.helpers import psnr

REPO_ROOT = Path(__file__).resolve().parents[1]


def _episode_arrays(dataset: LeRobotDataset, index: int, key: str) -> np.ndarray:
    record = dataset.meta.episodes[index]
    rows = dataset.hf_dataset.with_format("numpy")[record["dataset_from_index"] : record["dataset_to_index"]]
    return np.asarray(rows[key])


@pytest.mark.slow
def test_convert_real_bridge_samples(tmp_path: Path) -> None:
    root = shared_path("data", "bridge_v2")
    out = tmp_path / "b"
    assert main(["samples", str(root), "--preset", "bridge", "--out", str(out), "--no-progress"]) == 0
    dataset = LeRobotDataset("local/b", root=out)
    source = SamplesSource(root, "bridge")
    assert dataset.meta.total_episodes == 4 and dataset.meta.robot_type == "widowx_250s"
    converted = LeRobotSource(out)
    for index in range(4):
        original, copy = source.load(index), converted.load(index)
        assert copy.length == len(original.cameras["image_0"])
        assert copy.instruction == original.instruction
        np.testing.assert_array_equal(_episode_arrays(dataset, index, "action"), original.action)
        np.testing.assert_array_equal(copy.gripper, original.gripper)
        values = [psnr(a, b) for a, b in zip(copy.cameras["image_0"], original.cameras["image_0"], strict=True)]
        assert min(values) >= 30.0, f"episode {index}: min PSNR {min(values):.1f} dB"


@pytest.mark.slow
def test_convert_real_droid_samples_three_cameras(tmp_path: Path) -> None:
    root = shared_path("data", "droid")
    out = tmp_path / "d"
    assert (
        main(["samples", str(root), "--preset", "droid", "--out", str(out), "--episodes", "0:2", "--no-progress"]) == 0
    )
    dataset = LeRobotDataset("local/d", root=out)
    assert dataset.meta.video_keys == [
        "observation.images.exterior_1_left",
        "observation.images.exterior_2_left",
        "observation.images.wrist_left",
    ]
    annotation = json.loads((root / "episode_1" / "annotation.json").read_text())
    joints = np.asarray(annotation["observation.state.joint_position"], np.float32)[::3][: annotation["video_length"]]
    np.testing.assert_array_equal(_episode_arrays(dataset, 1, "observation.state")[:, :7], joints)
    assert dataset.meta.features["observation.state"]["names"][:2] == ["joint_1", "joint_2"]


def test_existing_out_without_flags_is_refused(bridge_samples: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "ds"
    out.mkdir()
    assert main(["samples", str(bridge_samples), "--out", str(out), "--no-progress"]) == 1
    assert "--overwrite" in capsys.readouterr().err


def test_bad_episode_stops_with_a_clear_message_or_is_skipped(bridge_samples: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = bridge_samples / "episode_1" / "annotation.json"
    data = json.loads(path.read_text())
    data["action"][2][0] = float("inf")
    path.write_text(json.dumps(data))
    args = ["samples", str(bridge_samples), "--out", str(tmp_path / "ds"), "--no-progress", "--vcodec", "h264"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "samples/episode_1" in err and "'action'" in err
    assert not is_lerobot_dataset(tmp_path / "ds")
    assert main([*args, "--resume", "--skip-invalid"]) == 0
    assert LeRobotDataset("local/ds", root=tmp_path / "ds").meta.total_episodes == 3


def test_push_offline_exits_3_and_keeps_the_dataset(bridge_samples: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "ds"
    code = main(
        [
            "samples",
            str(bridge_samples),
            "--out",
            str(out),
            "--episodes",
            "0",
            "--no-progress",
            "--vcodec",
            "h264",
            "--push",
            "--repo-id",
            "someone/ds",
        ]
    )
    assert code == 3 and "HF_HUB_OFFLINE" in capsys.readouterr().err
    assert LeRobotDataset("someone/ds", root=out).meta.total_episodes == 1


def test_hub_repo_offline_is_a_clear_source_error(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["lerobot", "nobody/not-a-dataset", "--out", str(tmp_path / "x"), "--no-progress"]) == 1
    assert "cannot load LeRobot dataset nobody/not-a-dataset" in capsys.readouterr().err


def _convert_command(src: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "rebot_lerobot.convert",
        "samples",
        str(src),
        "--out",
        str(out),
        "--no-progress",
        "--vcodec",
        "h264",
        *extra,
    ]


def _summary(out: Path) -> list[tuple[int, str, list[float]]]:
    dataset = LeRobotDataset(f"local/{out.name}", root=out)
    return [
        (
            int(dataset.meta.episodes[i]["length"]),
            str(dataset.meta.episodes[i]["tasks"][0]),
            _episode_arrays(dataset, i, "action").ravel().tolist(),
        )
        for i in range(dataset.meta.total_episodes)
    ]


@pytest.mark.slow
def test_killed_conversion_leaves_no_dataset_and_resume_completes_it(tmp_path: Path) -> None:
    from tests.helpers import write_bridge_samples

    src = write_bridge_samples(tmp_path / "src", num_episodes=6, num_frames=20)
    reference = tmp_path / "reference"
    subprocess.run(_convert_command(src, reference), check=True, cwd=REPO_ROOT, capture_output=True)

    out = tmp_path / "interrupted"
    process = subprocess.Popen(
        _convert_command(src, out),
        cwd=REPO_ROOT,
        env=os.environ.copy(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    marker = staging_dir_for(out) / "shards" / "00000001" / SHARD_MARKER
    deadline = time.monotonic() + 120
    while not marker.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert marker.exists(), "the conversion ended before two episodes were written"
    assert not out.exists() and not is_lerobot_dataset(out)
    with pytest.raises(Exception):  # noqa: B017 - any failure to load is the point
        LeRobotDataset("local/interrupted", root=out)

    refused = subprocess.run(_convert_command(src, out), cwd=REPO_ROOT, capture_output=True, text=True)
    assert refused.returncode == 1 and "--resume" in refused.stderr
    resumed = subprocess.run(_convert_command(src, out, "--resume"), cwd=REPO_ROOT, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed 2" in resumed.stdout or "resumed 3" in resumed.stdout
    assert _summary(out) == _summary(reference)


@pytest.mark.slow
def test_convert_real_bridge_rlds(tmp_path: Path) -> None:
    from rebot_lerobot.sources.rlds import RLDSSource

    root = shared_path("data", "bridge_rlds_debug", "bridge_dataset", "1.0.0")
    out = tmp_path / "r"
    assert main(["rlds", str(root), "--preset", "bridge", "--out", str(out), "--episodes", "0:4", "--no-progress"]) == 0
    converted, original = LeRobotSource(out), RLDSSource(root, "bridge", episodes=[0, 1, 2, 3])
    assert len(converted) == 4 and converted.robot_type == "widowx_250s"
    for index in range(4):
        copy, source = converted.load(index), original.load(index)
        assert copy.length == source.length == 10 and copy.instruction == source.instruction
        np.testing.assert_array_equal(copy.action, source.action)
        for camera in source.cameras:
            pairs = zip(copy.cameras[camera], source.cameras[camera], strict=True)
            assert min(psnr(a, b) for a, b in pairs) >= 30.0
