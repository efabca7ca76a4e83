"""Twin-guided segmentation: robot masks rendered from the digital twin plus the image evidence around them.

:class:`TwinGuidedSegmenter` is the default segmenter of the pipeline when a twin render exists.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.arrays import VideoLike, as_video, check_masks, params_of
from rebot_lerobot.background.masks import dilate_masks
from rebot_lerobot.background.moving import MovingForegroundSegmenter
from rebot_lerobot.background.object_point import ObjectPointSegmenter
from rebot_lerobot.background.segment import SegmentHints


@dataclass
class TwinGuidedSegmenter:
    """Rendered robot masks, widened, plus the image evidence attached to them.

    The rendered masks are dilated by ``robot_margin_px`` (calibration error, motion blur) and excluded
    from the background model of the image-evidence segmenter; evidence components that touch the robot
    (cables, shadows, the robot where the twin misses it) or the prompted object are added, and by
    default so is detached evidence: on the shared Bridge episodes it is a shiny pot that mirrors the
    black robot, exposure and shadow changes, and things moving at the image border. None of it belongs
    in the background the sim robot is composited on; it is filled from frames where the scene is
    visible (a person walking by too).

    Attributes:
        robot_margin_px: Dilation of the rendered robot masks, pixels.
        keep_detached: Also remove evidence components that touch neither robot nor object (default);
            False keeps only the attached ones (less to inpaint, but reflections and shadows remain).
        evidence: Video-only segmenter giving the image evidence.
        objects: Segmenter for the prompted object (used when ``hints.object_point`` is set).
    """

    robot_margin_px: int = 6
    keep_detached: bool = True
    evidence: MovingForegroundSegmenter = field(default_factory=MovingForegroundSegmenter)
    objects: ObjectPointSegmenter = field(default_factory=ObjectPointSegmenter)

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return params_of(self)

    def segment(self, frames: VideoLike, hints: SegmentHints | None = None) -> np.ndarray:
        """``(T, H, W)`` bool masks.

        Raises:
            BackgroundError: ``hints.robot_masks`` missing or of the wrong shape.
        """
        video = as_video(frames)
        if hints is None or hints.robot_masks is None:
            raise BackgroundError("TwinGuidedSegmenter needs hints.robot_masks (T, H, W) rendered from the twin")
        robot = dilate_masks(check_masks(hints.robot_masks, video, "robot_masks"), self.robot_margin_px)
        evidence = self.evidence.segment(video, SegmentHints(robot_masks=robot))
        anchor = robot.copy()
        if hints.object_point is not None:
            anchor |= self.objects.segment(video, hints)
        if self.keep_detached:
            return evidence | anchor
        out = anchor.copy()
        for t in range(video.shape[0]):
            count, labels = cv2.connectedComponents(evidence[t].astype(np.uint8), connectivity=8)
            touching = np.zeros(count, dtype=bool)
            touching[np.unique(labels[anchor[t]])] = True
            touching[0] = False
            out[t] |= touching[labels]
        return out
