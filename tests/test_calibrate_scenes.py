"""Scene registration: one joint fit per scene, checked on every episode (calibrate/scenes.py)."""

from __future__ import annotations

import dataclasses
import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.calibrate.cameras import resolve_cameras
from rebot_lerobot.calibrate.scenes import ScenePlan, plan_scenes
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.executor import LocalExecutor
from rebot_lerobot.pipeline import PipelineError
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.twin.camera import camera_preset
from tests.test_pipeline import config

pytestmark = [pytest.mark.robot_models, pytest.mark.slow]


def _position_error_m(camera: CameraCalibration, truth: CameraCalibration) -> float:
    return float(np.linalg.norm(camera.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3]))


def test_a_scene_is_registered_once_and_checked_on_every_episode(tmp_path: Path) -> None:
    """Episodes the dataset puts in one scene share one joint fit; one whose camera moved is registered alone."""
    from rebot_lerobot.replay.scripted import scripted_pick_place
    from tests.test_calibrate import FAST, HEIGHT, WIDTH, make_synthetic

    first = make_synthetic()
    truth = first["truth"]
    second = make_synthetic(scripted_pick_place(pick_xy_m=(0.27, 0.05), place_xy_m=(0.33, -0.1)), truth)
    # Filmed from the unperturbed preset: 2 cm and 1.5 degrees from the others' camera.
    preset = camera_preset("simplerenv_bridge").scaled(WIDTH, HEIGHT)
    moved = make_synthetic(scripted_pick_place(pick_xy_m=(0.31, -0.03), place_xy_m=(0.26, -0.12)), preset)
    sink = LeRobotSink(tmp_path / "source", video=VideoSettings(vcodec="h264", crf=18))
    for order, (data, scene) in enumerate(((first, "rig"), (moved, "rig"), (second, "rig"), (moved, "other"))):
        sink.write(dataclasses.replace(data["episode"], scene_id=scene), order)
    sink.finalize()
    source = LeRobotSource(tmp_path / "source")
    assert [source.load(i).scene_id for i in range(4)] == ["rig"] * 3 + ["other"]  # written by the sink, read back

    cache = tmp_path / "out.rebot-cache" / "calibration"
    plan = plan_scenes(source, [0, 1, 2, 3], "auto", cache, registration=FAST, max_episodes=2)
    assert plan.scene_of == {0: "rig", 1: "rig", 2: "rig"}  # "other" has one episode: no scene to share
    joint = plan.cameras["rig"]["image_0"]
    # Fitted to the first and the last episode (evenly spread), five loss frames each, one frame late.
    assert joint.extra["episodes"] == ["source/episode_0", "source/episode_2"] and joint.extra["scene"] == "rig"
    assert joint.extra["time_offset_frames"] == 1.0
    assert _position_error_m(joint, truth) < 0.01

    shared = resolve_cameras(source.load(0), "auto", cache, FAST, plan.cameras_of(0))["image_0"]
    assert shared.extra["method"] == "evaluate" and shared.extra["scene"] == "rig"
    np.testing.assert_allclose(shared.T_world_from_camera, joint.T_world_from_camera)
    # The scene's camera is not confident on the episode filmed from elsewhere: it is registered alone.
    alone = resolve_cameras(source.load(1), "auto", cache, FAST, plan.cameras_of(1))["image_0"]
    assert "scene" not in alone.extra and alone.extra["method"] != "evaluate" and alone.extra["confident"]
    assert _position_error_m(alone, preset) < 0.01 < _position_error_m(alone, truth)

    # A user's scene file names the scenes instead; "none" registers every episode alone.
    scene_file = tmp_path / "scenes.json"
    scene_file.write_text(json.dumps({"monday": [0, 2], "tuesday": [1]}))
    by_file = plan_scenes(source, [0, 1, 2], str(scene_file), cache, FAST, 2)
    assert by_file.scene_of == {0: "monday", 2: "monday"} and by_file.cameras_of(1) == {}
    np.testing.assert_allclose(by_file.cameras["monday"]["image_0"].T_world_from_camera, joint.T_world_from_camera)
    assert plan_scenes(source, [0, 1, 2], "none", cache, FAST) == ScenePlan()

    # With workers, scenes are fitted in parallel processes, to the same cameras as one after another
    # (separate caches; every fit accepted, so that there is a camera to compare).
    quick = dataclasses.replace(FAST, levels=(80,), evals=(60,), time_offsets=(), loss_frames=6, max_frames=12,
                                min_iou=0.0, max_reprojection_fraction=1.0, min_tracked_fraction=0.0)  # fmt: skip
    scene_file.write_text(json.dumps({"monday": [0, 2], "tuesday": [1, 3]}))
    plans = []
    for workers in (2, 1):
        plans.append(
            plan_scenes(
                source,
                [0, 1, 2, 3],
                str(scene_file),
                tmp_path / f"cache_{workers}",
                quick,
                executor=LocalExecutor(workers),
                reopen=partial(LeRobotSource, tmp_path / "source"),
            )
        )
    assert plans[0].scene_of == plans[1].scene_of == {0: "monday", 2: "monday", 1: "tuesday", 3: "tuesday"}
    for scene in ("monday", "tuesday"):
        parallel, serial = (p.cameras[scene]["image_0"] for p in plans)
        np.testing.assert_allclose(parallel.T_world_from_camera, serial.T_world_from_camera)
        assert parallel.extra["scene"] == scene
    with pytest.raises(PipelineError, match=r"scene file .* not found"):
        config(tmp_path / "source", tmp_path / "out", scenes=str(tmp_path / "missing.json"))
