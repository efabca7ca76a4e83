"""What ``python -m rebot_lerobot.background`` writes: the background video and PNGs, masks, meta, a debug strip."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.video import write_mp4

STRIP_FRAMES = 5
STRIP_TILE_WIDTH = 320
"""Width in pixels of one tile of the debug strip (frames are downscaled to it)."""


def overlay(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``frame`` with ``mask`` tinted red and outlined (for eyes, not for data)."""
    out = frame.copy()
    tint = np.array([255, 0, 0], dtype=np.float32)
    out[mask] = (0.5 * out[mask].astype(np.float32) + 0.5 * tint).astype(np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, (255, 255, 0), 1)
    return out


def debug_strip(video: np.ndarray, masks: np.ndarray, background: np.ndarray, count: int = STRIP_FRAMES) -> np.ndarray:
    """RGB image: one row per evenly spaced frame, original | mask overlay | background, frame index drawn."""
    T, H, W = masks.shape
    scale = min(1.0, STRIP_TILE_WIDTH / W)
    size = (max(1, round(W * scale)), max(1, round(H * scale)))
    rows = []
    for t in np.unique(np.linspace(0, T - 1, count).round().astype(int)):
        tiles = [video[t], overlay(video[t], masks[t]), background[t]]
        row = np.concatenate([cv2.resize(tile, size, interpolation=cv2.INTER_AREA) for tile in tiles], axis=1)
        cv2.putText(row, f"t={t}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
        rows.append(row)
    return np.concatenate(rows, axis=0)


def write_pngs(folder: Path, images: np.ndarray, rgb: bool) -> None:
    """``folder/%05d.png`` for each image (RGB ``(H, W, 3)`` or gray ``(H, W)`` uint8)."""
    folder.mkdir(parents=True, exist_ok=True)
    for t, image in enumerate(images):
        data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if rgb else image
        if not cv2.imwrite(str(folder / f"{t:05d}.png"), data):
            raise BackgroundError(f"cannot write {folder / f'{t:05d}.png'}")


def write_outputs(
    out: Path, video: np.ndarray, background: np.ndarray, masks: np.ndarray, meta: dict, fps: float
) -> None:
    """All CLI outputs into ``out`` (see the module docstring)."""
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    write_mp4(out / "background.mp4", background, fps)
    write_pngs(out / "background", background, rgb=True)
    write_pngs(out / "masks", masks.astype(np.uint8) * 255, rgb=False)
    strip = debug_strip(video, masks, background)
    cv2.imwrite(str(out / "debug_strip.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
    meta["timings"]["write_s"] = round(time.perf_counter() - start, 4)
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
