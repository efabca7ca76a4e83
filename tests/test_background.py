"""Background stage: segmentation, temporal inpainting, cache and CLI on small synthetic videos.

One test runs on the real Bridge video in ``../shared`` (downscaled) and skips when it is absent.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from rebot_lerobot.background import (
    BackgroundCache,
    BackgroundError,
    BackgroundStage,
    CacheKey,
    MovingForegroundSegmenter,
    ObjectPointSegmenter,
    OpenCVInpainter,
    ProPainterInpainter,
    SAM2Segmenter,
    SegmentHints,
    TemporalInpainter,
    TwinGuidedSegmenter,
)
from rebot_lerobot.background.__main__ import main as cli_main
from rebot_lerobot.background.arrays import fit_channel_affine
from rebot_lerobot.background.cache import params_hash
from rebot_lerobot.background.masks import add_seen_elsewhere, hysteresis
from rebot_lerobot.frames import VideoFileFrames
from tests.helpers import psnr, write_video

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
H, W, T = 48, 64, 20
SQUARE = 12


def textured_background(height: int = H, width: int = W, seed: int = 0) -> np.ndarray:
    """``(H, W, 3)`` uint8: smooth random texture over a colour gradient (a table-like surface)."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.uniform(0, 255, (height, width, 3)).astype(np.float32), (0, 0), 1.5)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    gradient = np.stack([80 + 100 * xx / width, 60 + 80 * yy / height, np.full_like(xx, 90)], axis=-1)
    return np.clip(0.5 * gradient + 0.5 * noise, 0, 255).astype(np.uint8)


def square_video(
    num_frames: int = T, noise: float = 0.0, exposure: bool = False, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A dark square sliding over a textured static background.

    Returns:
        ``(frames (T, H, W, 3) uint8, square masks (T, H, W) bool, true background (T, H, W, 3) uint8)``;
        with ``exposure`` the whole image brightens and darkens slowly (auto-exposure).
    """
    rng = np.random.default_rng(seed + 1)
    background = textured_background(seed=seed).astype(np.float32)
    frames, masks, truths = [], [], []
    for t in range(num_frames):
        gain = 1.0 + (0.1 * np.sin(2 * np.pi * t / num_frames) if exposure else 0.0)
        truth = background * gain
        frame = truth.copy()
        x = int((W - SQUARE) * t / max(1, num_frames - 1))
        y = H // 3
        frame[y : y + SQUARE, x : x + SQUARE] = (30, 30, 35)
        mask = np.zeros((H, W), dtype=bool)
        mask[y : y + SQUARE, x : x + SQUARE] = True
        if noise:
            frame += rng.normal(0, noise, frame.shape)
            truth = truth + rng.normal(0, noise, truth.shape)
        frames.append(np.clip(np.round(frame), 0, 255).astype(np.uint8))
        truths.append(np.clip(np.round(truth), 0, 255).astype(np.uint8))
        masks.append(mask)
    return np.stack(frames), np.stack(masks), np.stack(truths)


def masked_psnr(result: np.ndarray, truth: np.ndarray, masks: np.ndarray) -> float:
    """PSNR (dB) over all masked pixels of all frames."""
    return psnr(result[masks], truth[masks])


# --------------------------------------------------------------------------------------------------
# (a) moving square: masks and recovered background
# --------------------------------------------------------------------------------------------------


def test_moving_square_is_segmented_and_removed() -> None:
    frames, square, truth = square_video()
    masks = MovingForegroundSegmenter().segment(frames)
    assert masks.shape == square.shape and masks.dtype == bool
    assert masks[square].mean() > 0.98, "the square must be covered"
    assert masks[~square].mean() < 0.1, "the background must stay mostly unmasked"
    result = TemporalInpainter().inpaint(frames, masks)
    assert result.background.shape == frames.shape and result.background.dtype == np.uint8
    assert masked_psnr(result.background, truth, masks) > 35.0
    assert not result.spatial_fill_used
    assert result.never_seen_fraction.max() == 0.0


def test_robot_parked_most_of_the_video_is_still_removed() -> None:
    """The robot stands still over one place in 60 % of the frames: the mode there is the robot (a ghost)."""
    background = textured_background(seed=3)
    frames, truth_masks = [], []
    for t in range(T):
        frame = background.copy()
        mask = np.zeros((H, W), dtype=bool)
        x, y = (int(4 + 3 * t), 6) if t < 8 else (40, 20)  # moves for 8 frames, then parks for 12
        frame[y : y + SQUARE, x : x + SQUARE] = (20, 20, 25)
        mask[y : y + SQUARE, x : x + SQUARE] = True
        frames.append(frame)
        truth_masks.append(mask)
    frames_array, truth = np.stack(frames), np.stack(truth_masks)
    masks = MovingForegroundSegmenter().segment(frames_array)
    assert masks[truth].mean() > 0.95, "the parked robot must be segmented"
    result = TemporalInpainter().inpaint(frames_array, masks)
    expected = np.broadcast_to(background, frames_array.shape)
    assert masked_psnr(result.background, expected, truth) > 35.0


def test_one_blurred_frame_does_not_turn_static_scenery_into_foreground() -> None:
    """A shaken, blurred frame has weaker edges than the model everywhere: that is no ghost.

    Seen on Bridge episode 3 (frame 6): the model patched from that one frame flagged an object resting
    at the image corner in every other frame.
    """
    frames, robot, _ = square_video(num_frames=20)
    frames = frames.copy()
    frames[:, 34:48, 0:14] = (230, 200, 40)  # a static object with sharp edges at the corner
    frames[:, 36:48, 2:12] = (30, 30, 30)
    frames[7] = np.roll(cv2.GaussianBlur(frames[7], (0, 0), 2.0), (1, 1), axis=(0, 1))
    static = np.zeros(frames.shape[:3], dtype=bool)
    static[:, 34:48, 0:14] = True
    static[7] = False
    masks = MovingForegroundSegmenter().segment(frames)
    assert masks[static].mean() < 0.05
    assert masks[robot].mean() > 0.95


def test_moved_object_is_segmented_where_it_rested() -> None:
    """An object at rest, carried away by the robot: its rest place is masked while it is there."""
    background = textured_background(seed=5)
    frames, rest = [], np.zeros((T, H, W), dtype=bool)
    for t in range(T):
        frame = background.copy()
        if t < 6:  # at rest, the robot elsewhere
            frame[30:40, 8:18] = (200, 40, 40)
            rest[t, 30:40, 8:18] = True
            frame[2:14, 44 - 2 * t : 56 - 2 * t] = (25, 25, 25)
        else:  # carried to the right with the gripper
            x = 8 + 3 * (t - 6)
            frame[30 - 10 : 40 - 10, x : x + 10] = (200, 40, 40)
            frame[8:20, x : x + 10] = (25, 25, 25)
        frames.append(frame)
    masks = MovingForegroundSegmenter().segment(np.stack(frames))
    assert masks[rest].mean() > 0.95


# --------------------------------------------------------------------------------------------------
# (b), (c) never-seen pixels: spatial fill, flagged
# --------------------------------------------------------------------------------------------------


def test_object_that_never_moves_is_filled_spatially_and_flagged() -> None:
    """Documented behaviour: a static object is background to the video-only segmenter; given as a
    known mask (twin or prompt), its pixels are never visible, so they are filled spatially and flagged."""
    frames, _, _ = square_video()
    frames = frames.copy()
    frames[:, 30:40, 40:50] = (220, 200, 40)  # a static object, the same in every frame
    static = np.zeros((T, H, W), dtype=bool)
    static[:, 30:40, 40:50] = True
    alone = MovingForegroundSegmenter().segment(frames)
    assert alone[static].mean() < 0.2, "a never-moving object is part of the video-only background"
    masks = MovingForegroundSegmenter().segment(frames, SegmentHints(robot_masks=static))
    assert masks[static].all()
    result = TemporalInpainter().inpaint(frames, masks)
    assert result.spatial_fill_used
    assert (result.never_seen_fraction > 0).all()
    assert result.never_seen[:, 30:40, 40:50].all()
    summary = result.summary()
    assert summary["spatial_fill_used"] is True and summary["never_seen_fraction_max"] > 0


def test_region_never_visible_is_filled_spatially_without_flicker() -> None:
    frames, square, truth = square_video()
    hole = np.zeros((H, W), dtype=bool)
    hole[4:12, 4:14] = True
    masks = square | hole[None]
    result = TemporalInpainter(gain_correction=False).inpaint(frames, masks)
    assert result.spatial_fill_used
    np.testing.assert_allclose(result.never_seen_fraction, hole.sum() / (H * W))
    assert np.array_equal(result.never_seen, np.broadcast_to(hole, masks.shape))
    # One clean plate: the spatial fill is identical in every frame.
    filled = result.background[:, hole]
    assert np.abs(filled.astype(int) - filled[0].astype(int)).max() == 0
    # Pixels that were visible somewhere are still recovered temporally.
    assert masked_psnr(result.background, truth, square & ~hole[None]) > 35.0


# --------------------------------------------------------------------------------------------------
# (g) temporal stability; exposure following
# --------------------------------------------------------------------------------------------------


def test_filled_region_is_as_stable_as_the_real_background() -> None:
    frames, square, truth = square_video(noise=2.0, exposure=True)
    masks = MovingForegroundSegmenter().segment(frames)
    result = TemporalInpainter().inpaint(frames, masks)
    both = masks[1:] & masks[:-1]
    never = ~masks.any(axis=0)
    out = result.background.astype(np.float32)
    raw = frames.astype(np.float32)
    filled_change = float(np.abs(np.diff(out, axis=0))[both].mean())
    still_change = float(np.abs(np.diff(raw, axis=0))[:, never].mean())
    assert filled_change <= 1.2 * still_change, (filled_change, still_change)
    # The fill follows the exposure: it matches the true (brightened) background.
    assert masked_psnr(result.background, truth, square) > 33.0


def test_baseline_flickers_more_than_temporal() -> None:
    frames, square, truth = square_video(noise=2.0)
    masks = np.stack([cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0 for m in square])
    ours = TemporalInpainter().inpaint(frames, masks)
    baseline = OpenCVInpainter().inpaint(frames, masks)
    assert masked_psnr(ours.background, truth, masks) > masked_psnr(baseline.background, truth, masks)
    assert baseline.spatial_fill_used and not ours.spatial_fill_used


def test_camera_motion_uses_flow_alignment() -> None:
    rng = np.random.default_rng(7)
    big = cv2.GaussianBlur(rng.uniform(0, 255, (H + 8, W + 40, 3)).astype(np.float32), (0, 0), 2.0)
    big = np.clip((big - big.mean()) * 3 + 128, 0, 255).astype(np.uint8)
    frames, masks, truth = [], [], []
    for t in range(12):
        view = big[4 : 4 + H, 2 * t : 2 * t + W].copy()  # the camera pans 2 px per frame
        truth.append(view.copy())
        mask = np.zeros((H, W), dtype=bool)
        x = 4 + 4 * t
        view[16:28, x : x + 10] = (250, 30, 30)
        mask[14:30, x - 2 : x + 12] = True
        frames.append(view)
        masks.append(mask)
    result = TemporalInpainter().inpaint(np.stack(frames), np.stack(masks))
    assert result.camera_moving
    assert masked_psnr(result.background, np.stack(truth), np.stack(masks)) > 28.0


# --------------------------------------------------------------------------------------------------
# Other segmenters and optional backends
# --------------------------------------------------------------------------------------------------


def test_object_point_segmenter_follows_the_gripper_track() -> None:
    background = textured_background(seed=2)
    frames, truth = [], np.zeros((T, H, W), dtype=bool)
    track = np.zeros((T, 2))
    for t in range(T):
        dx = 0 if t < 5 else min(3 * (t - 5), 30)  # rests, is carried, rests again after frame 15
        frame = background.copy()
        frame[20:32, 10 + dx : 22 + dx] = (230, 60, 50)
        truth[t, 20:32, 10 + dx : 22 + dx] = True
        track[t] = (16 + dx, 10)
        frames.append(frame)
    hints = SegmentHints(object_point=(16, 26), object_frame=0, grasp_frame=5, release_frame=15, gripper_track=track)
    masks = ObjectPointSegmenter(margin_px=1).segment(np.stack(frames), hints)
    assert masks[truth].mean() > 0.9
    assert masks[~truth].mean() < 0.05
    with pytest.raises(BackgroundError, match="object_point"):
        ObjectPointSegmenter().segment(np.stack(frames), None)


def test_twin_guided_segmenter_adds_attached_evidence() -> None:
    frames, square, _ = square_video()
    twin = np.zeros_like(square)
    twin[:, H // 3 : H // 3 + SQUARE // 2] = square[:, H // 3 : H // 3 + SQUARE // 2]  # the twin misses half
    masks = TwinGuidedSegmenter(robot_margin_px=1).segment(frames, SegmentHints(robot_masks=twin))
    assert masks[square].mean() > 0.98
    with pytest.raises(BackgroundError, match="robot_masks"):
        TwinGuidedSegmenter().segment(frames)


def test_twin_guided_segmenter_removes_detached_motion_by_default() -> None:
    """A reflection or shadow of the robot away from it is removed; ``keep_detached=False`` keeps it."""
    frames, square, _ = square_video()
    frames = frames.copy()
    blob = np.zeros_like(square)
    for t in range(T):
        x = 4 + t
        blob[t, H - 10 : H - 4, x : x + 6] = True  # a dark patch crossing the bottom, never near the square
    frames[blob] = 20
    twin = square.copy()
    default = TwinGuidedSegmenter(robot_margin_px=1).segment(frames, SegmentHints(robot_masks=twin))
    attached = TwinGuidedSegmenter(robot_margin_px=1, keep_detached=False).segment(
        frames, SegmentHints(robot_masks=twin)
    )
    assert not (cv2.dilate(square.any(axis=0).astype(np.uint8), np.ones((5, 5))) > 0)[blob.any(axis=0)].any()
    assert default[blob].mean() > 0.9
    assert attached[blob].mean() < 0.1
    assert default[square].mean() > 0.98 and attached[square].mean() > 0.98


def test_optional_backends_refuse_without_weights(tmp_path: Path) -> None:
    with pytest.raises(BackgroundError, match="SAM2 backend unavailable"):
        SAM2Segmenter(checkpoint=tmp_path / "missing.pt")
    with pytest.raises(BackgroundError, match="ProPainter backend unavailable"):
        ProPainterInpainter(repo_dir=tmp_path)


def test_bad_shapes_raise_background_error() -> None:
    frames, square, _ = square_video(num_frames=4)
    with pytest.raises(BackgroundError, match="shape"):
        TemporalInpainter().inpaint(frames, square[:, :10])
    with pytest.raises(BackgroundError, match="uint8"):
        MovingForegroundSegmenter().segment(frames.astype(np.float32))


def test_helpers() -> None:
    score = np.zeros((10, 10), dtype=np.float32)
    score[2:5, 2:5] = 5.0
    score[3, 3] = 20.0
    score[7:9, 7:9] = 5.0  # weak and not connected to a strong pixel
    mask = hysteresis(score, 2.0, 10.0)
    assert mask[2:5, 2:5].all() and not mask[7:9, 7:9].any()
    src = np.random.default_rng(0).uniform(0, 200, (20, 20, 3))
    gain, offset = fit_channel_affine(src, src * 1.1 + 5, np.ones((20, 20), bool))
    np.testing.assert_allclose(gain, 1.1, atol=1e-6)
    np.testing.assert_allclose(offset, 5.0, atol=1e-4)


# --------------------------------------------------------------------------------------------------
# (d) cache
# --------------------------------------------------------------------------------------------------


def test_cache_round_trip_and_key(tmp_path: Path) -> None:
    frames, _, _ = square_video(num_frames=8)
    cache = BackgroundCache(tmp_path / "cache")
    stage = BackgroundStage(cache=cache)
    first = stage.run(frames, episode="bridge/episode_3", camera="image_0")
    key = stage.key("bridge/episode_3", "image_0")
    assert cache.has(key)
    assert cache.path(key).parent == tmp_path / "cache" / "bridge" / "episode_3" / "image_0"
    assert not list(cache.path(key).parent.glob("*.tmp")), "no temporary files left"
    again = cache.read(key)
    assert np.array_equal(again.background, first.background)
    assert np.array_equal(again.masks, first.masks)
    assert again.meta["params_hash"] == key.params_hash
    assert stage.run(frames, episode="bridge/episode_3", camera="image_0").meta == again.meta  # from the cache
    with zipfile.ZipFile(cache.path(key)) as archive:  # compressed, not stored (its level is a speed choice)
        members = archive.infolist()
        assert {m.compress_type for m in members} == {zipfile.ZIP_DEFLATED}
        assert sum(m.compress_size for m in members) < sum(m.file_size for m in members)
    # Entries written before the level was set (np.savez_compressed) still read.
    with np.load(cache.path(key)) as data:
        entry = {name: data[name] for name in data.files}
    np.savez_compressed(cache.path(key), **entry)
    assert np.array_equal(cache.read(key).background, first.background) and cache.read(key).meta == again.meta

    other = BackgroundStage(segmenter=MovingForegroundSegmenter(low_threshold=8.0), cache=cache)
    assert other.key("bridge/episode_3", "image_0") != key
    assert params_hash(MovingForegroundSegmenter(), TemporalInpainter(feather_px=1.0)) != key.params_hash
    assert params_hash(MovingForegroundSegmenter(), TemporalInpainter()) == key.params_hash
    with pytest.raises(BackgroundError, match="no cached background"):
        cache.read(CacheKey("bridge/episode_4", "image_0", key.params_hash))


def test_added_pixels_are_kept_only_where_the_fill_can_see_behind_them() -> None:
    masks = np.zeros((3, 4, 4), dtype=bool)
    masks[0, 0, 0] = masks[1, 0, 1] = True
    extra = np.zeros_like(masks)
    extra[:, 2, 2] = True  # covered in every frame by the extra pixels alone: kept visible
    extra[0:2, 3, 3] = True  # visible in frame 2: removed in frames 0 and 1
    extra[1:, 0, 0] = True  # with the segmenter's frame 0, hidden everywhere: kept as the segmenter had it
    out = add_seen_elsewhere(masks, extra)
    assert not out[:, 2, 2].any()
    assert out[:2, 3, 3].all() and not out[2, 3, 3]
    np.testing.assert_array_equal(out[:, 0, 0], masks[:, 0, 0])
    assert out[1, 0, 1]  # the segmenter's own pixels stay


def test_rerun_removes_a_lingering_shadow_and_is_cached(tmp_path: Path) -> None:
    frames, _, truths = square_video(num_frames=12)
    # A shadow that lies on the same patch in 9 of 12 frames: the temporal fill takes it for background.
    shadowed = frames.copy()
    patch = (slice(H - 16, H - 4), slice(8, 28))
    shadowed[:9, patch[0], patch[1]] = (shadowed[:9, patch[0], patch[1]] * 0.6).astype(np.uint8)
    cache = BackgroundCache(tmp_path / "cache")
    stage = BackgroundStage(cache=cache)
    base = stage.run(shadowed, episode="e", camera="c")
    extra = np.zeros(base.masks.shape, dtype=bool)
    extra[:9, patch[0], patch[1]] = True
    calls = []

    def shadow() -> np.ndarray:
        calls.append(1)
        return extra

    clean = stage.rerun(shadowed, base, shadow, "shadow-a", episode="e", camera="c")
    region = np.zeros(base.masks.shape, dtype=bool)
    region[:, patch[0], patch[1]] = True
    before, after = masked_psnr(base.background, truths, region), masked_psnr(clean.background, truths, region)
    assert after > before + 10 and after > 35, (before, after)
    assert clean.masks[:9, patch[0], patch[1]].all() and clean.meta["also_removed"] == "shadow-a"
    assert cache.has(stage.key("e", "c", "shadow-a")) and stage.key("e", "c", "shadow-a") != stage.key("e", "c")
    again = stage.rerun(shadowed, base, shadow, "shadow-a", episode="e", camera="c")
    assert calls == [1] and np.array_equal(again.background, clean.background)  # read back, not computed
    with pytest.raises(BackgroundError, match="extra masks"):
        stage.rerun(shadowed, base, lambda: extra[:5], "shadow-b", episode="e", camera="c")


# --------------------------------------------------------------------------------------------------
# (e), (f) command line
# --------------------------------------------------------------------------------------------------


def test_cli_writes_all_outputs(tmp_path: Path) -> None:
    frames, _, _ = square_video(num_frames=10)
    video = tmp_path / "clip.mp4"
    write_video(video, frames)
    out = tmp_path / "out"
    assert cli_main([str(video), "--out", str(out)]) == 0
    decoded = VideoFileFrames(out / "background.mp4")
    assert len(decoded) == 10 and (decoded.height, decoded.width) == (H, W)
    assert len(list((out / "background").glob("*.png"))) == 10
    masks = sorted((out / "masks").glob("*.png"))
    assert len(masks) == 10
    mask = cv2.imread(str(masks[5]), cv2.IMREAD_GRAYSCALE)
    assert mask.shape == (H, W) and set(np.unique(mask)) <= {0, 255} and (mask == 255).any()
    png = cv2.imread(str(out / "background" / "00005.png"))
    assert png.shape == (H, W, 3)
    meta = json.loads((out / "meta.json").read_text())
    for key in ("params", "never_seen_fraction", "spatial_fill_used", "timings", "frames"):
        assert key in meta
    assert meta["frames"] == 10 and "segment_s" in meta["timings"] and "inpaint_s" in meta["timings"]
    strip = cv2.imread(str(out / "debug_strip.png"))
    assert strip is not None and strip.shape[1] == 3 * W


def test_cli_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(b"this is not a video" * 100)
    assert cli_main([str(corrupt), "--out", str(tmp_path / "o1")]) == 1
    assert "cannot read video" in capsys.readouterr().err
    assert cli_main([str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "o2")]) == 1
    assert "source not found" in capsys.readouterr().err
    empty_dir = tmp_path / "not_a_dataset"
    empty_dir.mkdir()
    assert cli_main([str(empty_dir), "--out", str(tmp_path / "o3")]) == 1
    assert "not a LeRobot dataset" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# Real data
# --------------------------------------------------------------------------------------------------


def test_real_bridge_video_downscaled() -> None:
    folder = SHARED / "data/simplerenv/real_video"
    if not (folder / "bridge_real_1.mp4").is_file():
        pytest.skip(f"shared data not available: {folder} (tests that need ../shared skip without it)")
    full = np.stack(list(VideoFileFrames(folder / "bridge_real_1.mp4")))
    frames = np.stack([cv2.resize(f, (160, 120), interpolation=cv2.INTER_AREA) for f in full])
    plate = cv2.resize(
        cv2.cvtColor(cv2.imread(str(folder / "bridge_real_1_cleanup.png")), cv2.COLOR_BGR2RGB),
        (160, 120),
        interpolation=cv2.INTER_AREA,
    )
    masks = MovingForegroundSegmenter().segment(frames)
    # The plate is frame 0 with the robot painted out: where they differ, the robot is.
    robot0 = np.abs(frames[0].astype(np.float32) - plate.astype(np.float32)).max(axis=-1) > 25
    assert masks[0][robot0].mean() > 0.9
    result = TemporalInpainter().inpaint(frames, masks)
    # Frame 0's robot area is free in the last frames (the robot is at the far left then).
    late = np.median(frames[-10:], axis=0).astype(np.uint8)
    right = np.zeros_like(robot0)
    right[:, 100:] = True
    region = robot0 & right
    assert psnr(result.background[0][region], late[region]) > 25.0


@pytest.mark.robot_models
@pytest.mark.slow
def test_cli_on_a_dataset_is_guided_by_the_twin(tmp_path: Path) -> None:
    """A dataset episode is segmented as the pipeline does it: the replayed twin's masks are removed."""
    from rebot_lerobot.calibrate.cameras import resolve_cameras
    from rebot_lerobot.replay.twin_render import render_robot_twin
    from rebot_lerobot.sample import write_sample_dataset
    from rebot_lerobot.sources.lerobot import LeRobotSource

    dataset = write_sample_dataset(tmp_path / "sample", num_episodes=1)
    episode = LeRobotSource(dataset).load(0)
    camera = next(iter(episode.cameras))
    cameras = resolve_cameras(episode, None)
    robot = render_robot_twin(episode, {camera: cameras[camera]}, "state").robot_masks[camera]
    out_twin, out_video = tmp_path / "twin", tmp_path / "video"
    assert cli_main([str(dataset), "--camera", camera, "--out", str(out_twin)]) == 0
    assert cli_main([str(dataset), "--camera", camera, "--guide", "video", "--out", str(out_video)]) == 0
    assert json.loads((out_twin / "meta.json").read_text())["guide"] == "twin"
    assert json.loads((out_video / "meta.json").read_text())["guide"] == "video"
    masks = np.stack(
        [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) == 255 for p in sorted((out_twin / "masks").glob("*.png"))]
    )
    assert masks.shape == robot.shape
    assert masks[robot].mean() > 0.99  # every rendered robot pixel is removed


def test_the_weighted_mode_is_the_densest_cluster() -> None:
    """Against a direct numpy statement of the rule: each sample's score is the weight within the radius."""
    from rebot_lerobot.background.moving import weighted_mode

    rng = np.random.default_rng(5)
    count, pixels, radius = 12, 300, 6.0
    samples = rng.normal(50, 3, (count, pixels, 3)).astype(np.float32)
    samples[: count // 3] += 40  # a third of the samples elsewhere (the robot passing)
    weights = (rng.uniform(size=(count, pixels)) * (rng.uniform(size=(count, pixels)) > 0.2)).astype(np.float32)
    weights[:, 0] = 0  # a pixel no sample shows
    members, has_any = weighted_mode(samples, weights, radius)
    d2 = np.square(samples[:, None] - samples[None, :]).sum(axis=-1)  # (N, N, P)
    near = d2 < np.float32(radius**2)
    score = np.where(weights > 0, (near * weights[None]).sum(axis=1), -1.0)
    best = score.argmax(axis=0)
    expected = np.where(near[best, :, np.arange(pixels)].T, weights, 0.0)
    assert not has_any[0] and has_any[1:].all()
    np.testing.assert_allclose(members, expected, atol=1e-6)
    # The background cluster (two thirds of the samples) wins where its weight does.
    assert (members[count // 3 :].sum(axis=0) > members[: count // 3].sum(axis=0)).mean() > 0.8
