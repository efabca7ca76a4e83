"""Writing RGB frames to an mp4 file for people to watch (datasets are written by lerobot's encoder)."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np


def write_mp4(path: str | Path, frames: np.ndarray | list[np.ndarray], fps: float, crf: int = 18) -> Path:
    """Encode RGB frames ``(T, H, W, 3)`` uint8 with libx264 yuv420p; odd sizes are padded by one pixel.

    Args:
        path: Output file; its folder is created.
        frames: The frames.
        fps: Frame rate in Hz (non-finite or non-positive: 30).
        crf: x264 quality; 18 is visually lossless.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    video = np.asarray(frames)
    height, width = video.shape[1:3]
    pad = ((0, 0), (0, height % 2), (0, width % 2), (0, 0))  # yuv420p needs even sizes
    video = np.pad(video, pad, mode="edge") if height % 2 or width % 2 else video
    rate = round(fps) if np.isfinite(fps) and fps > 0 else 30
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = video.shape[2], video.shape[1]
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": str(crf)}
        for frame in video:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path
