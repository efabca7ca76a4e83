"""rebot-lerobot: real-to-sim-to-real robot video synthesis (ReBot) for LeRobot datasets."""

from rebot_lerobot.episode import ROBOT_TYPES, Episode, Provenance
from rebot_lerobot.errors import EpisodeError, PushError, RebotError, SinkError, SourceError

__version__ = "0.1.0"

__all__ = [
    "ROBOT_TYPES",
    "Episode",
    "EpisodeError",
    "Provenance",
    "PushError",
    "RebotError",
    "SinkError",
    "SourceError",
]
