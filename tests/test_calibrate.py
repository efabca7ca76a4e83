"""Twin-to-video registration: silhouettes, gripper tracking, PnP, time offset, camera.json, failures.

The end-to-end test renders a twin video from a KNOWN camera (SimplerEnv's Bridge camera, perturbed)
with a scripted WidowX pick-and-place, one frame behind the states, and registers it back from the
preset. Everything is at 320x240 or below to keep the suite fast.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import rebot_lerobot.calibrate.fit as fit_module
from rebot_lerobot.calibrate import (
    CalibrationError,
    CameraModel,
    RegionConfig,
    RegistrationConfig,
    RobotSilhouette,
    evaluate,
    fit_camera_to_tip,
    rasterize,
    register,
    render_robot,
    track_gripper,
)
from rebot_lerobot.calibrate.__main__ import main as calibrate_main
from rebot_lerobot.calibrate.pnp import rotation_matrix
from rebot_lerobot.calibrate.view_search import ViewSearchResult
from rebot_lerobot.camera import CameraCalibration, perturbed_camera, pose_error
from rebot_lerobot.episode import Episode
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.controller import track_states
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.twin.camera import camera_preset
from rebot_lerobot.twin.robots import RobotError
from rebot_lerobot.twin.scene import Scene, SceneConfig
from tests.helpers import write_video

WIDTH, HEIGHT = 320, 240
TRUE_SHIFT = 1.0
"""The synthetic video shows at frame t the robot of state t + 1."""


def _perturbed(camera: CameraCalibration) -> CameraCalibration:
    """The preset turned by 1.5 deg, moved by 2 cm and with a 3 % longer focal length."""
    model = CameraModel(camera)
    x = np.array([0.012, -0.02, 0.01, 0.015, -0.01, 0.008, 0.03, 0.0])
    return model.calibration(x)


def _textured_background(seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.integers(150, 230, size=(HEIGHT // 16, WIDTH // 16, 3)).astype(np.uint8)
    import cv2

    return cv2.resize(coarse, (WIDTH, HEIGHT), interpolation=cv2.INTER_CUBIC)


@pytest.fixture(scope="module")
def synthetic() -> dict[str, object]:
    """A scripted episode, the known camera and a twin video of it (robot over a textured background)."""
    try:
        return make_synthetic()
    except RobotError as exc:  # no ../shared/menagerie and no internet to fetch the WidowX model
        pytest.skip(f"robot model not available: {exc}")


def make_synthetic(recorded: Episode | None = None, truth: CameraCalibration | None = None) -> dict[str, object]:
    """What :func:`synthetic` holds (a plain function so benchmarks and other tests can call it).

    Args:
        recorded: The episode whose states pose the twin (default: the scripted pick-and-place).
        truth: The camera that films it (default: the preset turned, moved and zoomed by :func:`_perturbed`).
    """
    recorded = recorded if recorded is not None else scripted_pick_place()
    truth = truth if truth is not None else _perturbed(camera_preset("simplerenv_bridge").scaled(WIDTH, HEIGHT))
    scene = Scene(SceneConfig("widowx_250s", table_height_m=-10.0))
    qpos = track_states(scene, recorded).qpos
    silhouette = RobotSilhouette(scene)
    times = np.clip(np.arange(recorded.length) + TRUE_SHIFT, 0, recorded.length - 1)
    shifted = np.stack([np.interp(times, np.arange(recorded.length), q) for q in qpos.T], axis=1)
    gripper = np.interp(times, np.arange(recorded.length), recorded.gripper)
    masks, rgb = render_robot("widowx_250s", truth, shifted, gripper, silhouette, rgb=True)
    assert rgb is not None
    background = _textured_background()
    video = np.where(masks[..., None], rgb, background[None]).astype(np.uint8)
    episode = replace_frames(recorded, video)
    return {"episode": episode, "truth": truth, "video": video, "masks": masks, "scene": scene, "qpos": qpos}


def replace_frames(episode: Episode, video: np.ndarray, episode_id: str | None = None) -> Episode:
    """The episode with its camera frames replaced by ``video`` and no calibration."""
    return dataclasses.replace(
        episode,
        episode_id=episode_id or episode.episode_id,
        cameras={"image_0": ArrayFrames(video)},
        calibration={},
        warnings=[],
    )


FAST = RegistrationConfig(
    evals=(250, 300, 300),
    loss_frames=10,
    time_offsets=(-1.0, 0.0, 1.0, 2.0),
    # The twin renders a grey robot: the real WidowX's black appearance gate does not apply.
    region=RegionConfig(use_appearance=False),
)


def test_silhouette_rasteriser_matches_mujoco(synthetic: dict[str, object]) -> None:
    scene = synthetic["scene"]
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    silhouette = RobotSilhouette(scene)
    frames = np.array([0, 10, 20, 30])
    qpos = np.asarray(synthetic["qpos"])[frames]
    posed = silhouette.pose(qpos, episode.gripper[frames])
    raster = rasterize(posed, truth.K, np.linalg.inv(truth.T_world_from_camera), WIDTH, HEIGHT)
    exact, _ = render_robot("widowx_250s", truth, qpos, episode.gripper[frames], silhouette)
    iou = (raster & exact).sum() / (raster | exact).sum()
    assert iou > 0.9
    assert (exact & ~raster).sum() < 0.02 * exact.sum()  # convex pieces contain the mesh


def test_windowed_rasteriser_and_sparse_dilation_are_exact(synthetic: dict[str, object]) -> None:
    """The fast paths draw and dilate exactly the pixels of the full-image ones (the fit depends on it)."""
    import cv2

    from rebot_lerobot.calibrate.framewise import dilate_sparse
    from rebot_lerobot.calibrate.silhouette import rasterize_window

    scene = synthetic["scene"]
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    silhouette = RobotSilhouette(scene)
    frames = np.arange(0, episode.length, 7)
    posed = silhouette.pose(np.asarray(synthetic["qpos"])[frames], episode.gripper[frames])
    model = CameraModel(truth)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (39, 39))
    for x in (np.zeros(8), np.array([0.05, -0.1, 0.02, 0.08, 0.0, -0.05, 0.1, 0.0])):
        K, T = model.matrices(x)
        window, (x0, y0, x1, y1) = rasterize_window(posed, K, T, WIDTH, HEIGHT)
        full = rasterize(posed, K, T, WIDTH, HEIGHT)
        assert full.any()
        assert np.array_equal(full[:, y0:y1, x0:x1], window == 1)
        assert full.sum() == window.sum()  # nothing outside the window
        assert 0 <= x0 < x1 <= WIDTH and 0 <= y0 < y1 <= HEIGHT
        for mask in full:
            assert np.array_equal(dilate_sparse(mask, kernel), cv2.dilate(mask.astype(np.uint8), kernel) > 0)


def test_silhouette_loss_leaves_out_the_robot_parts_that_never_move(synthetic: dict[str, object]) -> None:
    """Moving foreground cannot see the base: scored there, the true camera looks wrong."""
    from rebot_lerobot.calibrate.loss import SilhouetteLoss
    from rebot_lerobot.twin.camera import look_at_camera

    episode: Episode = synthetic["episode"]
    silhouette = RobotSilhouette(synthetic["scene"])
    qpos = np.asarray(synthetic["qpos"])
    # From the side, at the base's height: the base and shoulder are in view in every frame.
    side = look_at_camera(np.array([0.15, -0.55, 0.25]), np.array([0.15, 0.0, 0.1]), WIDTH, HEIGHT, 70.0)
    masks, _ = render_robot("widowx_250s", side, qpos, episode.gripper, silhouette)
    static = masks.mean(axis=0) >= 0.95
    assert static.sum() > 0.01 * static.size
    region = masks & ~static  # what a moving-foreground region sees of the true twin
    posed = [silhouette.pose(qpos, episode.gripper)]
    model = CameraModel(side)
    scoring_all = SilhouetteLoss(model, posed, [region], 160)
    leaving_out_static = SilhouetteLoss(model, posed, [region], 160, static_fraction=0.9)
    truth, moved = np.zeros(8), np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.03, 0.0, 0.0])  # along the optical axis
    # The convex pieces are not the meshes, and parts that rarely move count: not exactly 0.
    assert leaving_out_static(truth) < 0.2
    assert scoring_all(truth) > 2 * leaving_out_static(truth)
    assert leaving_out_static(truth) < leaving_out_static(moved)


def test_gripper_tracker_recovers_a_shift(synthetic: dict[str, object]) -> None:
    scene = synthetic["scene"]
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    silhouette = RobotSilhouette(scene)
    frames = np.arange(0, 32, 4)
    posed = silhouette.pose(np.asarray(synthetic["qpos"])[frames], episode.gripper[frames])
    T = np.linalg.inv(truth.T_world_from_camera)
    robot = rasterize(posed, truth.K, T, WIDTH, HEIGHT)
    gripper = rasterize(posed, truth.K, T, WIDTH, HEIGHT, pieces=silhouette.gripper_pieces)
    shift = np.array([6, -4])
    region = np.roll(robot, (shift[1], shift[0]), axis=(1, 2))
    region[:, 200:215, 20:40] = True  # a distant blob does not attract the tracker
    prior = truth.project(posed.tcp)
    track = track_gripper(region, gripper, robot, prior)
    assert track.valid.sum() >= len(frames) - 1
    error = np.linalg.norm(track.uv[track.valid] - (prior[track.valid] + shift), axis=1)
    assert np.median(error) < 0.6
    empty = track_gripper(np.zeros_like(region), gripper, robot, prior)
    assert not empty.valid.any() and all(reason.startswith("weak match") for reason in empty.reason)


def test_pnp_recovers_camera_despite_outliers() -> None:
    rng = np.random.default_rng(0)
    truth = camera_preset("simplerenv_bridge")
    T = 60
    ee = rng.uniform([0.15, -0.2, 0.02], [0.45, 0.2, 0.25], size=(T, 3))
    rotations = np.stack([rotation_matrix(rng.normal(0, 0.3, 3)) for _ in range(T)])
    tip = np.array([0.0, 0.0, 0.02])
    true_offset = np.array([0.004, -0.003, 0.005])
    uv = truth.project(ee + np.einsum("tij,j->ti", rotations, tip + true_offset)) + rng.normal(0, 0.5, (T, 2))
    outliers = rng.random(T) < 0.25
    uv[outliers] += rng.uniform(-80, 80, size=(outliers.sum(), 2))
    start = CameraModel(truth).calibration(np.array([0.04, -0.03, 0.02, 0.04, -0.03, 0.03, 0.05, 0.0]))
    model = CameraModel(start)
    fit = fit_camera_to_tip(model, np.zeros(8), ee, rotations, tip, uv, np.ones(T, dtype=bool), inlier_px=6.0)
    found = model.calibration(fit.x)
    assert np.linalg.norm(found.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3]) < 0.005
    delta = found.T_world_from_camera[:3, :3].T @ truth.T_world_from_camera[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(delta) - 1) / 2, -1, 1))) < 0.3
    assert abs(found.K[0, 0] / truth.K[0, 0] - 1) < 0.01
    assert np.abs(fit.offset_m - true_offset).max() < 0.003
    assert not fit.inliers[outliers].any() and fit.inliers[~outliers].mean() > 0.95
    assert fit.median_px < 1.5


def test_registration_recovers_known_camera_and_time_offset(synthetic: dict[str, object], tmp_path: Path) -> None:
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    result = register(episode, "image_0", init="simplerenv_bridge", config=FAST, cache_dir=tmp_path / "cache")
    found = result.calibration
    position_error = np.linalg.norm(found.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3])
    delta = found.T_world_from_camera[:3, :3].T @ truth.T_world_from_camera[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(delta) - 1) / 2, -1, 1)))
    initial_error = np.linalg.norm(result.initial.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3])
    assert initial_error > 0.015  # the start really is off
    assert position_error < 0.01, position_error
    assert angle < 1.0, angle
    assert found.extra["time_offset_frames"] == TRUE_SHIFT
    assert result.silhouette_iou > 0.9 and result.silhouette_iou > result.initial_iou
    assert result.reprojection_px_median < 2.0 < result.initial_reprojection_px_median
    assert result.confident and found.extra["confident"] is True

    # camera.json round trip keeps the quality figures
    path = tmp_path / "camera.json"
    found.save(path)
    loaded = CameraCalibration.load(path)
    np.testing.assert_allclose(loaded.K, found.K)
    np.testing.assert_allclose(loaded.T_world_from_camera, found.T_world_from_camera)
    for key in ("ee_offset_m", "time_offset_frames", "silhouette_iou", "reprojection_px_median", "confident",
                "method", "init"):  # fmt: skip
        assert loaded.extra[key] == json.loads(json.dumps(found.extra[key]))
    assert len(loaded.extra["ee_offset_m"]) == 3 and loaded.extra["init"] == "simplerenv_bridge"

    # the second call is answered from the cache
    again = register(episode, "image_0", init="simplerenv_bridge", config=FAST, cache_dir=tmp_path / "cache")
    assert again.cached and again.silhouette_iou == pytest.approx(result.silhouette_iou, abs=1e-4)
    np.testing.assert_allclose(again.calibration.T_world_from_camera, found.T_world_from_camera)


def test_a_start_that_ends_unconfident_falls_back_to_the_other(
    synthetic: dict[str, object], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The view search's candidate is made a wrong camera that wins the coarse comparison (no track is
    # trusted: the threshold is 0), as Bridge episode 3's wrong basin did from a moved preset. Its fit
    # ends not confident; the preset's start must then be fitted too and its confident result kept.
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    wrong = perturbed_camera(truth, 0.40, 90.0, np.random.default_rng(7))  # the robot barely in view

    def misleading_search(posed: object, regions: object, start: CameraCalibration, *rest: object) -> ViewSearchResult:
        return ViewSearchResult(start=start, start_loss=0.5, candidates=[(0.1, wrong)], replaced_start=True)

    monkeypatch.setattr(fit_module, "view_search", misleading_search)
    # The search first, as from a start that is not given (a given one is fitted first: next test).
    config = replace(FAST, trusted_track_px_fraction=0.0, search_skip_cm=None)
    result = register(episode, "image_0", init="simplerenv_bridge", config=config, log=True)
    log = capsys.readouterr().out
    assert "continuing from the search" in log
    assert "not confident from the view_search: fitting from the other start" in log
    position_m, rotation_deg, _ = pose_error(result.calibration, truth)
    assert result.confident and position_m < 0.01 and rotation_deg < 1.0, (position_m, rotation_deg)
    assert "view_search" not in result.calibration.extra["method"]


def test_a_given_start_that_ends_confident_nearby_needs_no_view_search(
    synthetic: dict[str, object], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The synthetic camera is the preset 2 cm / 1.5 degrees off: inside the basin, so the preset's own
    # fit ends confident within 5 cm / 5 degrees of it and the wide search never runs. Held to 0.1 cm,
    # the same fit is too far: the search runs, and the start's fit is reused, not repeated.
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    searches, fitted = [], []
    real_search, real_fit = fit_module.view_search, fit_module.LocalFit.fit

    def counted_search(*args: object, **kwargs: object) -> ViewSearchResult:
        searches.append(args)
        return real_search(*args, **kwargs)

    def counted_fit(self: object, start: object, *args: object) -> object:
        fitted.append(start.label)
        return real_fit(self, start, *args)

    monkeypatch.setattr(fit_module, "view_search", counted_search)
    monkeypatch.setattr(fit_module.LocalFit, "fit", counted_fit)
    result = register(episode, "image_0", init="simplerenv_bridge", config=FAST, log=True)
    assert "no view search" in capsys.readouterr().out
    assert searches == [] and fitted == ["start"]
    position_m, rotation_deg, _ = pose_error(result.calibration, truth)
    assert result.confident and position_m < 0.01 and rotation_deg < 1.0, (position_m, rotation_deg)

    with pytest.raises(ValueError, match="search_skip_cm"):
        replace(FAST, search_skip_cm=0.0)
    held = register(episode, "image_0", init="simplerenv_bridge", config=replace(FAST, search_skip_cm=0.1), log=True)
    log = capsys.readouterr().out
    assert "away: view search" in log and len(searches) == 1
    assert fitted.count("start") == 2  # once per registration: the second one's start was not refitted
    assert held.confident


def test_evaluate_scores_a_given_camera_without_moving_it(synthetic: dict[str, object], tmp_path: Path) -> None:
    episode: Episode = synthetic["episode"]
    truth: CameraCalibration = synthetic["truth"]
    timed = CameraCalibration(WIDTH, HEIGHT, truth.K, truth.T_world_from_camera, {"time_offset_frames": TRUE_SHIFT})
    right = evaluate(episode, timed, "image_0", config=FAST, cache_dir=tmp_path)
    np.testing.assert_allclose(right.calibration.T_world_from_camera, truth.T_world_from_camera)
    np.testing.assert_allclose(right.calibration.K, truth.K)
    assert right.calibration.extra["method"] == "evaluate" and right.calibration.extra["time_offset_frames"] == 1.0
    assert right.confident and right.silhouette_iou > 0.9 and right.reprojection_px_median < 2.0
    assert evaluate(episode, timed, "image_0", config=FAST, cache_dir=tmp_path).cached

    # 2 cm and 1 degree away, the same evidence says no.
    model = CameraModel(timed)
    moved = model.calibration(np.array([0.0, 0.017, 0.0, 0.012, -0.012, 0.012, 0.0, 0.0]))
    moved.extra["time_offset_frames"] = TRUE_SHIFT
    wrong = evaluate(episode, moved, "image_0", config=FAST)
    assert not wrong.confident and wrong.silhouette_iou < right.silhouette_iou - 0.1, wrong.silhouette_iou
    with pytest.raises(CalibrationError, match="scale it first"):
        evaluate(episode, truth.scaled(160, 120), "image_0", config=FAST)


def test_mismatched_motion_is_flagged_and_cli_exits_non_zero(synthetic: dict[str, object], tmp_path: Path) -> None:
    # The video of one trajectory with the states of another: no camera explains it.
    video = np.asarray(synthetic["video"])[:, ::2, ::2].copy()
    other = scripted_pick_place(pick_xy_m=(0.24, -0.14), place_xy_m=(0.36, 0.12))
    folder = tmp_path / "samples" / "episode_0"
    folder.mkdir(parents=True)
    length = 20  # enough frames to fit, few enough to be quick
    annotation = {
        "texts": [other.instruction],
        "episode_id": "0",
        "state": other.state[:length].tolist(),
        "action": other.action[: length - 1].tolist(),
        "continuous_gripper_state": other.gripper[:length].tolist(),
    }
    (folder / "annotation.json").write_text(json.dumps(annotation))
    write_video(folder / "rgb.mp4", video[:length])
    out = tmp_path / "out"
    args = [str(tmp_path / "samples"), "--episode", "0", "--out", str(out), "--quiet", "--focal", "hold"]
    code = calibrate_main(args)
    assert code == 2
    saved = CameraCalibration.load(out / "camera.json")
    assert saved.extra["confident"] is False and saved.extra["reasons"]
    # --focal hold: the preset's intrinsics, untouched by the fit.
    np.testing.assert_allclose(saved.K, camera_preset("simplerenv_bridge").scaled(saved.width, saved.height).K)
    assert (out / "overlay.png").stat().st_size > 1000

    # --evaluate scores a given camera (here at twice the frame size: it is scaled) without moving it.
    given = tmp_path / "given.json"
    _perturbed(camera_preset("simplerenv_bridge").scaled(2 * saved.width, 2 * saved.height)).save(given)
    checked_out = tmp_path / "checked"
    code = calibrate_main([*args[:-4], str(checked_out), "--quiet", "--evaluate", str(given)])
    assert code == 2
    checked = CameraCalibration.load(checked_out / "camera.json")
    assert checked.extra["method"] == "evaluate" and checked.extra["confident"] is False
    expected = CameraCalibration.load(given).scaled(saved.width, saved.height)
    np.testing.assert_allclose(checked.T_world_from_camera, expected.T_world_from_camera)
    np.testing.assert_allclose(checked.K, expected.K)


def test_errors_name_the_problem(synthetic: dict[str, object]) -> None:
    episode: Episode = synthetic["episode"]
    with pytest.raises(CalibrationError, match="no camera 'top'"):
        register(episode, "top", config=FAST)
    still = replace_frames(episode, np.repeat(np.asarray(synthetic["video"])[:1], episode.length, axis=0))
    with pytest.raises(CalibrationError, match="moving robot"):
        register(still, "image_0", config=replace(FAST, region=RegionConfig(use_appearance=False)))
    with pytest.raises(CalibrationError, match="unknown initial camera"):
        register(episode, "image_0", init="no_such_preset", config=FAST)


def test_joint_fit_over_episodes_of_one_scene(synthetic: dict[str, object]) -> None:
    episode: Episode = synthetic["episode"]
    video = np.asarray(synthetic["video"])
    second = replace_frames(episode, video, episode_id="scripted/pick_place_again")
    quick = replace(FAST, levels=(80,), evals=(80,), time_offsets=(), loss_frames=8, max_frames=12)
    result = register([episode, second], "image_0", init="simplerenv_bridge", config=quick)
    assert result.episodes == [episode.episode_id, second.episode_id]
    assert len(result.per_episode) == 2 and len(result.twin_masks) == 2
    assert result.per_episode[0]["silhouette_iou"] == pytest.approx(result.per_episode[1]["silhouette_iou"])
    assert result.silhouette_iou > result.initial_iou
    with pytest.raises(CalibrationError, match="share a robot type"):
        register([episode, _droid_like(episode)], "image_0", config=quick)


def _droid_like(episode: Episode) -> Episode:
    """An episode of another robot type (only its type matters: registration refuses to mix)."""
    return Episode(
        episode_id="other",
        cameras=dict(episode.cameras),
        action=np.zeros((episode.length, 8)),
        state=np.zeros((episode.length, 8)),
        gripper=episode.gripper,
        instruction="x",
        fps=episode.fps,
        robot_type="franka_panda_robotiq_2f85",
        provenance=episode.provenance,
    )


def test_colour_refinement_recovers_the_robot_outline() -> None:
    """GrabCut around a shifted twin puts the region on the black robot's edges, not the twin's."""
    from rebot_lerobot.calibrate import refine_robot_region

    background = _textured_background()
    truth = np.zeros((3, HEIGHT, WIDTH), dtype=bool)
    for t in range(3):
        truth[t, 60 + 10 * t : 170 + 10 * t, 120:160] = True  # an arm
        truth[t, 150 + 10 * t : 175 + 10 * t, 100:180] = True  # a gripper
    video = np.where(truth[..., None], np.uint8(12), background[None])
    twin = np.roll(truth, (4, -5), axis=(1, 2))  # calibration error
    motion = truth & (np.arange(WIDTH)[None, None, :] < 140)  # motion evidence found half of it
    refined = refine_robot_region(video, motion, twin, "widowx_250s")

    def iou(a: np.ndarray, b: np.ndarray) -> float:
        return float((a & b).sum() / (a | b).sum())

    assert iou(motion, truth) < 0.6
    assert iou(refined, truth) > 0.95
    assert iou(refined, truth) > iou(twin, truth) + 0.1


def test_unobservable_mask_is_where_the_background_has_the_robots_colour() -> None:
    from rebot_lerobot.calibrate import unobservable_mask

    background = _textured_background()
    background[:40, :80] = 8  # a black panel behind the robot's path
    twin = np.zeros((6, HEIGHT, WIDTH), dtype=bool)
    for t in range(6):
        twin[t, 20:60, 20 + 40 * t : 60 + 40 * t] = True
    video = np.where(twin[..., None], np.uint8(10), background[None])
    void = unobservable_mask(video, twin, "widowx_250s")
    assert void[5:35, 5:75].all()
    assert not void[60:, :].any() and not void[:, 120:].any()


def test_cli_init_auto_starts_from_the_datasets_own_calibration(synthetic: dict[str, object]) -> None:
    """``--init auto`` (the default) takes the episode's own camera (DROID's extrinsics) when it has one."""
    from rebot_lerobot.calibrate.__main__ import initial_camera

    episode: Episode = synthetic["episode"]
    assert initial_camera(episode, None, "auto") == "preset"  # no calibration of its own
    own = _perturbed(synthetic["truth"])
    calibrated = dataclasses.replace(episode, calibration={"image_0": own})
    assert initial_camera(calibrated, None, "auto") is own
    assert initial_camera(calibrated, "image_0", "auto") is own
    assert initial_camera(calibrated, None, "search") == "search"


def test_a_white_panda_from_a_given_camera_is_found_by_its_colour_too() -> None:
    """The lab Panda (white links on a light table) from its 2-3 cm / 1.5-2.5 degree start: the moving
    foreground misses its slow white links, GrabCut around the close twin finds them (the colour
    refinement is on for the Panda only from a given camera, not after a global search or from a guess)."""
    from rebot_lerobot.calibrate.config import refines
    from rebot_lerobot.labscene import PANDA
    from rebot_lerobot.twin.robots import RobotError
    from tests.helpers import lab_scene_episode

    config = RegistrationConfig()
    assert refines(config, PANDA, given_start=True) and not refines(config, PANDA, given_start=False)
    assert refines(config, "widowx_250s", given_start=False)
    try:
        layout, episode, _, _ = lab_scene_episode(PANDA, 1, 0.5, 0)  # 160x96: the lab's render costs ~30 s
    except RobotError as exc:  # no ../shared/menagerie and no internet for the Panda model
        pytest.skip(f"robot model not available: {exc}")
    camera = "exterior_1_left"
    start, truth = layout.initial_cameras[camera], layout.cameras[camera]
    result = register(episode, camera, init=start, config=dataclasses.replace(config, view_search=None))
    position_m, rotation_deg, _ = pose_error(result.calibration, truth)
    assert pose_error(start, truth)[0] > 0.02
    assert result.confident and result.silhouette_iou > 0.85
    assert position_m < 0.01 and rotation_deg < 1.0
