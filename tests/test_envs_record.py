"""``python -m lerobot_env_rebot.record``: oracle rollouts as a LeRobot v3 dataset with the Bridge keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lerobot_env_rebot.record import main
from lerobot_env_rebot.tasks import TASKS

pytestmark = pytest.mark.robot_models


def test_list_prints_the_task_names(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--list"]) == 0
    assert capsys.readouterr().out.split() == list(TASKS)
    assert {"widowx_spoon_on_towel", "widowx_carrot_on_plate", "widowx_stack_cube", "widowx_eggplant_in_basket"} <= set(
        TASKS
    )


def test_unknown_task_exits_1_naming_it(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--task", "fold_laundry", "--episodes", "1"]) == 1
    assert "fold_laundry" in capsys.readouterr().err


@pytest.mark.slow
def test_oracle_rollouts_are_written_as_a_lerobot_dataset(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from lerobot.datasets import LeRobotDataset

    from rebot_lerobot.sinks.lerobot import read_provenance

    out = tmp_path / "oracle"
    argv = ["--task", "widowx_carrot_on_plate", "--episodes", "2", "--seed", "5", "--out", str(out)]
    assert main([*argv, "--width", "64", "--height", "48", "--strip", str(tmp_path / "strip.png")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["success_rate"] == 1.0 and summary["grasp_rate"] == 1.0 and summary["written"] == 2
    dataset = LeRobotDataset("local/oracle", root=out)
    assert dataset.meta.total_episodes == 2 and dataset.fps == 5
    assert dataset.features["observation.images.image_0"]["shape"] == (48, 64, 3)
    assert dataset.features["observation.state"]["names"] == ["x", "y", "z", "roll", "pitch", "yaw", "gripper_open"]
    assert dataset.features["action"]["shape"] == (7,)
    frame = dataset[0]
    assert frame["task"] == "put carrot on plate" and frame["observation.images.image_0"].shape == (3, 48, 64)
    assert np.isfinite(frame["action"].numpy()).all()
    records = read_provenance(out)
    assert [r["source_extra"]["seed"] for r in records] == [5, 6]
    assert all(r["source_extra"]["policy"] == "oracle" and r["source_extra"]["success"] for r in records)
    assert (tmp_path / "strip.png").is_file()


@pytest.mark.slow
def test_panda_rollouts_have_the_droid_keys(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from lerobot.datasets import LeRobotDataset

    out = tmp_path / "panda"
    argv = ["--task", "panda_cube_on_plate", "--episodes", "1", "--out", str(out), "--width", "64", "--height", "48"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["success_rate"] == 1.0
    dataset = LeRobotDataset("local/panda", root=out)
    assert {"observation.images.exterior_1_left", "observation.images.exterior_2_left"} <= set(dataset.features)
    assert dataset.features["observation.state"]["names"][-1] == "gripper"
    assert dataset.features["observation.joint_positions"]["shape"] == (7,)
    assert dataset.features["action"]["shape"] == (8,)
