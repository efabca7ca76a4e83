"""The evaluation tasks: objects, placement ranges, camera, background and episode length of each.

WidowX 250 tasks mirror SimplerEnv's four Bridge tasks (Li et al., 2024;
``ManiSkill2_real2sim/mani_skill2_real2sim/envs/custom_scenes/put_on_in_scene.py``) with the same
object assets (``../shared/objects/simplerenv``), transcribed into the robot base frame (SimplerEnv
puts the robot at scene (0.147, 0.028) turned 180 degrees, so a scene point ``s`` is ``base - s``
here; the sink setup's base is at (0.127, 0.06)).

Placement (robot base frame, metres, radians), randomised from the reset seed:

* table tasks: source and target on two different corners of a square centred at
  ``placement_center_m`` with half side ``placement_half_m`` (SimplerEnv's 12 ordered corner pairs),
  each jittered uniformly by +-``jitter_m``; the source yaw is 0 or pi/2 (SimplerEnv's two), plus
  +-``yaw_jitter_rad``;
* eggplant: the eggplant on a 2 x 4 grid of +-1 cm x +-1.5 cm around (0.232, -0.146) in the sink's
  right basin, yaw 0 or +-pi/4, plus the same jitter; the basket (SimplerEnv's invisible target
  plane, 13 x 8 cm) at (0.252, 0.035) in the left basin.

Franka Panda + Robotiq 2F-85 tasks stand in a DROID-like scene: DROID's two exterior cameras (the
project's generic presets ``droid_exterior_1/2``, 320x192), a textured table, placement on a square
of half side 0.1 m centred 0.5 m ahead of the base, the DROID datasets' joint-space interface.

Without the SimplerEnv assets each object falls back to a primitive of its size and colour (the
eggplant task then has a flat yellow mat as basket and no sink).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from lerobot_env_rebot.errors import UnknownTaskError

WIDOWX_SIMPLER_INIT_QPOS = (-0.01840777, 0.0398835, 0.22242722, -0.00460194, 1.36524296, 0.00153398)
"""SimplerEnv's WidowX start posture for its Bridge table scenes (rad)."""
WIDOWX_SINK_INIT_QPOS = (-0.2600599, -0.12875618, 0.04461369, -0.00652761, 1.7033415, -0.26983038)
"""SimplerEnv's WidowX start posture for its sink scene (rad)."""
PANDA_INIT_QPOS = (0.0, -0.6, 0.0, -2.4, 0.0, 1.9, 0.8)
"""The Panda twin's home posture (rad), close to DROID's reset pose."""


@dataclass(frozen=True)
class ObjectChoice:
    """An object of a task: the SimplerEnv asset and the primitive used when the asset is absent.

    Attributes:
        name: Library name for :func:`rebot_lerobot.twin.objects.resolve_object`.
        fallback: Primitive spec with the same size and colour.
    """

    name: str
    fallback: str


@dataclass(frozen=True)
class TaskSpec:
    """One evaluation task.

    Attributes:
        name: Task name (``--env.task``).
        gym_id: Gymnasium id.
        robot_type: Robot twin key.
        instruction: Language instruction (SimplerEnv's).
        source: The object to move.
        target: The object it goes on (``None`` when the target is a region, ``target_region``).
        camera_setup: Camera setup (:data:`lerobot_env_rebot.cameras.CAMERA_SETUPS`).
        background: Background image name in ``../shared/data/simplerenv/backgrounds`` (``None``: the
            textured table).
        init_qpos: Start posture of the arm (rad).
        max_episode_steps: Episode length at 5 Hz (SimplerEnv's).
        placement_center_m: Centre of the placement square (x, y).
        placement_half_m: Half side of the placement square.
        jitter_m: Uniform jitter of each placement.
        yaw_choices_rad: Source yaws to choose from.
        yaw_jitter_rad: Uniform jitter of the source yaw.
        source_grid_m: Explicit source positions (x, y) instead of the square's corners.
        target_region: ``(x, y, half_x, half_y)`` of a target region (the eggplant's basket).
        fixture: A fixed body (the sink): ``(ObjectChoice, x, y, yaw)``; shown by the real background.
        fps: Control rate, Hz (the datasets' 5).
        image_size: Default observation size (width, height), pixels.
    """

    name: str
    gym_id: str
    robot_type: str
    instruction: str
    source: ObjectChoice
    target: ObjectChoice | None
    camera_setup: str
    background: str | None
    init_qpos: tuple[float, ...]
    max_episode_steps: int = 60
    placement_center_m: tuple[float, float] = (0.307, 0.028)
    placement_half_m: float = 0.075
    jitter_m: float = 0.01
    yaw_choices_rad: tuple[float, ...] = (0.0, 1.5707963267948966)
    yaw_jitter_rad: float = 0.2
    source_grid_m: tuple[tuple[float, float], ...] = ()
    target_region: tuple[float, float, float, float] | None = None
    fixture: tuple[ObjectChoice, float, float, float] | None = None
    fps: int = 5
    image_size: tuple[int, int] = (640, 480)


def _eggplant_grid() -> tuple[tuple[float, float], ...]:
    xs, ys = (0.232 - 0.01, 0.232 + 0.01), tuple(-0.146 + d for d in (-0.015, -0.005, 0.005, 0.015))
    return tuple((x, y) for x in xs for y in ys)


_CARROT_ON_PLATE = TaskSpec(
    name="widowx_carrot_on_plate",
    gym_id="rebot/WidowXCarrotOnPlate-v0",
    robot_type="widowx_250s",
    instruction="put carrot on plate",
    source=ObjectChoice("carrot", "box:0.115x0.032x0.038:orange"),
    target=ObjectChoice("plate", "cylinder:0.05x0.006:white"),
    camera_setup="widowx_real_eval",
    background="bridge_real_eval_1.png",
    init_qpos=WIDOWX_SIMPLER_INIT_QPOS,
)


TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in (
        TaskSpec(
            name="widowx_spoon_on_towel",
            gym_id="rebot/WidowXSpoonOnTowel-v0",
            robot_type="widowx_250s",
            instruction="put the spoon on the towel",
            source=ObjectChoice("spoon", "box:0.14x0.035x0.026:grey"),
            target=ObjectChoice("towel", "box:0.1x0.1x0.01:blue"),
            camera_setup="widowx_real_eval",
            background="bridge_real_eval_1.png",
            init_qpos=WIDOWX_SIMPLER_INIT_QPOS,
        ),
        _CARROT_ON_PLATE,
        replace(  # the carrot task with the spoon: object B of benchmarks/policy_value.py
            _CARROT_ON_PLATE,
            name="widowx_spoon_on_plate",
            gym_id="rebot/WidowXSpoonOnPlate-v0",
            instruction="put the spoon on plate",
            source=ObjectChoice("spoon", "box:0.14x0.035x0.026:grey"),
        ),
        TaskSpec(
            name="widowx_stack_cube",
            gym_id="rebot/WidowXStackCube-v0",
            robot_type="widowx_250s",
            instruction="stack the green block on the yellow block",
            source=ObjectChoice("green_cube_3cm", "green_cube"),
            target=ObjectChoice("yellow_cube_3cm", "yellow_cube"),
            camera_setup="widowx_real_eval",
            background="bridge_real_eval_1.png",
            init_qpos=WIDOWX_SIMPLER_INIT_QPOS,
            placement_half_m=0.05,
            yaw_choices_rad=(0.0,),
        ),
        TaskSpec(
            name="widowx_eggplant_in_basket",
            gym_id="rebot/WidowXEggplantInBasket-v0",
            robot_type="widowx_250s",
            instruction="put eggplant into yellow basket",
            source=ObjectChoice("eggplant", "box:0.08x0.037x0.038:purple"),
            target=None,
            camera_setup="widowx_sink",
            background="bridge_sink.png",
            init_qpos=WIDOWX_SINK_INIT_QPOS,
            max_episode_steps=120,
            jitter_m=0.005,
            yaw_choices_rad=(0.0, 0.7853981633974483, -0.7853981633974483),
            yaw_jitter_rad=0.1,
            source_grid_m=_eggplant_grid(),
            target_region=(0.252, 0.035, 0.065, 0.04),
            fixture=(ObjectChoice("sink", "box:0.13x0.08x0.004:yellow"), 0.287, -0.07, 3.141592653589793),
        ),
        TaskSpec(
            name="panda_cube_on_plate",
            gym_id="rebot/PandaCubeOnPlate-v0",
            robot_type="franka_panda_robotiq_2f85",
            instruction="put the red cube on the plate",
            source=ObjectChoice("cube:0.045:red", "cube:0.045:red"),
            target=ObjectChoice("plate", "cylinder:0.05x0.006:white"),
            camera_setup="droid_exterior",
            background=None,
            init_qpos=PANDA_INIT_QPOS,
            placement_center_m=(0.5, 0.0),
            placement_half_m=0.1,
            image_size=(320, 192),
        ),
        TaskSpec(
            name="panda_can_on_towel",
            gym_id="rebot/PandaCanOnTowel-v0",
            robot_type="franka_panda_robotiq_2f85",
            instruction="put the coke can on the towel",
            source=ObjectChoice("coke_can", "cylinder:0.033x0.12:red"),
            target=ObjectChoice("towel", "box:0.1x0.1x0.01:blue"),
            camera_setup="droid_exterior",
            background=None,
            init_qpos=PANDA_INIT_QPOS,
            placement_center_m=(0.5, 0.0),
            placement_half_m=0.1,
            yaw_choices_rad=(0.0,),
            image_size=(320, 192),
        ),
    )
}
"""Task name -> spec."""


def task_spec(name: str) -> TaskSpec:
    """The spec of task ``name`` (a task name or its gym id).

    Raises:
        UnknownTaskError: ``name`` is not a task; the message lists the known ones.
    """
    if name in TASKS:
        return TASKS[name]
    for spec in TASKS.values():
        if spec.gym_id == name:
            return spec
    raise UnknownTaskError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
