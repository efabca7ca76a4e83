"""Scenes of a run: episodes filmed from one camera placement, registered once, jointly.

:func:`plan_scenes` groups the selected episodes by scene (what the dataset records, or a user's
file) and fits each scene's cameras to up to :data:`MAX_SCENE_EPISODES` of its episodes, one scene
per executor job. Each episode then checks its scene's camera before using it
(:func:`rebot_lerobot.calibrate.cameras.resolve_cameras`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from rebot_lerobot.calibrate.cameras import registration_inits
from rebot_lerobot.calibrate.config import RegistrationConfig
from rebot_lerobot.calibrate.fit import register
from rebot_lerobot.calibrate.framewise import evenly_spaced
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.errors import RebotError
from rebot_lerobot.executor import Executor, LocalExecutor
from rebot_lerobot.sources.base import EpisodeSource
from rebot_lerobot.sources.scenes import read_scene_file

logger = logging.getLogger(__name__)

MAX_SCENE_EPISODES = 4
"""Episodes a scene's joint registration is fitted to at most (evenly chosen); the others are checked."""


@dataclass
class ScenePlan:
    """The scenes of a run, for ``calibration="auto"``.

    Attributes:
        scene_of: Source episode index -> scene id, for the selected episodes that share a scene with
            at least one other selected episode.
        cameras: Scene id -> camera -> the camera fitted jointly to that scene's episodes (confident fits only).
    """

    scene_of: dict[int, str] = field(default_factory=dict)
    cameras: dict[str, dict[str, CameraCalibration]] = field(default_factory=dict)

    def cameras_of(self, index: int) -> dict[str, CameraCalibration]:
        """The joint cameras of the scene of source episode ``index`` (empty when it has none)."""
        scene = self.scene_of.get(index)
        return self.cameras.get(scene, {}) if scene is not None else {}


def plan_scenes(
    source: EpisodeSource,
    indices: list[int],
    scenes: str,
    cache_dir: Path,
    registration: RegistrationConfig | None = None,
    max_episodes: int = MAX_SCENE_EPISODES,
    executor: Executor | None = None,
    reopen: Callable[[], EpisodeSource] | None = None,
    progress: bool = False,
    init_dir: Path | None = None,
) -> ScenePlan:
    """Group the selected episodes by scene and register each scene's cameras once, jointly.

    A scene's fit uses up to ``max_episodes`` of its episodes (evenly spread): one camera seen by more
    robot motion. It is cached like every registration; scenes are independent jobs of ``executor``
    (:func:`register_scene` per scene). Episodes then check it before using it, so a scene whose camera
    moved between episodes costs time, not quality.

    Args:
        source: The run's source.
        indices: Selected source episode indices.
        scenes: ``"auto"`` (what the dataset records, :mod:`rebot_lerobot.sources.scenes`), ``"none"``
            (no scenes: an empty plan) or a JSON file ``{"scene": [source episode indices]}``.
        cache_dir: Registration cache.
        registration: Registration parameters (default: :class:`RegistrationConfig`'s).
        max_episodes: Episodes per joint fit at most.
        executor: Where the scenes are fitted (default: one after another, here).
        reopen: Picklable callable that opens the same source in a worker process; needed when
            ``executor`` runs jobs elsewhere.
        progress: Show a progress bar.
        init_dir: A folder of rough ``camera.json`` files the fits start from
            (:func:`~rebot_lerobot.calibrate.cameras.registration_inits`).
    """
    if scenes == "none":
        return ScenePlan()
    from tqdm import tqdm

    if scenes == "auto":
        reading = tqdm(indices, desc="read scenes", unit="ep", disable=not progress)
        named = {index: source.load(index).scene_id for index in reading}
    else:
        given = read_scene_file(scenes)
        named = {index: given.get(index) for index in indices}
    members: dict[str, list[int]] = {}
    for index, scene in named.items():
        if scene is not None:
            members.setdefault(scene, []).append(index)
    members = {scene: group for scene, group in members.items() if len(group) > 1}
    plan = ScenePlan(scene_of={i: scene for scene, group in members.items() for i in group})
    jobs = [(scene, evenly_spaced(np.array(group), max_episodes).tolist()) for scene, group in members.items()]
    executor = executor or LocalExecutor()
    here = _SceneContext(source, registration, cache_dir, init_dir)
    setup = partial(_open_scene_context, reopen, registration, cache_dir, init_dir)
    with tqdm(total=len(jobs), desc="register scenes", unit="scene", disable=not progress) as bar:
        for scene, cameras in executor.map(_scene_task, jobs, setup, local_context=here):
            if cameras:
                plan.cameras[scene] = cameras
            bar.update()
    return plan


def register_scene(
    source: EpisodeSource,
    scene: str,
    indices: list[int],
    registration: RegistrationConfig | None,
    cache_dir: Path,
    init_dir: Path | None = None,
) -> tuple[str, dict[str, CameraCalibration]]:
    """``(scene, {camera: joint fit})``: every registrable camera fitted jointly to episodes ``indices``.

    Fits that fail or are not confident are left out, with a warning: the scene's episodes then
    register alone.
    """
    episodes = [source.load(i) for i in indices]
    cameras: dict[str, CameraCalibration] = {}
    for camera, init in registration_inits(episodes[0], init_dir).items():
        try:
            result = register(episodes, camera, init, config=registration, cache_dir=cache_dir)
        except RebotError as exc:
            logger.warning("scene %s/%s: joint registration failed (%s); its episodes register alone",
                           scene, camera, exc)  # fmt: skip
            continue
        if not result.confident:
            logger.warning("scene %s/%s: joint registration not confident (%s); its episodes register alone",
                           scene, camera, "; ".join(result.reasons))  # fmt: skip
            continue
        result.calibration.extra["scene"] = scene
        cameras[camera] = result.calibration
    return scene, cameras


@dataclass(frozen=True)
class _SceneContext:
    source: EpisodeSource
    registration: RegistrationConfig | None
    cache_dir: Path
    init_dir: Path | None = None


def _open_scene_context(
    reopen: Callable[[], EpisodeSource] | None,
    registration: RegistrationConfig | None,
    cache_dir: Path,
    init_dir: Path | None = None,
) -> _SceneContext:
    if reopen is None:
        raise RebotError("plan_scenes: an executor that runs scenes in other processes needs reopen=")
    return _SceneContext(reopen(), registration, cache_dir, init_dir)


def _scene_task(context: _SceneContext, job: tuple[str, list[int]]) -> tuple[str, dict[str, CameraCalibration]]:
    scene, indices = job
    return register_scene(context.source, scene, indices, context.registration, context.cache_dir, context.init_dir)
