"""Sinks: where finished :class:`~rebot_lerobot.episode.Episode` objects go (a LeRobot v3 dataset, the Hub)."""

from rebot_lerobot.sinks.hub import push_dataset
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings

__all__ = ["LeRobotSink", "VideoSettings", "push_dataset"]
