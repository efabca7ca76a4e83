"""``python -m lerobot_env_rebot.record``: roll a baseline policy out and write a LeRobot v3 dataset.

    python -m lerobot_env_rebot.record --task widowx_carrot_on_plate --episodes 20 --seed 0 \\
        --out /tmp/oracle_carrot [--policy oracle|random]
    python -m lerobot_env_rebot.record --list

Episodes ``i = 0 .. N-1`` reset with seed ``S + i`` and are written through the project's writer
(:class:`rebot_lerobot.sinks.lerobot.LeRobotSink`) with this project's Bridge keys; each episode's
seed, policy, success and grasp go to ``meta/rebot_episodes.jsonl``. The run ends with one JSON
line: task, policy, episodes, success_rate, grasp_rate, out. ``--out`` may be left out to measure
only (no images are rendered then). Exit codes: 0 done, 1 bad input or a failed write.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import cv2
import gymnasium as gym
import numpy as np

import lerobot_env_rebot  # noqa: F401 - registers the envs
from lerobot_env_rebot.policies import POLICIES, OraclePolicy, RandomPolicy
from lerobot_env_rebot.rollout import frame_strip, rollout_episode, run_episode
from lerobot_env_rebot.tasks import TASKS, task_spec
from rebot_lerobot.errors import RebotError
from rebot_lerobot.sinks.lerobot import LeRobotSink, WriteMode


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m lerobot_env_rebot.record", description=__doc__.split("\n")[0])
    parser.add_argument("--task", help="task name (see --list)")
    parser.add_argument("--episodes", type=int, default=20, help="number of episodes (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode i uses seed + i")
    parser.add_argument("--out", help="dataset folder to write (omit to only measure the rates)")
    parser.add_argument("--policy", choices=sorted(POLICIES), default="oracle", help="baseline policy (default oracle)")
    parser.add_argument("--width", type=int, help="image width (default: the task's, 640 WidowX, 320 Panda)")
    parser.add_argument("--height", type=int, help="image height (default: the task's, 480 WidowX, 192 Panda)")
    parser.add_argument("--background", help="auto (default), simplerenv, table, or a folder with camera.json")
    parser.add_argument("--repo-id", help="dataset repo id (default local/<out name>)")
    parser.add_argument("--successful-only", action="store_true", help="write only the successful episodes")
    parser.add_argument("--strip", help="write a frame strip (PNG, one row per camera) of the first episode here")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    mode.add_argument("--resume", action="store_true", help="continue an interrupted run at --out")
    parser.add_argument("--list", action="store_true", help="print the task names, one a line, and exit")
    return parser


def record(args: argparse.Namespace) -> dict:
    """Run the episodes of ``args`` and write them; returns the summary."""
    spec = task_spec(args.task)
    pixels = bool(args.out or args.strip)
    env = gym.make(
        spec.gym_id,
        obs_type="pixels_agent_pos" if pixels else "state",
        observation_width=args.width,
        observation_height=args.height,
        background=args.background,
    )
    policy = OraclePolicy(env) if args.policy == "oracle" else RandomPolicy(env, seed=args.seed)
    sink = None
    if args.out:
        mode: WriteMode = "overwrite" if args.overwrite else "resume" if args.resume else "new"
        run_info = {"task": spec.name, "policy": args.policy, "seed": args.seed, "episodes": args.episodes}
        sink = LeRobotSink(args.out, repo_id=args.repo_id, mode=mode, run_info=run_info)
    successes, grasps, written = [], [], 0
    try:
        for index in range(args.episodes):
            rollout = run_episode(env, policy, args.seed + index)
            successes.append(rollout.success)
            grasps.append(rollout.grasped)
            if index == 0 and args.strip:
                rows = [frame_strip(frames) for frames in rollout.frames.values()]
                cv2.imwrite(args.strip, cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))
            if sink is not None and (rollout.success or not args.successful_only):
                if not sink.is_finished(written):
                    sink.write(rollout_episode(rollout, env, index, args.policy), written)
                written += 1
        if sink is not None and written:
            sink.finalize()
    finally:
        env.close()
    return {
        "task": spec.name,
        "policy": args.policy,
        "episodes": args.episodes,
        "seed": args.seed,
        "success_rate": float(np.mean(successes)) if successes else 0.0,
        "grasp_rate": float(np.mean(grasps)) if grasps else 0.0,
        "written": written if args.out else 0,
        "out": args.out,
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list:
        print("\n".join(TASKS))
        return 0
    if not args.task:
        print("error: --task is required (see --list)", file=sys.stderr)
        return 1
    if args.episodes < 1:
        print(f"error: --episodes must be at least 1, got {args.episodes}", file=sys.stderr)
        return 1
    try:
        summary = record(args)
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
