"""The on-disk registration cache: :class:`RegistrationCache` and the video identity it is keyed by."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from rebot_lerobot.calibrate.config import Registration, RegistrationConfig
from rebot_lerobot.camera import CameraCalibration, CameraError
from rebot_lerobot.episode import Episode
from rebot_lerobot.paths import episode_folder, safe_component, write_json_atomic

CACHE_VERSION = 5
"""Bumped when results change in ways the parameters do not capture."""


def fingerprint(episode: Episode, camera: str) -> str:
    """Identity of an episode's video: file path, size and mtime when it is a file, else its length; the
    source as a resolved path when it is a local folder."""
    frames = episode.cameras.get(camera)
    parts = [episode.episode_id, camera, str(len(frames) if frames is not None else 0)]
    path = getattr(frames, "path", None)
    if path is not None and Path(path).is_file():
        stat = Path(path).stat()
        parts += [str(Path(path).resolve()), str(stat.st_size), str(stat.st_mtime_ns)]
    extra = episode.provenance.extra
    # A local source named by another path (relative, absolute, a link) is the same dataset.
    source = str(episode.provenance.source)
    if source and Path(source).expanduser().exists():
        source = str(Path(source).expanduser().resolve())
    parts += [source, str(episode.provenance.episode_index), str(extra.get("folder", ""))]
    digest = hashlib.sha256(np.ascontiguousarray(episode.state).tobytes()).hexdigest()[:16]
    return "|".join([*parts, digest])


class RegistrationCache:
    """Registrations on disk: ``ROOT/<episode>/<camera>/<hash>.json`` (a ``camera.json`` plus figures).

    The hash covers the episodes' video identity (path, size, mtime, state digest), the camera, the
    initial camera and every parameter, so any change recomputes.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def key(self, fingerprints: list[str], camera: str, init: object, config: RegistrationConfig) -> Path:
        blob = json.dumps(
            {
                "version": CACHE_VERSION,
                "videos": fingerprints,
                "camera": camera,
                "init": init,
                "config": config.params(),
            },
            sort_keys=True,
            default=str,
        )
        digest = hashlib.sha256(blob.encode()).hexdigest()[:16]
        episode = fingerprints[0].split("|")[0] + (f"+{len(fingerprints) - 1}" if len(fingerprints) > 1 else "")
        return self.root / episode_folder(episode) / safe_component(camera) / f"{digest}.json"

    def read(self, path: Path) -> Registration | None:
        if not path.is_file():
            return None
        try:
            payload = json.loads(path.read_text())
            calibration = CameraCalibration.from_json(payload["camera"])
            initial = CameraCalibration.from_json(payload["initial"])
        except (OSError, json.JSONDecodeError, KeyError, CameraError):
            return None  # a damaged entry is recomputed
        summary = payload["summary"]
        return Registration(
            calibration=calibration,
            initial=initial,
            silhouette_iou=float(summary["silhouette_iou"]),
            reprojection_px_median=float(summary["reprojection_px_median"]),
            initial_iou=float(summary["initial_iou"]),
            initial_reprojection_px_median=float(summary["initial_reprojection_px_median"]),
            confident=bool(summary["confident"]),
            reasons=list(summary["reasons"]),
            seconds=float(summary["seconds"]),
            episodes=list(summary["episodes"]),
            per_episode=list(payload.get("per_episode", [])),
            cached=True,
        )

    def write(self, path: Path, result: Registration) -> None:
        payload = {
            "camera": result.calibration.to_json(),
            "initial": result.initial.to_json(),
            "summary": result.summary(),
            "per_episode": result.per_episode,
        }
        write_json_atomic(path, payload)  # a crash mid-write never leaves a truncated entry behind
