"""LocalFit: the evidence it refuses, the regions a Start holds, and PnP from the tracked gripper."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

import tests.test_calibrate as synthetic_videos
from rebot_lerobot.calibrate import CalibrationError, RegionConfig, RegistrationConfig
from rebot_lerobot.calibrate.evidence import Twin, episode_data
from rebot_lerobot.calibrate.local_fit import LocalFit, Start
from rebot_lerobot.calibrate.loss import SilhouetteLoss, refine_camera, simplex_steps
from rebot_lerobot.camera import perturbed_camera, pose_error
from rebot_lerobot.twin.robots import RobotError
from tests.test_calibrate import make_synthetic, replace_frames

CONFIG = RegistrationConfig(loss_frames=10, region=RegionConfig(use_appearance=False))


@pytest.fixture(scope="module")
def setup() -> Iterator[tuple[dict[str, object], Twin]]:
    # Video and states in step (the tests' synthetic video is otherwise a frame late): PnP at offset 0.
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(synthetic_videos, "TRUE_SHIFT", 0.0)
        try:
            synthetic = make_synthetic()
        except RobotError as exc:  # no ../shared/menagerie and no internet to fetch the WidowX model
            pytest.skip(f"robot model not available: {exc}")
    twin = Twin("widowx_250s")
    yield synthetic, twin
    twin.close()


def _fit(synthetic: dict[str, object], twin: Twin) -> LocalFit:
    data = episode_data([synthetic["episode"]], "image_0", CONFIG, twin, lambda message: None)
    return LocalFit(data, "image_0", twin, CONFIG, lambda message: None)


def test_a_video_without_robot_motion_is_refused(setup: tuple[dict[str, object], Twin]) -> None:
    synthetic, twin = setup
    still = np.repeat(np.asarray(synthetic["video"])[:1], len(synthetic["video"]), axis=0)
    episode = replace_frames(synthetic["episode"], still)
    data = episode_data([episode], "image_0", CONFIG, twin, lambda message: None)
    with pytest.raises(CalibrationError, match="fewer than 3 frames show a moving robot"):
        LocalFit(data, "image_0", twin, CONFIG, lambda message: None)


def test_a_start_keeps_the_regions_it_was_judged_by(setup: tuple[dict[str, object], Twin]) -> None:
    """Refreshing the regions with another camera replaces the arrays; a Start still holds its own."""
    synthetic, twin = setup
    fit = _fit(synthetic, twin)
    fit.set_initial(synthetic["truth"], fit_aspect=False, given=True)
    start = Start.now("start", fit.model, np.zeros(8), False, fit.data)
    kept = [(raw.copy(), region.copy()) for raw, region in start.region_state]
    moved = np.array([0.0, 0.0, 0.0, 0.08, -0.05, 0.0, 0.0, 0.0])  # 8 cm sideways: another twin, other regions
    fit.refresh(moved, 0.0)
    assert not np.array_equal(fit.data[0].region, start.region_state[0][1])
    for (raw, region), (raw_kept, region_kept) in zip(start.region_state, kept, strict=True):
        assert np.array_equal(raw, raw_kept) and np.array_equal(region, region_kept)


def test_pnp_of_the_tracked_gripper_moves_a_perturbed_camera_towards_the_truth(
    setup: tuple[dict[str, object], Twin],
) -> None:
    synthetic, twin = setup
    truth = synthetic["truth"]
    fit = _fit(synthetic, twin)
    for seed in (1, 2, 4):
        start = perturbed_camera(truth, 0.02, 2.0, np.random.default_rng(seed))
        fit.set_initial(start, fit_aspect=False, given=True)
        x, trusted, used = fit.track_and_pnp(np.zeros(8))
        assert trusted and used  # the video is the twin's: one camera explains the track to a pixel
        before, after = pose_error(start, truth)[0], pose_error(fit.model.calibration(x), truth)[0]
        assert after < 0.75 * before, (seed, before, after)
    # With the focal held, PnP moves the pose only.
    held = LocalFit(fit.data, "image_0", twin, dataclasses.replace(CONFIG, fit_focal=False), lambda message: None)
    held.set_initial(start, fit_aspect=False, given=True)
    x_held, _, _ = held.track_and_pnp(np.zeros(8))
    assert x_held[6] == 0.0 and np.abs(x_held[:6]).max() > 0


def test_a_camera_refreshed_again_reuses_its_region(setup: tuple[dict[str, object], Twin]) -> None:
    """A start's camera is refreshed again after the other start: the region is the one computed then,
    without segmenting again; only the last few are kept."""
    import rebot_lerobot.calibrate.evidence as evidence

    synthetic, twin = setup
    fit = _fit(synthetic, twin)
    fit.set_initial(synthetic["truth"], fit_aspect=False, given=True)
    first = fit.data[0].region_raw.copy()
    moved = np.array([0.0, 0.0, 0.0, 0.08, -0.05, 0.0, 0.0, 0.0])
    fit.refresh(moved, 0.0)
    segmented = []
    original = evidence.segment_robot_region
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(evidence, "segment_robot_region", lambda *a, **k: segmented.append(1) or original(*a, **k))
        fit.refresh(np.zeros(8), 0.0)
        assert not segmented and np.array_equal(fit.data[0].region_raw, first)
        for step in range(1, 7):
            fit.refresh(np.r_[0.0, 0.0, 0.0, 0.01 * step, 0.0, 0.0, 0.0, 0.0], 0.0)
    assert len(segmented) == 6 and len(fit.data[0].refreshed) == 4


def test_a_fit_that_has_arrived_stops_before_its_budget(setup: tuple[dict[str, object], Twin]) -> None:
    """RegistrationConfig.stall_evals: Nelder-Mead from near the truth ends once the loss stops falling, close
    to where the whole budget would have taken it; without the rule it spends the budget."""
    synthetic, twin = setup
    truth = synthetic["truth"]
    fit = _fit(synthetic, twin)
    fit.set_initial(perturbed_camera(truth, 0.01, 1.0, np.random.default_rng(3)), fit_aspect=False, given=True)
    loss = fit.level_loss(1, 0.0, fit.regions)
    calls: list[float] = []

    class Counted(SilhouetteLoss):
        def __call__(self, x: np.ndarray) -> float:
            calls.append(super().__call__(x))
            return calls[-1]

    counted = Counted.__new__(Counted)
    counted.__dict__.update(loss.__dict__)
    steps = simplex_steps(fit.model, fit.centre, fit.free)
    ends = {}
    for stall in (None, 60):
        calls.clear()
        x, value = refine_camera(counted, np.zeros(8), fit.free, steps, 900, stall_evals=stall, stall_tolerance=1e-4)
        ends[stall] = (len(calls), value, pose_error(fit.model.calibration(x), truth)[0])
    (spent, full_value, full_error), (stopped, stall_value, stall_error) = ends[None], ends[60]
    assert spent >= 850 and stopped < 0.6 * spent, ends
    assert stall_value <= full_value + 0.002 and stall_error <= full_error + 0.0015, ends  # metres


def test_the_stall_rule_is_checked() -> None:
    for bad in ({"stall_evals": 0}, {"stall_tolerance": -1e-4}):
        with pytest.raises(ValueError, match="stall"):
            RegistrationConfig(**bad)
