"""Where a run's time goes: seconds per pipeline stage, accumulated in this process.

Stages mark their work with ``with stage("variant render"):``; the pipeline reads the totals before and
after each source episode (:func:`stage_totals`, :func:`stage_seconds_since`), so each episode's
outcome carries its own breakdown, also from worker processes. A few microseconds per mark: cheap
enough to stay on.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

STAGES = (
    "decode", "registration", "twin render", "segmentation", "inpainting", "table fit", "light fit", "variant replay",
    "variant render", "composite", "encode + write",
)  # fmt: skip
"""The stages of a run in pipeline order, as benchmarks report them."""

_SECONDS: Counter[str] = Counter()


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Count the wall time of the ``with`` block against stage ``name`` (seconds)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        _SECONDS[name] += time.perf_counter() - start


def stage_totals() -> dict[str, float]:
    """Seconds per stage since this process started (a snapshot)."""
    return dict(_SECONDS)


def stage_seconds_since(snapshot: dict[str, float]) -> dict[str, float]:
    """Seconds per stage spent since ``snapshot`` (:func:`stage_totals`) was taken, stages with time only."""
    return {name: seconds - snapshot.get(name, 0.0) for name, seconds in _SECONDS.items()
            if seconds > snapshot.get(name, 0.0)}  # fmt: skip
