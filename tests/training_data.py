"""Small LeRobot datasets for the training-side tests (recipes, mix, RLDS export), built once per session."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.sources.samples import SamplesSource
from tests.helpers import write_bridge_samples

FAST = VideoSettings(vcodec="h264", crf=18)
_CACHE: dict[str, Path] = {}


def small_dataset(base: Path, name: str = "real", num_episodes: int = 4, tasks: tuple[str, ...] = ()) -> Path:
    """A LeRobot dataset of generated Bridge-layout episodes (64x48, 12+ frames, no robot models needed).

    Args:
        base: Folder for the samples and the dataset (reused across calls with the same ``name``).
        name: Dataset folder name.
        num_episodes: Episodes.
        tasks: Task text of episode ``i`` is ``tasks[i % len(tasks)]``; empty keeps the samples' own.
    """
    key = f"{base}/{name}"
    if key not in _CACHE:
        samples = write_bridge_samples(base / f"{name}_samples", num_episodes=num_episodes)
        source = SamplesSource(samples)
        sink = LeRobotSink(base / name, video=FAST)
        for order, index in enumerate(source.episode_indices()):
            episode = source.load(index)
            if tasks:
                episode = dataclasses.replace(episode, instruction=tasks[order % len(tasks)])
            sink.write(episode, order)
        _CACHE[key] = sink.finalize()
    return _CACHE[key]


def pushed_dataset(base: Path) -> tuple[Path, Path]:
    """``(sample, rebot)``: the project's rendered sample episodes and the ReBot dataset ``push`` makes of them.

    Needs the robot models (mark tests ``robot_models``); about a minute on two cores.
    """
    key = f"{base}/pushed"
    if key not in _CACHE:
        from rebot_lerobot.pipeline import SynthConfig, run
        from rebot_lerobot.sample import write_sample_dataset

        sample = write_sample_dataset(base / "sample", num_episodes=2)
        out = base / "rebot"
        config = SynthConfig(source=str(sample), objects=["green_cube"], out=str(out), vcodec="h264", background="none")
        summary = run(config, progress=False)
        assert summary.synthesized == 2, summary
        _CACHE[key] = sample
    return _CACHE[key], base / "rebot"
