"""Replay real episodes in their digital twin with new objects and validate each replay.

Usage::

    python -m rebot_lerobot.replay --source /tmp/b --episode 0 --object carrot,green_cube,cube:0.03
    python -m rebot_lerobot.replay --source ../shared/data/droid --episode 3 --object cube:0.05 --video /tmp/d3.mp4

Prints, per episode and object: tracking error of the twin against the recording (mm, degrees),
grasp and release frames, table height, and accept/reject with the reason. ``--json`` prints one
JSON object per line instead. Exit code 0 when every replay ran (accepted or not), 1 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rebot_lerobot.errors import RebotError
from rebot_lerobot.sources.auto import open_source
from rebot_lerobot.sources.base import parse_episode_selection
from rebot_lerobot.video import write_mp4


def replay_report(result: object, episode_id: str, object_name: str) -> dict[str, object]:
    """The JSON-able summary of one replay (see :class:`~rebot_lerobot.replay.env.ReplayResult`)."""
    plan, validation = result.plan, result.validation  # type: ignore[attr-defined]
    return {
        "episode": episode_id,
        "object": object_name,
        "tracking_error_mm_median": round(float(np.median(result.position_error_m)) * 1e3, 2),  # type: ignore[attr-defined]
        "tracking_error_mm_max": round(float(np.max(result.position_error_m)) * 1e3, 2),  # type: ignore[attr-defined]
        "tracking_error_deg_median": round(float(np.degrees(np.median(result.rotation_error_rad))), 2),  # type: ignore[attr-defined]
        "t_grasp": plan.events.t_grasp,
        "t_release": plan.events.t_release,
        "table_height_m": round(plan.table_height_m, 4),
        "accepted": bool(validation and validation.accepted),
        "reason": validation.reason if validation else "no object",
        "max_distance_m": None
        if validation is None or np.isnan(validation.max_distance_m)
        else round(validation.max_distance_m, 4),
        "max_lift_m": None if validation is None else round(validation.max_lift_m, 4),
        "notes": plan.notes,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rebot_lerobot.replay", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--source", required=True, help="LeRobot dataset folder / repo id, RLDS folder or samples")
    parser.add_argument("--preset", choices=("bridge", "droid"), default=None, help="for RLDS and sample folders")
    parser.add_argument("--episode", default=None, help="episode selection, e.g. 0, 0:4, 1,3 (default all)")
    parser.add_argument("--object", default="green_cube", help="comma-separated objects: names, cube:0.03, mesh paths")
    parser.add_argument("--container", default=None, help="container placed at the release point")
    parser.add_argument(
        "--tracking",
        choices=("action", "state"),
        default="action",
        help="action: integrate the recorded actions (default); state: follow recorded states",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per replay")
    parser.add_argument("--video", type=Path, default=None, help="write twin | real side by side (first object)")
    args = parser.parse_args(argv)

    from rebot_lerobot.replay.env import ReplayEnv

    try:
        source = open_source(args.source, preset=args.preset, episodes=parse_episode_selection(args.episode))
        objects = [o.strip() for o in args.object.split(",") if o.strip()]
        for index in source.episode_indices():
            episode = source.load(index)
            for k, object_name in enumerate(objects):
                record_video = args.video is not None and k == 0
                env = ReplayEnv(
                    episode,
                    object=object_name,
                    container=args.container,
                    tracking=args.tracking,
                    obs_mode="pixels" if record_video else "state",
                )
                frames: list[np.ndarray] = []
                camera = next(iter(env.cameras))
                real = episode.cameras.get(camera)

                def keep(
                    t: int, observation: dict, camera: str = camera, real: object = real, frames: list = frames
                ) -> None:
                    twin = observation["pixels"][camera]
                    side = real[t] if real is not None else None  # type: ignore[index]
                    frames.append(np.hstack([twin, side]) if side is not None and side.shape == twin.shape else twin)

                result = env.replay(frame_callback=keep if record_video else None)
                env.close()
                report = replay_report(result, episode.episode_id, object_name)
                if args.json:
                    print(json.dumps(report))
                else:
                    verdict = "ACCEPT" if report["accepted"] else "reject"
                    track = (
                        f"{report['tracking_error_mm_median']:6.2f} mm {report['tracking_error_deg_median']:5.2f} deg"
                    )
                    print(
                        f"{episode.episode_id:28s} {object_name:22s} track {track}  "
                        f"grasp {report['t_grasp']}..{report['t_release']}  "
                        f"table {report['table_height_m']:+.3f} m  {verdict}: {report['reason']}"
                    )
                if record_video and frames:
                    video = (
                        args.video
                        if len(source) == 1
                        else args.video.with_name(f"{args.video.stem}_{index}{args.video.suffix}")
                    )
                    write_mp4(video, frames, episode.fps)
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
