"""Replay validation (ReBot III-A): keep only replays in which the object really travelled in the gripper.

A replay is accepted when, over the grasp window ``[t_grasp, t_release)``:
    * the object's centre stays within ``distance_threshold_m`` of the gripper's grasp centre
      (after the fingers have settled), and
    * the object is lifted at least ``lift_threshold_m`` above where it rested, and
    * the physics stayed sane (no object below the table or flying off).
The result carries the distance curve, so a report can show why a replay was rejected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rebot_lerobot.replay.events import GraspEvents


@dataclass(frozen=True)
class ValidationConfig:
    """Thresholds of :func:`validate_replay`.

    Attributes:
        distance_threshold_m: Largest allowed object-centre to grasp-centre distance in the window.
        lift_threshold_m: Smallest rise of the object above its resting height in the window.
        settle_frames: Frames after ``t_grasp`` given to the fingers to close before checking.
        release_slack_frames: Frames before ``t_release`` left unchecked: the gripper command leads
            the measured gripper signal, so the fingers may already be opening there.
        sink_tolerance_m: How far below the table top an object's origin may go.
    """

    distance_threshold_m: float = 0.05
    lift_threshold_m: float = 0.01
    settle_frames: int = 1
    release_slack_frames: int = 1
    sink_tolerance_m: float = 0.01


@dataclass(frozen=True)
class ReplayValidation:
    """Outcome of validating one replay.

    Attributes:
        accepted: Whether the object travelled in the gripper.
        reason: ``"accepted"`` or why not (``"no grasp"``, ``"object left the gripper"``, ...).
        distance_m: ``[T]`` object centre to grasp centre distance per frame, metres.
        lift_m: ``[T]`` object rise above its resting height per frame, metres.
        max_distance_m: Largest distance inside the checked window (NaN without a grasp).
        max_lift_m: Largest rise inside the window.
        t_grasp: Grasp frame.
        t_release: Release frame.
    """

    accepted: bool
    reason: str
    distance_m: np.ndarray = field(repr=False)
    lift_m: np.ndarray = field(repr=False)
    max_distance_m: float
    max_lift_m: float
    t_grasp: int | None
    t_release: int | None

    def to_json(self) -> dict[str, object]:
        return {
            "accepted": self.accepted,
            "reason": self.reason,
            "max_distance_m": None if np.isnan(self.max_distance_m) else round(self.max_distance_m, 4),
            "max_lift_m": round(self.max_lift_m, 4),
            "t_grasp": self.t_grasp,
            "t_release": self.t_release,
            "distance_m": [round(float(d), 4) for d in self.distance_m],
        }


def validation_window(events: GraspEvents, config: ValidationConfig | None = None) -> slice | None:
    """The frames :func:`validate_replay` checks, ``[t_grasp + settle, t_release - slack)``; None without a grasp."""
    config = config or ValidationConfig()
    if events.t_grasp is None or events.t_release is None:
        return None
    stop = max(events.t_grasp + 1, events.t_release - config.release_slack_frames)
    return slice(min(events.t_grasp + config.settle_frames, stop - 1), stop)


def fails_at(
    t: int,
    object_center_m: np.ndarray,
    grasp_center_m: np.ndarray,
    events: GraspEvents,
    table_height_m: float,
    config: ValidationConfig | None = None,
) -> bool:
    """Whether frame ``t`` alone already rejects the replay, whatever the frames after it do: the physics
    diverged, or ``t`` lies in the validation window with the object sunk below the table or out of the
    gripper (:func:`validate_replay` rejects any window with such a frame).

    Args:
        t: Frame index.
        object_center_m: ``(3,)`` the object's centre at ``t``, metres.
        grasp_center_m: ``(3,)`` the gripper's grasp centre at ``t``.
        events: Grasp events of the source episode.
        table_height_m: Table top height.
        config: Thresholds.
    """
    config = config or ValidationConfig()
    if not np.isfinite(object_center_m).all():
        return True
    window = validation_window(events, config)
    if window is None or not window.start <= t < window.stop:
        return False
    if object_center_m[2] < table_height_m - config.sink_tolerance_m:
        return True
    return float(np.linalg.norm(object_center_m - grasp_center_m)) > config.distance_threshold_m


def validate_replay(
    object_center_m: np.ndarray,
    grasp_center_m: np.ndarray,
    events: GraspEvents,
    table_height_m: float,
    config: ValidationConfig | None = None,
) -> ReplayValidation:
    """Decide whether a replay carried its object.

    Args:
        object_center_m: ``[T, 3]`` object centre (centre of mass) per frame, world frame, metres.
        grasp_center_m: ``[T, 3]`` gripper grasp centre (``tcp`` site) per frame.
        events: Grasp events of the source episode.
        table_height_m: Table top height.
        config: Thresholds.

    Returns:
        The validation result.
    """
    config = config or ValidationConfig()
    object_center_m = np.asarray(object_center_m, dtype=np.float64)
    grasp_center_m = np.asarray(grasp_center_m, dtype=np.float64)
    distance = np.linalg.norm(object_center_m - grasp_center_m, axis=1)
    rest_height = object_center_m[0, 2]
    lift = object_center_m[:, 2] - rest_height

    def result(accepted: bool, reason: str, max_distance: float = float("nan"), max_lift: float = 0.0):
        return ReplayValidation(
            accepted, reason, distance, lift, max_distance, max_lift, events.t_grasp, events.t_release
        )

    window = validation_window(events, config)
    if window is None:
        return result(False, events.reason or "no grasp")
    if not np.isfinite(object_center_m).all():
        return result(False, "physics diverged (non-finite object position)")
    start = window.start
    max_distance = float(distance[window].max())
    max_lift = float(lift[window].max())
    # Only inside the window: once released, an object may rightly fall below the table's height
    # (dropped into a bin, or off the local table top the twin models).
    if (object_center_m[window, 2] < table_height_m - config.sink_tolerance_m).any():
        return result(False, "object sank below the table", max_distance, max_lift)
    if max_distance > config.distance_threshold_m:
        frame = start + int(np.argmax(distance[window] > config.distance_threshold_m))
        return result(
            False,
            f"object left the gripper at frame {frame} ({max_distance * 100:.1f} cm > "
            f"{config.distance_threshold_m * 100:.1f} cm)",
            max_distance,
            max_lift,
        )
    if max_lift < config.lift_threshold_m:
        return result(
            False,
            f"object not lifted ({max_lift * 100:.1f} cm < {config.lift_threshold_m * 100:.1f} cm)",
            max_distance,
            max_lift,
        )
    return result(True, "accepted", max_distance, max_lift)
