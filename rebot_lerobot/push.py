"""Synthesize a ReBot dataset from real episodes and new objects; optionally push it to the Hub.

Usage::

    python -m rebot_lerobot.push --source /tmp/b --objects carrot,green_cube,coke_can --per-episode 3 --out /tmp/rb
    python -m rebot_lerobot.push --config run.yaml --workers 2 --resume
    python -m rebot_lerobot.push --config run.yaml --executor ray --ray-address auto

SRC is a Hub repo id, a local LeRobot folder, an RLDS folder or a raw sample folder. The config file
(YAML or JSON) holds the same fields as the flags (see ``rebot_lerobot.config.SynthConfig``, where
every flag is defined); flags given on the command line override it.

Exit codes: 0 dataset written; 1 bad input or a failed write (finished episodes are kept for
``--resume``); 2 every replay was rejected, so no dataset was written; 3 the dataset was written
but the push failed (it is kept locally); 4 some episodes failed after their retries (``--executor
ray``): they are named, nothing was merged, and ``--resume`` redoes only them.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

from rebot_lerobot.cli import add_config_arguments, config_overrides, quiet_libraries, tune_malloc
from rebot_lerobot.config import SynthConfig
from rebot_lerobot.errors import RebotError
from rebot_lerobot.pipeline import run
from rebot_lerobot.sinks.hub import push_and_report


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m rebot_lerobot.push", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    add_config_arguments(parser, SynthConfig)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", action="store_true", help="continue an interrupted run")
    group.add_argument("--overwrite", action="store_true", help="replace --out once the new dataset is complete")
    parser.add_argument("--config", help="YAML/JSON file with the same fields")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def config_from_args(args: argparse.Namespace) -> SynthConfig:
    """The run's config: the file's fields, overridden by the flags given."""
    overrides = config_overrides(args, SynthConfig)
    overrides["mode"] = "resume" if args.resume else "overwrite" if args.overwrite else None
    if args.config:
        return SynthConfig.from_file(args.config, **overrides)
    missing = [flag for flag, key in (("--source", "source"), ("--objects", "objects"), ("--out", "out"))
               if overrides[key] is None]  # fmt: skip
    if missing:
        raise RebotError(f"missing {', '.join(missing)} (or give --config FILE)")
    return SynthConfig(**{k: v for k, v in overrides.items() if v is not None})  # type: ignore[arg-type]


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    quiet_libraries()
    tune_malloc()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        config = config_from_args(args)
        summary = run(config, progress=not args.no_progress)
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(summary.to_json()) if args.json else summary.line())
    if summary.failed:
        for failure in summary.failed:
            print(f"failed: source episode {failure['episode_index']}: {failure['reason']}", file=sys.stderr)
        print(
            f"{len(summary.failed)} episode(s) failed: no dataset was written; the finished shards are kept in "
            f"{summary.staging}: run again with --resume to redo only the failed ones",
            file=sys.stderr,
        )
        return 4
    if summary.out is None:
        print("every replay was rejected: no dataset was written (see the reasons above)", file=sys.stderr)
        return 2
    if config.report:
        print(f"report: {config.report}/index.html")
    if config.push:
        return push_and_report(summary.out, config.repo_id, config.private)
    return 0


if __name__ == "__main__":
    sys.exit(main())
