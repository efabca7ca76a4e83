"""Open a source from whatever the user points at: a LeRobot folder or repo id, an RLDS folder, samples."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rebot_lerobot.errors import SourceError
from rebot_lerobot.sources.base import EpisodeSource


def detect_kind(source: str) -> str:
    """``"lerobot"``, ``"rlds"`` or ``"samples"`` for a path, or ``"lerobot"`` for a Hub repo id."""
    path = Path(source).expanduser()
    if not path.exists():
        if path.is_absolute() or source.startswith(".") or source.count("/") != 1:
            raise SourceError(f"source not found: {source}")
        return "lerobot"  # a Hub repo id
    if (path / "meta" / "info.json").is_file():
        return "lerobot"
    if (path / "dataset_info.json").is_file() and (path / "features.json").is_file():
        return "rlds"
    if any(p.is_dir() and p.name.startswith("episode_") for p in path.iterdir()):
        return "samples"
    raise SourceError(
        f"cannot tell what {path} holds: expected a LeRobot dataset (meta/info.json), an RLDS/TFDS version "
        "folder (dataset_info.json + features.json) or episode_<N>/ sample folders"
    )


def open_source(
    source: str,
    kind: str | None = None,
    preset: str | None = None,
    episodes: Sequence[int] | None = None,
    split: str = "train",
) -> EpisodeSource:
    """Build the right :class:`EpisodeSource` for ``source``.

    Args:
        source: Path or Hub repo id.
        kind: ``"lerobot"``, ``"rlds"`` or ``"samples"``; detected when ``None``.
        preset: ``"bridge"`` or ``"droid"`` for RLDS and samples (guessed from the path when ``None``).
        episodes: Selection of episode indices.
        split: RLDS split.
    """
    kind = kind or detect_kind(source)
    if preset is None and kind in ("rlds", "samples"):
        preset = "droid" if "droid" in str(source).lower() else "bridge"
    if kind == "samples":
        from rebot_lerobot.sources.samples import SamplesSource

        return SamplesSource(source, preset or "bridge", episodes)
    if kind == "rlds":
        from rebot_lerobot.sources.rlds import RLDSSource

        return RLDSSource(source, preset or "bridge", split=split, episodes=episodes)
    if kind == "lerobot":
        from rebot_lerobot.sources.lerobot import LeRobotSource

        return LeRobotSource(source, episodes)
    raise SourceError(f"unknown source kind {kind!r}; known: lerobot, rlds, samples")
