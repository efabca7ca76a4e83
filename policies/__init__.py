"""Finetuning recipes for ``lerobot-train`` on ReBot datasets, and the real + synthetic mix they train on.

* :mod:`policies.recipes`: the recipes (``policies/recipes/*.json``, lerobot-train configuration files)
  with the dataset features each one uses, and their checks: dataset features, packages, Hub weights,
  and lerobot's own configuration parser.
* :mod:`policies.mix`: real + synthetic datasets into one LeRobot dataset (lerobot's ``aggregate``),
  with a synthetic-to-real ratio, a per-task episode budget, and per-episode provenance.
* :mod:`policies.finetune`: the launcher, ``python -m policies.finetune RECIPE --dataset DIR ...``.
"""

from __future__ import annotations

from rebot_lerobot.errors import RebotError


class RecipeError(RebotError, ValueError):
    """A recipe cannot run as asked: unknown name, missing package, or a dataset it cannot train on."""


class HubWeightsUnavailableError(RecipeError):
    """A recipe finetunes pretrained weights that are not on this machine and the Hub cannot be reached."""


class MixError(RebotError, ValueError):
    """Datasets cannot be mixed: different features, fps or robot, or nothing selected."""


__all__ = ["HubWeightsUnavailableError", "MixError", "RecipeError"]
