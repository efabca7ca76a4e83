"""The dolly-zoom scan: a camera slid along the focal-distance valley is found back by the scan."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.calibrate.evidence import Twin
from rebot_lerobot.calibrate.focal_scan import focal_scan
from rebot_lerobot.calibrate.framewise import evenly_spaced
from rebot_lerobot.calibrate.loss import SilhouetteLoss
from rebot_lerobot.calibrate.pnp import NUM_PARAMS, CameraModel, dolly_zoom
from rebot_lerobot.camera import pose_error
from rebot_lerobot.twin.robots import RobotError
from tests.test_calibrate import make_synthetic


def test_scan_finds_the_focal_back_along_the_valley() -> None:
    try:
        synthetic = make_synthetic()
    except RobotError as exc:  # no ../shared/menagerie and no internet to fetch the WidowX model
        pytest.skip(f"robot model not available: {exc}")
    truth = synthetic["truth"]
    twin = Twin("widowx_250s")
    try:
        frames = evenly_spaced(np.arange(len(synthetic["video"])), 10)
        states = np.clip(frames + 1, 0, len(synthetic["qpos"]) - 1)  # make_synthetic's one-frame offset
        posed = twin.coarse.pose(synthetic["qpos"][states], synthetic["episode"].gripper[states].astype(float))
    finally:
        twin.close()
    model = CameraModel(truth)
    target = np.median(posed.tcp, axis=0)
    loss = SilhouetteLoss(model, [posed], [synthetic["masks"][frames]], 160, static_fraction=0.9)
    slid = dolly_zoom(model, np.zeros(NUM_PARAMS), target, 1.15)
    assert pose_error(model.calibration(slid), truth)[0] > 0.05
    found, value, scores = focal_scan(loss, slid, target, (0.8, 0.87, 0.93, 1.07), evals=60)
    assert set(scores) == {0.8, 0.87, 0.93, 1.07}
    assert found is not slid and value < loss(slid)
    position_m, _, focal = pose_error(model.calibration(found), truth)
    assert position_m < 0.02 and abs(focal) < 0.03, (position_m, focal)
