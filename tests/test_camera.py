"""Pinhole camera model, camera.json round trip and presets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.camera import (
    CameraCalibration,
    CameraError,
    camera_from_pose6,
    droid_camera,
    perturbed_camera,
    pose_error,
)
from rebot_lerobot.twin.camera import camera_preset, is_guess, look_at_camera, simplerenv_bridge_camera
from tests.conftest import shared_path


def test_json_round_trip_keeps_extra_fields(tmp_path: Path) -> None:
    camera = look_at_camera(np.array([0.5, -0.5, 0.5]), np.array([0.3, 0.0, 0.0]), 320, 240, 50.0)
    camera.extra.update({"silhouette_iou": 0.83, "confident": True})
    camera.save(tmp_path / "camera.json")
    loaded = CameraCalibration.load(tmp_path / "camera.json")
    np.testing.assert_allclose(loaded.K, camera.K)
    np.testing.assert_allclose(loaded.T_world_from_camera, camera.T_world_from_camera)
    assert loaded.extra == {"silhouette_iou": 0.83, "confident": True}


def test_projection_of_the_look_at_target_is_the_image_centre_and_behind_is_nan() -> None:
    camera = look_at_camera(np.array([0.5, -0.5, 0.5]), np.array([0.3, 0.0, 0.0]), 320, 240, 50.0)
    uv = camera.project(np.array([[0.3, 0.0, 0.0], [1.5, -2.0, 1.5]]))
    np.testing.assert_allclose(uv[0], [159.5, 119.5], atol=1e-6)
    assert np.isnan(uv[1]).all()
    half = camera.scaled(160, 120)
    np.testing.assert_allclose(half.project(np.array([[0.3, 0.0, 0.0]]))[0], [79.75, 59.75], atol=1e-6)


def test_invalid_calibrations_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="focal"):
        CameraCalibration(64, 48, np.zeros((3, 3)), np.eye(4))
    with pytest.raises(CameraError, match="rotation"):
        CameraCalibration(64, 48, np.diag([50.0, 50.0, 1.0]), np.diag([1.0, 1.0, -1.0, 1.0]))
    (tmp_path / "bad.json").write_text('{"width": 64}')
    with pytest.raises(CameraError, match="lacks"):
        CameraCalibration.load(tmp_path / "bad.json")
    with pytest.raises(CameraError, match="unknown camera preset"):
        camera_preset("gopro")


def test_builtin_bridge_preset_equals_the_shared_simplerenv_file() -> None:
    shared = simplerenv_bridge_camera(shared_path("data", "simplerenv", "bridge_camera_params.json"))
    builtin = camera_preset("simplerenv_bridge")
    np.testing.assert_allclose(shared.T_world_from_camera, builtin.T_world_from_camera)
    np.testing.assert_allclose(shared.K, builtin.K)
    # the camera looks down at the workspace in front of the robot
    assert builtin.T_world_from_camera[2, 2] < -0.5 and builtin.project(np.array([[0.3, 0.0, 0.0]]))[0][1] > 0


def test_droid_pose6_camera_and_its_refusals() -> None:
    """DROID's [x, y, z, roll, pitch, yaw] camera pose: a camera at the pose, looking along its z."""
    pose = np.array([0.2, 0.6, 0.5, -2.2, 0.0, -0.4])
    camera = droid_camera(pose, 320, 180, origin="camera_extrinsics.exterior_1_left")
    assert camera is not None and camera.extra["refine"] is True
    assert camera.K[0, 0] == pytest.approx(523.0 / 4) and camera.K[1, 1] == pytest.approx(523.0 / 4)
    ahead = camera.T_world_from_camera[:3, 3] + 0.5 * camera.T_world_from_camera[:3, 2]
    np.testing.assert_allclose(camera.project(ahead[None])[0], [159.5, 89.5], atol=1e-9)
    assert not is_guess(camera)  # the dataset's own extrinsics: approximate, but no generic guess
    assert is_guess(camera_preset("droid_exterior_1")) and is_guess(camera_preset("droid_exterior_2"))
    assert not is_guess(camera_preset("simplerenv_bridge"))
    assert droid_camera(np.zeros(6), 320, 180, origin="x") is None  # the release's "unknown"
    assert droid_camera(np.full(6, np.nan), 320, 180, origin="x") is None
    with pytest.raises(CameraError, match="6 finite numbers"):
        camera_from_pose6(np.ones(5), np.eye(3), 320, 180)


@pytest.mark.parametrize(
    ("translation_m", "rotation_deg", "focal_factor"), [(0.0, 0.0, 1.0), (0.1, 10.0, 1.2), (0.4, 40.0, 0.8)]
)
def test_perturbed_camera_is_exactly_that_far_from_the_original(
    translation_m: float, rotation_deg: float, focal_factor: float
) -> None:
    camera = camera_preset("simplerenv_bridge")
    moved = perturbed_camera(camera, translation_m, rotation_deg, np.random.default_rng(3), focal_factor)
    position_m, angle_deg, focal = pose_error(moved, camera)
    assert position_m == pytest.approx(translation_m, abs=1e-9)
    assert angle_deg == pytest.approx(rotation_deg, abs=1e-5)
    assert focal == pytest.approx(focal_factor - 1.0, abs=1e-9)
    # The focal error is compared at the truth's frame size.
    assert pose_error(moved.scaled(320, 240), camera)[2] == pytest.approx(focal_factor - 1.0, abs=1e-9)
