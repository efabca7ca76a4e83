"""The ReBot pipeline: the stages joined for one source episode, and a whole dataset run.

Before the episodes, the selected episodes are grouped by scene and each scene's cameras are registered
once, jointly (:func:`rebot_lerobot.calibrate.scenes.plan_scenes`; only with ``calibration="auto"``).
Then, per source episode (the unit of work, a job of the run's :class:`~rebot_lerobot.executor.Executor`,
so runs shard by episode across processes or a cluster), :func:`process_episode`:

1. resolves the cameras (``calibrate.cameras``): an episode with a camera that is not verified (not the
   dataset's or the user's calibration, a confident registration, or a preset that passes its check on
   the episode) is rejected as "uncalibrated camera" unless ``allow_guess_cameras``; then decodes the
   real frames of every camera once;
2. plans the twin (tracking, grasp, table, placement) and renders the robot-only twin once
   (``replay.twin_render``), which guides segmentation;
3. computes the real background once per camera (``background.episode``; cached on disk, shared by
   every variant), measures the table's height from the table seen by two cameras or the real object seen
   resting and carried where the video shows it (``calibrate.table``; cached; else the plan's fingertip rule
   stays), and fits the scene's key light to the real robot's shadow (``synth.lighting``; cached);
4. for each of K variants (object, container, seed): replay -> validate -> composite every camera
   from the same sim state -> rewrite the instruction (``synth.variant``) -> write the episode
   (``sinks.lerobot``; real actions and state).

Rejected replays are counted by reason and skipped. Memory holds one episode at a time.

The accepted variants of a source episode are one shard of the staging folder, named by the episode's
first position (source episode position x K; each variant's position adds its index), so a run over any
executor (``config.executor``: local processes, or Ray tasks on a cluster) writes each source episode
once, in the same place, and the driver merges them in that order: the dataset of a run does not
depend on where its episodes ran. An
episode whose job fails for good (Ray, after its retries) is listed in :attr:`RunSummary.failed`;
nothing is merged then, and ``--resume`` redoes only what is missing.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from rebot_lerobot.background.episode import compute_backgrounds, remove_cast_shadows
from rebot_lerobot.calibrate.cameras import (
    CAMERA_FILE_PATTERNS,
    resolve_cameras,
    uncalibrated_reason,
    unverified_cameras,
)
from rebot_lerobot.calibrate.scenes import ScenePlan, plan_scenes
from rebot_lerobot.calibrate.table import episode_table
from rebot_lerobot.camera import CameraCalibration, CameraError
from rebot_lerobot.config import PipelineError, SynthConfig
from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import RebotError
from rebot_lerobot.executor import Executor, JobsFailedError, make_executor
from rebot_lerobot.paths import pixels_key
from rebot_lerobot.replay.env import plan_replay
from rebot_lerobot.replay.twin_render import render_robot_twin
from rebot_lerobot.sinks.lerobot import LeRobotSink, ShardWriter, VideoSettings
from rebot_lerobot.sources.auto import open_source
from rebot_lerobot.sources.base import EpisodeSource, parse_episode_selection
from rebot_lerobot.synth.lighting import episode_light, real_shadows, shadow_tag
from rebot_lerobot.synth.variant import synthesize_variant, variants_for
from rebot_lerobot.timing import stage, stage_seconds_since, stage_totals
from rebot_lerobot.twin.objects import resolve_object

__all__ = ["EpisodeOutcome", "PipelineError", "RunSummary", "SynthConfig", "process_episode", "run"]

logger = logging.getLogger(__name__)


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
    stage_seconds: dict[str, float] = field(default_factory=dict)


def process_episode(
    source: EpisodeSource, index: int, position: int, config: SynthConfig, sink: LeRobotSink,
    report_dir: Path | None = None, scenes: ScenePlan | None = None,
) -> EpisodeOutcome:  # fmt: skip
    """Run the pipeline for one source episode and write its accepted variants to ``sink``.

    ``scenes`` (:func:`~rebot_lerobot.calibrate.scenes.plan_scenes`) gives the cameras fitted to this
    episode's scene, if any.
    """
    started, totals = time.perf_counter(), stage_totals()
    episode = source.load(index)
    outcome = EpisodeOutcome(episode.episode_id, index)
    variants = variants_for(config, position)
    first_order = position * config.per_episode
    if sink.is_finished(first_order):  # its shard (its variants, or their rejections) was written
        outcome.skipped = "already written"
        return outcome
    scene_cameras = scenes.cameras_of(index) if scenes is not None else None
    cameras = resolve_cameras(
        episode, config.calibration, config.cache_root / "calibration", scene_cameras=scene_cameras,
        init_dir=config.init_cameras,
    )  # fmt: skip
    unverified = unverified_cameras(cameras)
    plan, reason = None, None
    if unverified and not config.allow_guess_cameras:
        reason = uncalibrated_reason(unverified)
    else:
        if unverified:
            logger.warning("%s: compositing with unverified camera(s) %s, as --allow-guess-cameras asks",
                           episode.episode_id, ", ".join(unverified))  # fmt: skip
        plan = plan_replay(episode)
        if plan.events.t_grasp is None:
            reason = plan.events.reason or "no grasp"
    if reason is not None:
        outcome.rejected[_reason_class(reason)] += len(variants)
        record = {"episode_id": episode.episode_id, "reason": reason, "cameras": _verification(cameras)}
        with sink.shard(first_order) as shard:  # a shard of rejections only: the episode is done
            for variant in variants:
                shard.skip(first_order + variant.index, record)
        outcome.report = {"episode_id": episode.episode_id, "instruction": episode.instruction, "reason": reason,
                          "cameras": record["cameras"], "variants": []}  # fmt: skip
        outcome.seconds, outcome.stage_seconds = time.perf_counter() - started, stage_seconds_since(totals)
        return outcome
    with stage("decode"):
        real = {name: np.stack(list(episode.cameras[name])) for name in cameras}
        extra = {}
        if config.keep_uncomposited:
            extra = {name: np.stack(list(f)) for name, f in episode.cameras.items() if name not in cameras}
    light, table_note = None, None
    if config.background == "inpaint":
        # The robot-only twin guides segmentation only: with every background cached it is not rendered.
        removed = compute_backgrounds(
            episode, real, cameras, lambda: render_robot_twin(episode, cameras, config.tracking, plan),
            config.cache_root / "backgrounds",
        )  # fmt: skip
        cleaned = {n: b.background for n, b in removed.items()}
        # The frames are hashed once for both caches that read them (the table's and the light's).
        pixels = pixels_key(real, cleaned, cameras) if config.table == "video" or config.light == "fit" else None
        if config.table == "video":  # the real object is seen against a clean background
            table = episode_table(episode, real, cleaned, cameras, plan, config.cache_root / "tables", pixels=pixels)
            table_note = table.to_json()
            if table.table_height_m is not None:
                seen = "the object seen resting and carried"
                if table.method == "stereo":
                    seen = "the table seen by two cameras"
                note = f"table height {table.table_height_m:.4f} m from {seen}"
                plan = dataclasses.replace(plan, table_height_m=table.table_height_m, notes=[*plan.notes, note])
        if config.light == "fit":  # a shadow is seen against a clean background
            faces = config.layer_mesh_faces or None
            lights = config.cache_root / "lights"
            light = episode_light(episode, real, cleaned, cameras, plan, config.tracking, faces, lights,
                                  shadow_reference_frames=True, pixels=pixels)  # fmt: skip
            if light.position_m is not None:  # then the real robot's shadow goes too, where the light casts it
                found = light
                lengths = {name: len(frames) for name, frames in real.items()}
                removed = remove_cast_shadows(
                    episode, real, removed,
                    lambda: real_shadows(episode, lengths, cameras, plan, found, config.tracking, faces),
                    light.cameras, shadow_tag(light), config.cache_root / "backgrounds",
                )  # fmt: skip
        backgrounds = {name: b.background for name, b in removed.items()}
    else:
        backgrounds = real
    outcome.report = {"episode_id": episode.episode_id, "instruction": episode.instruction, "variants": [],
                      "light": light.to_json() if light is not None else None, "table": table_note}  # fmt: skip
    # The encoder (C, without the GIL) writes one accepted variant while the next one replays and renders:
    # one write in flight at most, so memory holds two variants' frames and a failed write stops the episode
    # at the next variant. All the variants go into one shard (one merge load for the K of them), committed
    # when the last is written: an interrupted episode is redone whole.
    writes = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rebot-write")
    with sink.shard(first_order) as shard, writes as writer:
        pending: list[Future[int]] = []

        def drain() -> None:
            while pending:
                outcome.frames += pending.pop().result()

        for variant in variants:
            order = first_order + variant.index
            synthetic, result, metadata = synthesize_variant(
                episode, variant, cameras, backgrounds, real, config, extra, plan, light
            )
            entry = {"variant": variant.index, "object": variant.object, "container": variant.container, **metadata}
            if synthetic is None:
                reason = result.validation.reason if result.validation else "no object"
                outcome.rejected[_reason_class(reason)] += 1
                shard.skip(order, {"episode_id": episode.episode_id, "reason": reason, **metadata})
                entry["accepted"] = False
            else:
                drain()
                pending.append(writer.submit(_timed_write, shard, synthetic, order, metadata))
                outcome.written += 1
                entry["accepted"] = True
            if report_dir is not None:
                from rebot_lerobot.report import save_variant_assets

                entry["assets"] = save_variant_assets(
                    report_dir, episode, real, backgrounds, synthetic, result, variant
                )
            outcome.report["variants"].append(entry)  # type: ignore[union-attr]
        drain()
    outcome.seconds, outcome.stage_seconds = time.perf_counter() - started, stage_seconds_since(totals)
    return outcome


def _timed_write(shard: ShardWriter, episode: Episode, order: int, metadata: dict[str, object]) -> int:
    """``shard.add`` counted as the "encode + write" stage (its seconds overlap the next variant's)."""
    with stage("encode + write"):
        return shard.add(episode, order, metadata)


def _verification(cameras: dict[str, CameraCalibration]) -> dict[str, dict[str, object]]:
    """Per camera, whether and how it was verified (``calibrate.cameras`` marks), for skipped records."""
    keys = ("verified", "camera_source", "verification")
    return {name: {k: camera.extra.get(k) for k in keys} for name, camera in cameras.items()}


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
    stage_seconds: Counter = field(default_factory=Counter)
    """Seconds per stage (:mod:`rebot_lerobot.timing`), summed over the episodes and the scene registration
    of this process; with worker processes, a sum of their times (more than the wall time)."""
    failed: list[dict[str, object]] = field(default_factory=list)
    """Source episodes whose job failed for good: ``{"episode_index", "position", "reason"}``. When any
    did, no dataset is written (``out`` is ``None``) and the finished shards stay in ``staging``."""
    staging: Path | None = None
    """The run's staging folder (kept for ``--resume`` when the run did not finish)."""

    def line(self) -> str:
        rejected = ", ".join(f"{reason}: {count}" for reason, count in self.rejected.most_common()) or "none"
        rate = self.frames / self.seconds if self.seconds > 0 else 0.0
        where = str(self.out) if self.out else "no dataset written"
        failed = f"failed {len(self.failed)}, " if self.failed else ""
        return (
            f"episodes read {self.episodes_read}, synthesized {self.synthesized}, "
            f"rejected {sum(self.rejected.values())} ({rejected}), {failed}frames {self.frames}, "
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
            "stage_seconds": {name: round(seconds, 2) for name, seconds in self.stage_seconds.items()},
            "failed": self.failed,
        }


@dataclass(frozen=True)
class EpisodeContext:
    """What a worker needs for :func:`process_episode`: the run, its source and sink, scenes, report."""

    config: SynthConfig
    source: EpisodeSource
    sink: LeRobotSink
    scenes: ScenePlan
    report_dir: Path | None


@dataclass(frozen=True)
class OpenEpisodeContext:
    """Picklable setup of a worker: opens the source and the run's staging folder (resume mode) once."""

    config: SynthConfig
    scenes: ScenePlan
    report_dir: Path | None

    def __call__(self) -> EpisodeContext:
        config = self.config
        sink = LeRobotSink(config.out, repo_id=config.repo_id, mode="resume", run_info=config.run_info(),
                           video=VideoSettings(config.vcodec, config.crf, config.gop),
                           staging_root=config.staging_root)  # fmt: skip
        return EpisodeContext(config, open_source(config.source, preset=config.preset), sink, self.scenes,
                              self.report_dir)  # fmt: skip


def episode_task(context: EpisodeContext, job: tuple[int, int]) -> EpisodeOutcome:
    """One executor job: source episode ``index`` at output ``position``, written to the staging folder."""
    position, index = job
    return process_episode(
        context.source, index, position, context.config, context.sink, context.report_dir, context.scenes
    )


def _failures(exc: JobsFailedError) -> list[dict[str, object]]:
    """The failed episode jobs ``(position, index)`` of a run, in source order, with their reasons."""
    failed = [{"episode_index": f.job[1], "position": f.job[0], "reason": f.reason} for f in exc.failures]  # type: ignore[index]
    return sorted(failed, key=lambda f: f["position"])  # type: ignore[arg-type,return-value]


def check_objects(config: SynthConfig) -> None:
    """Every object and container of the run loads (meshes are converted once and cached).

    Raises:
        PipelineError: Naming the object that does not, before any registration or replay starts.
    """
    for flag, specs in (("--objects", config.objects), ("--containers", config.containers)):
        for spec in specs:
            try:
                resolve_object(spec)
            except RebotError as exc:
                raise PipelineError(f"{flag}: {exc}") from exc


def check_camera_files(config: SynthConfig) -> None:
    """A ``--calibration DIR`` or ``--init-cameras DIR`` exists and every camera file in it loads.

    A mistyped folder would otherwise leave every episode to its fallback camera (and most episodes
    rejected as uncalibrated) after the whole run, and a corrupt file would surface mid-run.

    Raises:
        PipelineError: Naming the folder or the file, before any registration or replay starts.
    """
    folders = {"--init-cameras": config.init_cameras}
    if config.calibration not in (None, "auto", "preset"):
        folders["--calibration"] = config.calibration
    if config.init_cameras is not None and config.calibration != "auto":
        raise PipelineError("--init-cameras starts registration: it needs --calibration auto")
    for flag, folder in folders.items():
        if folder is None:
            continue
        root = Path(folder)
        if not root.is_dir():
            raise PipelineError(
                f"{flag} {root}: no such folder (a folder of <episode id with / as _>/<camera>/camera.json "
                "or <camera>.json files)"
            )
        # Only where camera_file looks: other JSON beside them (a calibrate run's figures) is not a camera.
        files = [path for pattern in CAMERA_FILE_PATTERNS for path in sorted(root.glob(pattern))]
        if not files:
            raise PipelineError(f"{flag} {root}: the folder holds no camera.json files")
        for path in files:
            try:
                CameraCalibration.load(path)
            except (CameraError, TypeError, ValueError) as exc:
                raise PipelineError(f"{flag}: {exc}") from exc


def run(
    config: SynthConfig,
    progress: bool = True,
    on_episode: Callable[[EpisodeOutcome], None] | None = None,
    executor: Executor | None = None,
) -> RunSummary:
    """Synthesize a dataset: every selected source episode, K variants each, written atomically.

    Args:
        config: The run.
        progress: Show progress bars.
        on_episode: Called with each episode's outcome as it finishes.
        executor: Where episodes (and scene registrations) run; default: the one ``config.executor``
            names (:func:`~rebot_lerobot.executor.make_executor`): ``config.workers`` local processes,
            or a Ray cluster.

    Returns:
        The run summary. ``summary.out`` is ``None`` when every replay was rejected (no dataset is
        written then: an empty dataset would load but train nothing) or when an episode's job failed
        for good (``summary.failed`` says which and why; finished shards are kept for ``--resume``).
    """
    from tqdm import tqdm

    started = time.perf_counter()
    check_objects(config)
    check_camera_files(config)
    if config.executor == "ray":
        config = config.with_absolute_paths()  # workers on other machines do not share this folder
    executor = executor or make_executor(config.executor, config.workers, config.ray_address, config.max_retries)
    source = open_source(config.source, preset=config.preset, episodes=parse_episode_selection(config.episodes))
    indices = source.episode_indices()
    sink = LeRobotSink(config.out, repo_id=config.repo_id, mode=config.mode,  # type: ignore[arg-type]
                       video=VideoSettings(config.vcodec, config.crf, config.gop), run_info=config.run_info(),
                       staging_root=config.staging_root)  # fmt: skip
    summary = RunSummary(out=sink.out, staging=sink.staging)
    if sink.already_complete:
        summary.episodes_read = len(indices)
        return summary
    report_dir = Path(config.report) if config.report else None
    if report_dir is not None:
        report_dir.mkdir(parents=True, exist_ok=True)
    scenes, totals = ScenePlan(), stage_totals()
    if config.calibration == "auto":
        reopen = partial(open_source, config.source, preset=config.preset)
        scenes = plan_scenes(source, indices, config.scenes, config.cache_root / "calibration",
                             executor=executor, reopen=reopen, progress=progress,
                             init_dir=Path(config.init_cameras) if config.init_cameras else None)  # fmt: skip
    summary.stage_seconds.update(stage_seconds_since(totals))
    jobs = list(enumerate(indices))
    bar = tqdm(total=len(jobs), desc="synthesize", unit="ep", disable=not progress)
    here = EpisodeContext(config, source, sink, scenes, report_dir)
    try:
        for outcome in executor.map(episode_task, jobs, OpenEpisodeContext(config, scenes, report_dir), here):
            summary.episodes_read += 1
            summary.synthesized += outcome.written
            summary.frames += outcome.frames
            summary.rejected.update(outcome.rejected)
            summary.stage_seconds.update(outcome.stage_seconds)
            summary.resumed += outcome.skipped == "already written"
            summary.outcomes.append(outcome)
            elapsed = time.perf_counter() - started
            bar.update()
            bar.set_postfix(accepted=summary.synthesized, rejected=sum(summary.rejected.values()),
                            fps=f"{summary.frames / max(elapsed, 1e-6):.1f}")  # fmt: skip
            if on_episode is not None:
                on_episode(outcome)
    except JobsFailedError as exc:
        summary.failed = _failures(exc)
        bar.update(len(summary.failed))
        bar.set_postfix(accepted=summary.synthesized, rejected=sum(summary.rejected.values()),
                        failed=len(summary.failed))  # fmt: skip
    bar.close()
    summary.outcomes.sort(key=lambda o: o.episode_index)
    if summary.failed:
        summary.out = None  # a dataset missing episodes would look complete; --resume redoes only these
        for failure in summary.failed:
            logger.error("source episode %s failed: %s", failure["episode_index"], failure["reason"])
    elif sink.finished_orders():
        sink.finalize()
    else:
        summary.out = None
    summary.seconds = time.perf_counter() - started
    if report_dir is not None:
        from rebot_lerobot.report import write_report

        write_report(report_dir, config, summary)
    return summary
