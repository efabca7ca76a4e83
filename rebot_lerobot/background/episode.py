"""The real background of one episode, guided by its twin: hints per camera, then segment + inpaint.

What the twin tells the segmenter (robot masks, where the object was grasped, the gripper's track) is
rendered at the recorded state times; registration fits ``time_offset_frames`` (video frame ``t``
shows the robot of state ``t + offset``), so masks and tracks are read at video times here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.cache import BackgroundCache, BackgroundStage, CachedBackground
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


@dataclass(frozen=True)
class RealShadow:
    """The real robot's cast shadow in one camera's video, as the twin casts it from the fitted light.

    Attributes:
        masks: ``(T, H, W)`` bool where it may lie (widened: the light and the camera are fitted).
        shading: Per frame, ``((x0, y0, x1, y1), (y1 - y0, x1 - x0) float32)``: what the shadow multiplies
            the table's light by over the box it darkens (1 = lit, elsewhere too), or None for no shadow.
            Boxes, not whole frames: a float per pixel and frame would outweigh the video.
    """

    masks: np.ndarray
    shading: Sequence[tuple[tuple[int, int, int, int], np.ndarray] | None]

    def __post_init__(self) -> None:
        if len(self.shading) != len(self.masks):
            raise BackgroundError(f"shadow: {len(self.shading)} shading boxes for {len(self.masks)} masks")

    def relit(self, frames: np.ndarray) -> np.ndarray:
        """``frames`` ``(T, H, W, 3)`` uint8 with the shadow's darkening undone."""
        out = np.array(frames, dtype=np.uint8, copy=True)
        for t, box in enumerate(self.shading):
            if box is None:
                continue
            (x0, y0, x1, y1), patch = box
            lit = frames[t, y0:y1, x0:x1].astype(np.float32) / np.maximum(patch, 0.05)[..., None]
            out[t, y0:y1, x0:x1] = np.clip(np.round(lit), 0, 255).astype(np.uint8)
        return out


def episode_stage(cache_dir: Path | None) -> BackgroundStage:
    """The pipeline's background stage (twin-guided segmentation, temporal inpainting), cached in ``cache_dir``."""
    return BackgroundStage(segmenter=TwinGuidedSegmenter(), cache=BackgroundCache(cache_dir) if cache_dir else None)


def compute_backgrounds(
    episode: Episode,
    real: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    twin: Callable[[], TwinRender],
    cache_dir: Path | None,
) -> dict[str, CachedBackground]:
    """The real background per camera (robot and original object removed), cached per episode.

    Args:
        episode: The source episode (its id keys the cache).
        real: Camera -> ``(T, H, W, 3)`` uint8 real frames.
        cameras: Camera -> calibration at the frames' size.
        twin: Renders the robot-only twin (:func:`~rebot_lerobot.replay.twin_render.render_robot_twin`):
            called once, and only when a background is not in the cache.
        cache_dir: Background cache folder, or None for no cache.

    Returns:
        Camera -> background (``.background`` ``(T, H, W, 3)`` uint8) and the removed pixels.
    """
    stage = episode_stage(cache_dir)
    rendered = functools.cache(twin)
    return {
        name: stage.run(
            frames, episode.episode_id, name, lambda name=name: background_hints(cameras[name], rendered(), name)
        )
        for name, frames in real.items()
    }


def remove_cast_shadows(
    episode: Episode,
    real: dict[str, np.ndarray],
    backgrounds: dict[str, CachedBackground],
    shadows: Callable[[], dict[str, RealShadow]],
    shadow_cameras: Collection[str],
    tag: str,
    cache_dir: Path | None,
) -> dict[str, CachedBackground]:
    """The backgrounds with the real robot's cast shadow removed as well.

    The segmenter removes what moves with the robot; its shadow on the table moves too but lies outside
    the robot, and where it stays for most of the video the temporal fill keeps it (a dark patch beside
    which the synthetic robot's own shadow is then drawn). With the scene's light fitted, the twin's shadow
    says where the real one fell and how dark it is: the frames are relit there (divided by the shadow's
    shading) and those pixels inpainted from the frames where they are lit; where no frame shows them lit,
    the relit pixels stay. Lab WidowX episode 1 (640x480, ad-hoc): 26.1 -> 32.0 dB against the true
    background; masking alone 26.1, relighting alone 32.0.

    Args:
        episode: The source episode (its id keys the cache).
        real: Camera -> ``(T, H, W, 3)`` uint8 real frames.
        backgrounds: Camera -> its background from :func:`compute_backgrounds`.
        shadows: Makes camera -> its shadow for ``shadow_cameras`` (called once, and only when one of their
            backgrounds is not in the cache).
        shadow_cameras: The cameras the light casts a shadow in; the others keep their background.
        tag: Identifies the shadows (the light they come from) in the cache key.
        cache_dir: Background cache folder, or None for no cache.
    """
    stage = episode_stage(cache_dir)
    made = functools.cache(shadows)
    out = dict(backgrounds)
    for name in (n for n in backgrounds if n in shadow_cameras):
        out[name] = stage.rerun(
            lambda name=name: made()[name].relit(real[name]), backgrounds[name], lambda name=name: made()[name].masks,
            tag, episode.episode_id, name,
        )  # fmt: skip
    return out


def twin_guidance(
    episode: Episode, camera: str, calibration: str | None, cache_dir: Path | None = None
) -> SegmentHints | None:
    """Segmentation hints from the robot-only twin for one camera, or None when it has no calibration."""
    cameras = resolve_cameras(episode, calibration, cache_dir)
    if camera not in cameras:
        return None
    twin = render_robot_twin(episode, {camera: cameras[camera]}, "state")
    return background_hints(cameras[camera], twin, camera)
