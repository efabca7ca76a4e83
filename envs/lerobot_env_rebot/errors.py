"""Errors of the evaluation environments; each names the task, folder or input that is wrong."""

from __future__ import annotations

from rebot_lerobot.errors import RebotError


class EnvError(RebotError, ValueError):
    """Base class of the errors this package raises on bad input."""


class UnknownTaskError(EnvError, KeyError):
    """A task name that is not one of :data:`lerobot_env_rebot.tasks.TASKS`."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class BackgroundError(EnvError):
    """A background folder (``--env.background=DIR``) is missing or lacks its image or ``camera.json``."""


class ActionError(EnvError):
    """An action of the wrong shape or with non-finite values."""
