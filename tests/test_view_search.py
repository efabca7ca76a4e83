"""The wide viewpoint search: from a camera 20 cm and 20 degrees off, back into the local fit's basin.

The video is the twin's, rendered from a known camera (``tests.test_calibrate.make_synthetic``), so the
search's answer is checked against the truth, not against another estimate.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rebot_lerobot.calibrate import RegionConfig
from rebot_lerobot.calibrate.evidence import Twin
from rebot_lerobot.calibrate.framewise import evenly_spaced
from rebot_lerobot.calibrate.track import segment_robot_region
from rebot_lerobot.calibrate.view_search import ViewSearchConfig, view_search
from rebot_lerobot.camera import perturbed_camera, pose_error
from rebot_lerobot.twin.robots import RobotError
from tests.test_calibrate import make_synthetic


@pytest.fixture(scope="module")
def evidence() -> dict[str, object]:
    try:
        synthetic = make_synthetic()
    except RobotError as exc:  # no ../shared/menagerie and no internet to fetch the WidowX model
        pytest.skip(f"robot model not available: {exc}")
    twin = Twin("widowx_250s")
    try:
        frames = evenly_spaced(np.arange(len(synthetic["video"])), 12)
        region = segment_robot_region(synthetic["video"], "widowx_250s", RegionConfig(use_appearance=False))[frames]
        # The video shows state t + 1 at frame t (make_synthetic's time offset): pose the twin likewise.
        states = np.clip(frames + 1, 0, len(synthetic["qpos"]) - 1)
        posed = twin.coarse.pose(synthetic["qpos"][states], synthetic["episode"].gripper[states].astype(float))
    finally:
        twin.close()
    return {"truth": synthetic["truth"], "posed": posed, "region": region}


def test_search_brings_a_far_start_back_near_the_truth(evidence: dict[str, object]) -> None:
    truth = evidence["truth"]
    start = perturbed_camera(truth, 0.20, 20.0, np.random.default_rng(4))
    found = view_search([evidence["posed"]], [evidence["region"]], start, static_fraction=0.9)
    values = [value for value, _ in found.candidates]
    assert values == sorted(values)
    assert found.replaced_start and found.camera is found.candidates[0][1]
    assert found.candidates[0][0] < found.start_loss - ViewSearchConfig().min_gain
    position_m, rotation_deg, focal = pose_error(found.camera, truth)
    start_position_m, start_rotation_deg, _ = pose_error(start, truth)
    assert (start_position_m, start_rotation_deg) == pytest.approx((0.20, 20.0), abs=1e-6)
    # Within the local fit's basin (about 5 cm / 5 degrees), the focal length untouched.
    assert position_m < 0.05 and rotation_deg < 5.0, (position_m, rotation_deg)
    assert focal == pytest.approx(0.0, abs=1e-9)
    assert 1.0 - found.candidates[0][0] > 0.5


def test_a_start_in_the_basin_is_kept(evidence: dict[str, object]) -> None:
    truth = evidence["truth"]
    start = perturbed_camera(truth, 0.01, 1.0, np.random.default_rng(5))
    found = view_search([evidence["posed"]], [evidence["region"]], start, static_fraction=0.9)
    assert not found.replaced_start and found.camera is start


def test_config_is_checked() -> None:
    with pytest.raises(ValueError, match="at least 16"):
        ViewSearchConfig(long_side=8)
    with pytest.raises(ValueError, match="at least one value"):
        ViewSearchConfig(roll_deg=())
    with pytest.raises(ValueError, match="at least 1"):
        dataclasses.replace(ViewSearchConfig(), keep=0)
    with pytest.raises(ValueError, match="positive"):
        ViewSearchConfig(distance_factors=(0.0, 1.0))
    with pytest.raises(ValueError, match="prepass_frames must be at least 3"):
        ViewSearchConfig(prepass_frames=2)
    with pytest.raises(ValueError, match="prepass_keep at least keep"):
        ViewSearchConfig(prepass_keep=3, keep=4)
