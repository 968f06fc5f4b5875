"""Mobile robots from embodiment files: a ``kind: mobile_base`` end effector block read into a :class:`Robot`.

The block (see ``config/embodiments/fetch.yaml``) reads::

    <name>_base:
      kind: mobile_base
      skills: [navigation]
      urdf: aa_assets://fetch/fetch.urdf     # the whole robot, base, torso and arm
      drive: differential                    # differential | holonomic | ackermann
      radius / base_height / base_yaw        # m, m, rad
      max_speed / max_yaw_rate / max_accel / max_yaw_accel
      wheelbase / max_steer                  # ackermann only, else 0.0
      reverse: true
      home_joints: [...]                     # set before driving, with home_positions
      home_positions: [...]
      arm_joints: [...]                      # [] and arm_ee_link "" for a bare base
      arm_ee_link: ...
      arm_approach_axis: [1.0, 0.0, 0.0]     # the ee link's axis the hand acts along; [] position only
      reach_tolerance: 0.02

Every key is required and no other is allowed, so a misspelt key is an error
rather than a silent default.
"""
from __future__ import annotations

import math
from typing import Dict, List

from aa_core.embodiment import load_embodiment
from aa_core.errors import ConfigError
from aa_core.skills.navigation.types import ArmReach, BaseModel, Robot

MOBILE_BASE = "mobile_base"
SKILL = "navigation"
FLOATS = ("radius", "base_height", "base_yaw", "max_speed", "max_yaw_rate", "max_accel", "max_yaw_accel",
          "wheelbase", "max_steer", "reach_tolerance")
NAMES = ("home_joints", "arm_joints")
KEYS = ("kind", "skills", "urdf", "drive", "reverse", "home_positions", "arm_ee_link",
        "arm_approach_axis") + FLOATS + NAMES


def _float(where: str, key: str, value) -> float:
    # bool is an int to Python; `radius: true` is a typo, not 1 m
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}.{key}: expected a finite number, got {value!r}")
    return float(value)


def _names(where: str, key: str, value) -> List[str]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise ConfigError(f"{where}.{key}: expected a list of joint names, got {value!r}")
    repeated = sorted({v for v in value if list(value).count(v) > 1})
    if repeated:
        raise ConfigError(f"{where}.{key}: {repeated} named more than once")
    return list(value)


def robot_from_block(name: str, block: dict) -> Robot:
    """The :class:`Robot` of the end effector ``name`` whose parameters are ``block``.

    Parameters
    ----------
    name : str
        The end effector's name in the file (``fetch_base``); it names the robot.
    block : dict
        Its parameters, as :func:`aa_core.embodiment.load_embodiment` reads them (module docstring).

    Returns
    -------
    Robot

    Raises
    ------
    ConfigError
        A key is missing, unknown or of the wrong type or range, the kind is not
        ``mobile_base``, home joints and positions differ in length, or the arm is
        half given (joints without an end-effector link or the other way round).
    """
    where = f"end_effectors.{name}"
    if not isinstance(block, dict):
        raise ConfigError(f"{where}: expected a mapping")
    if block.get("kind") != MOBILE_BASE:
        raise ConfigError(f"{where}: kind must be {MOBILE_BASE!r} for a mobile robot, got {block.get('kind')!r}")
    missing, unknown = sorted(set(KEYS) - set(block)), sorted(set(block) - set(KEYS))
    if missing or unknown:
        raise ConfigError(f"{where}: missing {missing}, unknown {unknown}")
    for key in ("urdf", "drive", "arm_ee_link"):
        if not isinstance(block[key], str):
            raise ConfigError(f"{where}.{key}: expected a string, got {block[key]!r}")
    if not block["urdf"]:
        raise ConfigError(f"{where}.urdf: must name the robot's URDF")
    if not isinstance(block["reverse"], bool):
        raise ConfigError(f"{where}.reverse: expected true or false, got {block['reverse']!r}")
    num: Dict[str, float] = {k: _float(where, k, block[k]) for k in FLOATS}
    home_joints, arm_joints = (_names(where, k, block[k]) for k in NAMES)
    positions = block["home_positions"]
    if not isinstance(positions, (list, tuple)):
        raise ConfigError(f"{where}.home_positions: expected a list of numbers, got {positions!r}")
    positions = [_float(where, "home_positions", v) for v in positions]
    if len(positions) != len(home_joints):
        raise ConfigError(f"{where}: home_positions has {len(positions)} values for {len(home_joints)} home_joints")
    if num["reach_tolerance"] <= 0:
        raise ConfigError(f"{where}.reach_tolerance: must be > 0, got {num['reach_tolerance']}")
    drive = block["drive"]
    if drive != "ackermann" and (num["wheelbase"] != 0.0 or num["max_steer"] != 0.0):
        raise ConfigError(f"{where}: wheelbase and max_steer are for an ackermann base; give 0.0 for a {drive} one")
    try:
        base = BaseModel(drive=drive, radius=num["radius"], max_speed=num["max_speed"],
                         max_yaw_rate=num["max_yaw_rate"], max_accel=num["max_accel"],
                         max_yaw_accel=num["max_yaw_accel"], wheelbase=num["wheelbase"], max_steer=num["max_steer"],
                         reverse=block["reverse"])
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    ee_link = block["arm_ee_link"]
    if bool(arm_joints) != bool(ee_link):
        raise ConfigError(f"{where}: arm_joints and arm_ee_link come together (both empty for a bare base), "
                          f"got {len(arm_joints)} joints and arm_ee_link {ee_link!r}")
    axis = block["arm_approach_axis"]
    if not isinstance(axis, (list, tuple)) or len(axis) not in (0, 3):
        raise ConfigError(f"{where}.arm_approach_axis: expected [x, y, z] or [], got {axis!r}")
    axis = [_float(where, "arm_approach_axis", v) for v in axis]
    if axis and abs(math.hypot(*axis) - 1.0) > 1e-6:
        raise ConfigError(f"{where}.arm_approach_axis: must be a unit vector, got {axis}")
    arm = ArmReach(joints=tuple(arm_joints), ee_link=ee_link, tolerance=num["reach_tolerance"],
                   approach_axis=tuple(axis)) if arm_joints else None
    return Robot(name=name, urdf=block["urdf"], base=base, base_height=num["base_height"], base_yaw=num["base_yaw"],
                 arm=arm, home=tuple(zip(home_joints, positions)))


def robot_of(embodiment_name: str) -> Robot:
    """The robot of embodiment ``embodiment_name``: its end effector serving ``navigation``.

    Parameters
    ----------
    embodiment_name : str
        ``config/embodiments/<name>.yaml``.

    Raises
    ------
    ConfigError
        Unknown embodiment, no end effector for ``navigation``, or a bad block
        (the message names the file).
    """
    emb = load_embodiment(embodiment_name)
    name, block = emb.end_effector(SKILL)
    try:
        return robot_from_block(name, block)
    except ConfigError as exc:
        raise ConfigError(f"{emb.source}: {exc}") from exc
