"""Finetune a policy on a ReBot dataset with one command: a recipe, an optional real + synthetic mix, lerobot-train.

Usage::

    python -m policies.finetune RECIPE --dataset DIR [--real DIR --ratio R] [--output DIR] [-- lerobot-train flags]

``RECIPE`` is one of :data:`policies.recipes.RECIPES` (``octo-style``, ``openvla-style``,
``from-scratch``, ``from-scratch-diffusion``). With ``--real``, the real and synthetic datasets are
first mixed into one (:mod:`policies.mix`, next to the output as ``<output>-mix``). The recipe is then
checked (dataset features, packages, Hub weights, lerobot's own configuration parser) and
``lerobot-train --config_path=<recipe> --dataset.root=... --output_dir=... <extra flags>`` runs in a
child process. ``--check`` stops after the checks and prints the command.

Batch size: lerobot 0.6.1's trainer has no gradient accumulation (``update_policy`` steps the
optimizer after every batch), so a batch that one GPU cannot hold is reached by data parallelism:
``--gpus N`` runs ``accelerate launch --num_processes N`` with ``batch_size / N`` per process (the
effective batch, which lerobot-train logs, is per-process batch x processes).

Exit codes: 0 trained (or checked), 1 bad input (recipe, dataset, mix, configuration, package),
2 pretrained weights needed from the Hub while offline, otherwise lerobot-train's own exit code.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from policies import HubWeightsUnavailableError, MixError, RecipeError
from policies.mix import PAPER_PER_TASK, MixConfig, mix
from policies.recipes import (
    RECIPES,
    ParsedRecipe,
    check_dataset,
    check_packages,
    check_pretrained,
    get_recipe,
    parse_train_config,
    read_dataset_features,
)


@dataclass(frozen=True)
class FinetuneConfig:
    """One finetuning run.

    Attributes:
        recipe: Recipe name.
        dataset: Synthetic (ReBot) dataset folder, or the only dataset without ``real``.
        output: lerobot-train output folder (must not exist).
        real: Real dataset folder to mix in, or None.
        ratio: Synthetic episodes per real episode in the mix; None: all (within ``per_task``).
        per_task: Synthetic episodes per task at most, in the mix.
        seed: Seed of the mix's per-task draw.
        mix_out: Where the mix is written; default ``<output>-mix``.
        pretrained: Replaces the recipe's pretrained policy (a folder or Hub repo id).
        gpus: Processes for ``accelerate launch`` (1: plain lerobot-train).
        extra: Extra lerobot-train flags, applied last.
        check: Check and print the command, do not train.
    """

    recipe: str
    dataset: Path
    output: Path
    real: Path | None = None
    ratio: float | None = None
    per_task: int | None = PAPER_PER_TASK
    seed: int = 0
    mix_out: Path | None = None
    pretrained: str | None = None
    gpus: int = 1
    extra: tuple[str, ...] = field(default_factory=tuple)
    check: bool = False


def command(parsed: ParsedRecipe, gpus: int) -> list[str]:
    """The child process that trains: lerobot-train, or ``accelerate launch`` of it on ``gpus`` processes.

    Raises:
        RecipeError: The recipe's batch size does not split evenly over ``gpus``.
    """
    train = ["-m", "lerobot.scripts.lerobot_train", *parsed.args]
    if gpus <= 1:
        return [sys.executable, *train]
    batch = int(parsed.config.batch_size)
    if batch % gpus:
        raise RecipeError(f"batch size {batch} does not split evenly over {gpus} GPUs")
    launch = [sys.executable, "-m", "accelerate.commands.launch", "--multi_gpu", f"--num_processes={gpus}"]
    return [*launch, *train, f"--batch_size={batch // gpus}"]


def prepare(config: FinetuneConfig) -> tuple[ParsedRecipe, list[str]]:
    """Mix (if asked), check everything, parse the configuration: what :func:`run` then executes.

    Raises:
        RecipeError: A check failed (:class:`~policies.HubWeightsUnavailableError` for Hub weights).
        MixError: The mix cannot be built.
    """
    recipe = get_recipe(config.recipe)
    output = config.output.resolve()
    if output.exists():
        raise RecipeError(f"{output} exists; lerobot-train refuses to overwrite a run: choose another --output")
    dataset = read_dataset_features(config.dataset)
    check_dataset(recipe, dataset)
    if config.real is not None:
        check_dataset(recipe, read_dataset_features(config.real))
    if not config.check:
        check_pretrained(recipe, config.pretrained)
        check_packages(recipe)
    if config.real is not None:
        mix_out = (config.mix_out or output.with_name(output.name + "-mix")).resolve()
        summary = mix(MixConfig(synthetic=config.dataset, real=config.real, out=mix_out, ratio=config.ratio,
                                per_task=config.per_task, seed=config.seed))  # fmt: skip
        print(f"mix: {summary.real} real + {summary.synthetic} synthetic episodes -> {summary.out}")
        dataset = read_dataset_features(mix_out)
    parsed = parse_train_config(recipe, dataset, output, config.extra, config.pretrained)
    return parsed, command(parsed, config.gpus)


def run(config: FinetuneConfig) -> int:
    """Prepare and, unless ``config.check``, train; returns lerobot-train's exit code (0 when checked)."""
    parsed, cmd = prepare(config)
    if parsed.substituted:
        print(f"note: {config.recipe}'s pretrained policy is not on this machine; its configuration was checked "
              f"with the default {parsed.config.policy.type} architecture")  # fmt: skip
    print(" ".join(shlex.quote(part) for part in cmd), flush=True)
    if config.check:
        return 0
    return subprocess.run(cmd, check=False).returncode


def _parser() -> argparse.ArgumentParser:
    recipes = "\n".join(f"  {name}: {recipe.summary}" for name, recipe in RECIPES.items())
    parser = argparse.ArgumentParser(
        prog="python -m policies.finetune",
        description="Finetune a LeRobot policy on a ReBot dataset (optionally mixed with real episodes).",
        epilog=f"recipes:\n{recipes}\n\nFlags after `--` go to lerobot-train unchanged (e.g. -- --steps=2).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("recipe", choices=sorted(RECIPES), help="the recipe")
    parser.add_argument("--dataset", type=Path, required=True, help="synthetic (ReBot) LeRobot dataset folder")
    parser.add_argument("--real", type=Path, help="real LeRobot dataset folder to mix in")
    parser.add_argument("--ratio", type=float, help="synthetic episodes per real episode in the mix (default: all)")
    parser.add_argument(
        "--per-task",
        type=int,
        default=PAPER_PER_TASK,
        help=f"synthetic episodes per task at most (default {PAPER_PER_TASK}, the paper's)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the mix's per-task draw")
    parser.add_argument("--mix-out", type=Path, help="where the mix is written (default <output>-mix)")
    parser.add_argument("--output", type=Path, help="lerobot-train output folder (default outputs/train/<recipe>)")
    parser.add_argument("--pretrained", help="pretrained policy folder or Hub id, replacing the recipe's")
    parser.add_argument("--gpus", type=int, default=1, help="data-parallel processes (accelerate launch)")
    parser.add_argument("--check", action="store_true", help="run every check, print the command, do not train")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; see the module docstring."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1 :]
    args = _parser().parse_args(argv)
    config = FinetuneConfig(
        recipe=args.recipe,
        dataset=args.dataset,
        output=args.output or Path("outputs/train") / args.recipe,
        real=args.real,
        ratio=args.ratio,
        per_task=args.per_task,
        seed=args.seed,
        mix_out=args.mix_out,
        pretrained=args.pretrained,
        gpus=args.gpus,
        extra=tuple(extra),
        check=args.check,
    )
    try:
        return run(config)
    except HubWeightsUnavailableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (RecipeError, MixError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
