"""Navigation validation in PyBullet: the base drives the refined commands in the scene, then the arm reaches.

A candidate passes when, in :class:`~aa_core.skills.navigation.world.NavWorld`
with the scene's collision pieces and the embodiment's whole robot:

- the robot, placed at every ``stride``-th pose of its refined path (the
  poses its commands integrate to), touches nothing (``collision``) and
  keeps ``clearance`` from the scene (``clearance``);
- the last pose is within the goal checker's tolerances of the goal
  (``goal_not_reached``);
- from there the arm reaches the target point with IK, its links out of the
  scene (``reach``: ``out_of_reach`` / ``arm_collision``); a base without an
  arm passes when its origin is within ``reach_distance`` of the target.

Metrics: ``collision``, ``min_clearance``, ``goal_xy_err``, ``goal_yaw_err``,
``reach_err``, ``reached``, ``path_length``, ``connected`` (the coarse
path exists, as every simulated candidate's does).
"""
from __future__ import annotations

import logging
from typing import List, Sequence

import numpy as np

from aa_core.schema import STAGE_PHYSICS_VALIDATED, Asset, Candidate, Validation
from aa_core.skills.navigation.config import NavView
from aa_core.skills.navigation.generation import goal_of, path_poses, reach_of, value
from aa_core.skills.navigation.types import wrap_angle

PROTOCOL = "mobile_base_drive_reach"


class NavSkillWorld:
    """A validator's world: the embodiment's robot and the current scene."""

    def __init__(self, view: NavView, logger: logging.Logger):
        from aa_core.skills.navigation.world import NavWorld

        self.world = NavWorld(view.robot, logger)

    def set_object(self, asset: Asset) -> None:
        self.world.set_scene(asset)

    def close(self) -> None:
        self.world.close()


def validate_navigation(world: NavSkillWorld, candidates: Sequence[Candidate], validator: str,
                        view: NavView) -> List[Candidate]:
    v = view.validation
    out = []
    for c in candidates:
        poses, goal = path_poses(c), goal_of(c)
        drive = world.world.drive(poses, v.clearance, v.stride)
        end = poses[-1]
        xy_err, yaw_err = float(np.linalg.norm(end[:2] - goal[:2])), abs(float(wrap_angle(end[2] - goal[2])))
        target, approach = reach_of(c)
        reason = ""
        if drive.collided:
            reason = "collision"
        elif not drive.clearance_ok:
            reason = "clearance"
        elif xy_err > v.xy_tolerance or yaw_err > v.yaw_tolerance:
            reason = "goal_not_reached"
        reached, reach_err = 0.0, float("nan")
        if view.robot.arm is not None:
            r = world.world.reach(end, target[None, :], approaches=None if approach is None else approach[None])
            reached, reach_err = float(r.reached), float(r.error)
            if not reason and not r.reached:
                reason = r.reason or "out_of_reach"
        else:
            reach_err = float(np.linalg.norm(end[:2] - target[:2]))
            reached = float(reach_err <= v.reach_distance)
            if not reason and not reached:
                reason = "out_of_reach"
        metrics = (("collision", float(drive.collided)), ("min_clearance", float(drive.min_clearance)),
                   ("goal_xy_err", xy_err), ("goal_yaw_err", yaw_err), ("reach_err", reach_err), ("reached", reached),
                   ("path_length", value(c, "path_length")), ("connected", 1.0),
                   ("checked_poses", float(drive.checked)))
        out.append(c.replace(validation=Validation(simulated=True, passed=not reason, failure_reason=reason,
                                                   validator=validator, embodiment=view.name, protocol=PROTOCOL,
                                                   metrics=metrics),
                             stage=STAGE_PHYSICS_VALIDATED if not reason else c.stage))
    return out
