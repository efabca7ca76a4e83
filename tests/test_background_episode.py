"""The background of one episode from its twin: removal masks and prompts at video times (background/episode.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.episode import background_hints, masks_at_video_times, shift_track
from rebot_lerobot.calibrate.cameras import resolve_cameras
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.replay.twin_render import render_robot_twin
from rebot_lerobot.sources.lerobot import LeRobotSource

pytestmark = [pytest.mark.robot_models, pytest.mark.slow]


def test_registered_time_offset_moves_the_removal_masks_and_track() -> None:
    """Video frame t shows the robot of state t + offset: its removal mask covers both neighbours."""
    masks = np.zeros((5, 4, 10), dtype=bool)
    for t in range(5):
        masks[t, :, 2 * t] = True  # the robot one column further each state, two columns apart
    half_back = masks_at_video_times(masks, -0.5)
    assert half_back[3, :, 4].all() and half_back[3, :, 6].all() and half_back[3].sum() == 8
    assert np.array_equal(half_back[0], masks[0])  # clamped at the start
    assert np.array_equal(masks_at_video_times(masks, 1.0)[2], masks[3])
    assert masks_at_video_times(masks, 0.0) is masks
    track = np.column_stack([np.arange(5.0) * 10, np.zeros(5)])
    assert shift_track(track, -0.5)[2, 0] == pytest.approx(15.0)
    assert shift_track(track, 0.5)[4, 0] == pytest.approx(40.0)  # clamped at the end


def test_grasp_out_of_view_prompts_no_object(sample: Path) -> None:
    """The object prompt is the grasp point projected into the camera; outside the frame there is none."""
    episode = LeRobotSource(sample).load(0)
    cameras = resolve_cameras(episode, "preset")
    name, camera = next(iter(cameras.items()))
    twin = render_robot_twin(episode, cameras, "state")
    hints = background_hints(camera, twin, name)
    assert hints.object_point is not None and hints.grasp_frame is not None
    u, v = hints.object_point
    assert 0 <= u < camera.width and 0 <= v < camera.height
    # The same camera with its principal point a frame width to the left: the grasp falls off the image.
    K = camera.K.copy()
    K[0, 2] -= camera.width
    aside = CameraCalibration(camera.width, camera.height, K, camera.T_world_from_camera, dict(camera.extra))
    hints_aside = background_hints(aside, twin, name)
    assert hints_aside.object_point is None
    assert hints_aside.grasp_frame == hints.grasp_frame  # the rest of the evidence is unchanged


def test_a_shadow_relit_is_the_table_again() -> None:
    from rebot_lerobot.background.episode import RealShadow

    rng = np.random.default_rng(0)
    table = rng.integers(60, 200, (2, 6, 8, 3)).astype(np.uint8)
    shading = np.ones((2, 6, 8), dtype=np.float32)
    shading[0, 2:5, 3:7] = 0.55  # frame 0 shadowed in a box, frame 1 lit
    shadowed = np.round(table * shading[..., None]).astype(np.uint8)
    boxes = [((3, 2, 7, 5), shading[0, 2:5, 3:7]), None]
    relit = RealShadow(shading < 1, boxes).relit(shadowed)
    assert np.abs(relit.astype(int) - table.astype(int)).max() <= 1
    assert np.array_equal(relit[shading == 1], shadowed[shading == 1])
    with pytest.raises(BackgroundError, match="shading boxes"):
        RealShadow(shading < 1, boxes[:1])
