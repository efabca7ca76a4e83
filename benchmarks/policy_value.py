"""Policy value: does a policy trained with ReBot episodes succeed more often on an object it never saw?

A closed-loop experiment on this project's evaluation envs (``envs/``), run as a user would run each
tool, in subprocesses:

1. **"Real" demonstrations**: the oracle recorder (``python -m lerobot_env_rebot.record``) writes
   ``--demos`` demonstrations of ``widowx_carrot_on_plate`` (object A, the carrot) at ``--size``. They
   are then made to look like real data: the calibration the recorder stores and the recorder's own
   extras are removed, so the pipeline is told nothing real data would not carry (no camera, no
   masks, no object identity beyond the instruction).
2. **ReBot data**: ``python -m rebot_lerobot.push`` on them with ``--objects spoon,eggplant``
   (objects B and C), ``--per-episode K``, every demonstration declared one scene (``--scenes``; the
   camera is registered once, jointly, from the Bridge preset), the default inpainted background.
3. **Three training sets, one budget** (``--steps``, ``--batch``, ``--size``, ``--recipe``:
   ``from-scratch``, ACT, or ``from-scratch-diffusion``, neither language-conditioned: the image says
   which object to move):
   ``real-only`` (the demonstrations), ``real+rebot`` (the demonstrations mixed with all ReBot
   episodes, ``python -m policies.finetune --real``), ``oracle-B`` (``--demos`` oracle
   demonstrations of ``widowx_spoon_on_plate``, recorded with the same seeds: the upper bound a
   perfect synthesizer would approach). Each trained once per ``--train-seeds``.
4. **Evaluation** with ``lerobot-eval`` on ``widowx_spoon_on_plate`` (object B) and
   ``widowx_carrot_on_plate`` (object A), ``--eval-episodes`` seeded episodes per policy and object
   (seeds from ``--eval-seed``, far from the demonstrations' 0..N-1). Success and grasp rate pooled
   over the training seeds, with Wilson 95% confidence intervals, and per seed.

Every stage keeps its output under ``--work`` and is skipped when that output is complete, so an
interrupted run resumes and more ``--train-seeds`` only train and evaluate the new seeds (``--fresh``
starts over; other settings in the same ``--work`` are refused). A strip (``--strip``) shows a ReBot
episode with the spoon beside the oracle-B demonstration of the same seed (the same placements and
nearly the same motion), then their absolute difference.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/policy_value.py [--demos 40] [--variants 2] [--steps 5000]
            [--batch 8] [--recipe from-scratch] [--train-seeds 0 1] [--eval-episodes 50] [--size 160x120]
            [--work outputs/policy_value] [--strip docs/policy_value_strip.jpg]

Prints a table and, last, one line of JSON with every figure.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # sibling helpers, run as a script or with -m
from commands import run_command

from policies.recipes import RECIPES
from rebot_lerobot.sinks.lerobot import is_lerobot_dataset, read_provenance

TASK_A = "widowx_carrot_on_plate"
TASK_B = "widowx_spoon_on_plate"
NEW_OBJECTS = "spoon,eggplant"
"""Objects B and C of the ReBot arm; B is the spoon of ``TASK_B``."""
ARMS = ("real-only", "real+rebot", "oracle-B")
FROM_SCRATCH_RECIPES = tuple(name for name, recipe in RECIPES.items() if "path" not in recipe.load()["policy"])
"""The recipes that start from no pretrained policy (offline, on a CPU): ``--recipe``'s choices."""
RECORDER_EXTRAS = ("calibration", "source_extra")
"""What the recorder writes into ``meta/rebot_episodes.jsonl`` that real data would not carry."""


@dataclass(frozen=True)
class Budget:
    """What every arm is trained and evaluated with.

    Attributes:
        steps: Optimizer steps.
        batch: Batch size (frames).
        width: Image width, pixels (demonstrations, ReBot data and evaluation alike).
        height: Image height, pixels.
        train_seeds: One policy per seed and arm.
        eval_episodes: Evaluation episodes per policy and object.
        eval_seed: Seed of the first evaluation episode.
        curve_every: Also evaluate the checkpoints every this many steps on object B (a learning curve);
            ``None``: the final policy only.
        recipe: The :mod:`policies.finetune` recipe every arm is trained with (``from-scratch``: ACT;
            ``from-scratch-diffusion``: Diffusion Policy).
    """

    steps: int
    batch: int
    width: int
    height: int
    train_seeds: tuple[int, ...]
    eval_episodes: int
    eval_seed: int
    curve_every: int | None = None
    recipe: str = "from-scratch"

    def run_name(self, arm: str, seed: int) -> str:
        """The training run folder of ``arm`` and ``seed``: named by every training setting, so budgets share data."""
        recipe = "" if self.recipe == "from-scratch" else f"_{self.recipe}"  # the first runs' names stay valid
        return f"{arm}{recipe}_batch{self.batch}_steps{self.steps}_seed{seed}"

    def checkpoint_steps(self) -> list[int]:
        """The steps whose checkpoints are evaluated, the last one (``steps``) included."""
        every = self.curve_every or self.steps
        return sorted({*range(every, self.steps + 1, every), self.steps})


def record(task: str, demos: int, budget: Budget, out: Path) -> None:
    """Oracle demonstrations of ``task`` with seeds ``0 .. demos-1`` at ``out`` (skipped when complete)."""
    if is_lerobot_dataset(out):
        return
    code = run_command(
        [sys.executable, "-m", "lerobot_env_rebot.record", "--task", task, "--episodes", str(demos), "--seed", "0",
         "--width", str(budget.width), "--height", str(budget.height), "--out", str(out), "--overwrite"],
        out.with_name(out.name + "_log.txt"),
    )  # fmt: skip
    if code != 0 or not is_lerobot_dataset(out):
        raise SystemExit(f"error: recording {task} failed (see {out.name}_log.txt)")


def strip_recorder_extras(dataset: Path) -> int:
    """Remove what only the recorder knows (camera, seed, policy) from ``dataset``'s provenance.

    Returns:
        How many episode records had something removed.
    """
    path = dataset / "meta" / "rebot_episodes.jsonl"
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    changed = 0
    for record in records:
        if any(record.get(key) for key in RECORDER_EXTRAS):
            changed += 1
        for key in RECORDER_EXTRAS:
            record[key] = {}
    temporary = path.with_suffix(".tmp")
    temporary.write_text("".join(json.dumps(record) + "\n" for record in records))
    temporary.replace(path)
    return changed


def synthesize(real: Path, out: Path, variants: int, demos: int) -> dict:
    """``push`` on the "real" demonstrations, all declared one scene; returns push's JSON summary."""
    log = out.with_name(out.name + "_log.txt")
    if not is_lerobot_dataset(out):
        scenes = out.with_name("scenes.json")
        scenes.write_text(json.dumps({"tabletop": list(range(demos))}))
        code = run_command(
            [sys.executable, "-m", "rebot_lerobot.push", "--source", str(real), "--objects", NEW_OBJECTS,
             "--per-episode", str(variants), "--scenes", str(scenes), "--out", str(out), "--overwrite",
             "--no-progress", "--json"],
            log,
        )  # fmt: skip
        if code != 0 or not is_lerobot_dataset(out):
            raise SystemExit(f"error: push exited {code} (see {log})")
    for line in reversed(log.read_text(errors="replace").splitlines()):
        if line.startswith("{") and '"synthesized"' in line:
            return json.loads(line)
    return {}


def checkpoint(run: Path, step: int) -> Path:
    """The policy a lerobot-train output folder saved at ``step``."""
    return run / "checkpoints" / f"{step:06d}" / "pretrained_model"


def train(arm: str, seed: int, data: dict[str, Path], budget: Budget, work: Path) -> tuple[Path, float]:
    """Train ``arm`` with ``seed`` (skipped when its checkpoint exists); returns the run and its seconds."""
    run = work / "train" / budget.run_name(arm, seed)
    timing = run.with_name(run.name + "_seconds.txt")
    if all(checkpoint(run, step).is_dir() for step in budget.checkpoint_steps()) and timing.is_file():
        return run, float(timing.read_text())
    for stale in (run, run.with_name(run.name + "-mix")):
        shutil.rmtree(stale, ignore_errors=True)  # an interrupted run: lerobot-train refuses to resume a partial one
    sources = {"real-only": ["--dataset", str(data["real"])],
               "real+rebot": ["--dataset", str(data["rebot"]), "--real", str(data["real"])],
               "oracle-B": ["--dataset", str(data["oracle_b"])]}[arm]  # fmt: skip
    started = time.perf_counter()
    code = run_command(
        [sys.executable, "-m", "policies.finetune", budget.recipe, *sources, "--output", str(run), "--",
         f"--steps={budget.steps}", f"--batch_size={budget.batch}", f"--seed={seed}",
         f"--save_freq={budget.curve_every or budget.steps}", f"--log_freq={max(1, budget.steps // 10)}"],
        run.with_name(run.name + "_log.txt"),
    )  # fmt: skip
    if code != 0 or not checkpoint(run, budget.steps).is_dir():
        raise SystemExit(f"error: training {arm} seed {seed} exited {code} (see {run.name}_log.txt)")
    seconds = time.perf_counter() - started
    timing.write_text(f"{seconds:.1f}")
    return run, seconds


def evaluate(run: Path, task: str, budget: Budget, step: int) -> dict:
    """``lerobot-eval`` of ``run``'s policy at ``step`` on ``task``; returns per-episode successes and grasps."""
    out = run.with_name(f"{run.name}_eval_{task}_at{step}_episodes{budget.eval_episodes}_from{budget.eval_seed}")
    info = out / "eval_info.json"
    if not info.is_file():
        shutil.rmtree(out, ignore_errors=True)
        lerobot_eval = Path(sys.executable).with_name("lerobot-eval")
        code = run_command(
            [str(lerobot_eval), "--env.type=rebot", f"--env.task={task}",
             f"--env.observation_width={budget.width}", f"--env.observation_height={budget.height}",
             f"--policy.path={checkpoint(run, step)}", "--policy.device=cpu",
             f"--eval.n_episodes={budget.eval_episodes}", "--eval.batch_size=1", f"--seed={budget.eval_seed}",
             f"--output_dir={out}"],
            out.with_name(out.name + "_log.txt"),
        )  # fmt: skip
        if code != 0 or not info.is_file():
            raise SystemExit(f"error: lerobot-eval of {run.name} on {task} exited {code}")
    metrics = json.loads(info.read_text())["per_task"][0]["metrics"]
    return {"successes": [bool(s) for s in metrics["successes"]],
            "grasps": [float(r) >= 1.0 for r in metrics["max_rewards"]]}  # fmt: skip


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% by default), as fractions."""
    if trials <= 0:
        return (math.nan, math.nan)
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(outcomes: list[bool]) -> dict:
    """Rate and Wilson 95% interval of ``outcomes``, in percent."""
    if not outcomes:
        return {"pct": None, "ci95": [None, None], "n": 0}
    low, high = wilson_interval(sum(outcomes), len(outcomes))
    rate = 100.0 * sum(outcomes) / len(outcomes)
    return {"pct": round(rate, 1), "ci95": [round(100 * low, 1), round(100 * high, 1)], "n": len(outcomes)}


def episode_frames(dataset: Path, episode: int) -> np.ndarray:
    """``(T, H, W, 3)`` uint8 frames of ``observation.images.image_0`` of one episode."""
    from rebot_lerobot.sources.lerobot import LeRobotSource

    loaded = LeRobotSource(str(dataset)).load(episode)
    return np.stack(list(loaded.cameras["image_0"]))


def write_strip(rebot: Path, oracle_b: Path, path: Path, columns: int = 6) -> str:
    """ReBot episode (spoon) | oracle-B demonstration of the same seed | absolute difference, as rows."""
    spoon = [r for r in read_provenance(rebot) if r["source_extra"]["object"] == "spoon"]
    if not spoon:
        return "no ReBot episode with the spoon"
    chosen = spoon[0]
    synthetic = episode_frames(rebot, int(chosen["episode_index"]))
    oracle = episode_frames(oracle_b, int(chosen["source_episode_index"]))
    count = min(len(synthetic), len(oracle))
    picks = np.linspace(0, count - 1, columns).round().astype(int)
    rows = [np.concatenate([frames[i] for i in picks], axis=1) for frames in (synthetic, oracle)]
    rows.append(np.abs(rows[0].astype(np.int16) - rows[1].astype(np.int16)).astype(np.uint8))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))
    return (
        f"{path}: ReBot episode {chosen['episode_index']} (spoon, from demonstration "
        f"{chosen['source_episode_index']}) | oracle-B demonstration {chosen['source_episode_index']} | |difference|"
    )


def _with_interval(rate: dict) -> str:
    """``summarize``'s figure as ``"  6.0 [2.1, 16.2]"``."""
    return f"{rate['pct']:>5.1f} [{rate['ci95'][0]:.1f}, {rate['ci95'][1]:.1f}]"


def print_table(results: dict) -> None:
    """One row per arm and object: pooled success and grasp rates with their intervals, and per seed."""
    print(f"\n{'arm':<12} {'object':<7} {'success % [95% CI]':<22} {'grasp % [95% CI]':<22} per seed (success %)")
    for arm, row_of in results.items():
        for obj in ("B", "A"):
            row = row_of[obj]
            per_seed = " ".join(f"{s:.0f}" for s in row["success_per_seed"])
            success, grasp = _with_interval(row["success"]), _with_interval(row["grasp"])
            print(f"{arm:<12} {obj:<7} {success:<22} {grasp:<22} {per_seed}")


def print_curve(curve: dict) -> None:
    """Object-B success and grasp rate (pooled over seeds) of each arm's checkpoints."""
    print(f"\n{'arm':<12} {'step':>6}  {'object B: success % [95% CI]':<30} grasp %")
    for arm, points in curve.items():
        for point in points:
            print(f"{arm:<12} {point['step']:>6}  {_with_interval(point['success']):<30} {point['grasp']['pct']:>5.1f}")


def rates(per_seed: list[dict]) -> dict:
    """Pooled and per-seed success and grasp rates of one arm on one object."""
    return {
        "success": summarize([s for e in per_seed for s in e["successes"]]),
        "grasp": summarize([g for e in per_seed for g in e["grasps"]]),
        "success_per_seed": [summarize(e["successes"])["pct"] for e in per_seed],
        "grasp_per_seed": [summarize(e["grasps"])["pct"] for e in per_seed],
    }


def verdict(results: dict) -> tuple[dict, dict]:
    """The issue's comparisons where their arms were run: figures and targets met."""
    b = {arm: row["B"]["success"]["pct"] for arm, row in results.items()}
    a = {arm: row["A"]["success"] for arm, row in results.items()}
    figures: dict = {}
    targets: dict = {}
    if "oracle-B" in b:
        targets["oracle_b_at_least_40pct"] = b["oracle-B"] >= 40.0
    if {"real-only", "real+rebot"} <= set(b):
        figures["gain_on_b_points"] = round(b["real+rebot"] - b["real-only"], 1)
        targets["gain_on_b_at_least_15_points"] = figures["gain_on_b_points"] >= 15.0
        targets["object_a_kept"] = a["real+rebot"]["pct"] >= a["real-only"]["ci95"][0]
    if {"real+rebot", "oracle-B"} <= set(b):
        ratio = b["real+rebot"] / b["oracle-B"] if b["oracle-B"] > 0 else None
        figures["rebot_over_oracle_b"] = None if ratio is None else round(ratio, 3)
        targets["at_least_70pct_of_oracle_b"] = ratio is not None and ratio >= 0.7
    return figures, targets


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", type=int, default=40, help="demonstrations per recorded dataset (A and B)")
    parser.add_argument("--variants", type=int, default=2, help="push --per-episode (objects B and C alternate)")
    parser.add_argument(
        "--steps", type=int, default=5000, help="training steps per arm and seed (default: about 1 h on 2 CPU cores)"
    )
    parser.add_argument("--batch", type=int, default=8, help="training batch size")
    parser.add_argument(
        "--recipe", choices=FROM_SCRATCH_RECIPES, default="from-scratch",
        help="policies.finetune recipe of every arm (ACT or Diffusion Policy, both without pretrained weights)",
    )  # fmt: skip
    parser.add_argument("--train-seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS), help="which arms to train (default all)")
    parser.add_argument("--eval-episodes", type=int, default=50, help="lerobot-eval episodes per policy and object")
    parser.add_argument("--eval-seed", type=int, default=100_000)
    parser.add_argument(
        "--curve-every", type=int, default=None, help="also score object B at every this many steps (learning curve)"
    )
    parser.add_argument("--size", default="160x120", help="WIDTHxHEIGHT of every image")
    parser.add_argument("--work", type=Path, default=Path("outputs/policy_value"))
    parser.add_argument("--strip", type=Path, default=None, help="write the ReBot | oracle-B strip here (PNG)")
    parser.add_argument("--fresh", action="store_true", help="delete --work first (default: resume)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    budget = Budget(args.steps, args.batch, width, height, tuple(args.train_seeds), args.eval_episodes,
                    args.eval_seed, args.curve_every, args.recipe)  # fmt: skip
    if args.fresh:
        shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True, exist_ok=True)
    # The data is the work folder's; training and evaluation settings name their own run folders.
    data_settings = {"demos": args.demos, "variants": args.variants, "width": width, "height": height}
    settings_file = args.work / "settings.json"
    kept = json.loads(settings_file.read_text()) if settings_file.is_file() else None
    if kept is not None and kept != data_settings:
        print(f"error: {args.work} holds data made with {kept}; pass --fresh or another --work", file=sys.stderr)
        return 1
    settings_file.write_text(json.dumps(data_settings))
    started = time.perf_counter()

    data = {"real": args.work / "real_A", "oracle_b": args.work / "oracle_B", "rebot": args.work / "rebot"}
    record(TASK_A, args.demos, budget, data["real"])
    removed = strip_recorder_extras(data["real"])
    print(f"real_A: {args.demos} demonstrations; recorder-only fields removed from {removed} episode records")
    record(TASK_B, args.demos, budget, data["oracle_b"])
    synth = synthesize(data["real"], data["rebot"], args.variants, args.demos)
    print(f"rebot: {synth.get('synthesized')} episodes, rejected {synth.get('rejected')}, "
          f"{synth.get('frames')} frames in {synth.get('seconds')} s")  # fmt: skip
    strip_note = write_strip(data["rebot"], data["oracle_b"], args.strip) if args.strip else None
    if strip_note:
        print(f"strip: {strip_note}")

    results: dict = {}
    curve: dict = {}
    train_seconds: dict[str, list[float]] = {}
    arms = [arm for arm in ARMS if arm in args.arms]
    for arm in arms:
        evaluations: dict[str, list[dict]] = {"B": [], "A": []}
        by_step: dict[int, list[dict]] = {}
        for seed in budget.train_seeds:
            run, seconds = train(arm, seed, data, budget, args.work)
            train_seconds.setdefault(arm, []).append(round(seconds, 1))
            for step in budget.checkpoint_steps()[:-1]:
                by_step.setdefault(step, []).append(evaluate(run, TASK_B, budget, step))
            evaluations["B"].append(evaluate(run, TASK_B, budget, budget.steps))
            evaluations["A"].append(evaluate(run, TASK_A, budget, budget.steps))
        by_step[budget.steps] = evaluations["B"]
        results[arm] = {obj: rates(per_seed) for obj, per_seed in evaluations.items()}
        curve[arm] = [{"step": step, **rates(by_step[step])} for step in sorted(by_step)]
    print_table(results)
    if budget.curve_every:
        print_curve(curve)
    figures, targets = verdict(results)
    if figures:
        print("\n" + ", ".join(f"{k} {v}" for k, v in figures.items()))
    print("targets: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in targets.items()))
    summary = {
        "settings": {**data_settings, **budget.__dict__, "arms": arms},
        "results": results,
        **figures,
        "targets_met": targets,
        "curve": curve if budget.curve_every else None,
        "push": synth,
        "train_seconds": train_seconds,
        "seconds": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
