"""The segmenter interface: what a segmenter is given (:class:`SegmentHints`) and what it returns.

A segmenter turns a video ``(T, H, W, 3)`` uint8 RGB into masks ``(T, H, W)`` bool, ``True`` where a
pixel must be removed (robot, manipulated object, their shadows and soft edges). Implementations:

* :class:`~rebot_lerobot.background.moving.MovingForegroundSegmenter` needs nothing but the video (static
  camera): a robust per-pixel background model, hysteresis, shadows, ghost repair, iterated.
* :class:`~rebot_lerobot.background.twin_guided.TwinGuidedSegmenter` starts from robot masks rendered from
  the digital twin and adds image evidence attached to them (cables, shadows, twin misalignment).
* :class:`~rebot_lerobot.background.object_point.ObjectPointSegmenter` GrabCut-segments one object from a
  prompt point and follows it.
* :class:`~rebot_lerobot.background.sam2_segmenter.SAM2Segmenter` wraps SAM2's video predictor when the
  package and a local checkpoint exist.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rebot_lerobot.background.arrays import VideoLike


@dataclass
class SegmentHints:
    """Optional knowledge that helps a segmenter; every field may be left ``None``.

    Attributes:
        robot_masks: ``(T, H, W)`` bool robot silhouettes rendered from the digital twin, ``True`` = robot.
        object_point: ``(u, v)`` pixel (column, row) on the manipulated object in frame ``object_frame``.
        object_frame: Frame index of ``object_point`` (usually the grasp frame).
        grasp_frame: First frame in which the object moves with the gripper.
        release_frame: Last frame in which the object moves with the gripper.
        gripper_track: ``(T, 2)`` gripper position ``(u, v)`` in pixels per frame (twin projection); when
            given, a grasped object is moved with it instead of being tracked by template matching.
        robot_points: ``(u, v)`` pixels on the robot in frame ``object_frame`` (prompts for SAM2).
    """

    robot_masks: np.ndarray | None = None
    object_point: tuple[float, float] | None = None
    object_frame: int = 0
    grasp_frame: int | None = None
    release_frame: int | None = None
    gripper_track: np.ndarray | None = None
    robot_points: Sequence[tuple[float, float]] | None = None


@runtime_checkable
class Segmenter(Protocol):
    """Finds the pixels to remove in every frame of a video."""

    def segment(self, frames: VideoLike, hints: SegmentHints | None = None) -> np.ndarray:
        """Masks of what to remove.

        Args:
            frames: ``(T, H, W, 3)`` uint8 RGB frames.
            hints: Optional extra knowledge (twin masks, object prompt).

        Returns:
            ``(T, H, W)`` bool, ``True`` = remove.
        """
        ...

    def params(self) -> dict[str, Any]:
        """JSON-serialisable parameters; part of the background cache key."""
        ...
