"""The key light a source episode's composites are shaded with: fitted once per episode, kept on disk.

After registration and background removal, the robot-only twin is replayed (physics only) and, at a few
states spread over the episode, the light is fitted to the real robot's shadow in every composited camera
(:func:`rebot_lerobot.calibrate.light.fit_light`), and the intensities the sim layer is lit with are
fitted to the real robot's look in the same frames (:mod:`rebot_lerobot.calibrate.layer_lighting`).
Registration fits ``time_offset_frames`` per camera (video frame ``t`` shows state ``t + offset``), so
each camera's evidence is read at the video frame of each state. The result, a light or the reason there
is none, is one JSON file per episode keyed by what it depends on (the frames and backgrounds it read,
the cameras, the twin's states and the fit's options).

Layout: ``ROOT/<episode>/<hash>.json``, written atomically.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import logging
from pathlib import Path

import cv2
import mujoco
import numpy as np

from rebot_lerobot.background.episode import RealShadow, masks_at_video_times
from rebot_lerobot.background.masks import dilate_masks
from rebot_lerobot.calibrate.layer_lighting import fit_layer_lighting
from rebot_lerobot.calibrate.light import (
    LightEstimate,
    LightFitConfig,
    ShadowEvidence,
    fit_light,
    shadow_reference,
    working_size,
)
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.paths import content_key, episode_folder, pixels_key, read_cached, write_json_atomic
from rebot_lerobot.replay.env import ReplayEnv, ReplayPlan
from rebot_lerobot.synth.composite import CastShadow
from rebot_lerobot.timing import stage
from rebot_lerobot.twin.scene import Scene
from rebot_lerobot.twin.shadow import LightView, ShadowCaster

LIGHT_IMAGE_PX = 320
"""Most pixels on a side of the light's image the cast shadows are drawn from (and at most the first
camera's height, whose renderer draws it): a light 2 m away seeing the WidowX's workspace puts 3 mm of
table in a pixel, about 4 of Bridge's 640x480 pixels. Lab WidowX episodes (true camera and background,
ad-hoc): 192 px left the shadow blocky; 240 / 320 / 480 px gave whole frames within 0.1 dB of each other
(29.41-29.58 and 31.11-31.72 dB), at 6.6 ms a light image at 320 and 11 ms at 480 on this CPU."""


def light_caster(
    scene: Scene, cameras: dict[str, CameraCalibration], table_z_m: float, light: LightEstimate
) -> tuple[ShadowCaster, LightView]:
    """The caster of ``light``'s shadows on the table plane in ``cameras`` (a light with a position), its view
    drawn by the first camera's renderer (no new GL context), :data:`LIGHT_IMAGE_PX` at most."""
    assert light.position_m is not None
    first = next(iter(cameras.values()))
    size = min(LIGHT_IMAGE_PX, first.width, first.height)
    caster = ShadowCaster(scene, table_z_m, size, light.reach_m, renderer_size=(first.height, first.width))
    return caster, caster.view(np.asarray(light.position_m), np.asarray(light.target_m))


CACHE_VERSION = 6
"""Bumped when results change in ways the inputs and options do not capture."""

logger = logging.getLogger(__name__)


def fit_states(num_states: int, count: int) -> np.ndarray:
    """``(count,)`` state indices spread over an episode (its ends left out: the robot at rest casts on
    itself and the base, which says little of the light)."""
    return np.unique(np.linspace(0, num_states - 1, count + 2).round().astype(int)[1:-1])


def video_frame(state: int, calibration: CameraCalibration, num_frames: int) -> int:
    """The video frame that shows ``state`` (the registration's ``time_offset_frames``)."""
    offset = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
    return int(np.clip(round(state - offset), 0, num_frames - 1))


def episode_light(
    episode: Episode,
    real: dict[str, np.ndarray],
    backgrounds: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    plan: ReplayPlan,
    tracking: str = "state",
    max_visual_faces: int | None = 2000,
    cache_dir: Path | None = None,
    config: LightFitConfig | None = None,
    shadow_reference_frames: bool = False,
    pixels: str | None = None,
) -> LightEstimate:
    """The episode's key light, from the cache or fitted.

    Args:
        episode: The source episode.
        real: Camera -> ``(T, H, W, 3)`` uint8 real frames.
        backgrounds: Camera -> ``(T, H, W, 3)`` uint8 backgrounds.
        cameras: Camera -> calibration at the frames' size (the composited cameras).
        plan: The episode's replay plan (its table height is the plane shadows fall on).
        tracking: Replay tracking mode (as the variants replay).
        max_visual_faces: Visual mesh budget of the twin (as the variants render).
        cache_dir: Cache folder, or None.
        config: Fit options.
        shadow_reference_frames: Measure the darkening against
            :func:`~rebot_lerobot.calibrate.light.shadow_reference` of the real frames (the twin robot at every
            frame left out), so that a shadow the background kept is darkening again; else against
            ``backgrounds`` as they are.
        pixels: :func:`~rebot_lerobot.paths.pixels_key` of ``real`` and ``backgrounds`` in ``cameras``, when the
            caller has it.
    """
    config = config or LightFitConfig()
    states_index = fit_states(len(episode.state), config.frames)
    picked = {name: [video_frame(int(s), cameras[name], len(real[name])) for s in states_index] for name in cameras}
    path = None
    if cache_dir is not None:
        pixels = pixels or pixels_key(real, backgrounds, cameras)
        path = _cache_path(cache_dir, episode, pixels, cameras, picked, tracking, max_visual_faces, config,
                           shadow_reference_frames)  # fmt: skip
        cached = read_cached(path, LightEstimate.from_json)
        if cached is not None:
            return cached
    env = ReplayEnv(episode, object=None, cameras=cameras, tracking=tracking, obs_mode="state", plan=plan,
                    max_visual_faces=max_visual_faces)  # fmt: skip
    wanted = set(int(s) for s in states_index)
    states: list[mujoco.MjData] = []
    masks: dict[str, list[np.ndarray]] = {name: [] for name in cameras}
    every: dict[str, list[np.ndarray]] = {name: [] for name in cameras}  # the robot at every state, if asked
    # Everything the shadow is fitted to is read at the fit's working size (shadows are soft), so the twin
    # is drawn there and the frames shrunk once: at full size, masks and reference were 2.8 of the 5.3 s a
    # Bridge episode's light took (session 19's profile).
    size = {name: working_size(c.height, c.width, config.width_px) for name, c in cameras.items()}

    def shrunk(frames: np.ndarray, name: str) -> np.ndarray:
        return np.stack([cv2.resize(f, size[name][::-1], interpolation=cv2.INTER_AREA) for f in frames])

    def keep(t: int, observation: dict) -> None:
        if t not in wanted and not shadow_reference_frames:
            return
        for name in cameras:
            drawn = env.scene.render(name, rgb=False, size=size[name])["robot_mask"]
            if shadow_reference_frames:
                every[name].append(drawn)
            if t in wanted:
                masks[name].append(drawn)
        if t in wanted:
            states.append(copy.copy(env.scene.data))

    try:
        with stage("light fit"):
            env.replay(frame_callback=keep)
            if shadow_reference_frames:  # every frame is read: shrunk once, the picked ones taken from them
                small = {name: shrunk(real[name], name) for name in cameras}
                shown = {name: small[name][picked[name]] for name in cameras}
                against = {name: shadow_reference(small[name], shrunk(backgrounds[name], name),
                                                  _at_video_frames(np.stack(every[name]), cameras[name],
                                                                   len(real[name])))[picked[name]]
                           for name in cameras}  # fmt: skip
            else:
                shown = {name: shrunk(real[name][picked[name]], name) for name in cameras}
                against = {name: shrunk(backgrounds[name][picked[name]], name) for name in cameras}
            evidence = {name: ShadowEvidence(shown[name], against[name], np.stack(masks[name])) for name in cameras}
        light = fit_light(env.scene, plan.table_height_m, states, evidence, config)
        with stage("light fit"):
            position = None if light.position_m is None else np.asarray(light.position_m)
            layer = fit_layer_lighting(env.scene, states, {name: real[name][picked[name]] for name in cameras},
                                       position, np.asarray(light.target_m))  # fmt: skip
        light = dataclasses.replace(light, layer=layer)
    finally:
        env.close()
    if light.position_m is None:
        logger.info("%s: no cast shadows (%s)", episode.episode_id, light.reason)
    if path is not None:
        write_json_atomic(path, light.to_json())
    return light


def _at_video_frames(masks: np.ndarray, calibration: CameraCalibration, num_frames: int) -> np.ndarray:
    """Twin masks ``(T, H, W)`` at state times as the ``num_frames`` video frames of the camera see them
    (video frame ``t`` shows state ``t + time_offset_frames``: both neighbours)."""
    shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
    index = np.clip(np.arange(num_frames), 0, len(masks) - 1)  # a video a frame longer or shorter
    return masks_at_video_times(masks, shift)[index]


def _cache_path(
    root: Path, episode: Episode, pixels: str, cameras: dict[str, CameraCalibration], picked: dict[str, list[int]],
    tracking: str, max_visual_faces: int | None, config: LightFitConfig, shadow_reference_frames: bool,
) -> Path:  # fmt: skip
    meta = {
        "version": CACHE_VERSION,
        "cameras": {n: c.to_json() for n, c in sorted(cameras.items())},
        "picked": picked,
        "tracking": tracking,
        "faces": max_visual_faces,
        "config": dataclasses.asdict(config),
        "shadow_reference": shadow_reference_frames,
        "pixels": pixels,  # every frame and background (the reference, when asked for, reads them all)
    }
    return Path(root) / episode_folder(episode.episode_id) / f"{content_key(meta, [episode.state])}.json"


SHADOW_MARGIN_FRACTION = 0.01
"""Margin added around the twin's cast shadow when the real one is removed from the background, fraction of
the image diagonal (the light and the camera are fitted, not known), beyond its penumbra."""


def shadow_tag(light: LightEstimate) -> str:
    """Names the shadows a light casts (for the background cache): the light, and the masks' version."""
    blob = json.dumps({"light": light.to_json(), "margin": SHADOW_MARGIN_FRACTION, "version": 1}, sort_keys=True,
                      default=str)  # fmt: skip
    return "shadow-" + hashlib.sha256(blob.encode()).hexdigest()[:12]


def recorded_shadow_tag(light: dict | None, camera: str) -> str | None:
    """The background cache tag (:func:`shadow_tag`) of ``camera``'s background in a synthetic episode whose
    provenance recorded ``light`` (``source_extra["light"]``), None where the light cast no shadow there."""
    estimate = LightEstimate.from_json(light) if light else None
    return shadow_tag(estimate) if estimate is not None and estimate.shade(camera) is not None else None


def real_shadows(
    episode: Episode,
    num_frames: dict[str, int],
    cameras: dict[str, CameraCalibration],
    plan: ReplayPlan,
    light: LightEstimate,
    tracking: str = "state",
    max_visual_faces: int | None = 2000,
) -> dict[str, RealShadow]:
    """Where the real robot's cast shadow lies in each camera the light casts in, and how dark, at video times.

    The robot-only twin is replayed (physics only) and its shadow cast from the fitted light onto the table
    plane (:class:`~rebot_lerobot.twin.shadow.ShadowCaster`) with the camera's strength and penumbra, as a
    variant's is drawn (:class:`~rebot_lerobot.synth.composite.CastShadow`); the mask is the shadow widened
    by 2.5 penumbra sigmas and :data:`SHADOW_MARGIN_FRACTION`.

    Args:
        episode: The source episode.
        num_frames: Camera -> video frames.
        cameras: Camera -> calibration at the frames' size.
        plan: The episode's replay plan (its table height is the plane the shadow falls on).
        light: The fitted light.
        tracking: Replay tracking mode.
        max_visual_faces: Visual mesh budget of the twin.

    Returns:
        Camera -> its shadow, for the cameras with a shade (none when the light has no position).
    """
    shades = {name: shade for name in cameras if (shade := light.shade(name)) is not None}
    if not shades:  # also no position: then no camera has a shade
        return {}
    shaded = {name: cameras[name] for name in shades}
    env = ReplayEnv(episode, object=None, cameras=shaded, tracking=tracking, obs_mode="state", plan=plan,
                    max_visual_faces=max_visual_faces)  # fmt: skip
    caster, view = light_caster(env.scene, shaded, plan.table_height_m, light)
    cast: dict[str, list[CastShadow]] = {name: [] for name in shaded}

    def keep(t: int, observation: dict) -> None:
        mask = caster.light_mask(view)
        for name, shade in shades.items():
            coverage, origin = caster.cast_box(view, name, mask=mask)
            cast[name].append(CastShadow(coverage, origin, shade.strength, shade.softness_px))

    try:
        with stage("light fit"):
            env.replay(frame_callback=keep)
    finally:
        env.close()
    out = {}
    for name, calibration in shaded.items():
        H, W = calibration.height, calibration.width
        masks = np.zeros((len(cast[name]), H, W), dtype=bool)
        for t, shadow in enumerate(cast[name]):
            x0, y0 = shadow.origin
            h, w = shadow.coverage.shape
            masks[t, y0 : y0 + h, x0 : x0 + w] = shadow.coverage > 0.02
        shading = [shadow.shading_box((H, W)) for shadow in cast[name]]
        radius = round(2.5 * shades[name].softness_px + SHADOW_MARGIN_FRACTION * np.hypot(W, H))
        # video frame t shows state t + offset (nearest state for the shading; both neighbours for the mask)
        shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
        index = np.clip(np.arange(num_frames[name]), 0, len(masks) - 1)  # a video a frame longer or shorter
        nearest = np.clip(index + round(shift), 0, len(masks) - 1)
        out[name] = RealShadow(_at_video_frames(dilate_masks(masks, radius), calibration, num_frames[name]),
                               [shading[t] for t in nearest])  # fmt: skip
    return out
