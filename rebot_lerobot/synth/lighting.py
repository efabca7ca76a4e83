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

import mujoco
import numpy as np

from rebot_lerobot.calibrate.layer_lighting import fit_layer_lighting
from rebot_lerobot.calibrate.light import LightEstimate, LightFitConfig, ShadowEvidence, fit_light
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.paths import episode_folder, write_json_atomic
from rebot_lerobot.replay.env import ReplayEnv, ReplayPlan
from rebot_lerobot.timing import stage

CACHE_VERSION = 3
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
    """
    config = config or LightFitConfig()
    states_index = fit_states(len(episode.state), config.frames)
    picked = {name: [video_frame(int(s), cameras[name], len(real[name])) for s in states_index] for name in cameras}
    path = None
    if cache_dir is not None:
        path = _cache_path(cache_dir, episode, real, backgrounds, cameras, picked, tracking, max_visual_faces, config)
        cached = _read(path)
        if cached is not None:
            return cached
    env = ReplayEnv(episode, object=None, cameras=cameras, tracking=tracking, obs_mode="state", plan=plan,
                    max_visual_faces=max_visual_faces)  # fmt: skip
    wanted = set(int(s) for s in states_index)
    states: list[mujoco.MjData] = []
    masks: dict[str, list[np.ndarray]] = {name: [] for name in cameras}

    def keep(t: int, observation: dict) -> None:
        if t in wanted:
            states.append(copy.copy(env.scene.data))
            for name in cameras:
                masks[name].append(env.scene.render(name, rgb=False)["robot_mask"])

    try:
        with stage("light fit"):
            env.replay(frame_callback=keep)
        evidence = {
            name: ShadowEvidence(real[name][picked[name]], backgrounds[name][picked[name]], np.stack(masks[name]))
            for name in cameras
        }
        light = fit_light(env.scene, plan.table_height_m, states, evidence, config)
        with stage("light fit"):
            position = None if light.position_m is None else np.asarray(light.position_m)
            layer = fit_layer_lighting(env.scene, states, {name: e.frames for name, e in evidence.items()},
                                       position, np.asarray(light.target_m))  # fmt: skip
        light = dataclasses.replace(light, layer=layer)
    finally:
        env.close()
    if light.position_m is None:
        logger.info("%s: no cast shadows (%s)", episode.episode_id, light.reason)
    if path is not None:
        write_json_atomic(path, light.to_json())
    return light


def _cache_path(
    root: Path, episode: Episode, real: dict[str, np.ndarray], backgrounds: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration], picked: dict[str, list[int]], tracking: str,
    max_visual_faces: int | None, config: LightFitConfig,
) -> Path:  # fmt: skip
    digest = hashlib.sha256()
    digest.update(json.dumps({
        "version": CACHE_VERSION, "cameras": {n: c.to_json() for n, c in sorted(cameras.items())}, "picked": picked,
        "tracking": tracking, "faces": max_visual_faces, "config": dataclasses.asdict(config),
    }, sort_keys=True, default=str).encode())  # fmt: skip
    digest.update(np.ascontiguousarray(episode.state).tobytes())
    for name in sorted(cameras):  # the pixels the fit reads
        digest.update(np.ascontiguousarray(real[name][picked[name]]).tobytes())
        digest.update(np.ascontiguousarray(backgrounds[name][picked[name]]).tobytes())
    return Path(root) / episode_folder(episode.episode_id) / f"{digest.hexdigest()[:16]}.json"


def _read(path: Path) -> LightEstimate | None:
    if not path.is_file():
        return None
    try:
        return LightEstimate.from_json(json.loads(path.read_text()))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None  # a damaged entry is fitted again
