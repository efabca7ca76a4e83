"""Segment the real robot and the objects it moves in a real robot video.

A segmenter turns a video ``(T, H, W, 3)`` uint8 RGB into masks ``(T, H, W)`` bool, ``True`` where a
pixel must be removed (robot, manipulated object, their shadows and soft edges).

* :class:`MovingForegroundSegmenter` needs nothing but the video (static camera): it builds a robust
  per-pixel background model (a weighted temporal *mode* in CIE Lab, robust to a robot that sweeps over
  a pixel in more than half of the frames), thresholds each frame's difference to it with hysteresis,
  grows attached shadows, repairs "ghosts" (the model holding a robot that stood still), cleans the
  masks, and iterates: the model is re-estimated from unmasked samples only. Objects the robot moves are
  found too: where they rested before or after, they differ from the mode.
* :class:`TwinGuidedSegmenter` starts from robot masks rendered from the digital twin and adds image
  evidence attached to them (cables, shadows, twin misalignment).
* :class:`ObjectPointSegmenter` GrabCut-segments one object from a prompt point and follows it.
* :class:`SAM2Segmenter` wraps SAM2's video predictor when the package and a local checkpoint exist.
"""

from __future__ import annotations

import importlib.util
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.frames import Frames

VideoLike = np.ndarray | Sequence[np.ndarray] | Frames
"""Frames accepted by the background stage: an array ``(T, H, W, 3)`` uint8 or a sequence of frames."""


# --------------------------------------------------------------------------------------------------
# Interface
# --------------------------------------------------------------------------------------------------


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


def _params_of(obj: Any) -> dict[str, Any]:
    """``{"type": class name, **fields}`` of a parameter dataclass, paths as strings."""
    values = {key: (str(value) if isinstance(value, Path) else value) for key, value in asdict(obj).items()}
    return {"type": type(obj).__name__, **values}


# --------------------------------------------------------------------------------------------------
# Array helpers shared with the inpainter
# --------------------------------------------------------------------------------------------------


def as_video(frames: VideoLike) -> np.ndarray:
    """Stack frames into one ``(T, H, W, 3)`` uint8 array.

    Raises:
        BackgroundError: No frames, or frames that are not ``(H, W, 3)`` uint8 of one size.
    """
    if isinstance(frames, np.ndarray):
        video = frames
    else:
        listed = list(frames)
        if not listed:
            raise BackgroundError("no frames given")
        shapes = {np.asarray(f).shape for f in listed}
        if len(shapes) != 1:
            raise BackgroundError(f"frames differ in shape: {sorted(shapes)}")
        video = np.stack([np.asarray(f) for f in listed])
    if video.ndim != 4 or video.shape[-1] != 3 or video.shape[0] == 0:
        raise BackgroundError(f"expected frames (T, H, W, 3), got shape {video.shape}")
    if video.dtype != np.uint8:
        raise BackgroundError(f"expected uint8 frames, got {video.dtype}")
    return video


def check_masks(masks: np.ndarray, video: np.ndarray, name: str = "masks") -> np.ndarray:
    """``masks`` as ``(T, H, W)`` bool matching ``video`` ``(T, H, W, 3)``; raises BackgroundError otherwise."""
    masks = np.asarray(masks)
    if masks.shape != video.shape[:3]:
        raise BackgroundError(f"{name} shape {masks.shape} does not match frames {video.shape[:3]}")
    return masks.astype(bool, copy=False)


def disk(radius: int) -> np.ndarray:
    """Elliptical structuring element of the given radius in pixels (``2r + 1`` square)."""
    radius = max(0, int(radius))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def dilate_masks(masks: np.ndarray, radius: int) -> np.ndarray:
    """Dilate each ``(H, W)`` mask of ``(T, H, W)`` bool ``masks`` by ``radius`` pixels."""
    if radius <= 0:
        return masks.copy()
    kernel = disk(radius)
    return np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in masks])


def fit_channel_affine(
    src: np.ndarray, dst: np.ndarray, valid: np.ndarray, max_samples: int = 20000, trim: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel ``dst ≈ gain * src + offset`` fitted on ``valid`` pixels, robust to outliers.

    Used to follow auto-exposure: the real camera brightens when the dark robot leaves the view.

    Args:
        src: ``(H, W, C)`` image, any numeric dtype.
        dst: ``(H, W, C)`` image of the same shape.
        valid: ``(H, W)`` bool, pixels where ``src`` and ``dst`` show the same surface.
        max_samples: Pixels used (an even subsample): the fit is global, a few thousand suffice.
        trim: Fraction of the largest residuals dropped before the second, final fit.

    Returns:
        ``(gain, offset)``, each ``(C,)`` float64. Identity when fewer than 64 valid pixels.
    """
    channels = src.shape[-1]
    index = np.flatnonzero(valid.ravel())
    if index.size < 64:
        return np.ones(channels), np.zeros(channels)
    if index.size > max_samples:
        index = index[:: index.size // max_samples]
    x = src.reshape(-1, channels)[index].astype(np.float64)
    y = dst.reshape(-1, channels)[index].astype(np.float64)
    gain, offset = np.ones(channels), np.zeros(channels)
    for c in range(channels):
        keep = np.ones(x.shape[0], dtype=bool)
        for _ in range(2):
            xc, yc = x[keep, c], y[keep, c]
            var = float(np.var(xc))
            if var < 1e-6:  # a flat channel carries no gain information: fit the offset only
                g, o = 1.0, float(np.mean(yc - xc))
            else:
                g = float(np.mean((xc - xc.mean()) * (yc - yc.mean())) / var)
                o = float(yc.mean() - g * xc.mean())
            residual = np.abs(y[:, c] - (g * x[:, c] + o))
            keep = residual <= np.quantile(residual, 1.0 - trim)
        gain[c], offset[c] = g, o
    return gain, offset


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE Lab (L in 0..100, a/b about -128..127) of RGB values in 0..255, any leading shape, float32."""
    flat = np.clip(rgb.reshape(-1, 1, 3).astype(np.float32) / 255.0, 0.0, 1.0)
    return cv2.cvtColor(flat, cv2.COLOR_RGB2Lab).reshape(rgb.shape).astype(np.float32)


# --------------------------------------------------------------------------------------------------
# Mask post-processing
# --------------------------------------------------------------------------------------------------


def hysteresis(score: np.ndarray, low: float, high: float) -> np.ndarray:
    """Pixels above ``low`` connected (8-neighbourhood) to a pixel above ``high``; ``(H, W)`` bool."""
    weak = (score > low).astype(np.uint8)
    count, labels = cv2.connectedComponents(weak, connectivity=8)
    keep = np.zeros(count, dtype=bool)
    keep[np.unique(labels[score > high])] = True
    keep[0] = False
    return keep[labels]


def remove_small_components(mask: np.ndarray, min_area: int) -> np.ndarray:
    """``mask`` without 8-connected components smaller than ``min_area`` pixels."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_area
    keep[0] = False
    return keep[labels]


def fill_small_holes(mask: np.ndarray, max_area: int) -> np.ndarray:
    """``mask`` with enclosed background holes up to ``max_area`` pixels filled (gaps inside the robot)."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small = stats[:, cv2.CC_STAT_AREA] <= max_area
    small[border] = False
    small[0] = False  # label 0 is the mask itself
    return mask | small[labels]


def temporal_close(masks: np.ndarray) -> np.ndarray:
    """Fill one-frame drop-outs: a pixel masked in both neighbours of frame ``t`` is masked in ``t``."""
    closed = masks.copy()
    if masks.shape[0] >= 3:
        closed[1:-1] |= masks[:-2] & masks[2:]
    return closed


# --------------------------------------------------------------------------------------------------
# Background model
# --------------------------------------------------------------------------------------------------


def weighted_mode(
    samples: np.ndarray, weights: np.ndarray, radius: float, chunk: int = 2048
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel mode of ``N`` samples: the densest cluster, not the median.

    For each pixel, every sample with weight > 0 scores the summed weight of the samples within
    ``radius`` of it; the best-scoring sample's neighbours form the mode cluster. Unlike the median this
    stays on the background when the robot covers a pixel in more than half of the frames but with a
    changing appearance (different links, shadows, motion blur).

    Args:
        samples: ``(N, P, C)`` float32 feature per sample and pixel (Lab colour).
        weights: ``(N, P)`` float32 sample weights (0 = unusable, e.g. masked).
        radius: Cluster radius in feature units (Lab ΔE).
        chunk: Pixels per vectorised block (memory ~ ``N * N * chunk * 4`` bytes).

    Returns:
        ``(members, has_any)``: ``(N, P)`` float32 weights of the samples in each pixel's mode cluster
        (zero outside it) and ``(P,)`` bool, ``False`` where no sample had weight.
    """
    count, pixels, _ = samples.shape
    members = np.zeros((count, pixels), dtype=np.float32)
    r2 = float(radius) ** 2
    for start in range(0, pixels, chunk):
        x = samples[:, start : start + chunk]
        w = weights[:, start : start + chunk]
        d2 = np.zeros((count, count, x.shape[1]), dtype=np.float32)
        for c in range(x.shape[2]):  # per channel keeps the temporary at N * N * chunk
            d2 += np.square(x[:, None, :, c] - x[None, :, :, c])
        near = d2 < r2
        score = np.einsum("ijp,jp->ip", near.astype(np.float32), w)
        score[w <= 0] = -1.0
        best = score.argmax(axis=0)
        in_cluster = near[best, :, np.arange(x.shape[1])].T  # (N, p): within radius of the best sample
        members[:, start : start + chunk] = np.where(in_cluster, w, 0.0)
    has_any = (weights > 0).any(axis=0)
    return members, has_any


def _evenly_spaced(count: int, limit: int) -> np.ndarray:
    """Up to ``limit`` indices spread evenly over ``range(count)``."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(int))


@dataclass
class MovingForegroundSegmenter:
    """Video-only segmentation of everything that is not static background (static camera).

    Algorithm (all at a working resolution of ``work_long_side`` pixels, then upsampled):

    1. Per-frame exposure normalisation: a per-channel affine fit of each frame to the current background
       model on pixels believed to be background (the real camera's auto-exposure changes as the dark
       robot moves).
    2. Background model: per-pixel weighted temporal mode in Lab over up to ``max_model_frames`` frames.
       Samples inside moving regions (frame-to-frame change) get ``motion_weight``, so a robot that sweeps
       over a pixel does not form the mode even when its black links look alike.
    3. Per-frame ΔE difference to the model, hysteresis thresholds ``low_threshold`` / ``high_threshold``;
       attached shadows (luminance ``shadow_darkening`` below the model, chroma kept, touching the mask)
       are added; morphological closing, small holes filled, small components removed, one-frame
       drop-outs closed.
    4. Ghosts: where the robot stood still in most frames the mode *is* the robot, and the frames that
       show the scene there come out as a mask component whose outline is in the model, not in the frame.
       Such components set the model to the median of those frames, and the frames are segmented again.
    5. Iterate 2-4 with the masked samples excluded from the model, so pixels the robot covered often are
       re-estimated from the frames in which they are visible.
    6. Upsample, dilate by ``margin_fraction`` of the image diagonal (shadows, motion blur, soft edges).

    A manipulated object is segmented where it rests before the grasp and after the release (there it
    differs from the mode, which is the empty table) and while it moves. Known limitations: an object that
    never moves is background to this segmenter (give it as ``hints.robot_masks`` or use
    :class:`ObjectPointSegmenter`); a robot that stands still over a pixel in most frames is only recovered
    when the ghost test sees its outline (a crisp robot edge in the model against a frame without it);
    the twin-guided path removes that case, since rendered robot pixels never enter the model.

    Attributes:
        work_long_side: Long side in pixels of the working resolution.
        max_model_frames: Frames sampled evenly for the background model (cost grows with its square).
        mode_radius: Mode cluster radius, ΔE (CIE76).
        low_threshold: Hysteresis low threshold, ΔE.
        high_threshold: Hysteresis high threshold, ΔE.
        lightness_weight: Weight of ΔL² against Δa² + Δb² in the difference.
        motion_threshold: ΔE frame-to-frame change that marks a sample as moving.
        motion_weight: Mode weight of moving samples (static samples weigh 1).
        iterations: Model / mask refinement rounds.
        close_radius: Closing radius at working resolution, pixels.
        min_area_fraction: Smallest component kept, fraction of the working frame area.
        max_hole_fraction: Largest enclosed hole filled, fraction of the working frame area.
        margin_fraction: Final dilation radius as a fraction of the full-resolution diagonal.
        shadow_darkening: Relative luminance drop (0.12 = 12 % darker than the model) of shadow pixels grown
            from the masks; 0 disables shadow growth.
        shadow_chroma: Largest chroma change (Lab Δab) of a shadow pixel.
        ghost_edge_fraction: Fraction of a component's outline where the model's edges must beat the
            frame's for the component to count as a ghost.
        ghost_min_edge: Mean model gradient (Sobel of L, per pixel) along a ghost's outline.
    """

    work_long_side: int = 320
    max_model_frames: int = 48
    mode_radius: float = 9.0
    low_threshold: float = 10.0
    high_threshold: float = 22.0
    lightness_weight: float = 1.0
    motion_threshold: float = 12.0
    motion_weight: float = 0.3
    iterations: int = 3
    close_radius: int = 2
    min_area_fraction: float = 0.0015
    max_hole_fraction: float = 0.01
    margin_fraction: float = 0.012
    shadow_darkening: float = 0.1
    shadow_chroma: float = 10.0
    ghost_edge_fraction: float = 0.65
    ghost_min_edge: float = 6.0

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return _params_of(self)

    def segment(self, frames: VideoLike, hints: SegmentHints | None = None) -> np.ndarray:
        """Masks ``(T, H, W)`` bool of the robot and moved objects; see the class docstring.

        ``hints.robot_masks``, when given, are excluded from the background model and added to the result.
        """
        video = as_video(frames)
        H, W = video.shape[1:3]
        known = None if hints is None or hints.robot_masks is None else check_masks(hints.robot_masks, video)
        small, known_small = self._downscale(video, known)
        masks_small = self._segment_small(small, known_small)
        masks = self._upscale(masks_small, H, W)
        radius = round(self.margin_fraction * float(np.hypot(H, W)))
        masks = dilate_masks(masks, radius)
        if known is not None:
            masks |= known
        return masks

    # -- steps --------------------------------------------------------------------------------------

    def _work_size(self, height: int, width: int) -> tuple[int, int]:
        scale = min(1.0, self.work_long_side / max(height, width))
        return max(8, round(height * scale)), max(8, round(width * scale))

    def _downscale(self, video: np.ndarray, known: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        h, w = self._work_size(*video.shape[1:3])
        small = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in video]).astype(np.float32)
        # A light blur removes compression noise and demosaicing speckle that would trip the threshold.
        small = np.stack([cv2.GaussianBlur(f, (3, 3), 0) for f in small])
        known_small = None
        if known is not None:
            known_small = np.stack(
                [cv2.resize(m.astype(np.uint8), (w, h), interpolation=cv2.INTER_AREA) > 0 for m in known]
            )
        return small, known_small

    @staticmethod
    def _upscale(masks: np.ndarray, height: int, width: int) -> np.ndarray:
        return np.stack(
            [cv2.resize(m.astype(np.uint8) * 255, (width, height), interpolation=cv2.INTER_LINEAR) > 127 for m in masks]
        )

    def _segment_small(self, rgb: np.ndarray, known: np.ndarray | None) -> np.ndarray:
        """Masks at working resolution; ``rgb`` is ``(T, h, w, 3)`` float32 in 0..255."""
        T, h, w = rgb.shape[:3]
        model = _evenly_spaced(T, self.max_model_frames)
        usable = np.ones((T, h, w), dtype=bool) if known is None else ~known
        background = np.median(rgb[model], axis=0)  # first guess, refined by the mode below
        masks = np.zeros((T, h, w), dtype=bool)
        motion_w = None
        for _ in range(max(1, self.iterations)):
            normalised = self._normalise(rgb, background, usable & ~masks)
            lab = rgb_to_lab(normalised)
            if motion_w is None:
                motion_w = np.where(self._motion(lab), self.motion_weight, 1.0).astype(np.float32)
            weights = motion_w[model] * (usable & ~masks)[model]
            background = self._model(normalised[model], lab[model], weights, background)
            background_lab = rgb_to_lab(background)
            masks = self._threshold(lab, background_lab, normalised, background, known)
            ghosts = self._ghosts(lab, background_lab, masks)
            if ghosts.any():
                # The model shows the robot where it stood still for most of the video: take the frames
                # that show the scene there (the ghost frames) as the model, and segment again with it.
                background = _patch_model(background, normalised, ghosts)
                masks = self._threshold(lab, rgb_to_lab(background), normalised, background, known)
        return masks

    def _normalise(self, rgb: np.ndarray, background: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Each frame mapped to the background's exposure by a per-channel affine fit on ``valid``."""
        out = np.empty_like(rgb)
        for t in range(rgb.shape[0]):
            gain, offset = fit_channel_affine(rgb[t], background, valid[t], max_samples=8000)
            out[t] = rgb[t] * gain.astype(np.float32) + offset.astype(np.float32)
        return out

    def _motion(self, lab: np.ndarray) -> np.ndarray:
        """``(T, h, w)`` bool: pixels that change against the previous or next frame, filled and widened."""
        T = lab.shape[0]
        change = np.zeros(lab.shape[:3], dtype=bool)
        if T > 1:
            step = np.sqrt(np.square(np.diff(lab, axis=0)).sum(-1)) > self.motion_threshold
            change[1:] |= step
            change[:-1] |= step
        area = lab.shape[1] * lab.shape[2]
        kernel = disk(2)
        # The robot's uniform black interior does not change while it moves: fill enclosed regions.
        return np.stack(
            [fill_small_holes(cv2.dilate(c.astype(np.uint8), kernel) > 0, int(0.05 * area)) for c in change]
        )

    def _model(self, rgb: np.ndarray, lab: np.ndarray, weights: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Background RGB ``(h, w, 3)``: weighted mean of each pixel's mode cluster; ``previous`` where unseen."""
        n, h, w = weights.shape
        members, has_any = weighted_mode(lab.reshape(n, -1, 3), weights.reshape(n, -1), self.mode_radius)
        total = members.sum(axis=0)
        mean = np.einsum("np,npc->pc", members, rgb.reshape(n, -1, 3)) / np.maximum(total, 1e-6)[:, None]
        out = previous.reshape(-1, 3).copy()
        out[has_any] = mean[has_any]
        return out.reshape(h, w, 3)

    def _ghosts(self, lab: np.ndarray, background_lab: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(T, h, w)`` bool: mask components that are "ghosts" of the model, not objects in the frame.

        A real foreground object has its silhouette in the frame; a ghost (the frame shows the scene where
        the model wrongly holds the robot) has its outline in the model and not in the frame. A component
        is a ghost when, along a ring of ±2 px around its outline, the model's lightness gradient beats
        the frame's at most ring pixels and is strong on average. The model's edges are first scaled by
        the frame's sharpness (its mean gradient over unmasked pixels against the model's, at most 1):
        a motion-blurred frame has weaker edges than the model everywhere and is no ghost.
        """
        T, h, w = masks.shape
        model_edges = _gradient(background_lab[..., 0])
        inner = np.zeros((h, w), dtype=bool)
        inner[2:-2, 2:-2] = True  # the image border is no object outline
        kernel = disk(2)
        ghosts = np.zeros_like(masks)
        for t in range(T):
            count, labels = cv2.connectedComponents(masks[t].astype(np.uint8), connectivity=8)
            if count <= 1:
                continue
            frame_edges = _gradient(lab[t, ..., 0])
            static = ~masks[t] & inner
            sharpness = 1.0
            if static.any():
                sharpness = float(frame_edges[static].mean()) / max(float(model_edges[static].mean()), 1e-6)
            model_wins = model_edges * min(1.0, sharpness) > frame_edges
            for label in range(1, count):
                component = (labels == label).astype(np.uint8)
                ring = (cv2.dilate(component, kernel) > 0) & ~(cv2.erode(component, kernel) > 0) & inner
                if ring.sum() < 16:
                    continue
                if (
                    model_wins[ring].mean() > self.ghost_edge_fraction
                    and model_edges[ring].mean() > self.ghost_min_edge
                ):
                    ghosts[t] |= component > 0
        return ghosts

    def _threshold(
        self,
        lab: np.ndarray,
        background_lab: np.ndarray,
        rgb: np.ndarray,
        background: np.ndarray,
        known: np.ndarray | None,
    ) -> np.ndarray:
        """Per-frame ΔE to the model, hysteresis, attached shadows and clean-up; ``(T, h, w)`` bool.

        Args:
            lab: ``(T, h, w, 3)`` exposure-normalised frames in Lab.
            background_lab: ``(h, w, 3)`` model in Lab.
            rgb: ``(T, h, w, 3)`` the same frames in RGB (0..255), for the luminance ratio of shadows.
            background: ``(h, w, 3)`` model in RGB.
            known: ``(T, h, w)`` bool known foreground, or ``None``.
        """
        T, h, w = lab.shape[:3]
        area = h * w
        kernel = disk(self.close_radius)
        weight = np.array([self.lightness_weight, 1.0, 1.0], dtype=np.float32)
        luma = np.array([0.299, 0.587, 0.114], dtype=np.float32)
        background_y = background @ luma
        masks = np.empty((T, h, w), dtype=bool)
        for t in range(T):
            delta = np.sqrt((np.square(lab[t] - background_lab) * weight).sum(-1))
            mask = hysteresis(delta, self.low_threshold, self.high_threshold)
            if known is not None:
                mask |= known[t]
            if self.shadow_darkening > 0:
                mask |= self._attached_shadow(mask, rgb[t] @ luma, background_y, lab[t], background_lab)
            mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0
            mask = fill_small_holes(mask, int(self.max_hole_fraction * area))
            masks[t] = remove_small_components(mask, max(1, int(self.min_area_fraction * area)))
        return temporal_close(masks)

    def _attached_shadow(
        self, mask: np.ndarray, y: np.ndarray, background_y: np.ndarray, lab: np.ndarray, background_lab: np.ndarray
    ) -> np.ndarray:
        """``(h, w)`` bool: shadow regions touching ``mask``.

        A shadow darkens the luminance ``y`` by a ratio (by little in Lab ΔE on dark surfaces, hence
        the separate test) and keeps the chroma. Only regions attached to the foreground are taken,
        so a global exposure error cannot produce masks on its own.
        """
        ratio = (y + 4.0) / (background_y + 4.0)
        chroma = np.sqrt(np.square(lab[..., 1:] - background_lab[..., 1:]).sum(-1))
        candidate = (ratio < 1.0 - self.shadow_darkening) & (chroma < self.shadow_chroma) & (background_y > 12.0)
        candidate &= ~mask
        if not candidate.any():
            return candidate
        count, labels = cv2.connectedComponents(candidate.astype(np.uint8), connectivity=8)
        touching = np.zeros(count, dtype=bool)
        touching[np.unique(labels[(cv2.dilate(mask.astype(np.uint8), disk(1)) > 0) & candidate])] = True
        touching[0] = False
        return touching[labels]


def _gradient(lightness: np.ndarray) -> np.ndarray:
    """Sobel gradient magnitude ``(h, w)`` float32 of a lightness image."""
    gx = cv2.Sobel(lightness, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(lightness, cv2.CV_32F, 0, 1, ksize=3)
    return np.sqrt(gx * gx + gy * gy)


def _patch_model(background: np.ndarray, frames: np.ndarray, ghosts: np.ndarray) -> np.ndarray:
    """``background`` ``(h, w, 3)`` replaced by the median of ``frames`` ``(T, h, w, 3)`` where ``ghosts``."""
    where = ghosts.any(axis=0)
    values = np.where(ghosts[:, where, None], frames[:, where], np.nan)
    patched = background.copy()
    patched[where] = np.nanmedian(values, axis=0)
    return patched


# --------------------------------------------------------------------------------------------------
# Object from a prompt point
# --------------------------------------------------------------------------------------------------


def grabcut_from_point(image: np.ndarray, point: tuple[float, float], box_half: int, iterations: int) -> np.ndarray:
    """``(H, W)`` bool mask of the object under ``point`` ``(u, v)`` in ``image`` ``(H, W, 3)`` uint8.

    GrabCut is seeded with a box of half-size ``box_half`` around the point (outside = background),
    a sure-foreground disk at the point and a probable-foreground disk of a third of the box.
    """
    H, W = image.shape[:2]
    u, v = round(point[0]), round(point[1])
    if not (0 <= u < W and 0 <= v < H):
        raise BackgroundError(f"object point {point} is outside the {W}x{H} frame")
    gc = np.full((H, W), cv2.GC_BGD, dtype=np.uint8)
    y0, y1, x0, x1 = max(0, v - box_half), min(H, v + box_half), max(0, u - box_half), min(W, u + box_half)
    gc[y0:y1, x0:x1] = cv2.GC_PR_BGD
    cv2.circle(gc, (u, v), max(2, box_half // 3), cv2.GC_PR_FGD, -1)
    cv2.circle(gc, (u, v), max(1, box_half // 12), cv2.GC_FGD, -1)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(image, gc, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    _, labels = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
    fg = labels == labels[v, u]  # the component under the prompt; GrabCut may add stray blobs
    return fill_small_holes(fg, H * W)


def _shift_mask(mask: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``mask`` translated by ``(dx, dy)`` pixels, zeros shifted in."""
    matrix = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(mask.astype(np.uint8), matrix, mask.shape[::-1], flags=cv2.INTER_NEAREST) > 0


@dataclass
class ObjectPointSegmenter:
    """One manipulated object from a prompt point, followed through the video.

    The object is GrabCut-segmented in ``hints.object_frame`` around ``hints.object_point``; its
    translation in every other frame comes from ``hints.gripper_track`` while grasped (between
    ``grasp_frame`` and ``release_frame``), or else from masked template matching against the prompt
    frame. Outside ``[grasp_frame, release_frame]`` the object rests: the translation is held.

    Attributes:
        box_fraction: GrabCut box half-size as a fraction of the shorter image side.
        grabcut_iterations: GrabCut iterations.
        search_px: Template search radius per frame, pixels.
        stay_tolerance: RMS difference (RGB levels) within which the object counts as still in place.
        lost_tolerance: RMS difference above which no match is trusted (occluded): the position is held.
        margin_px: Final dilation, pixels.
    """

    box_fraction: float = 0.2
    grabcut_iterations: int = 4
    search_px: int = 40
    stay_tolerance: float = 12.0
    lost_tolerance: float = 45.0
    margin_px: int = 4

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return _params_of(self)

    def segment(self, frames: VideoLike, hints: SegmentHints | None = None) -> np.ndarray:
        """``(T, H, W)`` bool object masks.

        Raises:
            BackgroundError: No ``hints.object_point``, or ``object_frame`` out of range.
        """
        video = as_video(frames)
        T, H, W = video.shape[:3]
        if hints is None or hints.object_point is None:
            raise BackgroundError("ObjectPointSegmenter needs hints.object_point (u, v) in hints.object_frame")
        k = hints.object_frame
        if not 0 <= k < T:
            raise BackgroundError(f"object_frame {k} out of range for {T} frames")
        box_half = max(4, round(self.box_fraction * min(H, W)))
        base = grabcut_from_point(video[k], hints.object_point, box_half, self.grabcut_iterations)
        offsets = self._offsets(video, base, hints)
        masks = np.stack([_shift_mask(base, int(dx), int(dy)) for dx, dy in offsets])
        return dilate_masks(masks, self.margin_px)

    def _offsets(self, video: np.ndarray, base: np.ndarray, hints: SegmentHints) -> np.ndarray:
        """``(T, 2)`` integer translation ``(dx, dy)`` of the object relative to the prompt frame."""
        T = video.shape[0]
        k = hints.object_frame
        first = 0 if hints.grasp_frame is None else hints.grasp_frame
        last = T - 1 if hints.release_frame is None else hints.release_frame
        offsets = np.zeros((T, 2), dtype=int)
        if hints.gripper_track is not None:
            track = np.asarray(hints.gripper_track, dtype=np.float64)
            anchor = track[int(np.clip(k, first, last))]
            for t in range(T):
                offsets[t] = np.round(track[int(np.clip(t, first, last))] - anchor)
            return offsets
        ys, xs = np.nonzero(base)
        if ys.size == 0:
            return offsets
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        template = video[k, y0:y1, x0:x1]
        template_mask = base[y0:y1, x0:x1].astype(np.uint8)
        for order in (range(k + 1, T), range(k - 1, -1, -1)):
            previous = np.zeros(2, dtype=int)
            for t in order:
                if t < first or t > last:  # at rest: hold the translation of the nearest moving frame
                    offsets[t] = previous
                    continue
                previous = self._match(video[t], template, template_mask, (x0, y0), previous)
                offsets[t] = previous
        return offsets

    def _match(
        self, frame: np.ndarray, template: np.ndarray, mask: np.ndarray, origin: tuple[int, int], guess: np.ndarray
    ) -> np.ndarray:
        """Translation of ``template`` in ``frame`` near ``origin + guess`` by masked SSD.

        The object stays at ``guess`` while it still matches there within ``stay_tolerance`` (at rest), and
        keeps ``guess`` when no position matches within ``lost_tolerance`` (hidden by the gripper).
        """
        H, W = frame.shape[:2]
        th, tw = template.shape[:2]
        x0, y0 = origin[0] + int(guess[0]) - self.search_px, origin[1] + int(guess[1]) - self.search_px
        sx0, sy0 = max(0, x0), max(0, y0)
        sx1, sy1 = min(W, x0 + tw + 2 * self.search_px), min(H, y0 + th + 2 * self.search_px)
        if sx1 - sx0 < tw or sy1 - sy0 < th:
            return guess
        result = cv2.matchTemplate(frame[sy0:sy1, sx0:sx1], template, cv2.TM_SQDIFF, mask=mask)
        result /= max(1.0, float(mask.sum()) * template.shape[2])  # mean squared difference per value
        gx, gy = origin[0] + int(guess[0]) - sx0, origin[1] + int(guess[1]) - sy0
        if 0 <= gy < result.shape[0] and 0 <= gx < result.shape[1] and result[gy, gx] <= self.stay_tolerance**2:
            return guess
        lowest, _, best, _ = cv2.minMaxLoc(result)
        if lowest > self.lost_tolerance**2:
            return guess
        return np.array([sx0 + best[0] - origin[0], sy0 + best[1] - origin[1]], dtype=int)


# --------------------------------------------------------------------------------------------------
# Twin-guided
# --------------------------------------------------------------------------------------------------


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
        return _params_of(self)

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


# --------------------------------------------------------------------------------------------------
# SAM2 (optional)
# --------------------------------------------------------------------------------------------------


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
        return _params_of(self)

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
