"""The real background of one episode, guided by its twin: hints per camera, then segment + inpaint.

What the twin tells the segmenter (robot masks, where the object was grasped, the gripper's track) is
rendered at the recorded state times; registration fits ``time_offset_frames`` (video frame ``t``
shows the robot of state ``t + offset``), so masks and tracks are read at video times here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rebot_lerobot.background.cache import BackgroundCache, BackgroundStage
from rebot_lerobot.background.segment import SegmentHints
from rebot_lerobot.background.twin_guided import TwinGuidedSegmenter
from rebot_lerobot.calibrate.cameras import resolve_cameras
from rebot_lerobot.calibrate.evidence import interpolate_rows
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.replay.twin_render import TwinRender, render_robot_twin


def masks_at_video_times(masks: np.ndarray, time_offset_frames: float) -> np.ndarray:
    """Twin masks ``(T, H, W)`` (at state times) covering the real robot of each video frame.

    Registration fits ``time_offset_frames``: video frame ``t`` shows the robot of state ``t + offset``.
    Between two states the robot lies within the union of their silhouettes, so frame ``t`` gets the
    masks of states ``t + floor(offset)`` and ``t + ceil(offset)`` (clamped to the episode).
    """
    if time_offset_frames == 0:
        return masks
    T = len(masks)
    index = np.arange(T)
    low = np.clip(index + int(np.floor(time_offset_frames)), 0, T - 1)
    high = np.clip(index + int(np.ceil(time_offset_frames)), 0, T - 1)
    return masks[low] | masks[high]


def shift_track(track: np.ndarray, time_offset_frames: float) -> np.ndarray:
    """A per-frame pixel track ``(T, 2)`` at state times, read at video times ``t + offset`` (interpolated)."""
    if time_offset_frames == 0:
        return track
    return interpolate_rows(track, np.arange(len(track)) + time_offset_frames)


def background_hints(calibration: CameraCalibration, twin: TwinRender, camera: str) -> SegmentHints:
    """What the twin tells the segmenter of one camera: robot masks, object prompt, gripper track.

    Masks and track are read at video times (the registration's ``time_offset_frames``); the object
    prompt is the grasp centre projected at the grasp frame, none when that falls outside the frame.
    """
    events = twin.result.plan.events
    shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
    track = shift_track(calibration.project(twin.result.grasp_center_m), shift)
    point = None
    if events.t_grasp is not None and np.isfinite(track[events.t_grasp]).all():
        u, v = (float(c) for c in track[events.t_grasp])
        # A grasp out of this camera's view prompts nothing here; the other evidence still applies.
        if 0 <= u <= calibration.width - 1 and 0 <= v <= calibration.height - 1:
            point = (u, v)
    return SegmentHints(
        robot_masks=masks_at_video_times(twin.robot_masks[camera], shift),
        object_point=point,
        object_frame=events.t_grasp or 0,
        grasp_frame=events.t_grasp,
        release_frame=events.t_release,
        gripper_track=track,
    )


def compute_backgrounds(
    episode: Episode,
    real: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    twin: Callable[[], TwinRender],
    cache_dir: Path | None,
) -> dict[str, np.ndarray]:
    """The real background per camera (robot and original object removed), cached per episode.

    Args:
        episode: The source episode (its id keys the cache).
        real: Camera -> ``(T, H, W, 3)`` uint8 real frames.
        cameras: Camera -> calibration at the frames' size.
        twin: Renders the robot-only twin (:func:`~rebot_lerobot.replay.twin_render.render_robot_twin`):
            called once, and only when a background is not in the cache.
        cache_dir: Background cache folder, or None for no cache.

    Returns:
        Camera -> ``(T, H, W, 3)`` uint8 background.
    """
    stage = BackgroundStage(segmenter=TwinGuidedSegmenter(), cache=BackgroundCache(cache_dir) if cache_dir else None)
    rendered = functools.cache(twin)
    return {
        name: stage.run(
            frames, episode.episode_id, name, lambda name=name: background_hints(cameras[name], rendered(), name)
        ).background
        for name, frames in real.items()
    }


def twin_guidance(
    episode: Episode, camera: str, calibration: str | None, cache_dir: Path | None = None
) -> SegmentHints | None:
    """Segmentation hints from the robot-only twin for one camera, or None when it has no calibration."""
    cameras = resolve_cameras(episode, calibration, cache_dir)
    if camera not in cameras:
        return None
    twin = render_robot_twin(episode, {camera: cameras[camera]}, "state")
    return background_hints(cameras[camera], twin, camera)
