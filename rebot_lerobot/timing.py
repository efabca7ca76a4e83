"""Where a run's time goes: seconds per pipeline stage, accumulated in this process.

Stages mark their work with ``with stage("render"):``; the pipeline takes the totals once per source
episode (:func:`take_stage_seconds`), so each episode's outcome carries its own breakdown, also from
worker processes. Nested stages are counted in both (e.g. ``registration`` inside ``cameras``).
A few microseconds per mark: cheap enough to stay on.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

STAGES = (
    "decode", "registration", "twin render", "segmentation", "inpainting", "variant replay",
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


def take_stage_seconds() -> dict[str, float]:
    """Seconds per stage since the last call, and reset (this process only)."""
    taken = dict(_SECONDS)
    _SECONDS.clear()
    return taken
