"""The numbers of a pairwise trial (insertion, hanging): what an embodiment file's ``validation`` block gives.

Pybullet-free, so configuration and the optimizer read it without a physics
client. The trial itself is :mod:`aa_core.physics.pair_world`.
"""
from __future__ import annotations

from dataclasses import dataclass

from aa_core.embodiment import check_bounds


@dataclass(frozen=True)
class PairProtocol:
    """One pairwise trial (:class:`aa_core.physics.pair_world.PairWorld`).

    Attributes
    ----------
    protocol : str
        Its name in each candidate's validation record.
    lateral_friction : float
        Of the hand, the active and the passive object.
    time_step : float
        s per physics step.
    finger_open : float
        m per finger before closing on the active object.
    close_steps, hold_steps : int
        Closing the fingers (gravity off), then holding under gravity before moving.
    motion_steps : int
        Along the object's path (insertion, or engaging the support).
    motion_force : float
        N at most from the hand's carrier while following the path: a push into a
        jammed peg stalls instead of driving it through the wall.
    lower_steps : int
        Lowering onto the support (hanging; 0 for insertion).
    release_steps, retreat_steps, settle_steps : int
        Opening the fingers, backing the hand off ``retreat_distance`` (m) along
        its approach axis, then the object alone for ``settle_steps``.
    perturb_speed : float
        m/s given to the released object in each of four horizontal directions
        in turn (each followed by ``perturb_steps``); 0: no perturbation.
    depth_tolerance : float
        m the achieved depth may fall short of the target (insertion).
    angle_tolerance : float
        rad between the active and the passive axis after release.
    penetration_tolerance : float
        m the active object may sink into the passive one.
    drop_tolerance : float
        m the object may sag after release (hanging: between release and the
        end of the perturbations).
    coupling_force, coupling_erp : float
        N and ERP of the gear that ties the fingers together once closed (the
        URDF's mimic, which PyBullet ignores).
    collision_margin : float
        m PyBullet keeps around both objects (its default, about 1 mm each, would
        close a 2 mm clearance).
    """

    protocol: str
    lateral_friction: float
    time_step: float
    finger_open: float
    close_steps: int
    hold_steps: int
    motion_steps: int
    motion_force: float
    lower_steps: int
    release_steps: int
    retreat_distance: float
    retreat_steps: int
    settle_steps: int
    perturb_speed: float
    perturb_steps: int
    depth_tolerance: float
    angle_tolerance: float
    penetration_tolerance: float
    drop_tolerance: float
    coupling_force: float
    coupling_erp: float
    collision_margin: float

    def __post_init__(self):
        check_bounds(self, "validation", ("lateral_friction", "time_step", "finger_open", "motion_force",
                                          "depth_tolerance", "angle_tolerance", "penetration_tolerance",
                                          "drop_tolerance", "coupling_force", "coupling_erp", "collision_margin"), 0.0, strict=True)
        check_bounds(self, "validation", ("close_steps", "hold_steps", "motion_steps", "release_steps",
                                          "retreat_steps", "settle_steps"), 1)
        check_bounds(self, "validation", ("lower_steps", "perturb_steps", "retreat_distance", "perturb_speed"), 0)
