"""Embodiment parameter files (ROS 2 parameter YAML) read into validated dataclasses."""
from __future__ import annotations

import copy
import pathlib
from dataclasses import dataclass, fields, replace
from typing import Dict, Optional, Tuple

import numpy as np
import yaml

from aa_core.errors import ConfigError



def _config_dir() -> pathlib.Path:
    """The source tree's config/ (editable install), else the install space's share/ copy.

    A colcon build installs aa_core into <prefix>/lib/pythonX.Y/site-packages and the config into
    <prefix>/share/annotate_anything/config (setup.py's data_files).
    """
    here = pathlib.Path(__file__).resolve()
    source = here.parent.parent / "config"
    if (source / "embodiments").is_dir():
        return source
    return here.parents[4] / "share" / "annotate_anything" / "config"


CONFIG_DIR = _config_dir()


@dataclass(frozen=True)
class Gripper:
    name: str
    urdf: str
    ee_link: str
    finger_joints: Tuple[str, ...]
    tcp_offset: Tuple[float, float, float]
    approach_axis: Tuple[float, float, float]
    closing_axis: Tuple[float, float, float]
    max_width: float
    finger_length: float
    finger_force: float


@dataclass(frozen=True)
class LiftProtocol:
    protocol: str
    lateral_friction: float
    time_step: float
    finger_open: float
    pregrasp_distance: float
    approach_steps: int
    close_steps: int
    hold_steps: int
    lift_height: float
    lift_steps: int
    pass_lift: float


@dataclass(frozen=True)
class GraspGeneration:
    surface_samples: int
    local_frame_k: int
    max_anchors: int
    nms_radius: float
    rolls: int
    friction_cone_deg: float
    min_width: float
    width_margin: float


@dataclass(frozen=True)
class Augmentation:
    max_parents: int
    perturbations_per_grasp: int
    symmetry_copies: int


@dataclass(frozen=True)
class RobustnessProtocol:
    """Robustness re-tests of a grasp that passed the lift (see :mod:`aa_core.skills.grasp.protocol`).

    Attributes
    ----------
    gravity_directions : int
        Random gravity directions tried (K).
    gravity_scale : float
        Gravity magnitude during those tests, in g (9.81 m/s^2).
    gravity_steps : int
        Steps each direction is held, the ramp included.
    gravity_ramp_steps : int
        Steps over which the load turns from the previous direction (the
        first from 1 g down, as during the lift) to the next one; the last
        direction's test then turns it back to 1 g down in as many steps.
    slip_tol : float
        Largest displacement (m) of the object's centre of mass in the hand
        frame, counted from the start of the robustness tests.
    penetration_tol : float
        Deepest hand-object interpenetration (m) accepted at the end of a
        sub-test. The Panda finger contacts are soft (30 kN/m in the URDF), so
        the 70 N grip alone presses ~2.3 mm in.
    shake_steps : int
        Duration of the shake (one cycle; its peak acceleration is about
        61 amplitude / duration^2, ~5 m/s^2 for the defaults).
    shake_translation : float
        Peak hand displacement of the shake (m).
    shake_rotation : float
        Peak hand rotation of the shake (rad), about an axis through the grasp
        centre (the embodiment's TCP).
    grip_factor : float
        Finger force multiplier for the reduced-grip hold.
    grip_steps : int
        Steps of the reduced-grip hold.
    coupling_force : float
        Maximum force (N) of the finger coupling; far above any load the
        fingers can hold by friction, so the coupling acts as a rigid rack.
    coupling_erp : float
        Fraction of the coupling's position error corrected per step.
    settle_tol : float
        A hold under a constant load (a gravity direction once its ramp is
        over, the return upright, the reduced grip) ends early, as held, when
        the object has moved less than this (m) in the hand frame over the last
        :data:`~aa_core.physics.hand_world.CHECK_EVERY` steps, and its slip so far plus
        that creep rate kept up to the end of the hold stays within
        ``slip_tol``. A constant load on a grasp at rest leaves it at rest;
        0 runs every hold to its end.
    non_contact_iterations : int
        PyBullet ``numNonContactInnerIterations`` during these tests (the lift
        keeps PyBullet's 1). With one pass, the outcome depends on the order in
        which Bullet happens to list the hand's motors, limits and couplings
        (adding one inert constraint to the world moved the robust count of
        200 mug grasps from 153 to 172); from 2 passes on it no longer does.
    """

    gravity_directions: int = 8
    gravity_scale: float = 1.5
    gravity_steps: int = 60
    gravity_ramp_steps: int = 20
    slip_tol: float = 0.02
    penetration_tol: float = 0.005
    shake_steps: int = 60
    shake_translation: float = 0.005
    shake_rotation: float = float(np.deg2rad(5.0))
    grip_factor: float = 0.5
    grip_steps: int = 60
    coupling_force: float = 1000.0
    coupling_erp: float = 0.2
    non_contact_iterations: int = 4
    settle_tol: float = 0.0001

    def __post_init__(self):
        counts = {"gravity_directions": self.gravity_directions, "gravity_steps": self.gravity_steps,
                  "shake_steps": self.shake_steps, "grip_steps": self.grip_steps,
                  "non_contact_iterations": self.non_contact_iterations,
                  "gravity_ramp_steps": self.gravity_ramp_steps}
        for name, value in counts.items():
            if not (np.isfinite(value) and float(value) == int(value)
                    and value >= (0 if name == "gravity_directions" else 1)):
                raise ConfigError(f"robustness.{name} must be a count (>= 1, directions >= 0), got {value}")
        positive = {"gravity_scale": self.gravity_scale, "slip_tol": self.slip_tol,
                    "penetration_tol": self.penetration_tol, "grip_factor": self.grip_factor,
                    "coupling_force": self.coupling_force, "coupling_erp": self.coupling_erp}
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"robustness.{name} must be > 0, got {value}")
        for name in ("shake_translation", "shake_rotation", "settle_tol"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"robustness.{name} must be >= 0, got {value}")

    @property
    def max_steps(self) -> int:
        """Steps of a grasp that passes every sub-test."""
        back = self.gravity_ramp_steps if self.gravity_directions else 0
        return self.gravity_directions * self.gravity_steps + back + self.shake_steps + self.grip_steps


@dataclass(frozen=True)
class HandMount:
    """An end effector fixed on the arm's flange (``arm.hand_mount``): two URDFs made one robot.

    Link ``link`` of the effector's URDF is placed at ``xyz`` (m) / ``rpy``
    (rad, the URDF's fixed-axis roll, pitch, yaw) in the frame of the arm link
    ``parent``; whatever hangs below ``parent`` in the arm's URDF is left off
    (see :mod:`aa_core.arm.composition`). ``urdf`` is the effector's, filled in
    from ``end_effectors.<effector>.urdf`` when the file is read.
    """

    effector: str
    parent: str
    link: str
    xyz: Tuple[float, ...]
    rpy: Tuple[float, ...]
    urdf: str = ""

    def __post_init__(self):
        for name in ("xyz", "rpy"):
            v = getattr(self, name)
            if len(v) != 3 or not all(np.isfinite(v)):
                raise ConfigError(f"arm.hand_mount.{name} must be 3 finite numbers, got {list(v)}")


@dataclass(frozen=True)
class ArmSetup:
    """The full arm the rollout node executes candidates on (``arm:`` block).

    ``urdf`` is the robot's URDF; a file whose one end effector's URDF holds
    the arm too (pybullet_data's Panda) may leave it out. With ``hand_mount``
    it is the arm alone and the robot is the arm with that end effector on its
    flange. The ``ee_link`` and TCP offset are the end effector block's; the
    position and velocity limits are the URDF's (velocity scaled by
    ``velocity_scale``). Acceleration limits are not in a URDF, so they are
    stated here (scaled by ``acceleration_scale``).
    """

    base_position: Tuple[float, ...]
    base_quat: Tuple[float, ...]
    arm_joints: Tuple[str, ...]
    home: Tuple[float, ...]
    joint_margin: float
    acceleration_limits: Tuple[float, ...]
    velocity_scale: float
    acceleration_scale: float
    position_gain: float
    velocity_gain: float
    urdf: str = ""
    hand_mount: Optional[HandMount] = None

    def __post_init__(self):
        n = len(self.arm_joints)
        if n == 0:
            raise ConfigError("arm.arm_joints must name at least one joint")
        for name, want in (("base_position", 3), ("base_quat", 4), ("home", n), ("acceleration_limits", n)):
            v = getattr(self, name)
            if len(v) != want or not all(np.isfinite(v)):
                raise ConfigError(f"arm.{name} must be {want} finite numbers, got {list(v)}")
        if min(self.acceleration_limits) <= 0:
            raise ConfigError(f"arm.acceleration_limits must be > 0, got {list(self.acceleration_limits)}")
        for name in ("velocity_scale", "acceleration_scale"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"arm.{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("position_gain", "velocity_gain"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"arm.{name} must be in (0, 1], got {getattr(self, name)}")
        if not self.joint_margin >= 0:
            raise ConfigError(f"arm.joint_margin must be >= 0, got {self.joint_margin}")


@dataclass(frozen=True)
class ExecutionProtocol:
    """How a rollout executes a grasp on the full arm (``execution:`` block).

    See :mod:`aa_core.skills.grasp.executor`.
    """

    pregrasp_distance: float
    lift_height: float
    success_height: float
    close_steps: int
    hold_steps: int
    settle_steps: int
    collision_margin: float
    planning_time: float
    planning_resolution: float
    max_attempts: int
    max_candidates: int
    drop_after: int

    def __post_init__(self):
        for name in ("pregrasp_distance", "lift_height", "success_height", "planning_time",
                     "planning_resolution"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"execution.{name} must be > 0, got {getattr(self, name)}")
        if self.success_height > self.lift_height:
            raise ConfigError(f"execution.success_height {self.success_height} exceeds lift_height "
                              f"{self.lift_height}")
        if not self.collision_margin >= 0:
            raise ConfigError(f"execution.collision_margin must be >= 0, got {self.collision_margin}")
        for name in ("close_steps", "hold_steps", "settle_steps", "max_attempts", "max_candidates",
                     "drop_after"):
            if getattr(self, name) < 1:
                raise ConfigError(f"execution.{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class SceneRandomization:
    """The table scene of a rollout and what is drawn per episode (``scene:`` block).

    The table top is the plane z = 0 of the world the arm base is placed in.
    Ranges are (low, high) and drawn uniformly.
    """

    table_size: Tuple[float, ...]
    table_center: Tuple[float, ...]
    object_x: Tuple[float, ...]
    object_y: Tuple[float, ...]
    mass_scale: Tuple[float, ...]
    max_distractors: int
    distractor_size: Tuple[float, ...]
    distractor_clearance: float

    def __post_init__(self):
        if len(self.table_size) != 3 or min(self.table_size) <= 0:
            raise ConfigError(f"scene.table_size must be 3 positive lengths, got {list(self.table_size)}")
        if len(self.table_center) != 2:
            raise ConfigError(f"scene.table_center must be (x, y), got {list(self.table_center)}")
        for name in ("object_x", "object_y", "mass_scale", "distractor_size"):
            r = getattr(self, name)
            if len(r) != 2 or not all(np.isfinite(r)) or r[0] > r[1]:
                raise ConfigError(f"scene.{name} must be a range (low <= high), got {list(r)}")
        if self.mass_scale[0] <= 0 or self.distractor_size[0] <= 0:
            raise ConfigError("scene.mass_scale and scene.distractor_size must be > 0")
        if self.max_distractors < 0 or self.distractor_clearance < 0:
            raise ConfigError("scene.max_distractors and scene.distractor_clearance must be >= 0")


@dataclass(frozen=True)
class Embodiment:
    """A parallel-jaw skill's view of an :class:`EmbodimentFile` (what its ``configure`` returns).

    ``gripper`` is the end effector that serves the skill; ``validation``,
    ``generation`` and, where the skill uses them, ``augmentation`` and
    ``robustness`` come from the skill's own block; ``arm``, ``execution``
    and ``scene`` are the file's full-robot blocks (None for a gripper-only
    embodiment).
    """

    name: str
    skill: str
    gripper: Gripper
    validation: LiftProtocol
    generation: GraspGeneration
    source: str
    augmentation: Optional[Augmentation] = None
    robustness: Optional[RobustnessProtocol] = None
    arm: Optional[ArmSetup] = None
    execution: Optional[ExecutionProtocol] = None
    scene: Optional[SceneRandomization] = None


@dataclass(frozen=True)
class EmbodimentFile:
    """One ``config/embodiments/<name>.yaml``: its end effectors, the skills each serves, a block per skill.

    The embodiment is named by its file. The file (a ROS 2 parameter file) reads::

        end_effectors:
          <effector>:                 # one entry per end effector
            kind: parallel_jaw        # what the skills that use it expect
            skills: [grasp, bi_grasp] # the skills it serves (each served by one end effector)
            ...                       # its geometry, read by those skills
        skills:
          <skill>: {...}              # the skill's own parameters, read only by that skill
        arm: / execution: / scene:    # optional, together: the full robot for rollouts

    Attributes
    ----------
    name : str
    source : str
        Path of the file.
    end_effectors : dict
        Effector name -> its parameter mapping (``kind`` and ``skills`` included).
    skill_blocks : dict
        Skill name -> its parameter mapping.
    arm, execution, scene
        The full-robot blocks, or None.
    """

    name: str
    source: str
    end_effectors: Dict[str, dict]
    skill_blocks: Dict[str, dict]
    arm: Optional[ArmSetup] = None
    execution: Optional[ExecutionProtocol] = None
    scene: Optional[SceneRandomization] = None

    @property
    def skills(self) -> Tuple[str, ...]:
        """The skills some end effector of this embodiment serves, in file order."""
        return tuple(self.skill_blocks)

    def end_effector(self, skill: str) -> Tuple[str, dict]:
        """(name, parameters) of the end effector serving ``skill``.

        Raises
        ------
        ConfigError
            No end effector of this embodiment serves ``skill``.
        """
        for name, block in self.end_effectors.items():
            if skill in block["skills"]:
                return name, block
        raise ConfigError(f"embodiment {self.name!r} has no end effector for skill {skill!r}; "
                          f"it serves {', '.join(self.skills) or 'none'}")


def read_ros_params(path: pathlib.Path) -> dict:
    """Merge the ``ros__parameters`` blocks of every node section in a ROS 2 parameter file."""
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read parameter file {path}: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"parameter file {path} is not a mapping of node names")
    params: dict = {}
    for node_name, section in doc.items():
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ConfigError(f"{path}: section {node_name!r} has no ros__parameters")
        params.update(section["ros__parameters"] or {})
    return params


def build_block(cls, block: dict, where: str, ignore: Tuple[str, ...] = (), optional: Tuple[str, ...] = ()):
    """``cls(**block)`` with every field present, no unknown key, and values of the field's type.

    Fields named in ``optional`` may be absent (their default applies).

    Raises
    ------
    ConfigError
        Naming ``where`` and the key at fault.
    """
    if not isinstance(block, dict):
        raise ConfigError(f"{where}: expected a mapping")
    names = {f.name: f for f in fields(cls)}
    missing = sorted(set(names) - set(block) - set(optional))
    unknown = sorted(set(block) - set(names) - set(ignore))
    if missing or unknown:
        raise ConfigError(f"{where}: missing {missing}, unknown {unknown}")
    values = {}
    for name, f in names.items():
        if name not in block:
            continue
        value = block[name]
        try:
            if f.type in ("float",):
                value = float(value)
            elif f.type in ("int",):
                if float(value) != int(value):
                    raise ValueError("not an integer")
                value = int(value)
            elif f.type.startswith("Tuple"):
                value = tuple(float(v) if "float" in f.type else str(v) for v in value)
            else:
                value = str(value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}.{name}: bad value {value!r} ({exc})") from exc
        values[name] = value
    try:
        return cls(**values)
    except ConfigError as exc:  # checks of the dataclass itself
        raise ConfigError(f"{where}: {exc}") from exc


PARALLEL_JAW = "parallel_jaw"


def check_bounds(params, where: str, names: Tuple[str, ...], low: float, strict: bool = False) -> None:
    """Each field ``names`` of ``params`` at least ``low`` (above it when ``strict``; NaN never is).

    Raises
    ------
    ConfigError
        Naming ``where``, the field and its value.
    """
    for name in names:
        value = getattr(params, name)
        if not (value > low if strict else value >= low):
            raise ConfigError(f"{where}.{name}: must be {'>' if strict else '>='} {low}, got {value}")


def parallel_jaw_block(emb: EmbodimentFile, skill: str, blocks: Tuple[str, ...]) -> Tuple[Gripper, dict, str]:
    """(the parallel-jaw gripper serving ``skill``, the skill's block, where the block is) of ``emb``.

    Raises
    ------
    ConfigError
        The effector is not a parallel-jaw gripper, or the block is not a
        mapping of exactly ``blocks``.
    """
    ee_name, ee = emb.end_effector(skill)
    where = f"{emb.source}: end_effectors.{ee_name}"
    if ee.get("kind") != PARALLEL_JAW:
        raise ConfigError(f"{where}: skill {skill!r} needs a {PARALLEL_JAW} end effector, "
                          f"got kind {ee.get('kind')!r}")
    gripper = build_block(Gripper, {"name": ee_name, **ee}, where, ignore=("kind", "skills"))
    block = emb.skill_blocks[skill]
    here = f"{emb.source}: skills.{skill}"
    if not isinstance(block, dict):
        raise ConfigError(f"{here}: expected a mapping")
    extra = sorted(set(block) - set(blocks))
    missing = [k for k in blocks if k not in block]
    if missing or extra:
        raise ConfigError(f"{here}: missing blocks {missing}, unknown {extra}")
    return gripper, block, here


def parallel_jaw_view(emb: EmbodimentFile, skill: str, optional_blocks: Tuple[str, ...] = ()) -> Embodiment:
    """The :class:`Embodiment` of a parallel-jaw skill: its gripper and its block.

    The skill's block holds ``validation`` and ``generation``, and, when named
    in ``optional_blocks``, ``augmentation`` and ``robustness`` (required then).

    Raises
    ------
    ConfigError
        The effector serving ``skill`` is not a parallel-jaw gripper, or a
        block is missing, unknown or out of range.
    """
    wanted = ("validation", "generation") + tuple(optional_blocks)
    gripper, block, here = parallel_jaw_block(emb, skill, wanted)
    kinds = {"validation": LiftProtocol, "generation": GraspGeneration, "augmentation": Augmentation,
             "robustness": RobustnessProtocol}
    view = Embodiment(name=emb.name, skill=skill, gripper=gripper, source=emb.source,
                      arm=emb.arm, execution=emb.execution, scene=emb.scene,
                      **{k: build_block(kinds[k], block[k], f"{here}.{k}") for k in wanted})
    _check(view)
    return view


def _check(emb: Embodiment) -> None:
    g, v, gen = emb.gripper, emb.validation, emb.generation
    where = f"{emb.source} ({emb.skill})"
    positive = {
        "max_width": g.max_width, "finger_force": g.finger_force,
        "finger_length": g.finger_length, "validation.time_step": v.time_step,
        "validation.lateral_friction": v.lateral_friction, "validation.lift_height": v.lift_height,
        "validation.lift_steps": v.lift_steps, "validation.close_steps": v.close_steps,
        "generation.surface_samples": gen.surface_samples, "generation.max_anchors": gen.max_anchors,
        "generation.rolls": gen.rolls, "generation.nms_radius": gen.nms_radius,
    }
    for name, value in positive.items():
        if not value > 0:
            raise ConfigError(f"{where}: {name} must be > 0, got {value}")
    for name, vec in (("approach_axis", g.approach_axis), ("closing_axis", g.closing_axis)):
        if len(vec) != 3 or abs(sum(c * c for c in vec) - 1.0) > 1e-6:
            raise ConfigError(f"{where}: {name} must be a unit 3-vector, got {vec}")
    a = emb.augmentation
    if a is not None and min(a.max_parents, a.perturbations_per_grasp, a.symmetry_copies) < 0:
        raise ConfigError(f"{where}: augmentation counts must be >= 0")
    if gen.local_frame_k < 3:
        raise ConfigError(f"{where}: generation.local_frame_k must be >= 3, got {gen.local_frame_k}")
    if len(g.tcp_offset) != 3:
        raise ConfigError(f"{where}: tcp_offset must have 3 values")
    if not 0 < v.pass_lift <= v.lift_height:
        raise ConfigError(f"{where}: validation.pass_lift must be in (0, lift_height]")
    if not 0 < 2 * v.finger_open <= g.max_width + 1e-9:
        raise ConfigError(f"{where}: validation.finger_open must be in (0, max_width / 2]")


def flatten(params: dict, prefix: str = "") -> Dict[str, object]:
    """A nested parameter mapping as ``{"skills.grasp.validation.lift_height": 1.0, ...}``."""
    out: Dict[str, object] = {}
    for key, value in params.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def with_overrides(params: dict, overrides: Dict[str, object]) -> dict:
    """``params`` with each dotted ``overrides`` path replaced (paths must exist in ``params``)."""
    out = copy.deepcopy(params)
    for path, value in overrides.items():
        *parents, leaf = path.split(".")
        block = out
        for key in parents:
            block = block.get(key) if isinstance(block, dict) else None
        if not isinstance(block, dict) or leaf not in block:
            raise ConfigError(f"no parameter {path!r} to override")
        block[leaf] = value
    return out


def load_embodiment(name: str, config_dir: pathlib.Path = CONFIG_DIR,
                    overrides: Optional[Dict[str, object]] = None) -> EmbodimentFile:
    """Read ``config_dir/embodiments/<name>.yaml`` (see :class:`EmbodimentFile`).

    The skills' own blocks are read by the skills (``REGISTRY[skill].configure``).
    ``overrides`` replace values of the file by dotted path (:func:`flatten`), as the nodes'
    ``embodiments.<name>.*`` ROS parameters do.

    Raises
    ------
    ConfigError
        Unknown embodiment name or a malformed / out-of-range file.
    """
    emb_dir = pathlib.Path(config_dir) / "embodiments"
    known = sorted(p.stem for p in emb_dir.glob("*.yaml"))
    if name not in known:
        raise ConfigError(f"unknown embodiment {name!r}; known: {', '.join(known) or 'none'}")
    path = emb_dir / f"{name}.yaml"
    params = with_overrides(read_ros_params(path), overrides or {})
    unknown = sorted(set(params) - {"end_effectors", "skills", "arm", "execution", "scene"})
    if unknown:
        raise ConfigError(f"{path}: unknown top-level keys {unknown}")
    effectors, blocks = params.get("end_effectors"), params.get("skills")
    if not isinstance(effectors, dict) or not effectors:
        raise ConfigError(f"{path}: end_effectors must map at least one end effector name to its parameters")
    if not isinstance(blocks, dict):
        raise ConfigError(f"{path}: skills must map each served skill to its block")
    served: Dict[str, str] = {}
    for ee_name, ee in effectors.items():
        if not isinstance(ee, dict) or "kind" not in ee or not isinstance(ee.get("skills"), list):
            raise ConfigError(f"{path}: end_effectors.{ee_name} needs a kind and a skills list")
        for skill in ee["skills"]:
            if skill in served:
                raise ConfigError(f"{path}: skill {skill!r} is served by both {served[skill]!r} and {ee_name!r}")
            served[skill] = ee_name
    if set(served) != set(blocks):
        raise ConfigError(f"{path}: skills served by an end effector {sorted(served)} and skill blocks "
                          f"{sorted(blocks)} differ")
    return EmbodimentFile(name=name, source=str(path), end_effectors=dict(effectors),
                          skill_blocks=dict(blocks),
                          # the full-robot blocks come together or not at all: without them the
                          # embodiment is end effectors only and cannot run rollouts
                          **_arm_blocks(params, path))


def _arm_blocks(params: dict, path: pathlib.Path) -> dict:
    blocks = {"arm": ArmSetup, "execution": ExecutionProtocol, "scene": SceneRandomization}
    present = [k for k in blocks if k in params]
    if not present:
        return {}
    if len(present) != len(blocks):
        raise ConfigError(f"{path}: blocks {sorted(blocks)} come together; only {present} given")
    return {k: _arm_setup(params, path) if k == "arm" else build_block(cls, params[k], f"{path}: {k}")
            for k, cls in blocks.items()}


def _arm_setup(params: dict, path: pathlib.Path) -> ArmSetup:
    """The ``arm:`` block with its URDF and its mounted end effector's URDF filled in."""
    where = f"{path}: arm"
    block = params["arm"]
    if not isinstance(block, dict):
        raise ConfigError(f"{where}: expected a mapping")
    block = dict(block)
    mount = block.pop("hand_mount", None)
    effectors = params.get("end_effectors") if isinstance(params.get("end_effectors"), dict) else {}
    if "urdf" not in block:
        urdfs = sorted({ee.get("urdf") for ee in effectors.values() if isinstance(ee, dict) and ee.get("urdf")})
        if mount is not None or len(urdfs) != 1:
            raise ConfigError(f"{where}: give the arm's urdf (it is not the one URDF of the end effectors: "
                              f"{urdfs or 'none'}{', and a hand is mounted' if mount is not None else ''})")
        block["urdf"] = urdfs[0]
    arm = build_block(ArmSetup, block, where, optional=("hand_mount",))
    if mount is None:
        return arm
    here = f"{where}.hand_mount"
    if not isinstance(mount, dict):
        raise ConfigError(f"{here}: expected a mapping")
    if "urdf" in mount:
        raise ConfigError(f"{here}: unknown ['urdf'] (the URDF is end_effectors.<effector>.urdf)")
    effector = effectors.get(mount.get("effector"))
    if not isinstance(effector, dict) or not effector.get("urdf"):
        raise ConfigError(f"{here}.effector: {mount.get('effector')!r} is no end effector with a urdf "
                          f"(end effectors: {', '.join(effectors) or 'none'})")
    return replace(arm, hand_mount=build_block(HandMount, {**mount, "urdf": effector["urdf"]}, here))


def resolve_data_uri(uri: str) -> pathlib.Path:
    """Turn ``pybullet_data://rel/path`` or ``aa_assets://rel/path`` into a file path; other strings are paths.

    ``aa_assets://`` is ``<venv>/share/aa_assets``, where `make setup`
    (``tools/fetch_assets.py``) puts the third-party assets it fetches or converts.
    """
    prefix = "pybullet_data://"
    if uri.startswith(prefix):
        import pybullet_data

        return pathlib.Path(pybullet_data.getDataPath()) / uri[len(prefix):]
    if uri.startswith("aa_assets://"):
        import sys

        return pathlib.Path(sys.prefix) / "share" / "aa_assets" / uri[len("aa_assets://"):]
    return pathlib.Path(uri)
