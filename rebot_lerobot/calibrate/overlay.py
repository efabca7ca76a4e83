"""Overlays for a person to judge a registration: the twin's outline and the evidence on real frames."""

from __future__ import annotations

import cv2
import numpy as np

from rebot_lerobot.calibrate.config import Registration

OVERLAY_TILES = 6
"""Frames tiled in ``overlay.png``."""


def draw_overlay(frame: np.ndarray, twin_mask: np.ndarray | None, region: np.ndarray | None = None,
                 tracked: np.ndarray | None = None, projected: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """One frame with the twin's silhouette outline (green) and optional evidence drawn on it.

    Args:
        frame: ``(H, W, 3)`` uint8 RGB.
        twin_mask: ``(H, W)`` bool twin silhouette.
        region: ``(H, W)`` bool real robot region (outlined in yellow).
        tracked: ``(2,)`` tracked tip (red dot), NaN to skip.
        projected: ``(2,)`` fitted tip projected (cyan cross), NaN to skip.

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    image = frame.copy()
    thickness = max(1, round(min(frame.shape[:2]) / 240))
    if region is not None:
        contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(image, contours, -1, (255, 220, 0), 1)
    if twin_mask is not None:
        contours, _ = cv2.findContours(twin_mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(image, contours, -1, (0, 255, 0), thickness)
    if tracked is not None and np.isfinite(tracked).all():
        cv2.circle(image, (round(tracked[0]), round(tracked[1])), 2 * thickness + 1, (255, 0, 0), -1)
    if projected is not None and np.isfinite(projected).all():
        size = 4 * thickness + 2
        cv2.drawMarker(
            image, (round(projected[0]), round(projected[1])), (0, 255, 255), cv2.MARKER_CROSS, size, thickness
        )
    return image


def overlay_frames(result: Registration, video: np.ndarray, episode: int = 0, evidence: bool = True) -> np.ndarray:
    """Overlays ``(T, H, W, 3)`` of every frame of one registered episode (``video`` = its used frames)."""
    masks = result.twin_masks[episode] if result.twin_masks else [None] * len(video)
    regions = result.region_masks[episode] if evidence and result.region_masks else [None] * len(video)
    tracked = result.tracks[episode].uv if evidence and result.tracks else np.full((len(video), 2), np.nan)
    projected = result.projected_tip[episode] if evidence and result.projected_tip else np.full((len(video), 2), np.nan)
    return np.stack(
        [draw_overlay(f, m, r, t, p) for f, m, r, t, p in zip(video, masks, regions, tracked, projected, strict=True)]
    )


def tile(frames: np.ndarray, count: int = OVERLAY_TILES, columns: int = 3, label: str = "") -> np.ndarray:
    """``count`` evenly spaced frames of ``(T, H, W, 3)`` tiled in a grid, with frame numbers."""
    index = np.unique(np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int))
    tiles = []
    for i in index:
        image = frames[i].copy()
        scale = max(0.4, image.shape[0] / 480)
        cv2.putText(image, f"{label} t={i}", (6, round(18 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale,
                    (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
        tiles.append(image)
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[r : r + columns]) for r in range(0, len(tiles), columns)]
    return np.vstack(rows)
