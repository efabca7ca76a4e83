"""Peak memory of ``push`` as the run grows: 1, 4 and 16 source episodes (prints figures).

Renders the project's own sample episodes (16, each carrying its camera, so no registration), then runs
``python -m rebot_lerobot.push`` as a subprocess over the first 1, 4 and 16 of them for each ``--workers``
value, sampling the resident memory (RSS) of the push process and every process it spawns every 0.1 s.
Per run: the largest single process and the largest total at one time, in MB, and the growth from 1 to
16 episodes (target: flat within 10%). Last, one line of JSON::

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/memory.py [--workers 1 2] [--episodes 1 4 16]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from rebot_lerobot.cli import quiet_libraries
from rebot_lerobot.sample import write_sample_dataset


def peak_rss_mb(command: list[str], interval_s: float = 0.1) -> tuple[float, float, float, int]:
    """Run ``command``; ``(largest process MB, largest total MB, seconds, exit code)`` over it and its children."""
    started = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    root = psutil.Process(process.pid)
    largest = total = 0.0
    while process.poll() is None:
        try:
            family = [root, *root.children(recursive=True)]
            sizes = []
            for member in family:
                try:
                    sizes.append(member.memory_info().rss / 2**20)
                except psutil.NoSuchProcess:
                    continue
            largest, total = max(largest, *sizes, 0.0), max(total, sum(sizes))
        except psutil.NoSuchProcess:
            break
        time.sleep(interval_s)
    return largest, total, time.perf_counter() - started, process.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--episodes", type=int, nargs="*", default=[1, 4, 16])
    args = parser.parse_args()
    quiet_libraries()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        source = write_sample_dataset(Path(tmp) / "sample", num_episodes=max(args.episodes))
        for workers in args.workers:
            for count in args.episodes:
                out = Path(tmp) / f"out_w{workers}_n{count}"
                command = [sys.executable, "-m", "rebot_lerobot.push", "--source", str(source), "--episodes",
                           f"0:{count}", "--objects", "green_cube,can", "--per-episode", "2", "--out", str(out),
                           "--workers", str(workers), "--vcodec", "h264", "--no-progress"]  # fmt: skip
                largest, total, seconds, code = peak_rss_mb(command)
                rows.append({"workers": workers, "episodes": count, "largest_process_mb": round(largest),
                             "total_mb": round(total), "seconds": round(seconds, 1), "exit_code": code})  # fmt: skip
                print(f"workers {workers}, {count:>2} episodes: largest process {largest:.0f} MB, "
                      f"total {total:.0f} MB, {seconds:.1f} s, exit {code}", flush=True)  # fmt: skip
    growth = {}
    for workers in args.workers:
        mine = [r for r in rows if r["workers"] == workers]
        first, last = mine[0], mine[-1]
        growth[workers] = round(100 * (last["largest_process_mb"] / max(first["largest_process_mb"], 1) - 1), 1)
        print(f"workers {workers}: largest process grows {growth[workers]:+.1f}% from {first['episodes']} to "
              f"{last['episodes']} episodes")  # fmt: skip
    print(json.dumps({"runs": rows, "growth_percent": growth}))


if __name__ == "__main__":
    main()
