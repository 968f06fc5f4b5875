"""The numbers of an articulation trial, readable without PyBullet (the CLI and the registry import them)."""
from __future__ import annotations

from dataclasses import dataclass

from aa_core.embodiment import check_bounds


@dataclass(frozen=True)
class ArticulationProtocol:
    """Numbers of an articulation trial (an embodiment's ``skills.articulation.validation`` block).

    Lengths in m, forces in N (N m for revolute friction), ``density`` in
    kg/m^3, ``time_step`` in s; ``finger_open`` is the per-finger joint
    position of the open hand, ``lateral_friction`` that of the hand and
    the articulated body. A trial that passes is run again with every moving
    part ``margin_scale`` times as heavy and with ``margin_scale`` times the
    joint friction and damping; a candidate passes only if both do (1: no
    re-test).
    """

    protocol: str
    lateral_friction: float
    time_step: float
    finger_open: float
    density: float
    joint_friction: float
    joint_damping: float
    pregrasp_distance: float
    approach_steps: int
    close_steps: int
    motion_steps: int
    settle_steps: int
    pull_force: float
    pass_fraction: float
    margin_scale: float

    def __post_init__(self):
        check_bounds(self, "validation", ("lateral_friction", "time_step", "finger_open", "density",
                                          "pregrasp_distance", "approach_steps", "motion_steps", "pull_force",
                                          "pass_fraction"), 0.0, strict=True)
        check_bounds(self, "validation", ("margin_scale",), 1.0)
        check_bounds(self, "validation", ("joint_friction", "joint_damping", "close_steps", "settle_steps"), 0.0)
