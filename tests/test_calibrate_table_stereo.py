"""The table's height from two cameras (a plane sweep): found in the lab Panda scene, refused without texture."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rebot_lerobot.calibrate.table import TableEstimate, episode_table, grasp_geometry
from rebot_lerobot.calibrate.table_stereo import StereoTableConfig, static_image, stereo_table_height
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.labscene import PANDA, lab_episode, lab_layout, render_lab_background
from rebot_lerobot.replay.env import ReplayPlan, plan_replay

pytestmark = pytest.mark.robot_models


@pytest.fixture(scope="module")
def lab() -> tuple[object, Episode, ReplayPlan, dict[str, np.ndarray]]:
    """The lab Panda's scene 0 (two cameras at 320x192, the table top at z = 0; the scripted grasp closes
    20 mm above it): layout, episode 0's motion, its plan and the robot-free, object-free background."""
    layout = lab_layout(PANDA, 0, 0)
    episode = lab_episode(layout, 0)
    return layout, episode, plan_replay(episode), render_lab_background(layout)


def moved(camera: CameraCalibration, dz_m: float) -> CameraCalibration:
    """``camera`` moved up by ``dz_m`` in the world: the same image, so the table moved up with it."""
    pose = camera.T_world_from_camera.copy()
    pose[2, 3] += dz_m
    return dataclasses.replace(camera, T_world_from_camera=pose)


def test_the_lab_table_is_found_by_two_cameras_and_cached(lab, tmp_path) -> None:
    layout, episode, plan, background = lab
    frames = {n: np.repeat(b[None], 4, axis=0) for n, b in background.items()}
    table = episode_table(episode, frames, frames, layout.cameras, plan, tmp_path)
    # The fingertip rule puts it 17.6 mm high; the sweep finds it to a fraction of a millimetre
    assert plan.table_height_m > 0.015
    assert table.method == "stereo" and table.reason is None and table.votes >= 8, table
    assert abs(table.table_height_m) < 0.001 and table.sigma_m < 0.0005, table
    assert table.table_height_m < table.fingertip_z_m
    (cached,) = tmp_path.rglob("*.json")
    assert TableEstimate.from_json(json.loads(cached.read_text())).to_json() == table.to_json()  # NaN residual
    cached.write_text(json.dumps({**table.to_json(), "table_height_m": 0.5}))
    assert episode_table(episode, frames, frames, layout.cameras, plan, tmp_path).table_height_m == 0.5


def test_the_height_follows_the_cameras(lab) -> None:
    layout, episode, plan, background = lab
    grasp_pose, fingertip_z = grasp_geometry(episode, plan)
    # Cameras 3 cm lower over the same images: the table 3 cm lower, in their world
    lower = stereo_table_height(background, {n: moved(c, -0.03) for n, c in layout.cameras.items()},
                                grasp_pose[:3, 3], fingertip_z)  # fmt: skip
    assert lower.table_height_m == pytest.approx(-0.03, abs=0.001), lower
    # 3 cm higher: the table 1 cm above the fingertips at the grasp, found there and refused (a sweep that
    # ended at the fingertips found the wood grain's side lobe, 13 mm lower, with 44 agreeing votes)
    higher = stereo_table_height(background, {n: moved(c, 0.03) for n, c in layout.cameras.items()},
                                 grasp_pose[:3, 3], fingertip_z)  # fmt: skip
    assert higher.table_height_m is None and "above the fingertips" in higher.reason, higher


def test_a_plain_table_one_camera_or_an_unverified_one_gives_no_height(lab) -> None:
    layout, episode, plan, background = lab
    grasp_pose, fingertip_z = grasp_geometry(episode, plan)
    rng = np.random.default_rng(0)
    plain = {n: np.clip(128 + rng.normal(0, 1, b.shape), 0, 255).astype(np.uint8) for n, b in background.items()}
    flat = stereo_table_height(plain, layout.cameras, grasp_pose[:3, 3], fingertip_z)
    assert flat.table_height_m is None and "textured table blocks" in flat.reason
    # Through episode_table: the sweep's refusal is said, and this robot's object is not used after it
    plain_frames = {n: b[None] for n, b in plain.items()}
    kept = episode_table(episode, plain_frames, plain_frames, layout.cameras, plan)
    assert kept.table_height_m is None and kept.votes < 8 and kept.fingertip_z_m == pytest.approx(fingertip_z)
    assert "plane sweep: " in kept.reason and "(VIDEO_TABLE_ROBOTS)" in kept.reason
    (name, *_) = layout.cameras
    one = stereo_table_height(background, {name: layout.cameras[name]}, grasp_pose[:3, 3], fingertip_z)
    assert one.table_height_m is None and "two cameras" in one.reason
    # Far from the grasp (the radius about it holds no table pixel) there is nothing to score
    away = stereo_table_height(background, layout.cameras, grasp_pose[:3, 3] + [0.0, 5.0, 0.0], fingertip_z)
    assert away.table_height_m is None and away.votes == 0
    # A camera whose registration is not verified is not swept with, and this robot's object is not used
    frames = {n: b[None] for n, b in background.items()}
    unverified = {**layout.cameras, name: dataclasses.replace(layout.cameras[name], extra={"verified": False})}
    one_precise = episode_table(episode, frames, frames, unverified, plan)
    assert one_precise.table_height_m is None and "plane sweep (1 camera(s)" in one_precise.reason


def test_images_and_config_are_checked(lab) -> None:
    layout, episode, plan, background = lab
    grasp_pose, fingertip_z = grasp_geometry(episode, plan)
    small = {n: b[::2, ::2] for n, b in background.items()}
    with pytest.raises(ValueError, match="is not the camera's"):
        stereo_table_height(small, layout.cameras, grasp_pose[:3, 3], fingertip_z)
    with pytest.raises(ValueError, match="window_px"):
        StereoTableConfig(window_px=4)
    with pytest.raises(ValueError, match="block_px"):
        StereoTableConfig(block_px=5)
    with pytest.raises(ValueError, match="step_m"):
        StereoTableConfig(step_m=0.0)
    with pytest.raises(ValueError, match="no grasp"):
        grasp_geometry(episode, dataclasses.replace(plan, events=dataclasses.replace(plan.events, t_grasp=None)))
    # The matched image is the per-pixel median of the frames: a frame's passing shadow is not in it
    frames = np.repeat(background["exterior_1_left"][None], 5, axis=0)
    frames[2] //= 2
    assert np.array_equal(static_image(frames, 9), background["exterior_1_left"])
