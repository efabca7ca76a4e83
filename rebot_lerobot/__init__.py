"""rebot-lerobot: real-to-sim-to-real robot video synthesis (ReBot) for LeRobot datasets.

The package is laid out by pipeline stage, and imports go one way only: sources -> twin/replay ->
calibrate -> background -> synth -> sinks, each stage importing only the record (``episode``,
``camera``, ``geometry``, ``frames``, ``errors``, ``executor``, ``timing``, ``paths``) and the stages
before it, joined by ``pipeline`` (called by the CLIs ``push`` and ``convert``); no stage imports
``pipeline``, a CLI or a later stage.
"""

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
