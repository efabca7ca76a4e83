"""The lab scene renderer: layouts, scripted Panda motion, renders with ground truth, and the written dataset."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rebot_lerobot.camera import pose_error
from rebot_lerobot.episode import Episode
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.labscene import (
    ORIGINAL_OBJECTS,
    PANDA,
    WIDOWX,
    lab_episode,
    lab_layout,
    render_lab_episode,
    scaled_layout,
    write_lab_dataset,
)
from rebot_lerobot.replay.events import detect_grasp_events
from rebot_lerobot.replay.scripted_panda import scripted_panda_pick_place
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.twin.camera import camera_preset

SMALL = 0.25
"""Tests render at a quarter of the cameras' resolution (160x120 WidowX, 80x48 Panda)."""


def first_frames(episode: Episode, count: int) -> Episode:
    """The episode cut to its first ``count`` frames (the Panda's physics costs about 0.5 s a frame here)."""
    cut = {k: getattr(episode, k)[:count] for k in ("action", "state", "gripper", "ee_pose", "joint_positions")
           if getattr(episode, k) is not None}  # fmt: skip
    cameras = {n: ArrayFrames(np.stack([f[0]] * count)) for n, f in ((n, list(c)) for n, c in episode.cameras.items())}
    return dataclasses.replace(episode, cameras=cameras, **cut)


def test_layout_cameras_are_off_the_given_start_by_a_few_cm_and_degrees() -> None:
    widowx = lab_layout("widowx", 0, 0)
    position_m, rotation_deg, focal = pose_error(widowx.initial_cameras["image_0"], widowx.cameras["image_0"])
    assert 0.02 <= position_m <= 0.03 + 1e-9
    assert 1.5 <= rotation_deg <= 2.5 + 1e-6
    assert 0.0095 <= abs(focal) <= 0.031
    assert widowx.initial_cameras["image_0"].extra["preset"] == "simplerenv_bridge"  # the pipeline's own default
    assert np.allclose(widowx.initial_cameras["image_0"].K, camera_preset("simplerenv_bridge").K)
    panda = lab_layout("panda", 1, 0)
    assert set(panda.cameras) == {"exterior_1_left", "exterior_2_left"}
    for name, truth in panda.cameras.items():
        assert (truth.width, truth.height) == (320, 192)
        position_m, rotation_deg, _ = pose_error(panda.initial_cameras[name], truth)
        assert 0.02 <= position_m <= 0.03 + 1e-9 and 1.5 <= rotation_deg <= 2.5 + 1e-6


def test_seed_changes_scenes_and_motions_and_is_deterministic() -> None:
    a, b, c = lab_layout("widowx", 0, 0), lab_layout("widowx", 0, 0), lab_layout("widowx", 0, 1)
    assert np.array_equal(a.cameras["image_0"].T_world_from_camera, b.cameras["image_0"].T_world_from_camera)
    assert a.distractors == b.distractors
    assert not np.allclose(a.cameras["image_0"].T_world_from_camera, c.cameras["image_0"].T_world_from_camera)
    assert not np.allclose(lab_episode(a, 0).state, lab_episode(c, 0).state)
    assert not np.allclose(lab_episode(a, 0).state, lab_episode(a, 1).state)
    json.dumps(a.to_json(), default=float)


def test_scripted_panda_motion_is_droid_like() -> None:
    episode = scripted_panda_pick_place((0.52, 0.08), (0.52, -0.08))
    assert episode.robot_type == PANDA and episode.state.shape == (episode.length, 8)
    assert np.allclose(episode.action[:-1, :7], episode.joint_positions[1:])  # commanded = next joints
    events = detect_grasp_events(episode.gripper)
    assert events.t_grasp is not None and events.t_release > events.t_grasp
    assert abs(episode.ee_pose[0, 2] - episode.ee_pose[events.t_grasp, 2]) > 0.1  # it goes down to grasp


@pytest.mark.parametrize("robot", ["widowx", "panda"])
def test_render_carries_the_object_and_gives_a_robot_free_background(robot: str) -> None:
    layout = scaled_layout(lab_layout(robot, 0, 0), SMALL)
    motion = first_frames(lab_episode(layout, 0), 20)  # grasp at frame 12, lifted and carried after
    render = render_lab_episode(layout, motion, ORIGINAL_OBJECTS[layout.robot_type])
    assert render.accepted and render.t_grasp is not None
    for name, frames in render.frames.items():
        camera = layout.cameras[name]
        assert frames.shape == (20, camera.height, camera.width, 3) and frames.dtype == np.uint8
        robot_mask = render.robot_masks[name]
        assert robot_mask.any(axis=(1, 2)).all()
        # Robot pixels differ from the background; far from robot, object and shadows the frame is the background.
        diff = np.abs(frames[0].astype(int) - render.background[name].astype(int)).max(axis=-1)
        assert diff[robot_mask[0]].mean() > 20
        assert np.median(diff[~robot_mask[0]]) <= 2
    carry = render.object_in_tcp[render.t_grasp + 1 : render.t_release, :3, 3]
    assert np.ptp(carry, axis=0).max() < 0.01  # held: it stays put in the gripper


def test_ground_truth_with_a_new_object_keeps_scene_and_robot() -> None:
    layout = scaled_layout(lab_layout("widowx", 1, 0), SMALL)
    motion = first_frames(lab_episode(layout, 0), 16)
    original = render_lab_episode(layout, motion, "red_cube")
    truth = render_lab_episode(layout, motion, "green_cube", jitter_seed=123)
    assert np.array_equal(original.robot_masks["image_0"][0], truth.robot_masks["image_0"][0])
    assert np.array_equal(original.background["image_0"], truth.background["image_0"])
    frame = truth.frames["image_0"][0].astype(int)
    green = truth.object_masks["image_0"][0]
    assert green.any() and (frame[green, 1] > frame[green, 0]).mean() > 0.8


def test_write_lab_dataset_carries_no_calibration(tmp_path) -> None:
    path, layouts = write_lab_dataset(tmp_path / "lab", "widowx", scenes=1, episodes_per_scene=1, image_scale=SMALL)
    episode = LeRobotSource(str(path)).load(0)
    assert episode.calibration == {}
    assert episode.robot_type == WIDOWX and episode.scene_id == layouts[0].scene_id
    assert episode.cameras["image_0"].width == 160
    truth = json.loads((tmp_path / "lab.truth" / "layouts.json").read_text())
    assert truth["episodes"] == [{"episode_index": 0, "scene": 0, "index": 0}]
    assert (tmp_path / "lab.truth" / "initial" / "scene_0" / "image_0.json").is_file()
