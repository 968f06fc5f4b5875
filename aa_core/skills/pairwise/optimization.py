"""The geometry check of pairwise candidates: the held object and the hand against the passive object.

A candidate's path comes with it from generation (its trajectory); the
optimizer refuses, with the reason in ``validation.failure_reason``:

- ``clearance``: the active part is too wide for the passive one
  (``r_act + clearance_min > r_pas``; a loop too narrow for the support);
- ``misaligned``: the axes are further apart than ``angle_max``;
- ``collision_at_start``: the object overlaps the passive one where it starts;
- ``collision_at_end``: it overlaps where the path ends (a peg in a hole
  narrower than it, a loop lowered into the support);
- ``hand_collision``: the hand, closed on the object, overlaps the passive
  object at one of ``collision_checks`` poses along the path.
"""
from __future__ import annotations

import logging
from typing import Dict, List, Sequence

import coal
import numpy as np

from aa_core.physics.gripper_collision import GripperCollisionChecker, coal_transform, convex_shape, load_gripper_model
from aa_core.schema import STAGE_IK_FEASIBLE, Asset, Candidate, MeshData, Validation
from aa_core.skills.pairwise.candidates import final_pose, grasp_in_object, object_path, value
from aa_core.skills.pairwise.config import PairView

_LOG = logging.getLogger(__name__)
CACHE = 16


class PiecesChecker:
    """Do ``moving`` pieces at a pose overlap ``fixed`` ones (both closed convex, own frames)?"""

    def __init__(self, moving: Sequence[MeshData], fixed: Sequence[MeshData]):
        self._moving = [convex_shape(m.vertices) for m in moving]
        self._fixed = [convex_shape(m.vertices) for m in fixed]
        self._identity = coal.Transform3s()
        self._request = coal.CollisionRequest()

    def in_collision(self, pose: np.ndarray) -> bool:
        tf = coal_transform(pose)
        for a in self._moving:
            for b in self._fixed:
                if coal.collide(a, tf, b, self._identity, self._request, coal.CollisionResult()):
                    return True
        return False


class PairOptimizerModel:
    """The gripper's collision model and the checkers built from it, reused across requests."""

    def __init__(self, view: PairView):
        self.gripper = load_gripper_model(view.hand)
        self._checkers: Dict[tuple, object] = {}

    def _cached(self, key, build):
        if key not in self._checkers:
            if len(self._checkers) >= CACHE:
                self._checkers.pop(next(iter(self._checkers)))
            self._checkers[key] = build()
        return self._checkers[key]

    def hand(self, partner: Asset, width: float) -> GripperCollisionChecker:
        finger = round(0.5 * width, 4)
        return self._cached(("hand", partner.asset_id, finger),
                            lambda: GripperCollisionChecker(self.gripper, partner.collision_parts, finger))

    def hand_clear(self, partner: Asset, grasp: np.ndarray, width: float, path: Sequence[np.ndarray],
                   checks: int) -> bool:
        """Does the hand holding the object by ``grasp`` ((4, 4) ee_link in the object's frame) at ``width``
        stay off ``partner`` at ``checks`` poses along the object's ``path``?"""
        hand = self.hand(partner, width)
        return not any(hand.in_collision(t @ grasp) for t in along(path, checks))

    def objects(self, asset: Asset, partner: Asset) -> PiecesChecker:
        return self._cached(("pair", asset.asset_id, partner.asset_id),
                            lambda: PiecesChecker(asset.collision_parts, partner.collision_parts))


def axis_error(c: Candidate) -> float:
    """rad between the active axis, carried by the candidate's end pose, and the passive axis."""
    u_act = final_pose(c)[:3, :3] @ np.asarray(c.target.normals[1], float)
    u_pas = np.asarray(c.target.normals[0], float)
    cos = np.dot(u_act, u_pas) / (np.linalg.norm(u_act) * np.linalg.norm(u_pas))
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def along(path: Sequence[np.ndarray], n: int) -> List[np.ndarray]:
    """``n`` poses evenly spaced (by path parameter) along ``path``, ends included; each segment keeps the
    orientation of its end (the paths only translate the object)."""
    out = []
    for x in np.linspace(0.0, len(path) - 1, max(n, 2)):
        i = min(int(x), len(path) - 2)
        s = x - i
        t = path[i + 1].copy()
        t[:3, 3] = (1 - s) * path[i][:3, 3] + s * path[i + 1][:3, 3]
        out.append(t)
    return out


def optimize_pairs(candidates: Sequence[Candidate], asset: Asset, partner: Asset, view: PairView,
                   model: PairOptimizerModel, logger: logging.Logger = _LOG) -> List[Candidate]:
    """Each candidate ``STAGE_IK_FEASIBLE`` or with its reason (module docstring)."""
    gen = view.generation
    objects = model.objects(asset, partner)
    out = []
    for c in candidates:
        reason = ""
        if value(c, "clearance") < gen.clearance_min:
            reason = "clearance"
        elif axis_error(c) > gen.angle_max:
            reason = "misaligned"
        else:
            path = object_path(c)
            if objects.in_collision(path[0]):
                reason = "collision_at_start"
            elif objects.in_collision(path[-1]):
                reason = "collision_at_end"
            else:
                if not model.hand_clear(partner, grasp_in_object(c), c.params.widths[0], path,
                                        gen.collision_checks):
                    reason = "hand_collision"
        if reason:
            out.append(c.replace(validation=Validation(failure_reason=reason, embodiment=view.name)))
        else:
            out.append(c.replace(stage=STAGE_IK_FEASIBLE))
    logger.info("optimized %d %s candidates: %d feasible", len(out), view.skill,
                sum(c.stage >= STAGE_IK_FEASIBLE for c in out))
    return out
