"""Folder names from ids, content keys, and the atomic JSON write: the rules every on-disk cache and record follows."""

from __future__ import annotations

import hashlib
import json
import os
import re
import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np


def safe_component(part: str) -> str:
    """A path component: characters outside ``[A-Za-z0-9._-]`` replaced by ``_``, no leading/trailing dots."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", part).strip(".") or "_"


def episode_folder(episode_id: str) -> Path:
    """A relative folder for an episode id, one level per ``/``-separated part (``bridge_v2/episode_0``)."""
    parts = [safe_component(p) for p in episode_id.split("/") if p]
    return Path(*parts) if parts else Path("_")


def content_key(meta: dict, arrays: Iterable[np.ndarray] = ()) -> str:
    """16 hex digits naming what a cached result depends on: ``meta`` (as JSON, keys sorted) and, in order, the
    bytes of ``arrays``."""
    digest = hashlib.sha256()
    digest.update(json.dumps(meta, sort_keys=True, default=str).encode())
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()[:16]


def pixels_key(real: Mapping[str, np.ndarray], backgrounds: Mapping[str, np.ndarray], cameras: Iterable[str]) -> str:
    """The content key of an episode's frames and backgrounds of ``cameras`` (in name order): the part of a cache
    key that hashes pixels (tens of MB an episode, ~0.15 s a 640x480 camera), computed once by a caller whose
    caches all read them."""
    names = sorted(cameras)
    return content_key({"cameras": names}, [a for name in names for a in (real[name], backgrounds[name])])


def read_cached[T](path: Path, parse: Callable[[dict], T]) -> T | None:
    """``parse`` of the JSON cache entry at ``path``; None where there is none or it is damaged (fitted again)."""
    if not Path(path).is_file():
        return None
    try:
        return parse(json.loads(Path(path).read_text()))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None


def json_default(value: object) -> object:
    """``json.dumps(default=...)`` for what records here hold besides plain types: numpy scalars and arrays,
    paths."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_json_atomic(path: Path, data: object) -> None:
    """Write ``data`` as JSON to ``path`` (its folder made if missing) so that a reader never sees half a file:
    to a temporary file beside it, then renamed over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A name of its own per writer: worker processes may write the same file (the manifest) at once.
    tmp = path.with_name(f"{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=json_default))
    os.replace(tmp, path)
