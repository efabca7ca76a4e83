"""`SynthConfig`: everything a synthesis run needs, and the one place each of its options is defined.

``python -m rebot_lerobot.push`` derives its flags from these fields (:mod:`rebot_lerobot.cli`): a
field's ``metadata`` holds its help text and, where needed, its flag spelling and choices, so a new
option is added here and nowhere else. A YAML or JSON file with the same fields works too
(:meth:`SynthConfig.from_file`).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field
from pathlib import Path

from rebot_lerobot.errors import RebotError, SourceError
from rebot_lerobot.executor import EXECUTORS

MODES = ("new", "overwrite", "resume")
TRACKING = ("state", "action")
BACKGROUNDS = ("inpaint", "none")
LIGHTS = ("fit", "none")
TABLES = ("video", "gripper")
PRESETS = ("bridge", "droid")


class PipelineError(RebotError, RuntimeError):
    """A synthesis run cannot go on (bad configuration, nothing accepted)."""


def option(default: object = None, help: str = "", **cli: object) -> object:
    """A config field with its command-line help; ``cli`` may give ``choices`` or ``cli=False``.

    ``default=MISSING`` makes the field required.
    """
    if default is MISSING:
        return field(metadata={"help": help, **cli})
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={"help": help, **cli})
    return field(default=default, metadata={"help": help, **cli})


OUTPUT_FIELDS = (
    "source", "preset", "objects", "containers", "per_episode", "episodes", "seed", "tracking", "background",
    "calibration", "init_cameras", "scenes", "allow_guess_cameras", "keep_uncomposited", "shadow_strength", "light",
    "table", "appearance_match", "layer_mesh_faces", "vcodec", "crf", "gop",
)  # fmt: skip
"""The :class:`SynthConfig` fields that change what a run writes (its frames, episodes or cameras): a resumed
run must have the same values, or its shards would mix two outputs. The others (workers, executor, paths,
report, push) change where and how fast, not what."""


@dataclass
class SynthConfig:
    """Everything a synthesis run needs; ``python -m rebot_lerobot.push`` fills it from flags or a file.

    Each field's help (``metadata["help"]``) says what it means; ``python -m rebot_lerobot.push --help``
    prints them. Options that change the output are listed by :meth:`run_info`.
    """

    source: str = option(MISSING, help="Hub repo id, LeRobot folder, RLDS folder or sample folder")
    objects: list[str] = option(MISSING, help="comma-separated new objects: carrot,green_cube,cube:0.03,mesh.obj@0.1")
    out: str = option(MISSING, help="output dataset folder")
    containers: list[str] = option([], help="comma-separated containers placed at the release point (cycled)")
    per_episode: int = option(1, help="synthetic variants per source episode (default 1)")
    episodes: str | None = option(help="source episode selection, e.g. 0:10 (default all)")
    preset: str | None = option(help="layout of RLDS / sample sources (guessed from the path)", choices=PRESETS)
    repo_id: str | None = option(help="dataset repo id (default local/<out name>)")
    push: bool = option(False, help="upload to the Hub when done")
    private: bool = option(False, help="private Hub repo")
    workers: int = option(1, help="local worker processes (default 1); episodes are independent")
    executor: str = option(
        "local", help="where episodes run: local (this machine, --workers processes; default) or ray (a Ray "
        "cluster: each source episode a Ray task; needs pip install 'rebot-lerobot[ray]')", choices=EXECUTORS,
    )  # fmt: skip
    ray_address: str | None = option(
        help="with --executor ray: the cluster, 'auto' (started on this machine by ray start --head), "
        "'host:6379' or 'ray://host:10001'; default RAY_ADDRESS, else a Ray instance started for the run",
    )  # fmt: skip
    max_retries: int = option(2, help="with --executor ray: retries of an episode whose task raises or whose "
                              "worker dies, before it is reported as failed (default 2)")  # fmt: skip
    staging_root: str | None = option(
        help="folder that holds the shards before the merge, <out name>.rebot-partial (default: --out's "
        "folder); with --executor ray, storage every node mounts, like --out and --background-cache",
    )  # fmt: skip
    mode: str = option("new", help="new, overwrite or resume (flags --overwrite / --resume)", cli=False)
    seed: int = option(0, help="base seed (default 0); each variant's seed derives from it, the episode and k")
    report: str | None = option(help="write an HTML report to this folder")
    tracking: str = option(
        "state", help="twin follows the recorded states (default: aligned with the video) or integrates the "
        "actions, as a policy would", choices=TRACKING,
    )  # fmt: skip
    background: str = option(
        "inpaint", help="real background: inpaint (remove robot and object, default) or none (debugging)",
        choices=BACKGROUNDS,
    )  # fmt: skip
    background_cache: str | None = option(help="cache folder for registrations and backgrounds "
                                          "(default <out>.rebot-cache)")  # fmt: skip
    calibration: str | None = option(
        "auto", help="'auto' (default: register each camera the source does not calibrate, cached; only "
        "confident fits are used), 'preset' (no registration: the episode's own calibration, else the robot's "
        "preset camera if it passes its quality check on the episode) or a folder of camera.json from "
        "rebot_lerobot.calibrate. Episodes with a camera that is none of these are rejected "
        "('uncalibrated camera') unless --allow-guess-cameras",
    )  # fmt: skip
    init_cameras: str | None = option(
        None, help="with --calibration auto: a folder of rough camera.json files (laid out as for --calibration "
        "DIR) that registration starts from instead of the robot's preset or a global search (a few cm and "
        "degrees from the truth: see benchmarks/registration_basin.py)",
    )  # fmt: skip
    scenes: str = option(
        "auto", help="which episodes share a scene, fitted once jointly with --calibration auto: 'auto' "
        "(default: what the dataset records), 'none', or a JSON file {\"scene\": [episode indices]}",
    )  # fmt: skip
    allow_guess_cameras: bool = option(
        False, help="composite with cameras that are not verified: generic guesses (DROID presets) and presets "
        "that fail their quality check on the episode when registration is not confident; default: reject "
        "those episodes ('uncalibrated camera'), since the sim robot would not sit on the real one",
    )  # fmt: skip
    keep_uncomposited: bool = option(
        False, help="keep cameras that cannot be composited (e.g. wrist) with their real frames; by default "
        "they are left out, since they would still show the original object",
    )  # fmt: skip
    shadow_strength: float = option(0.25, help="contact shadow darkness, 0 = off (default 0.25)")
    light: str = option(
        "fit", help="cast shadows: fit the scene's key light to the real robot's shadow in each source episode "
        "and draw the sim robot's and object's shadow from it where the light explains the darkening "
        "(fit, default), or none (contact shadows only)", choices=LIGHTS,
    )  # fmt: skip
    table: str = option(
        "video", help="table height: from the video where it shows the real object resting and carried (its "
        "lowest point triangulated with the twin's motion; needs the inpainted background), else just below "
        "the fingertips at the grasp (video, default), or always the fingertip rule (gripper)", choices=TABLES,
    )  # fmt: skip
    appearance_match: bool = option(False, help="match the sim layer's colours to the real robot's")
    layer_mesh_faces: int = option(
        2000, help="draw the composited robot with its visual meshes simplified to at most this many faces "
        "each (physics unchanged; DROID's Panda: 198k -> 77k faces, 2x faster on a CPU renderer); 0 = the "
        "meshes as they are (default 2000)",
    )  # fmt: skip
    vcodec: str = option("libsvtav1", help="video codec (default libsvtav1)")
    crf: int | None = option(help="video quality (default: lerobot's, lower for small frames)")
    gop: int = option(
        2, help="keyframe interval, frames (default 2, lerobot's: cheap random access in training); larger "
        "halves the files and holds static pixels still (the lab's flicker 2.05x -> 0.52x the source's at 8) "
        "but a random frame decodes 30-60%% slower",
    )  # fmt: skip

    def __post_init__(self) -> None:
        if isinstance(self.objects, str):
            self.objects = [o.strip() for o in self.objects.split(",") if o.strip()]
        if isinstance(self.containers, str):
            self.containers = [c.strip() for c in self.containers.split(",") if c.strip()]
        if not self.objects:
            raise PipelineError("no objects given: pass --objects carrot,green_cube,...")
        if self.per_episode < 1:
            raise PipelineError(f"per_episode must be >= 1, got {self.per_episode}")
        if self.workers < 1:
            raise PipelineError(f"workers must be >= 1, got {self.workers}")
        if self.gop < 1:
            raise PipelineError(f"gop (keyframe interval) must be >= 1 frame, got {self.gop}")
        if self.layer_mesh_faces < 0 or 0 < self.layer_mesh_faces < 100:
            raise PipelineError(f"layer_mesh_faces must be 0 (off) or >= 100, got {self.layer_mesh_faces}")
        if self.executor not in EXECUTORS:
            raise PipelineError(f"executor must be one of {EXECUTORS}, got {self.executor!r}")
        if self.ray_address is not None and self.executor != "ray":
            raise PipelineError("--ray-address needs --executor ray")
        if self.max_retries < 0:
            raise PipelineError(f"max_retries must be >= 0, got {self.max_retries}")
        for name, value, allowed in (("mode", self.mode, MODES), ("tracking", self.tracking, TRACKING),
                                     ("background", self.background, BACKGROUNDS),
                                     ("light", self.light, LIGHTS), ("table", self.table, TABLES)):  # fmt: skip
            if value not in allowed:
                raise PipelineError(f"{name} must be one of {allowed}, got {value!r}")
        if self.scenes not in ("auto", "none"):
            from rebot_lerobot.sources.scenes import read_scene_file

            try:
                read_scene_file(self.scenes)
            except SourceError as exc:
                raise PipelineError(f"scenes must be auto, none or a scene file: {exc}") from exc

    @classmethod
    def from_file(cls, path: str | Path, **overrides: object) -> SynthConfig:
        """Load a YAML or JSON file holding the same fields, then apply ``overrides``."""
        import yaml

        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise PipelineError(f"cannot read config {path}: {exc}") from exc
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise PipelineError(f"config {path}: unknown field(s) {sorted(unknown)}")
        return cls(**{**data, **{k: v for k, v in overrides.items() if v is not None}})

    @property
    def cache_root(self) -> Path:
        """Where registrations and backgrounds are cached: ``background_cache``, else ``<out>.rebot-cache``."""
        return Path(self.background_cache) if self.background_cache else Path(self.out + ".rebot-cache")

    def with_absolute_paths(self) -> SynthConfig:
        """A copy whose local paths are absolute, for workers that do not share this process's folder.

        The source is changed only when it is a path that exists here (else it is a Hub repo id), and
        ``calibration`` / ``init_cameras`` / ``scenes`` only when they name a folder or file.
        """
        import dataclasses

        def absolute(value: str | None, must_exist: bool = False, keywords: tuple[str, ...] = ()) -> str | None:
            if value is None or value in keywords or (must_exist and not Path(value).expanduser().exists()):
                return value
            return str(Path(value).expanduser().absolute())

        return dataclasses.replace(
            self, source=absolute(self.source, must_exist=True), out=absolute(self.out),
            background_cache=absolute(self.background_cache), report=absolute(self.report),
            staging_root=absolute(self.staging_root), calibration=absolute(self.calibration, True, ("auto", "preset")),
            scenes=absolute(self.scenes, True, ("auto", "none")),  # type: ignore[arg-type]
            init_cameras=absolute(self.init_cameras, True),
        )  # fmt: skip

    def run_info(self) -> dict[str, object]:
        """What defines the run's output (resume refuses a staging folder made with other values)."""
        return {k: getattr(self, k) for k in OUTPUT_FIELDS}
