"""The interface every source implements, and helpers shared by sources."""

from __future__ import annotations

import abc
from collections.abc import Iterator, Sequence

from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import SourceError


class EpisodeSource(abc.ABC):
    """A dataset that yields :class:`Episode` objects one at a time.

    Episodes are addressed by their index in the source, so work can be sharded by episode
    (each worker calls :meth:`load` on its own indices) and a resumed run can skip finished ones.

    Args:
        episodes: Indices to select, in order; ``None`` selects every episode.
    """

    #: Short name of the source format, stored in provenance (``"samples"``, ``"rlds"``, ``"lerobot"``).
    source_format: str = "?"

    def __init__(self, episodes: Sequence[int] | None = None) -> None:
        self._selection = None if episodes is None else [int(i) for i in episodes]

    @property
    @abc.abstractmethod
    def name(self) -> str:
        """Path or repo id of the source, as given by the user."""

    @abc.abstractmethod
    def num_episodes(self) -> int:
        """Number of episodes the source holds (before selection)."""

    @abc.abstractmethod
    def load(self, index: int) -> Episode:
        """Build and validate the episode at ``index`` (frames stay undecoded)."""

    def episode_indices(self) -> list[int]:
        """Indices of the selected episodes, in iteration order."""
        total = self.num_episodes()
        if self._selection is None:
            return list(range(total))
        out_of_range = [i for i in self._selection if not 0 <= i < total]
        if out_of_range:
            raise SourceError(f"{self.name}: episode index {out_of_range[0]} out of range (source has {total})")
        return list(self._selection)

    def __iter__(self) -> Iterator[Episode]:
        for index in self.episode_indices():
            yield self.load(index)

    def __len__(self) -> int:
        return len(self.episode_indices())


def parse_episode_selection(text: str | None) -> list[int] | None:
    """Parse ``"0:10"``, ``"3"``, ``"0,2,5"`` or ``"0:4,9"`` into episode indices (``None`` = all).

    Ranges are Python-style: ``start:stop`` excludes ``stop``.
    """
    if text is None or text.strip() in ("", ":", "all"):
        return None
    indices: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if ":" in part:
                start_text, stop_text = part.split(":", 1)
                start, stop = int(start_text or 0), int(stop_text)
                if stop <= start:
                    raise ValueError
                indices.extend(range(start, stop))
            else:
                indices.append(int(part))
        except ValueError as exc:
            raise SourceError(f"cannot parse episode selection {text!r}: use e.g. '0:10', '3' or '0,2,5'") from exc
    if any(i < 0 for i in indices):
        raise SourceError(f"episode indices must be >= 0, got {text!r}")
    return indices
