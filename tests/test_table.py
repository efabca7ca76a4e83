"""Table height from depth (IQR, as the paper) and from the gripper."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.replay.table import depth_to_points, table_height_from_depth, table_height_from_gripper
from rebot_lerobot.twin.camera import camera_preset
from rebot_lerobot.twin.scene import Scene, SceneConfig

pytestmark = pytest.mark.robot_models


def test_iqr_rejects_outliers() -> None:
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(0, 1, (500, 2)), rng.normal(0.12, 0.002, 500)])
    clutter = np.column_stack([rng.uniform(0, 1, (60, 2)), rng.uniform(0.2, 0.5, 60)])
    estimate = table_height_from_depth(np.vstack([table, clutter]))
    assert abs(estimate - 0.12) < 0.002
    assert abs(np.vstack([table, clutter])[:, 2].mean() - 0.12) > 0.02  # a plain mean would be off


def test_depth_of_a_rendered_table_gives_its_height() -> None:
    camera = camera_preset("simplerenv_bridge").scaled(160, 120)
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}, table_height_m=-0.035))
    layer = scene.render("image_0", depth=True)
    points = depth_to_points(layer["depth"], camera, mask=~layer["robot_mask"])
    assert abs(table_height_from_depth(points) - (-0.035)) < 0.003
    scene.close()


def test_gripper_estimate_is_just_below_the_fingertips() -> None:
    scene = Scene(SceneConfig("widowx_250s", table_height_m=-1.0))
    q = np.tile(np.asarray(scene.robot.home_qpos), (3, 1))
    q[1, 1] += 0.3  # reach lower
    estimate = table_height_from_gripper(scene, q)
    assert estimate < table_height_from_gripper(scene, q[[0]])
