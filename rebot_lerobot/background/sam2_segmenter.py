"""Optional SAM2 backend: :class:`SAM2Segmenter`, SAM2's video predictor with a local checkpoint.

Named ``sam2_segmenter`` (not ``sam2``) so that it can never shadow the ``sam2`` package it imports.
"""

from __future__ import annotations

import importlib.util
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.arrays import VideoLike, as_video, params_of
from rebot_lerobot.background.segment import SegmentHints


@dataclass
class SAM2Segmenter:
    """SAM2 video predictor, prompted with the object point and robot masks/points (optional backend).

    Usable only when the ``sam2`` package is importable and ``checkpoint`` is a local file; nothing is
    ever downloaded. SAM2 is Apache-2.0 licensed. Not exercised by the test suite (no weights here).

    Attributes:
        checkpoint: Local SAM2 checkpoint, e.g. ``sam2.1_hiera_large.pt``.
        model_config: SAM2 model config name matching the checkpoint.
        device: Torch device.

    Raises:
        BackgroundError: On construction, when the package or the checkpoint is missing.
    """

    checkpoint: str | Path
    model_config: str = "configs/sam2.1/sam2.1_hiera_l.yaml"
    device: str = "cuda"

    def __post_init__(self) -> None:
        reason = self.unavailable_reason(self.checkpoint)
        if reason:
            raise BackgroundError(f"SAM2 backend unavailable: {reason}")

    @staticmethod
    def unavailable_reason(checkpoint: str | Path | None) -> str | None:
        """Why SAM2 cannot be used, or ``None`` when it can."""
        if importlib.util.find_spec("sam2") is None:
            return "the 'sam2' package is not installed (pip install from facebookresearch/sam2)"
        if checkpoint is None or not Path(checkpoint).is_file():
            return f"checkpoint {checkpoint} is not a local file (weights are never downloaded)"
        return None

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return params_of(self)

    def segment(self, frames: VideoLike, hints: SegmentHints | None = None) -> np.ndarray:
        """``(T, H, W)`` bool masks of every prompted object (robot and/or manipulated object)."""
        import torch
        from sam2.build_sam import build_sam2_video_predictor

        video = as_video(frames)
        if hints is None or (hints.object_point is None and hints.robot_points is None and hints.robot_masks is None):
            raise BackgroundError("SAM2Segmenter needs a prompt: hints.object_point, robot_points or robot_masks")
        predictor = build_sam2_video_predictor(self.model_config, str(self.checkpoint), device=self.device)
        out = np.zeros(video.shape[:3], dtype=bool)
        with tempfile.TemporaryDirectory() as folder, torch.inference_mode():
            for t, frame in enumerate(video):  # SAM2 reads a folder of numbered JPEG frames
                cv2.imwrite(str(Path(folder) / f"{t:05d}.jpg"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            state = predictor.init_state(video_path=folder)
            k = hints.object_frame
            if hints.object_point is not None:
                points = np.array([hints.object_point], dtype=np.float32)
                predictor.add_new_points_or_box(
                    state, frame_idx=k, obj_id=1, points=points, labels=np.ones(1, np.int32)
                )
            if hints.robot_masks is not None:
                predictor.add_new_mask(state, frame_idx=k, obj_id=2, mask=np.asarray(hints.robot_masks[k], dtype=bool))
            elif hints.robot_points is not None:
                points = np.asarray(hints.robot_points, dtype=np.float32)
                labels = np.ones(len(points), np.int32)
                predictor.add_new_points_or_box(state, frame_idx=k, obj_id=2, points=points, labels=labels)
            for reverse in (False, True):
                for t, _, logits in predictor.propagate_in_video(state, reverse=reverse):
                    out[t] |= (logits > 0.0).any(dim=0).squeeze(0).cpu().numpy()
        return out
