"""The scene's key light, fitted to the shadow the real robot casts in the real video.

The background stage removes the real robot together with its attached shadow, so where the real frame
is darker than its background the darkening is (mostly) the robot's shadow. The twin, registered to the
video, casts a shadow from any candidate light (:class:`~rebot_lerobot.twin.shadow.ShadowCaster`); the fit
picks the point light whose shadow, blurred by a penumbra and scaled by a strength, explains most of the
observed darkening over a few frames. The compositor then draws the new scene's shadow (sim robot and new
object) from that light, where the real robot's shadow was removed.

Evidence per frame, at a working resolution: darkening ``d = 1 - Y(frame) / Y(background)`` (Rec. 601
luma; the background raised where the frames show a pixel brighter, :func:`shadow_reference`), kept where
the background is not black, where the colour ratio is the same in every channel (a shadow scales colour;
the original object, moved, does not) and outside the twin robot (dilated: the real
robot itself is there). Model: ``d = strength * blur(coverage, softness)``; for a given light the best
strength is a least-squares one and the score is the fraction of the darkening's energy the model
explains, ``explained = (sum d p)^2 / (sum p^2 sum d^2)``. Search: a grid of directions at one distance,
then a pattern search over azimuth, elevation and distance. The found light's strength per camera is then
the median darkening where its shadow is full and the frame is darkened at all (:func:`core_strength`):
the least-squares one also averages in, as no darkening, the shadow the evidence cannot see (most likely that
of links that never move: it lies in every frame, so the reference keeps it). A light is used only when it explains at
least ``min_explained`` and darkens by at least ``min_strength`` (diffuse lighting, or a camera so wrong
that no shadow lines up, gives no cast shadow: the contact shadow alone, as before).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import cv2
import mujoco
import numpy as np

from rebot_lerobot.calibrate.layer_lighting import LayerLighting
from rebot_lerobot.timing import stage
from rebot_lerobot.twin.scene import Scene
from rebot_lerobot.twin.shadow import ShadowCaster, light_position

LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


@dataclass(frozen=True)
class LightFitConfig:
    """Options of :func:`fit_light`.

    Attributes:
        width_px: Working width of the real frames, pixels (shadows are soft; 160 keeps the fit ~1-3 s).
        frames: Frames used, evenly spaced over the episode.
        azimuth_step_deg: Grid step of the light's azimuth around the workspace, degrees.
        elevations_deg: Grid of the light's elevation above the table, degrees.
        distance_m: Grid distance of the light from the workspace centre, metres (refined after).
        min_distance_m: Nearest a light may be to the workspace centre, metres (a lamp, not a torch held
            beside the arm: a light close to the robot throws a shadow that can line up with anything).
        softness_px: Penumbra blurs tried (Gaussian sigma at the working width, pixels).
        min_explained: Smallest explained fraction of the darkening for a light to be used.
        min_strength: Smallest darkening (0..1) for a light to be used.
        light_size_px: Side of the light's image, pixels.
        max_refinements: Most rounds of each local search after the grid.
        starts: Local searches, from the best grid lights a grid step or more apart (the score has more
            than one basin: a far, blurred light lines up roughly with a shadow a near, sharp one fits).
        dilate_fraction: Twin robot mask dilation, fraction of the working width (the real robot's rim).
        core_coverage: A pixel is in the shadow's core where the blurred shadow covers it this much (0..1).
        core_min_pixels: Darkened core pixels (over the frames) needed for :func:`core_strength`; with fewer
            the least-squares strength stays.
    """

    width_px: int = 160
    frames: int = 4
    azimuth_step_deg: float = 20.0
    elevations_deg: tuple[float, ...] = (30.0, 45.0, 60.0, 75.0, 88.0)
    distance_m: float = 1.8
    min_distance_m: float = 1.0
    softness_px: tuple[float, ...] = (0.3, 0.6, 1.2, 2.4, 4.8)
    min_explained: float = 0.4
    min_strength: float = 0.05
    light_size_px: int = 160
    max_refinements: int = 16
    starts: int = 3
    dilate_fraction: float = 0.03
    core_coverage: float = 0.9
    core_min_pixels: int = 50

    def __post_init__(self) -> None:
        if self.width_px < 32 or self.frames < 1 or self.light_size_px < 16:
            raise ValueError("width_px >= 32, frames >= 1 and light_size_px >= 16 are needed")
        if not 0 < self.azimuth_step_deg <= 90 or not self.elevations_deg or not self.softness_px:
            raise ValueError("azimuth_step_deg in (0, 90], and elevations and softnesses to try, are needed")


@dataclass(frozen=True)
class CameraShade:
    """How a light's shadow shows in one camera.

    Attributes:
        strength: Darkening of the table in full shadow, 0..1 (exposure differs per camera).
        softness_px: Penumbra, Gaussian sigma in pixels at the camera's full resolution.
        explained: Fraction of this camera's observed darkening the shadow explains (0..1).
    """

    strength: float
    softness_px: float
    explained: float


@dataclass(frozen=True)
class LightEstimate:
    """A scene's fitted key light (one for every camera of the episode).

    Attributes:
        position_m: The light, world frame, metres; None when no light explains the darkening.
        target_m: The workspace centre the light was searched around (on the table), metres.
        reach_m: Radius around ``target_m`` that casts (the light's image covers it), metres.
        explained: Fraction of the darkening of all cameras the shadow explains (0..1).
        cameras: Camera -> its shade (cameras where the light is used).
        reason: Why no light is used, when none is.
        search: The best light's azimuth, elevation, distance and what the search tried.
        layer: The intensities the sim layer is lit with (:mod:`rebot_lerobot.calibrate.layer_lighting`),
            or None for the twin's own.
    """

    position_m: tuple[float, float, float] | None
    target_m: tuple[float, float, float]
    reach_m: float
    explained: float = 0.0
    cameras: dict[str, CameraShade] = field(default_factory=dict)
    reason: str | None = None
    search: dict[str, float] = field(default_factory=dict)
    layer: LayerLighting | None = None

    def shade(self, camera: str) -> CameraShade | None:
        """The camera's shade, or None where no cast shadow is drawn."""
        return self.cameras.get(camera) if self.position_m is not None else None

    def to_json(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> LightEstimate:
        position = data.get("position_m")
        return cls(
            position_m=tuple(float(x) for x in position) if position is not None else None,  # type: ignore[arg-type]
            target_m=tuple(float(x) for x in data["target_m"]),  # type: ignore[arg-type]
            reach_m=float(data["reach_m"]),
            explained=float(data.get("explained", 0.0)),
            cameras={name: CameraShade(**shade) for name, shade in data.get("cameras", {}).items()},
            reason=data.get("reason"),
            search={k: float(v) for k, v in data.get("search", {}).items()},
            layer=LayerLighting.from_json(data["layer"]) if data.get("layer") else None,
        )


@dataclass(frozen=True)
class ShadowEvidence:
    """What one camera shows of the real robot's shadow at the fit's frames.

    At any size of the camera's aspect (the fit reads them at :attr:`LightFitConfig.width_px`; given at that
    size, nothing is resized).

    Attributes:
        frames: ``(n, H, W, 3)`` uint8 real frames.
        backgrounds: ``(n, H, W, 3)`` uint8 their backgrounds (robot, object and attached shadows removed).
        exclude: ``(n, H, W)`` bool the twin robot at each frame (the real robot is there, not its shadow).
    """

    frames: np.ndarray
    backgrounds: np.ndarray
    exclude: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.frames)
        if not n or len(self.backgrounds) != n or len(self.exclude) != n:
            raise ValueError(
                f"frames, backgrounds and masks differ in number: {n}, {len(self.backgrounds)}, {len(self.exclude)}"
            )
        if self.frames.shape != self.backgrounds.shape or self.frames.shape[:3] != self.exclude.shape:
            raise ValueError(
                f"frames {self.frames.shape}, backgrounds {self.backgrounds.shape} and masks "
                f"{self.exclude.shape} differ in size"
            )


def _light_key(azimuth: float, elevation: float, distance: float) -> tuple[float, float, float]:
    """A light's place in the score table: the same light reached by two searches is scored once."""
    return round(azimuth % 360.0, 3), round(elevation, 3), round(distance, 3)


def _apart(a: tuple[float, ...], b: tuple[float, ...], azimuth_deg: float, elevation_deg: float) -> bool:
    """Whether two grid lights are more than a grid step apart in azimuth or elevation."""
    azimuth = abs((a[0] - b[0] + 180.0) % 360.0 - 180.0)
    return azimuth > azimuth_deg * 1.01 or abs(a[1] - b[1]) > elevation_deg * 1.01


def _pattern_search(
    light: tuple[float, float, float], score: Callable[[float, float, float], float], config: LightFitConfig
) -> tuple[float, float, float]:
    """Move to the best of the 26 neighbours while one is better, else halve the steps (azimuth, elevation in
    degrees, distance in metres); stop when the azimuth step is under half a degree."""
    steps = np.array([config.azimuth_step_deg / 2, 7.5, 0.25 * config.distance_m])
    for _ in range(config.max_refinements):
        azimuth, elevation, distance = light
        around = [
            (azimuth + da, float(np.clip(elevation + de, 15.0, 89.0)), distance + dd)
            for da in (-steps[0], 0.0, steps[0])
            for de in (-steps[1], 0.0, steps[1])
            for dd in (-steps[2], 0.0, steps[2])
        ]
        best = max(around, key=lambda c: score(*c))
        if score(*best) <= score(*light):
            steps /= 2
            if steps[0] < 0.5:  # finer than the evidence resolves
                break
        else:
            light = best
    return light


def working_size(height: int, width: int, width_px: int) -> tuple[int, int]:
    """``(height, width)`` pixels of an image of ``height`` x ``width`` scaled to ``width_px`` across (the fit's
    working size, as :meth:`~rebot_lerobot.twin.shadow.ShadowCaster.cast` scales a camera)."""
    return max(1, round(height * width_px / width)), int(width_px)


def darkening_evidence(
    frames: np.ndarray, backgrounds: np.ndarray, exclude: np.ndarray, width_px: int, dilate_fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the darkening ``(n, h, w)`` float32 in [0, 1] and where it counts ``(n, h, w)`` bool.

    Args:
        frames: ``(n, H, W, 3)`` uint8 real frames.
        backgrounds: ``(n, H, W, 3)`` uint8 their backgrounds (robot, object and attached shadows removed).
        exclude: ``(n, H, W)`` bool where the darkening is not a shadow (the twin robot at that frame).
        width_px: Working width.
        dilate_fraction: Growth of ``exclude``, a fraction of the working width.
    """
    size = working_size(*frames.shape[1:3], width_px)[::-1]  # cv2's (w, h); frames already this size stay as they are
    radius = max(1, round(dilate_fraction * width_px))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    darkening, valid = [], []
    for frame, background, excluded in zip(frames, backgrounds, exclude, strict=True):
        f = cv2.resize(frame, size, interpolation=cv2.INTER_AREA).astype(np.float32) + 1.0
        b = cv2.resize(background, size, interpolation=cv2.INTER_AREA).astype(np.float32) + 1.0
        ratio = f / b
        luma_ratio = (f @ LUMA) / (b @ LUMA)
        grey = np.abs(ratio - luma_ratio[..., None]).max(axis=-1) < 0.12  # a shadow scales every channel alike
        out = cv2.resize(excluded.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        out = cv2.dilate(out, kernel).astype(bool)
        darkening.append(np.clip(1.0 - luma_ratio, 0.0, 1.0))
        valid.append(grey & ~out & (b @ LUMA > 13.0))
    return np.stack(darkening), np.stack(valid)


def shadow_reference(
    frames: np.ndarray,
    backgrounds: np.ndarray,
    removed: np.ndarray,
    percentile: float = 90.0,
    margin_fraction: float = 0.03,
    min_frames: int = 3,
) -> np.ndarray:
    """Backgrounds ``(T, H, W, 3)`` uint8 to measure darkening against: each pixel raised to a bright
    ``percentile`` of the real frames that show it (outside ``removed`` grown by ``margin_fraction`` of the
    diagonal), where at least ``min_frames`` do.

    A shadow only darkens, and the background stage's temporal fill keeps a shadow that lies on a pixel in
    most of the frames that show it (a light nearly overhead keeps the arm's shadow under the arm): against
    such a background that shadow is no darkening. The lab Panda's scene 0 (key light 76 degrees up): the
    light fit explained 0.29 / 0.12 of the darkening against its inpainted backgrounds (no light), 0.64 / 0.50
    against this reference with the twin robot left out (lights 1-4 cm from the true one; 0.95 against the true
    robot-free render); the shared Bridge episodes 0.03-0.06 -> 0.10-0.17, still no light (ad-hoc
    ``/tmp/s17/ref_check.py``).

    Args:
        frames: ``(T, H, W, 3)`` uint8 real frames.
        backgrounds: ``(T, H, W, 3)`` uint8 their backgrounds.
        removed: ``(T, H, W)`` bool pixels that do not show the background (the twin robot at each frame).
        percentile: Which of the frames that show a pixel it takes (0-100).
        margin_fraction: Growth of ``removed`` (the real robot's rim and motion blur), a fraction of the diagonal.
        min_frames: Frames that must show a pixel for it to be raised.
    """
    if frames.shape != backgrounds.shape or frames.shape[:3] != removed.shape:
        raise ValueError(f"frames {frames.shape}, backgrounds {backgrounds.shape}, removed {removed.shape} differ")
    T, H, W = removed.shape
    radius = max(1, round(margin_fraction * float(np.hypot(W, H))))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    hidden = np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in removed])
    shown = (~hidden).sum(axis=0)  # (H, W) frames that show each pixel
    # Hidden samples sort first (-1 below every level): the k-th shown sample is at T - shown + k.
    ordered = np.sort(np.where(hidden[..., None], np.int16(-1), frames.astype(np.int16)), axis=0)
    rank = np.floor(percentile / 100.0 * np.maximum(shown - 1, 0)).astype(np.int64)
    index = np.clip(T - shown + rank, 0, T - 1)[None, :, :, None]
    bright = np.take_along_axis(ordered, np.broadcast_to(index, (1, H, W, 3)), axis=0)[0]
    raised = np.maximum(backgrounds, np.clip(bright, 0, 255).astype(np.uint8)[None])
    return np.where((shown >= min_frames)[None, :, :, None], raised, backgrounds)


def core_strength(
    darkening: np.ndarray,
    valid: np.ndarray,
    coverage: np.ndarray,
    min_strength: float,
    core_coverage: float,
    min_pixels: int,
) -> float | None:
    """A shadow's strength (0..1) from the darkening inside its core, or None where too little of it is seen.

    Where a light's shadow is full, the real frame is darkened by the strength, or not at all where the
    evidence cannot see that shadow: most likely where the reference keeps the shadow of links that never move
    (it lies there in every frame; not mapped pixel by pixel), and where a shadow a little misplaced misses at
    its edges. The darkening there is two clusters,
    zero and the strength, and a least-squares fit lands between them (lab Panda, scene 0, the camera its
    static links shadow most: 0.19-0.24 where the true shadow darkens by 0.39; 38-52 % of its core pixels read
    no darkening). The median over the darkened core pixels is the strength's cluster.

    Args:
        darkening: ``(n, h, w)`` observed darkening, 0..1 (:func:`darkening_evidence`).
        valid: ``(n, h, w)`` bool where it counts.
        coverage: ``(n, h, w)`` the light's blurred shadow at the same frames, 0..1.
        min_strength: Darkening below this is not darkened.
        core_coverage: Coverage from which a pixel is in the core.
        min_pixels: Fewest darkened core pixels to answer from.
    """
    darkened = valid & (coverage >= core_coverage) & (darkening >= min_strength)
    if int(darkened.sum()) < min_pixels:
        return None
    return float(np.median(darkening[darkened]))


def workspace_sphere(scene: Scene, states: Sequence[mujoco.MjData], table_z_m: float) -> tuple[np.ndarray, float]:
    """Centre (on the table, metres) and radius (m) of a sphere holding every robot body over ``states``."""
    bodies = sorted(scene.robot_body_ids)
    points = np.concatenate([state.xpos[bodies] for state in states])
    centre = np.array([*np.median(points[:, :2], axis=0), table_z_m])
    radius = float(np.linalg.norm(points - centre, axis=1).max()) + 0.12  # links reach past their frames
    return centre, radius


def fit_light(
    scene: Scene,
    table_z_m: float,
    states: Sequence[mujoco.MjData],
    evidence: dict[str, ShadowEvidence],
    config: LightFitConfig | None = None,
) -> LightEstimate:
    """The point light whose twin shadow explains the darkening of the real frames against their backgrounds.

    Args:
        scene: The twin, robot only, with the cameras of ``evidence`` registered to the video.
        table_z_m: Table top height, metres (the plane shadows fall on).
        states: The twin's state at each evidence frame (``copy.copy(scene.data)``).
        evidence: Camera -> its frames, backgrounds and twin masks at those states.
        config: Options.
    """
    config = config or LightFitConfig()
    if not states or not evidence:
        raise ValueError("fitting a light needs at least one frame and one camera")
    for name, shown in evidence.items():
        if len(shown.frames) != len(states):
            raise ValueError(f"camera {name}: {len(shown.frames)} frames for {len(states)} twin states")
    target, reach = workspace_sphere(scene, states, table_z_m)
    caster = ShadowCaster(scene, table_z_m, config.light_size_px, reach)
    with stage("light fit"):
        observed = {
            name: darkening_evidence(e.frames, e.backgrounds, e.exclude, config.width_px, config.dilate_fraction)
            for name, e in evidence.items()
        }
        weights = {name: valid.astype(np.float32) for name, (_, valid) in observed.items()}
        weighted = {name: darkening * weights[name] for name, (darkening, _) in observed.items()}
        energy = {name: float((weighted[name] * darkening).sum()) for name, (darkening, _) in observed.items()}
        total_energy = sum(energy.values())
        scores: dict[tuple[float, float, float], tuple[float, dict[str, tuple[float, float, float]]]] = {}

        def score(azimuth: float, elevation: float, distance: float) -> float:
            """Explained fraction of every camera's darkening by one light (each camera's shade kept)."""
            key = _light_key(azimuth, elevation, distance)
            if key not in scores:
                scores[key] = (0.0, {})
                if distance >= max(config.min_distance_m, reach + 0.05) and total_energy > 0:
                    view = caster.view(light_position(target, azimuth, elevation, distance), target)
                    masks = [caster.light_mask(view, state) for state in states]
                    shades, explained_energy = {}, 0.0
                    for name in evidence:
                        coverages = [caster.cast(view, name, mask=m, width=config.width_px) for m in masks]
                        best = (0.0, 0.0, config.softness_px[0])  # (explained energy, strength, softness)
                        for softness in config.softness_px:
                            dp = pp = 0.0
                            for coverage, dk, wk in zip(coverages, weighted[name], weights[name], strict=True):
                                p = cv2.GaussianBlur(coverage, (0, 0), softness)
                                dp += float((dk * p).sum())
                                pp += float((wk * p * p).sum())
                            if pp > 0 and dp > 0 and dp * dp / pp > best[0]:
                                best = (dp * dp / pp, dp / pp, softness)
                        shades[name] = best
                        explained_energy += best[0]
                    scores[key] = (explained_energy / total_energy, shades)
            return scores[key][0]

        grid = [
            (float(azimuth), elevation, config.distance_m)
            for elevation in config.elevations_deg
            for azimuth in np.arange(0.0, 360.0, config.azimuth_step_deg)
        ]
        ranked = sorted(grid, key=lambda c: -score(*c))
        starts: list[tuple[float, float, float]] = []
        for candidate in ranked:  # the best grid lights, apart by more than a grid step (other basins)
            if len(starts) == config.starts:
                break
            if all(_apart(candidate, start, config.azimuth_step_deg, 15.0) for start in starts):
                starts.append(candidate)
        light = ranked[0]
        # A local search raises a grid light's score by 10-20 % (lab scenes: 0.80 -> 0.95); one at half the
        # threshold is no light, and diffuse lighting (real Bridge: 0.05-0.17 after a search) stops here.
        if score(*light) >= config.min_explained / 2:
            light = max((_pattern_search(start, score, config) for start in starts), key=lambda c: score(*c))
    explained, shades = scores[_light_key(*light)]
    if explained >= config.min_explained:
        with stage("light fit"):
            view = caster.view(light_position(target, *light), target)
            masks = [caster.light_mask(view, state) for state in states]
            for name, (part, least_squares, softness) in shades.items():
                if least_squares < config.min_strength:
                    continue  # which cameras are shaded stays the least-squares fit's call
                coverage = np.stack([cv2.GaussianBlur(caster.cast(view, name, mask=m, width=config.width_px), (0, 0),
                                                      softness) for m in masks])  # fmt: skip
                core = core_strength(observed[name][0], observed[name][1], coverage, config.min_strength,
                                     config.core_coverage, config.core_min_pixels)  # fmt: skip
                if core is not None:
                    shades[name] = (part, core, softness)
    search = {
        "azimuth_deg": round(float(light[0]) % 360.0, 2),
        "elevation_deg": round(float(light[1]), 2),
        "distance_m": round(float(light[2]), 3),
        "lights_tried": float(len(scores)),
        "frames": float(len(states)),
    }
    common = {"target_m": tuple(float(x) for x in target), "reach_m": round(reach, 4), "search": search}
    kept = {
        name: CameraShade(
            strength=round(min(strength, 0.95), 4),
            softness_px=round(softness * scene.config.cameras[name].width / config.width_px, 3),
            explained=round(part / energy[name], 4) if energy[name] > 0 else 0.0,
        )
        for name, (part, strength, softness) in shades.items()
        if strength >= config.min_strength
    }
    if explained < config.min_explained or not kept:
        reason = (
            f"no light explains the darkening (best {explained:.2f} of its energy, needs {config.min_explained}; "
            f"cameras darkened by {config.min_strength} or more: {len(kept)})"
        )
        return LightEstimate(position_m=None, explained=round(explained, 4), reason=reason, **common)  # type: ignore[arg-type]
    position = light_position(target, *light)
    return LightEstimate(
        position_m=tuple(float(x) for x in position),  # type: ignore[arg-type]
        explained=round(explained, 4),
        cameras=kept,
        **common,  # type: ignore[arg-type]
    )
