"""Convert real robot episodes (RLDS, the json+mp4 samples, or LeRobot) into a LeRobot v3 dataset.

Usage::

    python -m rebot_lerobot.convert samples ../shared/data/bridge_v2 --preset bridge --out /tmp/b
    python -m rebot_lerobot.convert rlds ../shared/data/bridge_rlds_debug/bridge_dataset/1.0.0 --out /tmp/r
    python -m rebot_lerobot.convert lerobot /tmp/b --out /tmp/b_copy --episodes 0:2

Exit codes: 0 done; 1 bad input or a failed write (the message names the episode and field,
finished episodes are kept for ``--resume``); 3 the dataset was written but ``--push`` failed.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from rebot_lerobot.cli import quiet_libraries, tune_malloc
from rebot_lerobot.errors import EpisodeError, RebotError
from rebot_lerobot.sinks.hub import push_and_report
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings, WriteMode
from rebot_lerobot.sources.auto import open_source
from rebot_lerobot.sources.base import EpisodeSource, parse_episode_selection

SOURCE_KINDS = ("samples", "rlds", "lerobot")
PRESETS = ("bridge", "droid")


@dataclass
class ConvertSummary:
    """What a conversion did.

    Attributes:
        out: The dataset folder.
        episodes_written: Episodes written by this run.
        episodes_resumed: Episodes already finished by an earlier, interrupted run.
        episodes_skipped: ``(episode_id, reason)`` of invalid episodes skipped with ``skip_invalid``.
        frames: Frames written by this run.
        seconds: Wall time of this run.
        warnings: Non-fatal findings (empty instructions, ...).
    """

    out: Path
    episodes_written: int = 0
    episodes_resumed: int = 0
    episodes_skipped: list[tuple[str, str]] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)
    already_complete: bool = False

    def line(self) -> str:
        if self.already_complete:
            return f"{self.out} is already complete; nothing to do"
        rate = self.frames / self.seconds if self.seconds > 0 else 0.0
        return (
            f"wrote {self.episodes_written} episodes ({self.frames} frames) to {self.out} in {self.seconds:.1f} s "
            f"({rate:.1f} frames/s); resumed {self.episodes_resumed}, skipped {len(self.episodes_skipped)}, "
            f"warnings {len(self.warnings)}"
        )


def convert(
    source: EpisodeSource,
    out: str | Path,
    repo_id: str | None = None,
    mode: WriteMode = "new",
    video: VideoSettings | None = None,
    skip_invalid: bool = False,
    progress: bool = True,
) -> ConvertSummary:
    """Write every selected episode of ``source`` to a LeRobot v3 dataset at ``out``.

    Args:
        source: Where episodes come from.
        out: Dataset folder; written atomically (see :class:`~rebot_lerobot.sinks.lerobot.LeRobotSink`).
        repo_id: Repo id stored in the dataset (default ``local/<out name>``).
        mode: ``"new"``, ``"overwrite"`` or ``"resume"``.
        video: Video encoding settings.
        skip_invalid: Skip episodes that fail validation or decoding (reported) instead of stopping.
        progress: Show a progress bar.

    Returns:
        The summary; ``out`` is complete.

    Raises:
        EpisodeError: An episode is invalid and ``skip_invalid`` is off; earlier episodes are kept.
        SinkError: The output cannot be written (exists, disk full, ...).
    """
    started = time.perf_counter()
    indices = source.episode_indices()
    run_info = {"source": source.name, "format": source.source_format, "episodes": indices}
    sink = LeRobotSink(out, repo_id=repo_id, mode=mode, video=video, run_info=run_info)
    summary = ConvertSummary(out=sink.out)
    if sink.already_complete:
        summary.already_complete = True
        return summary
    bar = tqdm(total=len(indices), desc="convert", unit="ep", disable=not progress)
    for order, index in enumerate(indices):
        if sink.is_finished(order):
            summary.episodes_resumed += 1
            bar.update()
            continue
        try:
            episode = source.load(index)
            summary.frames += sink.write(episode, order)
        except EpisodeError as exc:
            if not skip_invalid:
                bar.close()
                raise
            summary.episodes_skipped.append((exc.episode, str(exc)))
            bar.update()
            continue
        summary.warnings.extend(episode.warnings)
        summary.episodes_written += 1
        bar.update()
        bar.set_postfix(frames=summary.frames)
    bar.close()
    sink.finalize()
    summary.seconds = time.perf_counter() - started
    return summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m rebot_lerobot.convert", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("kind", choices=SOURCE_KINDS, help="source format")
    parser.add_argument("src", help="source folder (or Hub repo id for 'lerobot')")
    parser.add_argument(
        "--preset",
        choices=PRESETS,
        default=None,
        help="feature layout (samples, rlds); default: droid if the path says so, else bridge",
    )
    parser.add_argument("--out", required=True, type=Path, help="output dataset folder")
    parser.add_argument("--repo-id", default=None, help="dataset repo id (default local/<out name>)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--overwrite", action="store_true", help="replace --out once the new dataset is complete")
    group.add_argument("--resume", action="store_true", help="continue an interrupted conversion")
    parser.add_argument("--episodes", default=None, help="selection, e.g. '0:10', '3', '0,2,5' (default all)")
    parser.add_argument("--split", default="train", help="RLDS split (default train)")
    parser.add_argument("--skip-invalid", action="store_true", help="skip invalid episodes instead of stopping")
    parser.add_argument("--vcodec", default="libsvtav1", help="video codec: libsvtav1 (default) or h264")
    parser.add_argument(
        "--crf", type=int, default=None, help="video quality, lower is better (default 30; 24 under 160 px)"
    )
    parser.add_argument("--push", action="store_true", help="upload to the Hub after writing")
    parser.add_argument("--private", action="store_true", help="create the Hub repo as private")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    quiet_libraries()
    tune_malloc()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    mode: WriteMode = "overwrite" if args.overwrite else "resume" if args.resume else "new"
    try:
        source = open_source(args.src, args.kind, args.preset, parse_episode_selection(args.episodes), args.split)
        summary = convert(
            source,
            args.out,
            repo_id=args.repo_id,
            mode=mode,
            video=VideoSettings(vcodec=args.vcodec, crf=args.crf),
            skip_invalid=args.skip_invalid,
            progress=not args.no_progress,
        )
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for warning in summary.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    for episode_id, reason in summary.episodes_skipped:
        print(f"skipped {episode_id}: {reason}", file=sys.stderr)
    print(summary.line())
    if args.push:
        return push_and_report(summary.out, args.repo_id, args.private)
    return 0


if __name__ == "__main__":
    sys.exit(main())
