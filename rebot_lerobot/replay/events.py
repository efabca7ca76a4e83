"""Grasp and release times from the gripper signal.

The signal is the episode's gripper closure (0 = open .. 1 = closed). A grasp is a stretch where the
gripper is closed; its level is how far the fingers closed on the object (about 0.65 for a Bridge
carrot, 0.95 for a thin pot handle). Detection uses hysteresis relative to that level, so a gripper
that closes to 0.5 on a wide object and one that closes to 0.95 on a thin one are both found, and
noise or chatter near the thresholds does not split one grasp into several.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MIN_CLOSED_LEVEL = 0.15
"""Closure below which the gripper is never considered closed (sensor noise, a twitch)."""


@dataclass(frozen=True)
class GraspEvents:
    """Grasp events of one episode.

    Attributes:
        t_grasp: Frame at which the main grasp closes (``None`` when there is none).
        t_release: Frame at which it opens again (``None`` when there is no grasp; the last frame
            when the gripper never reopens).
        segments: Every closed stretch as ``(start, stop)`` frames, stop exclusive.
        reason: Why there is no main grasp, or a note on how it was chosen.
    """

    t_grasp: int | None
    t_release: int | None
    segments: list[tuple[int, int]] = field(default_factory=list)
    reason: str = ""

    @property
    def has_grasp(self) -> bool:
        return self.t_grasp is not None

    def is_grasping(self, frame: int) -> bool:
        """Whether ``frame`` lies within the main grasp."""
        return self.t_grasp is not None and self.t_release is not None and self.t_grasp <= frame < self.t_release


def _closed_runs(closed: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], closed.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


def detect_grasp_events(
    gripper: np.ndarray,
    min_closed_frames: int = 2,
    merge_gap_frames: int = 1,
    policy: str = "longest",
) -> GraspEvents:
    """Find the main grasp of an episode.

    Args:
        gripper: ``[T]`` closure, 0 = open .. 1 = closed.
        min_closed_frames: Closed stretches shorter than this are chatter and ignored.
        merge_gap_frames: Closed stretches separated by at most this many open frames are one grasp.
        policy: With several grasps: ``"longest"`` (the main pick-and-place, default), ``"first"``,
            or ``"skip"`` (report no main grasp).

    Returns:
        The events; ``t_grasp is None`` with a ``reason`` when no grasp is used.
    """
    if policy not in ("longest", "first", "skip"):
        raise ValueError(f"unknown policy {policy!r}: use 'longest', 'first' or 'skip'")
    signal = np.clip(np.asarray(gripper, dtype=np.float64).ravel(), 0.0, 1.0)
    if signal.size == 0 or signal.max() < MIN_CLOSED_LEVEL:
        return GraspEvents(None, None, [], "no grasp: the gripper never closes")
    open_level = float(np.percentile(signal, 5))
    # Hysteresis between the open level and the closed plateau: enter at 60 %, leave at 40 %.
    plateau = float(np.percentile(signal[signal >= max(MIN_CLOSED_LEVEL, open_level + 0.1)], 50))
    enter = open_level + 0.6 * (plateau - open_level)
    leave = open_level + 0.4 * (plateau - open_level)
    closed = np.zeros(signal.size, dtype=bool)
    state = False
    for t, value in enumerate(signal):
        state = value >= enter if not state else value > leave
        closed[t] = state

    runs = _closed_runs(closed)
    merged: list[tuple[int, int]] = []
    for start, stop in runs:
        if merged and start - merged[-1][1] <= merge_gap_frames:
            merged[-1] = (merged[-1][0], stop)
        else:
            merged.append((start, stop))
    segments = [(a, b) for a, b in merged if b - a >= min_closed_frames]
    if not segments:
        return GraspEvents(None, None, [], f"no grasp: closed for fewer than {min_closed_frames} frames")
    if len(segments) > 1 and policy == "skip":
        return GraspEvents(None, None, segments, f"skipped: {len(segments)} grasps")
    chosen = segments[0] if policy == "first" else max(segments, key=lambda s: s[1] - s[0])
    note = "" if len(segments) == 1 else f"{len(segments)} grasps; using the {policy} ({chosen[0]}..{chosen[1]})"
    return GraspEvents(chosen[0], chosen[1], segments, note)
