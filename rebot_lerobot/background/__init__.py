"""Real-world background inpainting: remove the real robot and the objects it moves from a real video.

This is stage B of ReBot (see ``rebot-paper.tex``, "Real-world Background Inpainting"). The paper uses
GroundedSAM2 to segment the robot and object and ProPainter to remove them; their weights cannot be
fetched here, so the default path is weight-free:

* :mod:`~rebot_lerobot.background.segment`: the segmenter interface (:class:`SegmentHints`,
  :class:`Segmenter`); segmenters: :class:`MovingForegroundSegmenter` (:mod:`.moving`, video only, a
  robust per-pixel background model), :class:`TwinGuidedSegmenter` (:mod:`.twin_guided`, rendered robot
  masks + image evidence), :class:`ObjectPointSegmenter` (:mod:`.object_point`, GrabCut from a prompt
  point, then tracked), optional SAM2 (:mod:`.sam2_segmenter`).
* :mod:`~rebot_lerobot.background.inpaint`: the inpainter interface (:class:`InpaintResult`,
  :class:`Inpainter`) and :class:`TemporalInpainter` (fill from frames where a pixel is visible, spatial
  fill only for never-seen pixels, per-frame gain so the fill follows exposure; camera motion in
  :mod:`.motion`); :mod:`.inpaint_baselines`: :class:`OpenCVInpainter` (per-frame ``cv2.inpaint``
  baseline), optional ProPainter.
* :mod:`.arrays` and :mod:`.masks`: array and mask helpers shared by segmenters and inpainters.
* :mod:`~rebot_lerobot.background.cache`: one background per (episode, camera, parameters) on disk.

Command line: ``python -m rebot_lerobot.background SRC --out DIR`` (see ``__main__``).
"""

from __future__ import annotations

from rebot_lerobot.errors import RebotError


class BackgroundError(RebotError, ValueError):
    """The background stage got input it cannot use (bad shapes, unreadable video, missing backend)."""


# The submodules import BackgroundError from this package, so they are imported after it is defined.
from rebot_lerobot.background.cache import BackgroundCache, BackgroundStage, CachedBackground, CacheKey  # noqa: E402
from rebot_lerobot.background.inpaint import Inpainter, InpaintResult, TemporalInpainter  # noqa: E402
from rebot_lerobot.background.inpaint_baselines import OpenCVInpainter, ProPainterInpainter  # noqa: E402
from rebot_lerobot.background.moving import MovingForegroundSegmenter  # noqa: E402
from rebot_lerobot.background.object_point import ObjectPointSegmenter  # noqa: E402
from rebot_lerobot.background.sam2_segmenter import SAM2Segmenter  # noqa: E402
from rebot_lerobot.background.segment import Segmenter, SegmentHints  # noqa: E402
from rebot_lerobot.background.twin_guided import TwinGuidedSegmenter  # noqa: E402

__all__ = [
    "BackgroundCache",
    "BackgroundError",
    "BackgroundStage",
    "CacheKey",
    "CachedBackground",
    "InpaintResult",
    "Inpainter",
    "MovingForegroundSegmenter",
    "ObjectPointSegmenter",
    "OpenCVInpainter",
    "ProPainterInpainter",
    "SAM2Segmenter",
    "SegmentHints",
    "Segmenter",
    "TemporalInpainter",
    "TwinGuidedSegmenter",
]
