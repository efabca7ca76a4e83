"""Synthesis throughput: frames/s, episodes/min, where the time goes, and the floor (prints figures).

For each job (``bridge``: the ``make demo`` job, the 4 shared Bridge episodes at 640x480, 3 objects,
K = 3; ``droid``: the shared DROID sample, 2 exterior cameras at 320x192, K = 3, cameras allowed to be
guesses since this measures speed, not quality; ``sample``: the project's own sample episodes, used
when ``../shared`` is absent) and each ``--workers`` value, a cold run (empty caches: registration and
backgrounds computed) and a warm run (both cached). Per run: synthetic frames/s, source episodes/min,
and seconds per stage (:mod:`rebot_lerobot.timing`; summed over worker processes) with their share.

The floor is what any synthesizer of the same output must spend: decode the source frames, one render
pass per output frame and camera, and encode + write the output (the warm run's own figure). The
ratio end-to-end / floor is taken on the warm one-worker run. ``--k-split`` adds warm runs of one
source episode with K = 1, 3, 8: per-source-episode seconds (decode, registration, twin render,
segmentation, inpainting) against per-variant seconds (variant replay, render, composite, encode).

``--executor local ray`` runs every job and worker count on each executor: ``ray`` starts a local Ray
instance with ``--workers`` CPUs for those runs (or, with ``--ray-address``, uses that cluster as it
is), so the Ray rows beside the local ones are Ray's overhead on the same machine: starting the
instance and its worker processes (each imports torch, lerobot and MuJoCo and opens the source),
shipping jobs and results, and one CPU per task.

Prints a table and, last, one line of JSON with every figure::

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/throughput.py [--jobs bridge droid] [--workers 1 2] [--k-split] \\
        [--executor local ray] [--keep DIR [--warm-only]]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from rebot_lerobot.cli import quiet_libraries
from rebot_lerobot.config import SynthConfig
from rebot_lerobot.pipeline import RunSummary, run
from rebot_lerobot.timing import STAGES

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
PER_SOURCE_STAGES = ("decode", "registration", "twin render", "segmentation", "inpainting", "table fit", "light fit")
PER_VARIANT_STAGES = ("variant replay", "variant render", "composite", "encode + write")


def job_settings(job: str) -> dict[str, object]:
    """Source samples folder, preset and run options of a job."""
    if job == "bridge":
        return {"samples": SHARED / "data/bridge_v2", "preset": "bridge", "objects": "carrot,green_cube,coke_can"}
    if job == "droid":
        return {"samples": SHARED / "data/droid", "preset": "droid", "objects": "green_cube,can",
                "allow_guess_cameras": True}  # fmt: skip
    if job == "sample":
        return {"samples": None, "preset": None, "objects": "green_cube,can,cube:0.035:blue"}
    raise SystemExit(f"unknown job {job!r}; known: bridge, droid, sample")


def convert_source(job: str, folder: Path) -> Path:
    """The job's source as a LeRobot dataset under ``folder`` (not timed)."""
    settings = job_settings(job)
    out = folder / f"{job}_source"
    if settings["samples"] is None:
        from rebot_lerobot.sample import write_sample_dataset

        return write_sample_dataset(out, num_episodes=2)
    from rebot_lerobot.convert import convert
    from rebot_lerobot.sources.samples import SamplesSource

    convert(SamplesSource(settings["samples"], str(settings["preset"])), out, progress=False)
    return out


def synth(job: str, source: Path, out: Path, cache: Path, workers: int, per_episode: int = 3,
          episodes: str | None = None, executor: str = "local",
          ray_address: str | None = None) -> RunSummary:  # fmt: skip
    settings = job_settings(job)
    config = SynthConfig(
        source=str(source), objects=str(settings["objects"]), out=str(out), per_episode=per_episode,
        workers=workers, background_cache=str(cache), episodes=episodes,
        allow_guess_cameras=bool(settings.get("allow_guess_cameras", False)),
        executor=executor, ray_address=ray_address,
    )  # fmt: skip
    return run(config, progress=False)


def start_ray(workers: int, address: str | None) -> None:
    """A fresh local Ray instance with ``workers`` CPUs (or the cluster at ``address``, once)."""
    import ray

    if address is not None:
        if not ray.is_initialized():
            ray.init(address=address, logging_level="WARNING")
        return
    if ray.is_initialized():
        ray.shutdown()
    started = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, logging_level="WARNING")
    print(f"ray: local instance with {workers} CPUs started in {time.perf_counter() - started:.1f} s "
          "(not part of the runs' seconds)", flush=True)  # fmt: skip


def stage_seconds(summary: RunSummary) -> dict[str, float]:
    total = summary.stage_seconds
    return {name: round(total.get(name, 0.0), 2) for name in (*STAGES, *sorted(set(total) - set(STAGES)))}


def floor_seconds(source: Path, summary: RunSummary) -> dict[str, float]:
    """Decode every source frame of the composited cameras, and one render pass per output frame and camera
    (``Scene.render_layer``: colour and depth read together, the layer the pipeline composites)."""
    from rebot_lerobot.calibrate.cameras import fit_to_frames
    from rebot_lerobot.replay.env import ReplayEnv, default_cameras
    from rebot_lerobot.sources.lerobot import LeRobotSource

    dataset = LeRobotSource(source)
    decode = 0.0
    render_per_frame: list[float] = []
    cameras_per_frame = 1
    for index in dataset.episode_indices():
        episode = dataset.load(index)
        cameras = {n: fit_to_frames(c, episode.cameras[n].height, episode.cameras[n].width)
                   for n, c in default_cameras(episode).items() if n in episode.cameras}  # fmt: skip
        cameras_per_frame = len(cameras)
        started = time.perf_counter()
        for name in cameras:
            np.stack(list(episode.cameras[name]))
        decode += time.perf_counter() - started
        if len(render_per_frame) < 40:
            # The scene as the pipeline draws its layers (simplified visual meshes, one colour + depth pass).
            env = ReplayEnv(episode, object="green_cube", cameras=cameras, obs_mode="state",
                            max_visual_faces=SynthConfig.layer_mesh_faces or None)  # fmt: skip
            env.reset(seed=0)
            for name in cameras:
                env.scene.render_layer(name)  # renderer creation is not per frame
                for _ in range(10):
                    started = time.perf_counter()
                    env.scene.render_layer(name)
                    render_per_frame.append(time.perf_counter() - started)
            env.close()
    render_one_pass = statistics.median(render_per_frame) * summary.frames
    return {"decode": round(decode, 2), "render": round(render_one_pass, 2), "cameras": cameras_per_frame}


def row(job: str, mode: str, workers: int, summary: RunSummary, stages: dict[str, float],
        executor: str = "local") -> dict[str, object]:  # fmt: skip
    minutes = summary.seconds / 60
    return {
        "job": job, "executor": executor, "mode": mode, "workers": workers, "episodes": summary.episodes_read,
        "synthesized": summary.synthesized, "rejected": sum(summary.rejected.values()), "frames": summary.frames,
        "seconds": round(summary.seconds, 1),
        "frames_per_s": round(summary.frames / max(summary.seconds, 1e-9), 2),
        "episodes_per_min": round(summary.episodes_read / max(minutes, 1e-9), 2), "stages": stages,
    }  # fmt: skip


def print_table(rows: list[dict[str, object]]) -> None:
    columns = ("job", "executor", "mode", "workers", "episodes", "synthesized", "rejected", "frames", "seconds",
               "frames_per_s", "episodes_per_min")  # fmt: skip
    print(" ".join(f"{c[:12]:>12}" for c in columns))
    for r in rows:
        print(" ".join(f"{r[c]!s:>12}" for c in columns))
    print("\nseconds per stage (summed over workers) and share")
    names = [n for n in STAGES if any(r["stages"].get(n) for r in rows)]  # type: ignore[union-attr]
    print(f"{'run':22} " + " ".join(f"{n[:14]:>14}" for n in names))
    for r in rows:
        stages: dict[str, float] = r["stages"]  # type: ignore[assignment]
        total = sum(stages.get(n, 0.0) for n in STAGES) or 1.0
        cells = " ".join(f"{stages.get(n, 0.0):>7.1f} ({100 * stages.get(n, 0.0) / total:>3.0f}%)" for n in names)
        print(f"{r['job'] + ' ' + r['executor'] + ' ' + r['mode'] + ' w' + str(r['workers']):22} {cells}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", nargs="*", default=None, help="bridge, droid, sample (default: bridge droid, "
                        "or sample without ../shared)")  # fmt: skip
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--k-split", action="store_true", help="also K = 1, 3, 8 on one source episode, warm")
    parser.add_argument("--keep", type=Path, default=None, help="keep outputs here (default: a temporary folder)")
    parser.add_argument("--warm-only", action="store_true",
                        help="with --keep: only the warm runs, on the source and caches that an earlier run with "
                        "the same --keep left (registration takes minutes)")  # fmt: skip
    parser.add_argument("--executor", nargs="*", default=["local"], choices=("local", "ray"),
                        help="executors to run each job on (default local); ray: a local Ray instance with "
                        "--workers CPUs, or --ray-address")  # fmt: skip
    parser.add_argument("--ray-address", default=None, help="an existing Ray cluster for --executor ray")
    args = parser.parse_args()
    quiet_libraries()
    jobs = args.jobs or (["bridge", "droid"] if (SHARED / "data").is_dir() else ["sample"])
    rows: list[dict[str, object]] = []
    floors: dict[str, dict[str, float]] = {}
    splits: dict[str, list[dict[str, object]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        for job in jobs:
            if args.warm_only:
                if args.keep is None or not (root / f"{job}_source" / "meta" / "info.json").is_file():
                    raise SystemExit(f"--warm-only needs --keep with an earlier run's {job}_source and caches in it")
                source = root / f"{job}_source"
            else:
                source = convert_source(job, root)
            for executor, workers in [(e, w) for e in args.executor for w in args.workers]:
                if executor == "ray":
                    start_ray(workers, args.ray_address)
                cache = root / f"{job}_{executor}_cache_w{workers}"
                for mode in ("warm",) if args.warm_only else ("cold", "warm"):
                    out = root / f"{job}_{executor}_{mode}_w{workers}"
                    if args.warm_only:
                        if not cache.is_dir():
                            raise SystemExit(f"--warm-only: no cache {cache} from an earlier run")
                        shutil.rmtree(out, ignore_errors=True)
                    summary = synth(job, source, out, cache, workers, executor=executor, ray_address=args.ray_address)
                    rows.append(row(job, mode, workers, summary, stage_seconds(summary), executor))
                    print(f"{job} {executor} {mode} workers={workers}: {summary.line()}; stages {rows[-1]['stages']}",
                          flush=True)  # fmt: skip
                    if mode == "warm" and workers == min(args.workers) and executor == args.executor[0]:
                        floor = floor_seconds(source, summary)
                        floor["encode + write"] = rows[-1]["stages"].get("encode + write", 0.0)  # type: ignore[union-attr]
                        floor["total"] = round(floor["decode"] + floor["render"] + floor["encode + write"], 2)
                        floor["end_to_end_over_floor"] = round(summary.seconds / max(floor["total"], 1e-9), 2)
                        floor["floor_frames_per_s"] = round(summary.frames / max(floor["total"], 1e-9), 2)
                        floors[job] = floor
            if args.k_split:
                cache = root / f"{job}_{args.executor[0]}_cache_w{min(args.workers)}"
                splits[job] = []
                for k in (1, 3, 8):
                    summary = synth(job, source, root / f"{job}_k{k}", cache, 1, per_episode=k, episodes="0")
                    stages = stage_seconds(summary)
                    splits[job].append({
                        "k": k, "frames": summary.frames, "seconds": round(summary.seconds, 1),
                        "per_source_s": round(sum(stages.get(n, 0.0) for n in PER_SOURCE_STAGES), 2),
                        "per_variant_s": round(sum(stages.get(n, 0.0) for n in PER_VARIANT_STAGES), 2),
                    })  # fmt: skip
    print()
    print_table(rows)
    for job, floor in floors.items():
        print(f"\nfloor {job}: decode {floor['decode']} s + one render pass {floor['render']} s + encode/write "
              f"{floor['encode + write']} s = {floor['total']} s ({floor['floor_frames_per_s']} frames/s); "
              f"end-to-end / floor = {floor['end_to_end_over_floor']}")  # fmt: skip
    for job, split in splits.items():
        print(f"\nK split {job} (1 source episode, warm): " + "; ".join(
            f"K={s['k']}: {s['seconds']} s, per source {s['per_source_s']} s, per variant {s['per_variant_s']} s"
            for s in split))  # fmt: skip
    print(json.dumps({"runs": rows, "floor": floors, "k_split": splits}))


if __name__ == "__main__":
    main()
