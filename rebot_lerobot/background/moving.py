"""Video-only segmentation of a static-camera robot video: :class:`MovingForegroundSegmenter`.

It builds a robust per-pixel background model (a weighted temporal *mode* in CIE Lab, robust to a robot
that sweeps over a pixel in more than half of the frames), thresholds each frame's difference to it with
hysteresis, grows attached shadows, repairs "ghosts" (the model holding a robot that stood still), cleans
the masks, and iterates: the model is re-estimated from unmasked samples only. Objects the robot moves
are found too: where they rested before or after, they differ from the mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numba
import numpy as np

from rebot_lerobot.background.arrays import (
    VideoLike,
    as_video,
    check_masks,
    evenly_spaced,
    fit_channel_affine,
    params_of,
    rgb_to_lab,
)
from rebot_lerobot.background.masks import (
    dilate_masks,
    disk,
    fill_small_holes,
    hysteresis,
    remove_small_components,
    temporal_close,
)
from rebot_lerobot.background.segment import SegmentHints
from rebot_lerobot.threads import split_in_two

# --------------------------------------------------------------------------------------------------
# Background model
# --------------------------------------------------------------------------------------------------


def weighted_mode(samples: np.ndarray, weights: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel mode of ``N`` samples: the densest cluster, not the median.

    For each pixel, every sample with weight > 0 scores the summed weight of the samples within
    ``radius`` of it; the best-scoring sample's neighbours form the mode cluster. Unlike the median this
    stays on the background when the robot covers a pixel in more than half of the frames but with a
    changing appearance (different links, shadows, motion blur). Compiled, on two threads.

    Args:
        samples: ``(N, P, C)`` float32 feature per sample and pixel (Lab colour).
        weights: ``(N, P)`` float32 sample weights (0 = unusable, e.g. masked).
        radius: Cluster radius in feature units (Lab ΔE).

    Returns:
        ``(members, has_any)``: ``(N, P)`` float32 weights of the samples in each pixel's mode cluster
        (zero outside it) and ``(P,)`` bool, ``False`` where no sample had weight.
    """
    count, pixels, _ = samples.shape
    samples = np.ascontiguousarray(samples, dtype=np.float32)
    weights = np.ascontiguousarray(weights, dtype=np.float32)
    members = np.zeros((count, pixels), dtype=np.float32)
    r2 = np.float32(float(radius) ** 2)
    split_in_two(lambda start, stop: _mode_members(samples, weights, r2, members, start, stop), pixels)
    has_any = (weights > 0).any(axis=0)
    return members, has_any


@numba.njit(cache=True, nogil=True)
def _mode_members(
    samples: np.ndarray, weights: np.ndarray, r2: np.float32, members: np.ndarray, start: int, stop: int
) -> None:
    """:func:`weighted_mode` of pixels ``start .. stop``: ``samples`` ``(N, P, C)``, ``weights`` and
    ``members`` ``(N, P)`` (pixel by pixel: neighbouring pixels share cache lines, so no transpose).
    Ties go to the first sample, as ``argmax``."""
    count, channels = samples.shape[0], samples.shape[2]
    for p in range(start, stop):
        best, best_score = 0, np.float32(-np.inf)
        for i in range(count):
            score = np.float32(-1.0)
            if weights[i, p] > 0:
                score = np.float32(0.0)
                for j in range(count):
                    d2 = np.float32(0.0)
                    for c in range(channels):
                        diff = samples[i, p, c] - samples[j, p, c]
                        d2 += diff * diff
                    if d2 < r2:
                        score += weights[j, p]
            if score > best_score:
                best, best_score = i, score
        for j in range(count):
            d2 = np.float32(0.0)
            for c in range(channels):
                diff = samples[best, p, c] - samples[j, p, c]
                d2 += diff * diff
            members[j, p] = weights[j, p] if d2 < r2 else np.float32(0.0)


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
        return params_of(self)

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
        model = evenly_spaced(T, self.max_model_frames)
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
