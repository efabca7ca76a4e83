"""Folder names from ids: the one rule every on-disk cache uses to lay out episodes and cameras."""

from __future__ import annotations

import re
from pathlib import Path


def safe_component(part: str) -> str:
    """A path component: characters outside ``[A-Za-z0-9._-]`` replaced by ``_``, no leading/trailing dots."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", part).strip(".") or "_"


def episode_folder(episode_id: str) -> Path:
    """A relative folder for an episode id, one level per ``/``-separated part (``bridge_v2/episode_0``)."""
    parts = [safe_component(p) for p in episode_id.split("/") if p]
    return Path(*parts) if parts else Path("_")
