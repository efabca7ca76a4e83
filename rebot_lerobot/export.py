"""Export a LeRobot dataset to other training stacks' formats.

Usage::

    python -m rebot_lerobot.export rlds DATASET --out DIR [--name N] [--split S] [--episodes 0:10]

``rlds`` writes a TFDS-format RLDS dataset with BridgeData V2's keys (Octo and OpenVLA read it; see
:mod:`rebot_lerobot.sinks.rlds`) at ``DIR/<name>/1.0.0``, streaming episode by episode. ``DATASET``
is a local LeRobot v3 folder or a Hub repo id. Exit codes: 0 written, 1 bad input or a failed write.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rebot_lerobot.cli import add_config_arguments, config_overrides
from rebot_lerobot.errors import RebotError
from rebot_lerobot.sinks.lerobot import read_provenance
from rebot_lerobot.sinks.rlds import RLDSExportConfig, RLDSExportSummary, RLDSSink
from rebot_lerobot.sources.base import parse_episode_selection
from rebot_lerobot.sources.lerobot import LeRobotSource


def export_rlds(
    dataset: str | Path,
    out: str | Path,
    config: RLDSExportConfig | None = None,
    episodes: Sequence[int] | None = None,
) -> RLDSExportSummary:
    """Write ``dataset`` (a LeRobot v3 folder or Hub id) as an RLDS dataset under ``out``.

    Raises:
        SourceError: The dataset cannot be read.
        EpisodeError: An episode is invalid or differs in shape from the first.
        SinkError: ``out`` exists (without overwrite) or cannot be written.
    """
    source = LeRobotSource(dataset, episodes=episodes)
    records = {int(r.get("episode_index", i)): r for i, r in enumerate(read_provenance(dataset))}
    indices = source.episode_indices()
    sink = RLDSSink(out, len(indices), config)
    try:
        for index in indices:
            episode = source.load(index)
            sink.write(
                episode, {"source_dataset": str(dataset), "source_episode_index": index, **records.get(index, {})}
            )
        return sink.finalize()
    except BaseException:
        sink.abort()
        raise


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; see the module docstring."""
    parser = argparse.ArgumentParser(prog="python -m rebot_lerobot.export", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="format", required=True)
    rlds = sub.add_parser("rlds", help="TFDS RLDS (Octo / OpenVLA), Bridge keys")
    rlds.add_argument("dataset", help="LeRobot v3 dataset folder or Hub repo id")
    rlds.add_argument("--out", type=Path, required=True, help="output root; the dataset goes to OUT/<name>/<version>")
    rlds.add_argument("--episodes", default=None, help="selection, e.g. '0:10', '3', '0,2,5' (default all)")
    add_config_arguments(rlds, RLDSExportConfig)
    args = parser.parse_args(argv)
    given = {k: v for k, v in config_overrides(args, RLDSExportConfig).items() if v is not None}
    given.setdefault("name", Path(str(args.dataset)).name.replace("-", "_"))
    config = RLDSExportConfig(**given)  # type: ignore[arg-type]
    try:
        summary = export_rlds(args.dataset, args.out, config, parse_episode_selection(args.episodes))
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(
        f"{summary.path}: {summary.episodes} episodes, {summary.steps} steps, "
        f"{summary.shards} shard(s), {summary.num_bytes / 1e6:.2f} MB"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
