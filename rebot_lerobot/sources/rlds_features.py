"""TFDS ``features.json``: the feature tree of an RLDS dataset, flattened to ``tf.train.Example`` keys.

A TFDS feature tree nests ``featuresDict`` / ``sequence`` nodes down to tensor, image and text
leaves; :func:`load_feature_specs` walks it into one :class:`FeatureSpec` per flat key
(``steps/observation/state``, ``episode_metadata/file_path``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rebot_lerobot.errors import SourceError

__all__ = ["FeatureSpec", "load_feature_specs"]


@dataclass(frozen=True)
class FeatureSpec:
    """One leaf of a TFDS feature tree, under its flat ``tf.train.Example`` key.

    Attributes:
        key: Flat key, e.g. ``"steps/observation/state"``.
        kind: ``"tensor"`` (Tensor / Scalar / ClassLabel), ``"image"``, ``"text"`` or ``"other"``.
        shape: Per-step (or per-episode) shape; ``None`` for an unknown dimension.
        dtype: TFDS dtype name (``"float32"``, ``"uint8"``, ``"string"``, ...).
        per_step: The feature is inside ``steps`` (one value block per step).
        encoding: TFDS tensor encoding (``"none"``; ``"bytes"`` / ``"zlib"`` are not supported) or
            the image format (``"jpeg"`` / ``"png"``).
    """

    key: str
    kind: str
    shape: tuple[int | None, ...]
    dtype: str
    per_step: bool
    encoding: str = "none"

    @property
    def size(self) -> int | None:
        """Number of scalars per step (or per episode); ``None`` if a dimension is unknown."""
        if any(d is None for d in self.shape):
            return None
        return math.prod(d for d in self.shape if d is not None)

    @property
    def values_per_step(self) -> int | None:
        """List entries each step contributes to the flat feature: 1 for an image or text, else :attr:`size`."""
        return 1 if self.kind in ("image", "text") else self.size


def _shape(node: dict[str, Any]) -> tuple[int | None, ...]:
    shape = node.get("shape") or {}
    dims = shape.get("dimensions", []) if isinstance(shape, dict) else []
    out: list[int | None] = []
    for dim in dims:
        value = int(dim)
        out.append(None if value < 0 else value)
    return tuple(out)


def _walk_features(node: dict[str, Any], prefix: str, per_step: bool, out: dict[str, FeatureSpec]) -> None:
    if "featuresDict" in node:
        children = node["featuresDict"].get("features", {})
        for name, child in children.items():
            _walk_features(child, f"{prefix}{name}/", per_step, out)
        return
    key = prefix.rstrip("/")
    if "sequence" in node:
        if per_step:
            # A sequence inside `steps` would need TFDS's ragged encoding; no RLDS dataset we read has one.
            out[key] = FeatureSpec(key, "other", (), "sequence", per_step)
            return
        _walk_features(node["sequence"].get("feature", {}), prefix, True, out)
        return
    if "tensor" in node:
        tensor = node["tensor"]
        out[key] = FeatureSpec(
            key, "tensor", _shape(tensor), str(tensor.get("dtype", "?")), per_step, str(tensor.get("encoding", "none"))
        )
    elif "image" in node:
        image = node["image"]
        out[key] = FeatureSpec(
            key,
            "image",
            _shape(image),
            str(image.get("dtype", "uint8")),
            per_step,
            str(image.get("encodingFormat", "?")),
        )
    elif "text" in node:
        out[key] = FeatureSpec(key, "text", (), "string", per_step)
    elif "classLabel" in node:
        out[key] = FeatureSpec(key, "tensor", (), "int64", per_step)
    else:
        out[key] = FeatureSpec(key, "other", (), str(node.get("pythonClassName", "?")), per_step)


def load_feature_specs(path: str | Path) -> dict[str, FeatureSpec]:
    """Read a TFDS ``features.json`` into flat-key feature specs.

    Args:
        path: The ``features.json`` file.

    Returns:
        Flat key (``"steps/observation/state"``) to its spec, for every leaf of the tree.

    Raises:
        SourceError: The file is missing or not a TFDS feature tree.
    """
    path = Path(path)
    try:
        tree = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SourceError(f"{path}: missing; a TFDS version folder needs features.json") from exc
    except (OSError, json.JSONDecodeError) as exc:
        raise SourceError(f"{path}: cannot read features: {exc}") from exc
    specs: dict[str, FeatureSpec] = {}
    try:
        _walk_features(tree, "", False, specs)
    except (AttributeError, TypeError, ValueError) as exc:
        raise SourceError(f"{path}: not a TFDS feature tree: {exc}") from exc
    if not specs:
        raise SourceError(f"{path}: no features found")
    return specs
