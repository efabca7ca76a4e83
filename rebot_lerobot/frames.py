"""Lazily decoded camera frames.

An :class:`Episode` never holds its video in memory: each camera is a :class:`Frames` object that
decodes on demand, either in order (``for frame in frames``) or by index (``frames[i]``). Frames are
RGB ``uint8`` arrays of shape ``(H, W, 3)``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import av
import cv2
import numpy as np

from rebot_lerobot.errors import EpisodeError


@runtime_checkable
class Frames(Protocol):
    """A sequence of RGB frames decoded on demand."""

    @property
    def height(self) -> int: ...

    @property
    def width(self) -> int: ...

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> np.ndarray: ...

    def __iter__(self) -> Iterator[np.ndarray]: ...

    def bind(self, episode: str, field: str) -> None:
        """Tell the frames which episode and field they belong to, for error messages."""
        ...


class _Labelled:
    """Base of the frame classes: the (episode, field) label for error messages, and the size."""

    _episode: str = "?"
    _field: str = "?"
    _height: int = 0
    _width: int = 0
    _length: int = 0

    @property
    def height(self) -> int:
        return self._height

    @property
    def width(self) -> int:
        return self._width

    def __len__(self) -> int:
        return self._length

    def bind(self, episode: str, field: str) -> None:
        self._episode = episode
        self._field = field

    def _error(self, message: str) -> EpisodeError:
        return EpisodeError(self._episode, self._field, message)

    def _check_index(self, index: int, length: int) -> int:
        if index < 0:
            index += length
        if not 0 <= index < length:
            raise IndexError(f"frame {index} out of range for {length} frames ({self._episode}, {self._field})")
        return index


class VideoFileFrames(_Labelled):
    """Frames of one video file, decoded with PyAV.

    Opening the file demuxes it once (no decoding) to count frames and to detect files that are
    missing, truncated or not a video. Sequential access decodes each frame once; random access seeks
    to the nearest keyframe before the requested frame.

    Args:
        path: Video file (any container FFmpeg reads, usually mp4).
        episode: Episode label for error messages.
        field: Field label for error messages.

    Raises:
        EpisodeError: The file does not exist, cannot be opened, or holds no decodable video stream.
    """

    def __init__(self, path: str | Path, episode: str = "?", field: str = "?") -> None:
        self.path = Path(path)
        self.bind(episode, field)
        if not self.path.is_file():
            raise self._error(f"video file not found: {self.path}")
        try:
            with av.open(str(self.path)) as container:
                if not container.streams.video:
                    raise self._error(f"no video stream in {self.path}")
                stream = container.streams.video[0]
                self._width = int(stream.codec_context.width)
                self._height = int(stream.codec_context.height)
                rate = stream.average_rate or stream.guessed_rate
                self.fps = float(rate) if rate else float("nan")
                # Counting packets demuxes without decoding: cheap, and it reads the whole file,
                # so a file cut short in the middle of a packet fails here rather than mid-run.
                self._length = sum(1 for packet in container.demux(stream) if packet.size > 0)
        except EpisodeError:
            raise
        except (av.error.FFmpegError, OSError, ValueError) as exc:
            raise self._error(f"cannot read video {self.path}: {exc}") from exc
        if self._length == 0 or self._width == 0 or self._height == 0:
            raise self._error(f"video {self.path} holds no frames")
        self._iterator: Iterator[np.ndarray] | None = None
        self._next_index = 0

    def _decode_from_start(self) -> Iterator[np.ndarray]:
        try:
            with av.open(str(self.path)) as container:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                count = 0
                for frame in container.decode(stream):
                    yield frame.to_ndarray(format="rgb24")
                    count += 1
                if count < self._length:
                    raise self._error(
                        f"video {self.path} decoded only {count} of {self._length} frames (truncated or corrupt)"
                    )
        except EpisodeError:
            raise
        except (av.error.FFmpegError, OSError, ValueError) as exc:
            raise self._error(f"cannot decode video {self.path}: {exc}") from exc

    def __iter__(self) -> Iterator[np.ndarray]:
        for count, frame in enumerate(self._decode_from_start()):
            if count >= self._length:
                break
            yield frame

    def __getitem__(self, index: int) -> np.ndarray:
        index = self._check_index(index, self._length)
        # Short robot videos decode fast; restarting from frame 0 on a backward jump is simpler and
        # exact, where container seeks land on keyframes whose timestamps vary between encoders.
        if self._iterator is None or index < self._next_index:
            self._iterator = self._decode_from_start()
            self._next_index = 0
        frame = None
        while self._next_index <= index:
            try:
                frame = next(self._iterator)
            except StopIteration as exc:
                self._iterator = None
                raise self._error(f"video {self.path} ended before frame {index}") from exc
            self._next_index += 1
        assert frame is not None
        return frame


class EncodedImageFrames(_Labelled):
    """Frames stored as encoded images (JPEG/PNG bytes), e.g. the steps of an RLDS episode.

    Args:
        images: One encoded image per frame.
        episode: Episode label for error messages.
        field: Field label for error messages.
    """

    def __init__(self, images: Sequence[bytes], episode: str = "?", field: str = "?") -> None:
        self.bind(episode, field)
        if len(images) == 0:
            raise self._error("no images")
        self._images = list(images)
        self._length = len(self._images)
        first = self[0]
        self._height, self._width = int(first.shape[0]), int(first.shape[1])

    def __getitem__(self, index: int) -> np.ndarray:
        index = self._check_index(index, len(self._images))
        buffer = np.frombuffer(self._images[index], dtype=np.uint8)
        bgr = cv2.imdecode(buffer, cv2.IMREAD_COLOR) if buffer.size else None
        if bgr is None:
            raise self._error(f"frame {index}: image bytes cannot be decoded")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def __iter__(self) -> Iterator[np.ndarray]:
        for index in range(len(self._images)):
            yield self[index]


class CallableFrames(_Labelled):
    """Frames produced by a function ``index -> (H, W, 3) uint8``, e.g. a dataset reader or a renderer.

    Args:
        get_frame: Returns frame ``index``.
        length: Number of frames.
        height: Frame height in pixels.
        width: Frame width in pixels.
        get_many: Optional batched reader ``(start, stop) -> (N, H, W, 3)`` used by iteration.
        chunk: Frames per batch when iterating with ``get_many``.
    """

    def __init__(
        self,
        get_frame: Callable[[int], np.ndarray],
        length: int,
        height: int,
        width: int,
        get_many: Callable[[int, int], np.ndarray] | None = None,
        chunk: int = 16,
        episode: str = "?",
        field: str = "?",
    ) -> None:
        self.bind(episode, field)
        self._get_frame = get_frame
        self._get_many = get_many
        self._length = int(length)
        self._height = int(height)
        self._width = int(width)
        self._chunk = int(chunk)

    def __getitem__(self, index: int) -> np.ndarray:
        return self._get_frame(self._check_index(index, self._length))

    def __iter__(self) -> Iterator[np.ndarray]:
        if self._get_many is None:
            for index in range(self._length):
                yield self._get_frame(index)
            return
        for start in range(0, self._length, self._chunk):
            yield from self._get_many(start, min(start + self._chunk, self._length))


class ArrayFrames(_Labelled):
    """Frames already in memory, shape ``(T, H, W, 3)`` uint8 (tests, rendered sample episodes)."""

    def __init__(self, frames: np.ndarray, episode: str = "?", field: str = "?") -> None:
        self.bind(episode, field)
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise self._error(f"expected (T, H, W, 3) uint8 frames, got {frames.shape} {frames.dtype}")
        self._frames = frames
        self._length, self._height, self._width = (int(n) for n in frames.shape[:3])

    def __getitem__(self, index: int) -> np.ndarray:
        return self._frames[self._check_index(index, len(self))]

    def __iter__(self) -> Iterator[np.ndarray]:
        yield from self._frames
