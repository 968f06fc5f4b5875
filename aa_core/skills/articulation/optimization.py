"""Waypoints of each articulation candidate, and the gripper's clearance from the body along them.

The optimizer turns a candidate's contact and joint change into the analytic
waypoints (:func:`.candidates.joint_path`) and checks, with the gripper's
collision model (open fingers for a grasp, closed for a push):

- the gripper at the contact and along its approach, against the whole body
  with the part at its start position (``collision_at_contact``,
  ``collision_on_approach``): nothing in the way, and no grasp through a
  panel or a neighbouring door;
- the gripper at ``collision_checks`` waypoints, against every piece that
  does not move with the part (``collision_along_path``): a door swinging
  open must not carry the hand into the cabinet's side. What moves with the
  part keeps its place relative to the hand, so the contact check covers it.
"""
from __future__ import annotations

import logging
from typing import Dict, List, Sequence, Tuple

import numpy as np

from aa_core.assets.articulation import Articulation, articulation_of
from aa_core.physics.gripper_collision import GripperCollisionChecker, load_gripper_model
from aa_core.schema import STAGE_IK_FEASIBLE, Asset, Candidate, Validation
from aa_core.skills.articulation.candidates import GRASPING, contact_pose, joint_path, trajectory, value
from aa_core.skills.articulation.config import ArticulationView
from aa_core.skills.articulation.pushes import moved_pieces

_LOG = logging.getLogger(__name__)
APPROACH_CHECKS = (1.0, 0.5)   # fractions of the approach distance checked, besides the contact itself
CACHE = 32                     # collision checkers kept (per asset, joint, start and finger opening)


class ArticulationOptimizerModel:
    """The gripper's collision model and the checkers built from it, reused across requests."""

    def __init__(self, view: ArticulationView):
        self.gripper = load_gripper_model(view.hand)
        self._checkers: Dict[Tuple, GripperCollisionChecker] = {}

    def checker(self, key: Tuple, pieces, fingers: float) -> GripperCollisionChecker:
        if key not in self._checkers:
            if len(self._checkers) >= CACHE:
                self._checkers.pop(next(iter(self._checkers)))
            self._checkers[key] = GripperCollisionChecker(self.gripper, pieces(), fingers)
        return self._checkers[key]


def _static(art: Articulation, moving) -> list:
    moving = set(moving)
    return [pc.mesh for pc in art.pieces if pc.link not in moving]


def optimize_articulation(candidates: Sequence[Candidate], asset: Asset, view: ArticulationView,
                          model: ArticulationOptimizerModel, logger: logging.Logger = _LOG) -> List[Candidate]:
    """Each candidate with its trajectory (feasible: ``STAGE_IK_FEASIBLE``) or its collision reason."""
    art = articulation_of(asset)
    pr, hand = view.primitives, view.hand
    a_ee = np.asarray(hand.gripper.approach_axis, float)
    open_width = 2 * view.trial.finger_open
    out = []
    for c in candidates:
        joint = art.joint(c.params.joint_names[0])
        start, target = c.params.joint_positions
        fingers = view.trial.finger_open if c.sub_skill in GRASPING else 0.0
        whole = model.checker((asset.asset_id, joint.name, round(start, 6), fingers),
                              lambda: moved_pieces(art, joint, start), fingers)
        static = model.checker((asset.asset_id, joint.name, "static", fingers),
                               lambda: _static(art, joint.moving), fingers)
        contact = contact_pose(c)
        approach = contact[:3, :3] @ a_ee
        path = joint_path(joint, contact, start, target, pr.waypoints, value(c, "spacing", 1.0),
                          c.params.directions[1] if len(c.params.directions) > 1 else (0.0, 0.0, 0.0))
        reason = ""
        if whole.in_collision(contact):
            reason = "collision_at_contact"
        else:
            for frac in APPROACH_CHECKS:
                back = contact.copy()
                back[:3, 3] -= frac * value(c, "approach_distance") * approach
                if whole.in_collision(back):
                    reason = "collision_on_approach"
                    break
        if not reason:
            picks = np.unique(np.linspace(0, len(path) - 1, pr.collision_checks).round().astype(int))
            if any(static.in_collision(path[i]) for i in picks):
                reason = "collision_along_path"
        if reason:
            out.append(c.replace(validation=Validation(failure_reason=reason, embodiment=view.name)))
            continue
        out.append(c.replace(trajectory=trajectory(c, joint, path, a_ee, open_width, view.trial),
                             stage=STAGE_IK_FEASIBLE))
    logger.info("optimized %d articulation candidates: %d feasible", len(out),
                sum(c.stage >= STAGE_IK_FEASIBLE for c in out))
    return out
