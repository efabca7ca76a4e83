"""The inpainters :class:`~rebot_lerobot.background.inpaint.TemporalInpainter` is compared with.

* :class:`OpenCVInpainter`: per-frame ``cv2.inpaint``, the baseline the temporal one is measured against.
* :class:`ProPainterInpainter`: ProPainter (the paper's choice) when a local checkout with weights exists.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.arrays import VideoLike, as_video, check_masks, params_of
from rebot_lerobot.background.inpaint import InpaintResult


@dataclass
class OpenCVInpainter:
    """Per-frame ``cv2.inpaint`` (the baseline): every masked pixel is filled spatially, frame by frame.

    Attributes:
        radius: Inpainting neighbourhood radius, pixels.
        method: ``"telea"`` or ``"ns"`` (Navier-Stokes).
    """

    radius: int = 5
    method: str = "telea"

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return params_of(self)

    def inpaint(self, frames: VideoLike, masks: np.ndarray) -> InpaintResult:
        """Each frame inpainted on its own; ``never_seen`` still reports pixels masked in every frame."""
        video = as_video(frames)
        masks = check_masks(masks, video)
        flag = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}.get(self.method)
        if flag is None:
            raise BackgroundError(f"unknown cv2.inpaint method {self.method!r}; use 'telea' or 'ns'")
        background = np.stack(
            [
                cv2.inpaint(np.ascontiguousarray(f), m.astype(np.uint8) * 255, self.radius, flag)
                for f, m in zip(video, masks, strict=True)
            ]
        )
        never = masks.all(axis=0)
        return InpaintResult(
            background=background,
            never_seen=np.broadcast_to(never, masks.shape) & masks,
            spatial_fill_used=bool(masks.any()),
            info={"method": f"cv2.inpaint_{self.method}_per_frame", "spatial_fraction_mean": float(masks.mean())},
        )


@dataclass
class ProPainterInpainter:
    """ProPainter video inpainting (Zhou et al., ICCV 2023), the paper's inpainter (optional backend).

    Licence: ProPainter's code and weights are under the NTU S-Lab License 1.0, **non-commercial use
    only**; check it before using this backend. Usable only with a local ProPainter checkout holding
    ``inference_propainter.py`` and ``weights/ProPainter.pth`` (nothing is downloaded). It is run as a
    subprocess on PNG frames and masks; the result is read from ``<output>/<name>/frames``. Not exercised
    by the test suite (no weights here).

    Attributes:
        repo_dir: Local ProPainter checkout.
        fp16: Pass ``--fp16`` (half precision on GPU).
        extra_args: Further command-line arguments for ``inference_propainter.py``.

    Raises:
        BackgroundError: On construction when the checkout or the weights are missing.
    """

    repo_dir: str | Path
    fp16: bool = True
    extra_args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        reason = self.unavailable_reason(self.repo_dir)
        if reason:
            raise BackgroundError(f"ProPainter backend unavailable: {reason}")

    @staticmethod
    def unavailable_reason(repo_dir: str | Path | None) -> str | None:
        """Why ProPainter cannot be used, or ``None`` when it can."""
        if repo_dir is None or not (Path(repo_dir) / "inference_propainter.py").is_file():
            return f"{repo_dir} is not a ProPainter checkout (no inference_propainter.py)"
        if not (Path(repo_dir) / "weights" / "ProPainter.pth").is_file():
            return f"no weights at {Path(repo_dir) / 'weights' / 'ProPainter.pth'} (weights are never downloaded)"
        return None

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return params_of(self)

    def inpaint(self, frames: VideoLike, masks: np.ndarray) -> InpaintResult:
        """Background video from ProPainter; ``never_seen`` is not known to it and reported as empty."""
        video = as_video(frames)
        masks = check_masks(masks, video)
        T, H, W = masks.shape
        with tempfile.TemporaryDirectory() as folder:
            root = Path(folder)
            (root / "clip").mkdir()
            (root / "clip_mask").mkdir()
            for t in range(T):
                cv2.imwrite(str(root / "clip" / f"{t:05d}.png"), cv2.cvtColor(video[t], cv2.COLOR_RGB2BGR))
                cv2.imwrite(str(root / "clip_mask" / f"{t:05d}.png"), masks[t].astype(np.uint8) * 255)
            command = [sys.executable, "inference_propainter.py", "--video", str(root / "clip")]
            command += ["--mask", str(root / "clip_mask"), "--output", str(root / "out"), "--save_frames"]
            command += ["--height", str(H), "--width", str(W), *(["--fp16"] if self.fp16 else []), *self.extra_args]
            done = subprocess.run(command, cwd=self.repo_dir, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                raise BackgroundError(f"ProPainter failed ({done.returncode}): {done.stderr[-2000:]}")
            files = sorted((root / "out" / "clip" / "frames").glob("*.png"))
            if len(files) != T:
                raise BackgroundError(f"ProPainter wrote {len(files)} frames, expected {T}")
            background = np.stack([cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in files])
        return InpaintResult(
            background=background,
            never_seen=np.zeros_like(masks),
            spatial_fill_used=False,
            info={"method": "propainter"},
        )
