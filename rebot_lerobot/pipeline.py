"""The ReBot pipeline for one source episode, and a whole dataset run.

Before the episodes, the selected episodes are grouped by scene and each scene's cameras are registered
once, jointly (:func:`plan_scenes`; only with ``calibration="auto"``). Then, per source episode (the unit
of work, so runs shard by episode across processes or Ray tasks):

1. decode the real frames of every camera once;
2. plan the twin (tracking, grasp, table, placement) and render the robot-only twin once, which
   guides segmentation;
3. compute the real background once per camera (cached on disk, shared by every variant);
4. for each of K variants (object, container, seed): replay -> validate -> composite every camera
   from the same sim state -> rewrite the instruction -> write the episode (real actions and state).

Rejected replays are counted by reason and skipped. Memory holds one episode at a time.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.errors import RebotError
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.env import ReplayEnv, ReplayPlan, ReplayResult, default_cameras, plan_replay
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.sources.base import EpisodeSource
from rebot_lerobot.synth.composite import CompositeConfig, ShadowBlob, appearance_gain, composite_frame
from rebot_lerobot.synth.instruction import rewrite_instruction
from rebot_lerobot.twin.camera import CameraCalibration, is_guess

if TYPE_CHECKING:
    from rebot_lerobot.background.segment import SegmentHints
    from rebot_lerobot.calibrate.fit import RegistrationConfig

logger = logging.getLogger(__name__)


class PipelineError(RebotError, RuntimeError):
    """A synthesis run cannot go on (bad configuration, nothing accepted)."""


@dataclass
class SynthConfig:
    """Everything a synthesis run needs; ``python -m rebot_lerobot.push`` fills it from flags or a file.

    Attributes:
        source: Hub repo id, local LeRobot folder, RLDS folder or raw sample folder.
        objects: New objects (library names, primitive specs, mesh paths).
        out: Output dataset folder.
        containers: Containers placed at the release point (cycled over variants); empty = none.
        per_episode: Variants K per source episode.
        episodes: Episode selection ("0:10", "3", "0,2"); ``None`` = all.
        preset: ``bridge`` / ``droid`` for RLDS and sample sources (guessed from the path).
        repo_id: Dataset repo id (default ``local/<out name>``).
        push: Upload to the Hub at the end.
        private: Create the Hub repo as private.
        workers: Local worker processes (episodes are independent).
        mode: ``new``, ``overwrite`` or ``resume``.
        seed: Base seed; every variant's seed derives from it, the episode and the variant index.
        report: Folder for the HTML report (``None`` = no report).
        tracking: ``state`` (twin follows the recorded states: aligned with the real video) or
            ``action`` (integrates the recorded actions, as a policy would).
        background: ``inpaint`` (remove robot and object from the real video) or ``none`` (use the
            real frames as they are; only for debugging).
        background_cache: Folder of cached backgrounds (default ``<out>.rebot-cache``).
        calibration: ``"auto"`` (default: register each camera the episode does not calibrate itself
            with ``rebot_lerobot.calibrate``, cached; only confident fits are used), ``"preset"``
            (the episode's calibration, else the robot's preset camera, no registration) or a folder
            of ``camera.json`` files (see :func:`resolve_cameras`).
        scenes: Which episodes share a scene (one placement of the static cameras), for ``calibration
            "auto"``: ``"auto"`` (what the dataset records, :mod:`rebot_lerobot.sources.scenes`),
            ``"none"`` (every episode registered on its own) or a JSON file ``{"scene": [source episode
            indices]}``. A scene's cameras are fitted once, jointly (:func:`plan_scenes`), and checked on
            each of its episodes before use.
        allow_guess_cameras: Composite with a camera that is only a generic guess (DROID's exterior
            presets, when registration is not confident). Off by default: the sim robot would not sit
            on the real one, so such episodes are rejected ("uncalibrated camera") and nothing is written.
        keep_uncomposited: Keep cameras that cannot be composited (no calibration, e.g. a wrist
            camera) with their real frames; by default they are left out, since their real frames
            would still show the original object.
        shadow_strength: Contact shadow darkness, 0 = off.
        appearance_match: Match the sim layer's colours to the real robot's.
        vcodec: Video codec of the output.
        crf: Video quality (``None``: lerobot's default, lower for small frames).
    """

    source: str
    objects: list[str]
    out: str
    containers: list[str] = field(default_factory=list)
    per_episode: int = 1
    episodes: str | None = None
    preset: str | None = None
    repo_id: str | None = None
    push: bool = False
    private: bool = False
    workers: int = 1
    mode: str = "new"
    seed: int = 0
    report: str | None = None
    tracking: str = "state"
    background: str = "inpaint"
    background_cache: str | None = None
    calibration: str | None = "auto"
    scenes: str = "auto"
    allow_guess_cameras: bool = False
    keep_uncomposited: bool = False
    shadow_strength: float = 0.25
    appearance_match: bool = False
    vcodec: str = "libsvtav1"
    crf: int | None = None

    def __post_init__(self) -> None:
        if isinstance(self.objects, str):
            self.objects = [o.strip() for o in self.objects.split(",") if o.strip()]
        if isinstance(self.containers, str):
            self.containers = [c.strip() for c in self.containers.split(",") if c.strip()]
        if not self.objects:
            raise PipelineError("no objects given: pass --objects carrot,green_cube,...")
        if self.per_episode < 1:
            raise PipelineError(f"per_episode must be >= 1, got {self.per_episode}")
        if self.workers < 1:
            raise PipelineError(f"workers must be >= 1, got {self.workers}")
        for name, value, allowed in (
            ("mode", self.mode, ("new", "overwrite", "resume")),
            ("tracking", self.tracking, ("state", "action")),
            ("background", self.background, ("inpaint", "none")),
        ):
            if value not in allowed:
                raise PipelineError(f"{name} must be one of {allowed}, got {value!r}")
        if self.scenes not in ("auto", "none"):
            from rebot_lerobot.errors import SourceError
            from rebot_lerobot.sources.scenes import read_scene_file

            try:
                read_scene_file(self.scenes)
            except SourceError as exc:
                raise PipelineError(f"scenes must be auto, none or a scene file: {exc}") from exc

    @classmethod
    def from_file(cls, path: str | Path, **overrides: object) -> SynthConfig:
        """Load a YAML or JSON file holding the same fields, then apply ``overrides``."""
        import yaml

        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise PipelineError(f"cannot read config {path}: {exc}") from exc
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise PipelineError(f"config {path}: unknown field(s) {sorted(unknown)}")
        return cls(**{**data, **{k: v for k, v in overrides.items() if v is not None}})

    def run_info(self) -> dict[str, object]:
        """What defines the run's output (resume refuses a staging folder made with other values)."""
        keys = ("source", "objects", "containers", "per_episode", "episodes", "seed", "tracking", "background",
                "calibration", "scenes", "allow_guess_cameras")  # fmt: skip
        return {k: getattr(self, k) for k in keys}


@dataclass(frozen=True)
class Variant:
    """One synthetic episode to make from a source episode."""

    index: int
    object: str
    container: str | None
    seed: int


def variants_for(config: SynthConfig, episode_index: int) -> list[Variant]:
    """The K variants of a source episode: objects (and containers) cycled, seeds derived."""
    out = []
    for k in range(config.per_episode):
        position = episode_index * config.per_episode + k
        obj = config.objects[position % len(config.objects)]
        container = config.containers[position % len(config.containers)] if config.containers else None
        digest = hashlib.sha256(f"{config.seed}/{episode_index}/{k}".encode()).digest()
        out.append(Variant(k, obj, container, int.from_bytes(digest[:4], "little")))
    return out


@dataclass
class EpisodeOutcome:
    """What happened to one source episode: accepted variants written, rejections by reason."""

    episode_id: str
    episode_index: int
    written: int = 0
    frames: int = 0
    rejected: Counter = field(default_factory=Counter)
    skipped: str | None = None
    seconds: float = 0.0
    report: dict[str, object] = field(default_factory=dict)


def registration_inits(episode: Episode) -> dict[str, str | CameraCalibration]:
    """Cameras that ``calibration="auto"`` registers, each with the camera its fit starts from.

    Every camera with a preset or an own calibration, except those the dataset calibrates itself
    (trusted as they are) and wrist cameras (no preset: they move with the gripper). A calibration the
    dataset marks ``refine`` (DROID's extrinsics) is the start of a local fit, with no search.
    """
    out: dict[str, str | CameraCalibration] = {}
    for camera in default_cameras(episode):
        given = episode.calibration.get(camera)
        if camera not in episode.cameras or (given is not None and not given.extra.get("refine")):
            continue
        out[camera] = given if given is not None else "preset"
    return out


def resolve_cameras(
    episode: Episode,
    calibration: str | None,
    cache_dir: Path | None = None,
    registration: RegistrationConfig | None = None,
    scene_cameras: Mapping[str, CameraCalibration] | None = None,
) -> dict[str, CameraCalibration]:
    """Calibrations per camera, scaled to the episode's frame size.

    Args:
        episode: The source episode.
        calibration: ``None`` or ``"preset"`` (the episode's own calibration, else robot presets),
            ``"auto"`` (register every camera the episode does not calibrate itself, now, with
            :mod:`rebot_lerobot.calibrate`, cached in ``cache_dir``; a calibration the dataset marks
            ``refine`` (DROID's extrinsics) is the fit's starting point), or a folder of ``camera.json``
            files from ``python -m rebot_lerobot.calibrate``, laid out as
            ``<dir>/<episode id with / as _>/<camera>/camera.json`` or ``<dir>/<camera>.json``.
        cache_dir: Registration cache for ``"auto"``.
        registration: Registration parameters for ``"auto"`` (default: :class:`RegistrationConfig`'s).
        scene_cameras: For ``"auto"``: cameras fitted jointly to episodes of this episode's scene
            (:func:`plan_scenes`). Each is checked on this episode (:func:`rebot_lerobot.calibrate.evaluate`)
            and used when confident here; otherwise the episode is registered on its own.

    A registration that is not confident is never used: the preset, or the dataset's own camera, stays,
    with a warning. Cameras without any calibration (a wrist camera) are left out.
    """
    cameras = default_cameras(episode)
    found: dict[str, CameraCalibration] = {}
    if calibration == "auto":
        from rebot_lerobot.calibrate.fit import evaluate, register
        from rebot_lerobot.calibrate.track import CalibrationError

        for camera, init in registration_inits(episode).items():
            fallback = "dataset's" if not isinstance(init, str) else "preset"
            try:
                shared = (scene_cameras or {}).get(camera)
                if shared is not None:
                    frames = episode.cameras[camera]
                    shared = _fit_calibration(shared, frames.height, frames.width)
                    checked = evaluate(episode, shared, camera, config=registration, cache_dir=cache_dir)
                    if checked.confident:
                        checked.calibration.extra["scene"] = shared.extra.get("scene")
                        found[camera] = checked.calibration
                        continue
                    logger.warning("%s/%s: the scene's camera is not confident here (%s); registering the "
                                   "episode alone", episode.episode_id, camera, "; ".join(checked.reasons))  # fmt: skip
                result = register(episode, camera, init, config=registration, cache_dir=cache_dir)
            except CalibrationError as exc:
                # One camera that cannot be registered (the robot never moves in its view) must not end the
                # run: the episode keeps the fallback camera, which the guess-camera rule may then reject.
                logger.warning("%s/%s: registration failed (%s); using the %s camera",
                               episode.episode_id, camera, exc, fallback)  # fmt: skip
                continue
            if result.confident:
                found[camera] = result.calibration
            else:
                logger.warning("%s/%s: registration not confident (%s); using the %s camera",
                               episode.episode_id, camera, "; ".join(result.reasons), fallback)  # fmt: skip
    elif calibration not in (None, "preset"):
        root = Path(str(calibration))
        safe_id = episode.episode_id.replace("/", "_")
        for camera in episode.cameras:
            for candidate in (root / safe_id / camera / "camera.json", root / f"{camera}.json"):
                if candidate.is_file():
                    loaded = CameraCalibration.load(candidate)
                    if loaded.extra.get("confident", True) is False:
                        logger.warning("%s: registration marked not confident; not used", candidate)
                    else:
                        found[camera] = loaded
                    break
    cameras.update(found)
    for name, camera in cameras.items():
        if name in episode.cameras and is_guess(camera):
            logger.warning(
                "%s/%s: camera is the generic guess %r, not a calibration: the composited robot will not sit "
                "on the real one. Register it (--calibration auto, or python -m rebot_lerobot.calibrate) or "
                "give the dataset's extrinsics",
                episode.episode_id, name, camera.extra["preset"],
            )  # fmt: skip
    return {
        name: _fit_calibration(c, episode.cameras[name].height, episode.cameras[name].width)
        for name, c in cameras.items()
        if name in episode.cameras
    }


def _fit_calibration(calibration: CameraCalibration, height: int, width: int) -> CameraCalibration:
    return (
        calibration if (calibration.width, calibration.height) == (width, height) else calibration.scaled(width, height)
    )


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


def _cache_root(config: SynthConfig) -> Path:
    return Path(config.background_cache) if config.background_cache else Path(config.out + ".rebot-cache")


def plan_scenes(
    source: EpisodeSource,
    indices: list[int],
    config: SynthConfig,
    registration: RegistrationConfig | None = None,
    max_episodes: int = MAX_SCENE_EPISODES,
    progress: bool = False,
) -> ScenePlan:
    """Group the selected episodes by scene and register each scene's cameras once, jointly.

    A scene's fit uses up to ``max_episodes`` of its episodes (evenly spread): one camera seen by more
    robot motion. It is cached like every registration; with ``config.workers > 1`` scenes are fitted
    in parallel processes (:func:`register_scene` per scene). Episodes then check it before using it
    (:func:`resolve_cameras`), so a scene whose camera moved between episodes costs time, not quality.

    Args:
        source: The run's source.
        indices: Selected source episode indices.
        config: The run (its ``scenes`` and ``calibration``).
        registration: Registration parameters (default: :class:`RegistrationConfig`'s).
        max_episodes: Episodes per joint fit at most.
        progress: Show a progress bar.
    """
    if config.calibration != "auto" or config.scenes == "none":
        return ScenePlan()
    from tqdm import tqdm

    from rebot_lerobot.calibrate.fit import evenly_spaced
    from rebot_lerobot.sources.scenes import read_scene_file

    if config.scenes == "auto":
        reading = tqdm(indices, desc="read scenes", unit="ep", disable=not progress)
        named = {index: source.load(index).scene_id for index in reading}
    else:
        given = read_scene_file(config.scenes)
        named = {index: given.get(index) for index in indices}
    members: dict[str, list[int]] = {}
    for index, scene in named.items():
        if scene is not None:
            members.setdefault(scene, []).append(index)
    members = {scene: group for scene, group in members.items() if len(group) > 1}
    plan = ScenePlan(scene_of={i: scene for scene, group in members.items() for i in group})
    cache_dir = _cache_root(config) / "calibration"
    jobs = [(scene, evenly_spaced(np.array(group), max_episodes).tolist()) for scene, group in members.items()]
    bar = tqdm(total=len(jobs), desc="register scenes", unit="scene", disable=not progress)
    if config.workers == 1 or len(jobs) < 2:
        fitted = []
        for scene, chosen in jobs:
            fitted.append(register_scene(source, scene, chosen, registration, cache_dir))
            bar.update()
    else:
        import multiprocessing

        # Scenes are independent jobs, like episodes: the same spawn pool, one scene per task.
        context = multiprocessing.get_context("spawn")
        with context.Pool(min(config.workers, len(jobs)), initializer=_init_scene_worker,
                          initargs=(config.source, config.preset, registration, str(cache_dir))) as pool:  # fmt: skip
            fitted = []
            for result in pool.imap_unordered(_scene_worker, jobs):
                fitted.append(result)
                bar.update()
    bar.close()
    for scene, cameras in fitted:
        if cameras:
            plan.cameras[scene] = cameras
    return plan


def register_scene(
    source: EpisodeSource,
    scene: str,
    indices: list[int],
    registration: RegistrationConfig | None,
    cache_dir: Path,
) -> tuple[str, dict[str, CameraCalibration]]:
    """``(scene, {camera: joint fit})``: every registrable camera fitted jointly to episodes ``indices``.

    Fits that fail or are not confident are left out, with a warning: the scene's episodes then
    register alone.
    """
    from rebot_lerobot.calibrate.fit import register

    episodes = [source.load(i) for i in indices]
    cameras: dict[str, CameraCalibration] = {}
    for camera, init in registration_inits(episodes[0]).items():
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


_SCENE_WORKER: dict[str, object] = {}
"""Per scene-registration worker process: the source, the registration parameters and the cache folder."""


def _init_scene_worker(source: str, preset: str | None, registration: RegistrationConfig | None, cache: str) -> None:
    from rebot_lerobot.sources.auto import open_source

    _SCENE_WORKER.update(source=open_source(source, preset=preset), registration=registration, cache=Path(cache))


def _scene_worker(job: tuple[str, list[int]]) -> tuple[str, dict[str, CameraCalibration]]:
    scene, indices = job
    return register_scene(
        _SCENE_WORKER["source"],
        scene,
        indices,
        _SCENE_WORKER["registration"],
        _SCENE_WORKER["cache"],  # type: ignore[arg-type]
    )


@dataclass
class TwinRender:
    """The robot-only twin of an episode: its replay and the robot mask per camera and frame."""

    result: ReplayResult
    robot_masks: dict[str, np.ndarray]


def render_robot_twin(
    episode: Episode, cameras: dict[str, CameraCalibration], tracking: str, plan: ReplayPlan | None = None
) -> TwinRender:
    """Replay without an object, keeping the robot masks per camera (they guide segmentation)."""
    env = ReplayEnv(episode, object=None, cameras=cameras, tracking=tracking, obs_mode="state", plan=plan)
    masks: dict[str, list[np.ndarray]] = {name: [] for name in cameras}

    def keep(t: int, observation: dict) -> None:
        for name in cameras:
            masks[name].append(env.scene.render(name, hide_table=True)["robot_mask"])

    result = env.replay(frame_callback=keep)
    env.close()
    return TwinRender(result, {name: np.stack(m) for name, m in masks.items()})


def masks_at_video_times(masks: np.ndarray, time_offset_frames: float) -> np.ndarray:
    """Twin masks ``(T, H, W)`` (at state times) covering the real robot of each video frame.

    Registration fits ``time_offset_frames``: video frame ``t`` shows the robot of state ``t + offset``.
    Between two states the robot lies within the union of their silhouettes, so frame ``t`` gets the
    masks of states ``t + floor(offset)`` and ``t + ceil(offset)`` (clamped to the episode).
    """
    if time_offset_frames == 0:
        return masks
    T = len(masks)
    index = np.arange(T)
    low = np.clip(index + int(np.floor(time_offset_frames)), 0, T - 1)
    high = np.clip(index + int(np.ceil(time_offset_frames)), 0, T - 1)
    return masks[low] | masks[high]


def shift_track(track: np.ndarray, time_offset_frames: float) -> np.ndarray:
    """A per-frame pixel track ``(T, 2)`` at state times, read at video times ``t + offset`` (interpolated)."""
    if time_offset_frames == 0:
        return track
    from rebot_lerobot.calibrate.fit import interpolate_rows

    return interpolate_rows(track, np.arange(len(track)) + time_offset_frames)


def compute_backgrounds(
    episode: Episode,
    real: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    twin: TwinRender,
    cache_dir: Path | None,
) -> dict[str, np.ndarray]:
    """The real background per camera (robot and original object removed), cached per episode."""
    from rebot_lerobot.background.cache import BackgroundCache, BackgroundStage
    from rebot_lerobot.background.segment import TwinGuidedSegmenter

    stage = BackgroundStage(segmenter=TwinGuidedSegmenter(), cache=BackgroundCache(cache_dir) if cache_dir else None)
    return {
        name: stage.run(frames, episode.episode_id, name, background_hints(cameras[name], twin, name)).background
        for name, frames in real.items()
    }


def background_hints(calibration: CameraCalibration, twin: TwinRender, camera: str) -> SegmentHints:
    """What the twin tells the segmenter of one camera: robot masks, object prompt, gripper track.

    Masks and track are read at video times (the registration's ``time_offset_frames``); the object
    prompt is the grasp centre projected at the grasp frame, none when that falls outside the frame.
    """
    from rebot_lerobot.background.segment import SegmentHints

    events = twin.result.plan.events
    shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
    track = shift_track(calibration.project(twin.result.grasp_center_m), shift)
    point = None
    if events.t_grasp is not None and np.isfinite(track[events.t_grasp]).all():
        u, v = (float(c) for c in track[events.t_grasp])
        # A grasp out of this camera's view prompts nothing here; the other evidence still applies.
        if 0 <= u <= calibration.width - 1 and 0 <= v <= calibration.height - 1:
            point = (u, v)
    return SegmentHints(
        robot_masks=masks_at_video_times(twin.robot_masks[camera], shift),
        object_point=point,
        object_frame=events.t_grasp or 0,
        grasp_frame=events.t_grasp,
        release_frame=events.t_release,
        gripper_track=track,
    )


def _shadow(
    calibration: CameraCalibration, center: np.ndarray, size_m: np.ndarray, table_z: float
) -> ShadowBlob | None:
    height = float(center[2] - table_z)
    footprint = np.array([center[0], center[1], table_z])
    uv = calibration.project(footprint[None])[0]
    if not np.isfinite(uv).all():
        return None
    camera_z = float(np.linalg.inv(calibration.T_world_from_camera)[2] @ np.append(footprint, 1.0))
    radius_px = 0.5 * float(max(size_m[0], size_m[1])) * calibration.K[0, 0] / max(camera_z, 1e-3)
    return ShadowBlob((float(uv[0]), float(uv[1])), (radius_px, 0.45 * radius_px), float(np.exp(-height / 0.08)))


def synthesize_variant(
    episode: Episode,
    variant: Variant,
    cameras: dict[str, CameraCalibration],
    backgrounds: dict[str, np.ndarray],
    real: dict[str, np.ndarray],
    config: SynthConfig,
    extra_cameras: dict[str, np.ndarray] | None = None,
    plan: ReplayPlan | None = None,
) -> tuple[Episode | None, ReplayResult, dict[str, object]]:
    """Replay one variant; when accepted, composite every camera and build the synthetic episode."""
    env = ReplayEnv(
        episode, object=variant.object, container=variant.container, cameras=cameras, tracking=config.tracking,
        obs_mode="state", randomize_object=True, plan=plan,
    )  # fmt: skip
    layers: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {name: [] for name in cameras}
    object_centers: list[np.ndarray] = []

    def keep(t: int, observation: dict) -> None:
        for name in cameras:
            layer = env.scene.render(name, hide_table=True)
            mask = layer["robot_mask"] | layer["object_mask"] | layer["container_mask"]
            layers[name].append((layer["rgb"], mask, layer["object_mask"]))
        center = env.object_center()
        object_centers.append(center if center is not None else np.full(3, np.nan))

    result = env.replay(seed=variant.seed, frame_callback=keep)
    obj, container = env.object, env.container
    table_z = env.plan.table_height_m
    env.close()
    validation = result.validation
    rewrite = rewrite_instruction(
        episode.instruction,
        obj.phrase,
        container.phrase if container is not None else None,  # type: ignore[attr-defined]
    )
    metadata: dict[str, object] = {
        "source_episode_id": episode.episode_id,
        "variant": variant.index,
        "object": variant.object,
        "object_phrase": obj.phrase,  # type: ignore[attr-defined]
        "container": variant.container,
        "seed": variant.seed,
        "tracking": config.tracking,
        "validation": validation.to_json() if validation else None,
        "instruction": rewrite.to_json(),
        "cameras": {name: c.to_json() for name, c in cameras.items()},
    }
    if validation is None or not validation.accepted:
        return None, result, metadata
    composited: dict[str, ArrayFrames] = {}
    for name, frames in layers.items():
        calibration = cameras[name]
        config_c = CompositeConfig(shadow_strength=config.shadow_strength)
        if config.appearance_match:
            rgb0, mask0, _ = frames[0]
            gain = appearance_gain(rgb0, mask0 & ~frames[0][2], real[name][0], mask0 & ~frames[0][2])
            config_c = CompositeConfig(shadow_strength=config.shadow_strength, colour_gain=tuple(gain))
        out = np.empty_like(real[name])
        for t, (rgb, mask, _object_mask) in enumerate(frames):
            shadow = _shadow(calibration, object_centers[t], np.asarray(obj.size_m), table_z)  # type: ignore[attr-defined]
            out[t] = composite_frame(backgrounds[name][t], rgb, mask, shadow, config_c)
        composited[name] = ArrayFrames(out)
    for name, frames in (extra_cameras or {}).items():
        composited[name] = ArrayFrames(frames)
    # Same actions, state and robot data as the source; only frames, task and provenance change.
    synthetic = dataclasses.replace(
        episode,
        episode_id=f"{episode.episode_id}/rebot_{variant.index}_{variant.object}",
        cameras=composited,
        instruction=rewrite.text,
        provenance=Provenance(episode.provenance.source, episode.provenance.episode_index, "synthetic", metadata),
        calibration={name: cameras[name] for name in composited if name in cameras},
        warnings=[],
    )
    return synthetic, result, metadata


def process_episode(
    source: EpisodeSource, index: int, position: int, config: SynthConfig, sink: LeRobotSink,
    report_dir: Path | None = None, scenes: ScenePlan | None = None,
) -> EpisodeOutcome:  # fmt: skip
    """Run the pipeline for one source episode and write its accepted variants to ``sink``.

    ``scenes`` (:func:`plan_scenes`) gives the cameras fitted to this episode's scene, if any.
    """
    started = time.perf_counter()
    episode = source.load(index)
    outcome = EpisodeOutcome(episode.episode_id, index)
    variants = variants_for(config, position)
    if all(sink.is_done(position * config.per_episode + v.index) for v in variants):
        outcome.skipped = "already written"
        return outcome
    cache_root = _cache_root(config)
    scene_cameras = scenes.cameras_of(index) if scenes is not None else None
    cameras = resolve_cameras(episode, config.calibration, cache_root / "calibration", scene_cameras=scene_cameras)
    guessed = [name for name, camera in cameras.items() if is_guess(camera)]
    plan, reason = None, None
    if guessed and not config.allow_guess_cameras:
        reason = (
            f"uncalibrated camera: {', '.join(guessed)} only a generic guess "
            "(register it: --calibration auto or DIR; or --allow-guess-cameras)"
        )
    else:
        plan = plan_replay(episode)
        if plan.events.t_grasp is None:
            reason = plan.events.reason or "no grasp"
    if reason is not None:
        outcome.rejected[_reason_class(reason)] += len(variants)
        for variant in variants:
            sink.mark_skipped(
                position * config.per_episode + variant.index, {"episode_id": episode.episode_id, "reason": reason}
            )
        outcome.seconds = time.perf_counter() - started
        return outcome
    real = {name: np.stack(list(episode.cameras[name])) for name in cameras}
    extra = {}
    if config.keep_uncomposited:
        extra = {name: np.stack(list(f)) for name, f in episode.cameras.items() if name not in cameras}
    twin = render_robot_twin(episode, cameras, config.tracking, plan)
    if config.background == "inpaint":
        backgrounds = compute_backgrounds(episode, real, cameras, twin, cache_root / "backgrounds")
    else:
        backgrounds = real
    outcome.report = {"episode_id": episode.episode_id, "instruction": episode.instruction, "variants": []}
    for variant in variants:
        order = position * config.per_episode + variant.index
        if sink.is_done(order):
            continue
        synthetic, result, metadata = synthesize_variant(
            episode, variant, cameras, backgrounds, real, config, extra, plan
        )
        entry = {"variant": variant.index, "object": variant.object, "container": variant.container, **metadata}
        if synthetic is None:
            reason = result.validation.reason if result.validation else "no object"
            outcome.rejected[_reason_class(reason)] += 1
            sink.mark_skipped(order, {"episode_id": episode.episode_id, "reason": reason, **metadata})
            entry["accepted"] = False
        else:
            outcome.frames += sink.write(synthetic, order, metadata)
            outcome.written += 1
            entry["accepted"] = True
        if report_dir is not None:
            from rebot_lerobot.report import save_variant_assets

            entry["assets"] = save_variant_assets(report_dir, episode, real, backgrounds, synthetic, result, variant)
        outcome.report["variants"].append(entry)  # type: ignore[union-attr]
    outcome.seconds = time.perf_counter() - started
    return outcome


def _reason_class(reason: str) -> str:
    """Group rejection reasons for the summary: "object left the gripper at frame 12 (...)" -> its first part."""
    return reason.split(" at frame")[0].split(" (")[0]


@dataclass
class RunSummary:
    """The result of a synthesis run."""

    out: Path | None
    episodes_read: int = 0
    synthesized: int = 0
    rejected: Counter = field(default_factory=Counter)
    frames: int = 0
    seconds: float = 0.0
    resumed: int = 0
    outcomes: list[EpisodeOutcome] = field(default_factory=list)

    def line(self) -> str:
        rejected = ", ".join(f"{reason}: {count}" for reason, count in self.rejected.most_common()) or "none"
        rate = self.frames / self.seconds if self.seconds > 0 else 0.0
        where = str(self.out) if self.out else "no dataset written"
        return (
            f"episodes read {self.episodes_read}, synthesized {self.synthesized}, "
            f"rejected {sum(self.rejected.values())} ({rejected}), frames {self.frames}, "
            f"{self.seconds:.1f} s ({rate:.2f} frames/s) -> {where}"
        )

    def to_json(self) -> dict[str, object]:
        return {
            "out": str(self.out) if self.out else None,
            "episodes_read": self.episodes_read,
            "synthesized": self.synthesized,
            "rejected": dict(self.rejected),
            "frames": self.frames,
            "seconds": round(self.seconds, 2),
        }


_WORKER: dict[str, object] = {}
"""Per worker process: the source and the sink, opened once by :func:`_init_worker`."""


def _init_worker(config: SynthConfig, report_dir: str | None, scenes: ScenePlan) -> None:
    from rebot_lerobot.sources.auto import open_source

    _WORKER["config"] = config
    _WORKER["scenes"] = scenes
    _WORKER["source"] = open_source(config.source, preset=config.preset)
    _WORKER["sink"] = LeRobotSink(config.out, repo_id=config.repo_id, mode="resume", run_info=config.run_info(),
                                  video=VideoSettings(config.vcodec, config.crf))  # fmt: skip
    _WORKER["report"] = Path(report_dir) if report_dir else None


def _worker(job: tuple[int, int]) -> EpisodeOutcome:
    """Worker process task: one source episode, written to the shared staging folder."""
    position, index = job
    return process_episode(
        _WORKER["source"],
        index,
        position,
        _WORKER["config"],
        _WORKER["sink"],
        _WORKER["report"],  # type: ignore[arg-type]
        _WORKER["scenes"],  # type: ignore[arg-type]
    )


def run(
    config: SynthConfig, progress: bool = True, on_episode: Callable[[EpisodeOutcome], None] | None = None
) -> RunSummary:
    """Synthesize a dataset: every selected source episode, K variants each, written atomically.

    Returns:
        The run summary. ``summary.out`` is ``None`` when every replay was rejected (no dataset is
        written then: an empty dataset would load but train nothing).
    """
    from tqdm import tqdm

    from rebot_lerobot.sources.auto import open_source
    from rebot_lerobot.sources.base import parse_episode_selection

    started = time.perf_counter()
    source = open_source(config.source, preset=config.preset, episodes=parse_episode_selection(config.episodes))
    indices = source.episode_indices()
    sink = LeRobotSink(config.out, repo_id=config.repo_id, mode=config.mode,  # type: ignore[arg-type]
                       video=VideoSettings(config.vcodec, config.crf), run_info=config.run_info())  # fmt: skip
    summary = RunSummary(out=sink.out)
    if sink.already_complete:
        summary.episodes_read = len(indices)
        return summary
    report_dir = Path(config.report) if config.report else None
    if report_dir is not None:
        report_dir.mkdir(parents=True, exist_ok=True)
    scenes = plan_scenes(source, indices, config, progress=progress)
    jobs = list(enumerate(indices))
    bar = tqdm(total=len(jobs), desc="synthesize", unit="ep", disable=not progress)

    def account(outcome: EpisodeOutcome) -> None:
        summary.episodes_read += 1
        summary.synthesized += outcome.written
        summary.frames += outcome.frames
        summary.rejected.update(outcome.rejected)
        summary.resumed += outcome.skipped == "already written"
        summary.outcomes.append(outcome)
        elapsed = time.perf_counter() - started
        bar.update()
        bar.set_postfix(accepted=summary.synthesized, rejected=sum(summary.rejected.values()),
                        fps=f"{summary.frames / max(elapsed, 1e-6):.1f}")  # fmt: skip
        if on_episode is not None:
            on_episode(outcome)

    if config.workers == 1:
        for position, index in jobs:
            account(process_episode(source, index, position, config, sink, report_dir, scenes))
    else:
        import multiprocessing

        # spawn, not fork: MuJoCo's EGL contexts and torch threads do not survive a fork.
        context = multiprocessing.get_context("spawn")
        report = str(report_dir) if report_dir else None
        # One episode per task, so the pool balances long and short episodes.
        with context.Pool(config.workers, initializer=_init_worker, initargs=(config, report, scenes)) as pool:
            for outcome in pool.imap_unordered(_worker, jobs):
                account(outcome)
    bar.close()
    summary.outcomes.sort(key=lambda o: o.episode_index)
    if sink.finished_orders():
        sink.finalize()
    else:
        summary.out = None
    summary.seconds = time.perf_counter() - started
    if report_dir is not None:
        from rebot_lerobot.report import write_report

        write_report(report_dir, config, summary)
    return summary


__all__ = ["PipelineError", "RunSummary", "ScenePlan", "SynthConfig", "Variant", "plan_scenes", "run", "variants_for"]
