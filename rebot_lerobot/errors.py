"""Exception classes shared by every stage.

Every error that comes from bad input names the episode and the field it concerns, so a user with a
few hundred episodes can find the one that is wrong without a debugger.
"""

from __future__ import annotations


class RebotError(Exception):
    """Base class of every error rebot-lerobot raises on purpose."""


class EpisodeError(RebotError, ValueError):
    """An episode's data is invalid.

    Attributes:
        episode: Human-readable episode identifier, e.g. ``"bridge_v2/episode_3"``.
        field: The field that is wrong, e.g. ``"action"`` or ``"observation.images.cam0"``.
    """

    def __init__(self, episode: str, field: str, message: str) -> None:
        self.episode = episode
        self.field = field
        self.detail = message
        super().__init__(f"episode {episode!r}, field {field!r}: {message}")


class SourceError(RebotError, ValueError):
    """A source (dataset path, repo id, preset or key mapping) cannot be read."""


class SinkError(RebotError, RuntimeError):
    """A dataset cannot be written where or how it was asked for."""


class PushError(SinkError):
    """Uploading to the Hugging Face Hub failed; the local dataset is kept."""
