"""The table's height from the real object seen resting and carried: found in a lab scene, refused without evidence."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rebot_lerobot.calibrate.table import (
    ObjectView,
    TableEstimate,
    TableFitConfig,
    _fit_point,
    _Point,
    episode_table,
    fit_table_height,
    object_views,
)
from rebot_lerobot.episode import Episode
from rebot_lerobot.labscene import (
    perturbed_camera,
)
from rebot_lerobot.replay.env import ReplayPlan, plan_replay
from rebot_lerobot.twin.camera import look_at_camera
from tests.helpers import lab_widowx

pytestmark = pytest.mark.robot_models


@pytest.fixture(scope="module")
def lab() -> tuple[object, Episode, ReplayPlan, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A WidowX lab episode at 320x240 (the table top at z = 0; the scripted grasp closes 8 mm above it):
    layout, episode, plan, frames and the true robot-free, object-free background."""
    layout, episode, frames, backgrounds = lab_widowx(0.5, 0)
    return layout, episode, plan_replay(episode), frames, backgrounds


def test_the_lab_table_is_found_from_the_object_and_cached(lab, tmp_path) -> None:
    layout, episode, plan, frames, backgrounds = lab
    table = episode_table(episode, frames, backgrounds, layout.cameras, plan, tmp_path)
    assert table.reason is None and table.table_height_m is not None
    # The fingertip rule puts it 5 mm high; the object says where it is: within 3 standard errors and
    # nearer than half the rule's bias (-2.1 mm at a standard error of 1.0 mm; -1.4 mm, claimed to 0.5 mm,
    # while the 12 rest frames counted as 12 observations).
    assert plan.table_height_m > 0.004
    assert abs(table.table_height_m) < min(3 * table.sigma_m, 0.5 * plan.table_height_m), table
    assert table.sigma_m < 0.002 and table.rest_points >= 2 and table.carry_points >= 4
    assert table.table_height_m < table.fingertip_z_m
    (cached,) = tmp_path.rglob("*.json")
    assert TableEstimate.from_json(json.loads(cached.read_text())) == TableEstimate.from_json(table.to_json())
    # The cached entry is what a second call returns (a damaged one is fitted again)
    cached.write_text(json.dumps({**table.to_json(), "table_height_m": 0.5}))
    assert episode_table(episode, frames, backgrounds, layout.cameras, plan, tmp_path).table_height_m == 0.5
    cached.write_text("{not json")
    again = episode_table(episode, frames, backgrounds, layout.cameras, plan, tmp_path)
    assert again.table_height_m == pytest.approx(table.table_height_m)


def test_no_object_or_a_wrong_camera_gives_no_height(lab) -> None:
    layout, episode, plan, frames, backgrounds = lab
    # The frames as their own background: nothing differs, so no object is seen carried (at rest it is told
    # from the table the carry frames show)
    nothing = episode_table(episode, frames, {n: f.copy() for n, f in frames.items()}, layout.cameras, plan)
    assert nothing.table_height_m is None and "carried in 0 frames" in nothing.reason
    # A camera 3 cm and 2 degrees off: the points do not fit one rigid point below the fingertips
    rng = np.random.default_rng(0)
    off = {n: perturbed_camera(c, 0.03, 2.0, rng) for n, c in layout.cameras.items()}
    wrong = episode_table(episode, frames, backgrounds, off, plan)
    assert wrong.table_height_m is None and wrong.reason
    # A camera accepted by hand (its registration not confident) is not triangulated with
    by_hand = {n: dataclasses.replace(c, extra={**c.extra, "accepted_by_hand": True})
               for n, c in layout.cameras.items()}  # fmt: skip
    refused = episode_table(episode, frames, backgrounds, by_hand, plan)
    assert refused.table_height_m is None and "precisely enough" in refused.reason
    # A robot whose object estimate is not validated keeps the fingertip rule with one camera, whatever the
    # evidence (two would measure the table by the plane sweep: tests/test_calibrate_table_stereo.py)
    other = dataclasses.replace(episode, robot_type="franka_panda_robotiq_2f85")
    kept = episode_table(other, frames, backgrounds, layout.cameras, plan)
    assert kept.table_height_m is None and "not measured from the object" in kept.reason
    # The same camera twice, one of them 3 cm off: the two do not agree
    views, grasp_pose, fingertip_z = object_views(episode, frames, backgrounds, layout.cameras, plan)
    ((name, view),) = views.items()
    pair = {"true": view, "off": dataclasses.replace(view, calibration=off[name])}
    assert fit_table_height(pair, grasp_pose, fingertip_z).table_height_m is None


def test_views_and_config_are_checked(lab) -> None:
    layout, _, _, frames, backgrounds = lab
    calibration = layout.cameras["image_0"]
    n, h, w = len(frames["image_0"]), calibration.height, calibration.width
    good = dict(frames=frames["image_0"], backgrounds=backgrounds["image_0"], robot_masks=np.zeros((n, h, w), bool),
                tcp_poses=np.tile(np.eye(4), (n, 1, 1)), rest=np.arange(n) < 3, carry=np.arange(n) > 5)  # fmt: skip
    ObjectView(calibration, **good)
    with pytest.raises(ValueError, match="backgrounds"):
        ObjectView(calibration, **{**good, "backgrounds": backgrounds["image_0"][:, :10]})
    with pytest.raises(ValueError, match="robot_masks"):
        ObjectView(calibration, **{**good, "robot_masks": np.zeros((n - 1, h, w), bool)})
    with pytest.raises(ValueError, match="disjoint"):
        ObjectView(calibration, **{**good, "carry": np.ones(n, bool)})
    with pytest.raises(ValueError, match="difference_levels"):
        TableFitConfig(difference_levels=0)
    with pytest.raises(ValueError, match="min_rest_frames"):
        TableFitConfig(min_carry_frames=0)


def test_estimate_round_trips_through_json() -> None:
    found = TableEstimate(-0.001, 0.0006, 0.45, 12, 15, 0.0083, None)
    assert TableEstimate.from_json(json.loads(json.dumps(found.to_json()))) == found
    refused = TableEstimate(None, float("nan"), float("nan"), 0, 0, 0.0083, "object seen at rest in 0")
    back = TableEstimate.from_json(json.loads(json.dumps(refused.to_json())))
    assert back.table_height_m is None and back.reason == refused.reason and np.isnan(back.sigma_m)


def _pose(position: np.ndarray, yaw_rad: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    pose[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])  # tcp down
    pose[:3, 3] = position
    return pose


def test_each_camera_sees_its_own_base_point_at_one_height() -> None:
    # A 5 cm box resting at z = 0 under the tcp, then carried: a camera on either side sees a different
    # corner of its base lowest (as the lab Panda's two cameras do). Exact projections, no noise.
    grasp = _pose(np.array([0.5, 0.0, 0.025]))
    carried = [_pose(np.array([0.5 + 0.01 * k, 0.02 * k, 0.025 + 0.03 * k]), 0.05 * k) for k in range(1, 9)]
    corners_tcp = {  # the base's corners nearest each camera, in the tcp frame (the base 25 mm below the tcp)
        "left": np.array([0.025, 0.025, 0.025]),
        "right": np.array([-0.025, -0.025, 0.025]),
    }
    cameras = {
        "left": look_at_camera(np.array([0.9, 0.6, 0.5]), np.array([0.5, 0.0, 0.05]), 320, 192, 60.0),
        "right": look_at_camera(np.array([0.1, -0.6, 0.6]), np.array([0.5, 0.0, 0.05]), 320, 192, 60.0),
    }
    points = []
    for name, camera in cameras.items():
        for pose, rest in [(grasp, True)] * 10 + [(p, False) for p in carried]:
            world = pose[:3, :3] @ corners_tcp[name] + pose[:3, 3]
            points.append(_Point(name, camera, pose, camera.project(world[None])[0], rest))
    height, _, residual_px = _fit_point(points, grasp, 0.02, TableFitConfig())
    assert abs(height) < 1e-4 and residual_px < 0.01, (height, residual_px)

    # Repeating a rest frame repeats one measurement: it does not make the height more certain.
    once = [p for p in points if not p.rest] + [next(p for p in points if p.rest and p.camera == n) for n in cameras]
    noisy = [dataclasses.replace(p, uv=p.uv + np.array([0.0, 0.4])) if p.rest else p for p in points]
    noisy_once = [dataclasses.replace(p, uv=p.uv + np.array([0.0, 0.4])) if p.rest else p for p in once]
    assert _fit_point(noisy, grasp, 0.02, TableFitConfig())[:2] == pytest.approx(
        _fit_point(noisy_once, grasp, 0.02, TableFitConfig())[:2]
    )
    assert _fit_point(once, grasp, 0.02, TableFitConfig())[0] == pytest.approx(height, abs=1e-6)
