"""End-to-end synthesis throughput and memory on a source dataset (prints figures).

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/pipeline_throughput.py --source /tmp/b --objects carrot,green_cube --per-episode 2

Without --source it renders the project's own sample dataset first.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from rebot_lerobot.pipeline import SynthConfig, run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--source", default=None)
    parser.add_argument("--objects", default="green_cube,can")
    parser.add_argument("--per-episode", type=int, default=2)
    parser.add_argument("--episodes", default=None)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--calibration", default="auto",
        help="auto (default; registration counts in the first run, cached for the second), preset, or a folder",
    )  # fmt: skip
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        source = args.source
        if source is None:
            from rebot_lerobot.sample import write_sample_dataset

            started = time.perf_counter()
            source = str(write_sample_dataset(Path(tmp) / "sample", num_episodes=2))
            print(f"rendered the sample dataset in {time.perf_counter() - started:.1f} s")
        for background in ("inpaint", "none"):
            config = SynthConfig(
                source=source, objects=args.objects, per_episode=args.per_episode, episodes=args.episodes,
                out=str(Path(tmp) / f"out_{background}"), workers=args.workers, background=background,
                background_cache=str(Path(tmp) / "cache"), calibration=args.calibration,
            )  # fmt: skip
            summary = run(config, progress=False)
            print(f"background={background}: {summary.line()}")
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"peak resident memory of this process: {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
