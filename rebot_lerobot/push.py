"""Synthesize a ReBot dataset from real episodes and new objects; optionally push it to the Hub.

Usage::

    python -m rebot_lerobot.push --source /tmp/b --objects carrot,green_cube,coke_can --per-episode 3 --out /tmp/rb
    python -m rebot_lerobot.push --config run.yaml --workers 2 --resume

SRC is a Hub repo id, a local LeRobot folder, an RLDS folder or a raw sample folder. The config file
(YAML or JSON) holds the same fields as the flags (see ``rebot_lerobot.pipeline.SynthConfig``);
flags given on the command line override it.

Exit codes: 0 dataset written; 1 bad input or a failed write (finished episodes are kept for
``--resume``); 2 every replay was rejected, so no dataset was written; 3 the dataset was written
but the push failed (it is kept locally).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

from rebot_lerobot.errors import RebotError
from rebot_lerobot.pipeline import SynthConfig, run
from rebot_lerobot.sinks.lerobot import push_and_report


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m rebot_lerobot.push", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--source", help="Hub repo id, LeRobot folder, RLDS folder or sample folder")
    parser.add_argument("--objects", help="comma-separated new objects: carrot,green_cube,cube:0.03,mesh.obj@0.1")
    parser.add_argument("--containers", help="comma-separated containers placed at the release point")
    parser.add_argument("--per-episode", type=int, help="synthetic variants per source episode (default 1)")
    parser.add_argument("--episodes", help="source episode selection, e.g. 0:10 (default all)")
    parser.add_argument("--preset", choices=("bridge", "droid"), help="layout of RLDS / sample sources")
    parser.add_argument("--out", help="output dataset folder")
    parser.add_argument("--repo-id", help="dataset repo id (default local/<out name>)")
    parser.add_argument("--push", action="store_true", default=None, help="upload to the Hub when done")
    parser.add_argument("--private", action="store_true", default=None, help="private Hub repo")
    parser.add_argument("--workers", type=int, help="local worker processes (default 1)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", action="store_true", help="continue an interrupted run")
    group.add_argument("--overwrite", action="store_true", help="replace --out once the new dataset is complete")
    parser.add_argument("--seed", type=int, help="base seed (default 0)")
    parser.add_argument("--report", help="write an HTML report to this folder")
    parser.add_argument("--tracking", choices=("state", "action"), help="twin follows states (default) or actions")
    parser.add_argument(
        "--calibration",
        help="'auto' (default: register each camera the source does not calibrate, cached), 'preset' "
        "(the robot's preset camera, no registration) or a folder of camera.json from rebot_lerobot.calibrate",
    )
    parser.add_argument(
        "--scenes",
        help="which episodes share a scene, fitted once jointly with --calibration auto: 'auto' (default: what "
        "the dataset records), 'none', or a JSON file {\"scene\": [episode indices]}",
    )
    parser.add_argument(
        "--allow-guess-cameras",
        action="store_true",
        default=None,
        help="composite with cameras that are only generic guesses (DROID presets); default: reject those episodes",
    )
    parser.add_argument("--background", choices=("inpaint", "none"), help="real background (default inpaint)")
    parser.add_argument(
        "--keep-uncomposited",
        action="store_true",
        default=None,
        help="keep cameras that cannot be composited (e.g. wrist) with their real frames",
    )
    parser.add_argument("--vcodec", help="video codec (default libsvtav1)")
    parser.add_argument("--config", help="YAML/JSON file with the same fields")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def config_from_args(args: argparse.Namespace) -> SynthConfig:
    """The run's config: the file's fields, overridden by the flags given."""
    overrides = {
        "source": args.source,
        "objects": args.objects,
        "containers": args.containers,
        "per_episode": args.per_episode,
        "episodes": args.episodes,
        "preset": args.preset,
        "out": args.out,
        "repo_id": args.repo_id,
        "push": args.push,
        "private": args.private,
        "workers": args.workers,
        "seed": args.seed,
        "report": args.report,
        "tracking": args.tracking,
        "calibration": args.calibration,
        "scenes": args.scenes,
        "allow_guess_cameras": args.allow_guess_cameras,
        "background": args.background,
        "keep_uncomposited": args.keep_uncomposited,
        "vcodec": args.vcodec,
        "mode": "resume" if args.resume else "overwrite" if args.overwrite else None,
    }
    if args.config:
        return SynthConfig.from_file(args.config, **overrides)
    missing = [flag for flag, key in (("--source", "source"), ("--objects", "objects"), ("--out", "out"))
               if overrides[key] is None]  # fmt: skip
    if missing:
        raise RebotError(f"missing {', '.join(missing)} (or give --config FILE)")
    return SynthConfig(**{k: v for k, v in overrides.items() if v is not None})  # type: ignore[arg-type]


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        config = config_from_args(args)
        summary = run(config, progress=not args.no_progress)
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(summary.to_json()) if args.json else summary.line())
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
