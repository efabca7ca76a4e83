"""Lazy frame decoding from video files and encoded images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rebot_lerobot.errors import EpisodeError
from rebot_lerobot.frames import EncodedImageFrames, VideoFileFrames
from tests.helpers import moving_square_frames, psnr, write_video


@pytest.fixture
def video(tmp_path: Path) -> tuple[Path, np.ndarray]:
    frames = moving_square_frames(15)
    path = tmp_path / "clip.mp4"
    write_video(path, frames)
    return path, frames


def test_sequential_and_random_access_agree(video: tuple[Path, np.ndarray]) -> None:
    path, source = video
    frames = VideoFileFrames(path, "ep", "cam")
    assert (len(frames), frames.height, frames.width) == (15, 48, 64)
    decoded = list(frames)
    assert len(decoded) == 15
    assert all(psnr(a, b) > 30 for a, b in zip(decoded, source, strict=True))
    for index in (7, 3, 14, 0, -1):
        np.testing.assert_array_equal(frames[index], decoded[index])
    with pytest.raises(IndexError):
        frames[15]


def test_missing_file_names_episode_and_field(tmp_path: Path) -> None:
    with pytest.raises(EpisodeError) as info:
        VideoFileFrames(tmp_path / "nope.mp4", "bridge/episode_2", "observation.images.image_0")
    assert info.value.episode == "bridge/episode_2" and "not found" in str(info.value)


def test_not_a_video_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "junk.mp4"
    path.write_bytes(b"this is not a video" * 100)
    with pytest.raises(EpisodeError, match="cannot read video"):
        VideoFileFrames(path, "ep", "cam")


def test_truncated_video_is_rejected_at_open_or_decode(video: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, _ = video
    data = path.read_bytes()
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(EpisodeError) as info:
        frames = VideoFileFrames(truncated, "bridge/episode_1", "observation.images.image_0")
        list(frames)  # a file cut after its index may open; then decoding must fail
    assert info.value.episode == "bridge/episode_1"


def test_encoded_images(tmp_path: Path) -> None:
    source = moving_square_frames(4)
    images = [cv2.imencode(".png", cv2.cvtColor(f, cv2.COLOR_RGB2BGR))[1].tobytes() for f in source]
    frames = EncodedImageFrames(images)
    np.testing.assert_array_equal(np.stack(list(frames)), source)
    bad = EncodedImageFrames([images[0], b"garbage"], "rlds/0", "observation.images.image_0")
    with pytest.raises(EpisodeError, match="frame 1"):
        bad[1]
