"""Running a user's command from a benchmark: its output kept in a log, one line printed per command."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path


def run_command(command: list[str], log: Path) -> int:
    """Run ``command`` with its output in ``log``; print it, its exit code, seconds and last output line."""
    print("$ " + " ".join(command), flush=True)
    log.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with log.open("w") as stream:
        code = subprocess.call(command, stdout=stream, stderr=subprocess.STDOUT)
    tail = log.read_text(errors="replace").strip().splitlines()[-1:]
    print(f"  exit {code} in {time.perf_counter() - started:.0f} s: {tail[0][:200] if tail else ''}", flush=True)
    return code
