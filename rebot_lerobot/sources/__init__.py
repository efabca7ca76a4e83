"""Sources: everything that yields :class:`~rebot_lerobot.episode.Episode` objects."""

from rebot_lerobot.sources.base import EpisodeSource, parse_episode_selection

__all__ = ["EpisodeSource", "parse_episode_selection"]
