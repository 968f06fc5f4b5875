"""A floating parallel-jaw gripper carrying an active object to a fixed passive one, in PyBullet.

The world of the pairwise skills (insertion, hanging). The passive object
(:meth:`PairWorld.set_partner`) is fixed at the origin of its own frame, which
is the world frame; the floor is a plane under it (at its lowest point, or at
z = 0 when it reaches above that: a wall hook hangs over the floor). The
active object (:meth:`~aa_core.physics.hand_world.HandWorld.set_object`) is a
free body with its asset's mass, and the hand holds it only by friction.

A trial (:meth:`PairWorld.carry`):

1. gravity off, the active object at its start pose and the open hand at the
   grasp pose on it; either overlapping the passive object, or the hand
   overlapping the active one, fails the trial before any step;
2. the fingers close over ``close_steps`` with the object held in place (as a
   table or fixture holds it while a real hand closes); both must touch it;
3. gravity on, ``hold_steps`` of holding;
4. the hand's carrier follows the object's path (segment by segment,
   minimum-jerk timing), pushing with at most ``motion_force``; contact with
   the passive object may turn the object in the hand, as it would a real one;
5. the fingers open over ``release_steps``, the hand backs off
   ``retreat_distance`` along its approach axis, the object settles alone for
   ``settle_steps``, and then takes ``perturb_speed`` in four horizontal
   directions in turn, ``perturb_steps`` after each.

The skill judges the outcome from the poses recorded at the path's end, after
settling and after the perturbations.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pybullet as p

from aa_core.embodiment import Embodiment
from aa_core.errors import SimulationError
from aa_core.physics.hand_world import CLOSE_SPEED_FRACTION, GRAVITY, PENETRATION_TOL, HandWorld, min_jerk
from aa_core.physics.pair_protocol import PairProtocol
from aa_core.schema import Asset
from aa_core.se3 import matrix_to_quat, pose_matrix

# above the floor: a plane holds everything below it, however deep
PARK = (0.0, 0.0, 10.0)
# N: what keeps the object in place while the fingers close on it
HOLD_FORCE = 200.0
# m: a body this close counts as touching
TOUCH = 0.002
FAILURES = ("penetration_at_start", "hand_in_object", "not_held", "dropped_in_transit")
_DIRECTIONS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))


@dataclass(frozen=True)
class CarryOutcome:
    """What a trial measured; poses are (4, 4) of the active asset's frame in the passive frame.

    ``failure`` is "" when the trial ran to its end, else one of :data:`FAILURES`
    (the later fields are then those of the moment it stopped). ``penetration``
    is the deepest signed distance (m, negative inside) between the objects
    at the path's end and at the end; ``max_force`` (N) the carrier's largest
    force along the path; ``on_passive`` / ``on_ground`` whether the object
    touches the passive object / the floor at the end; ``held_at_end`` whether
    the fingers still touched it when the path ended.
    """

    failure: str
    steps: int
    at_path_end: np.ndarray
    settled: np.ndarray
    final: np.ndarray
    penetration: float
    max_force: float
    on_passive: bool
    on_ground: bool
    held_at_end: bool


class PairWorld(HandWorld):
    """One floating gripper of ``emb``, an active object and a fixed passive one (module docstring)."""

    def __init__(self, emb: Embodiment, protocol: PairProtocol, logger: logging.Logger):
        super().__init__(emb, [PARK], logger)
        self.protocol = protocol
        self.hand = self.hands[0]
        self.passive, self.partner, self.ground = -1, None, -1

    def set_object(self, asset: Asset) -> None:
        """The active ``asset`` as a free body (:meth:`HandWorld.set_object`), with the protocol's margin."""
        super().set_object(asset)
        self._surface(self.obj)

    def _surface(self, body: int) -> None:
        # the margin PyBullet keeps around a convex body (about 1 mm by default) would close a clearance
        # of 2 mm between peg and hole
        p.changeDynamics(body, -1, lateralFriction=self.protocol.lateral_friction,
                         collisionMargin=self.protocol.collision_margin, physicsClientId=self.cid)

    def set_partner(self, asset: Asset) -> None:
        """Build the passive ``asset`` fixed at the world origin, and the floor under it; same id: no-op."""
        self.require_open()
        if self.partner is not None and asset.asset_id == self.partner.asset_id and self.passive >= 0:
            return
        for body in (self.passive, self.ground):
            if body >= 0:
                p.removeBody(body, physicsClientId=self.cid)
        self.passive, self.partner, self.ground = -1, None, -1
        # from a URDF whatever its piece count: a hole block is often more than a compound's 16 pieces
        body = self.urdf_body(asset, fixed=True)
        self._surface(body)
        low = min(float(np.min(np.asarray(pc.vertices)[:, 2])) for pc in asset.collision_parts)
        # a plane of its own: PyBullet refuses to remove a body whose shape another body uses
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.cid)
        self.ground = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=plane,
                                        basePosition=[0.0, 0.0, min(low, 0.0)], physicsClientId=self.cid)
        p.changeDynamics(self.ground, -1, lateralFriction=self.protocol.lateral_friction, physicsClientId=self.cid)
        self.passive, self.partner = body, asset

    # -- the active object's asset-frame pose (PyBullet's base pose is its inertial frame) --

    def _rest(self) -> np.ndarray:
        return pose_matrix(*self.obj_rest)

    def object_pose(self) -> np.ndarray:
        """(4, 4) the active asset's frame in the world (= passive) frame."""
        return pose_matrix(*self.obj_pose()) @ np.linalg.inv(self._rest())

    def put_object(self, pose: np.ndarray) -> None:
        base = pose @ self._rest()
        p.resetBasePositionAndOrientation(self.obj, base[:3, 3].tolist(), matrix_to_quat(base[:3, :3]).tolist(),
                                          physicsClientId=self.cid)
        p.resetBaseVelocity(self.obj, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)

    def _distance(self, a: int, b: int, within: float = 0.0) -> float:
        pts = p.getClosestPoints(a, b, within, physicsClientId=self.cid)
        return min((pt[8] for pt in pts), default=np.inf)

    def _touches(self, a: int, b: int) -> bool:
        return bool(p.getClosestPoints(a, b, TOUCH, physicsClientId=self.cid))

    # -- the trial ---------------------------------------------------------------

    def carry(self, start: np.ndarray, grasp: np.ndarray, path: Sequence[np.ndarray],
              segment_steps: Sequence[int]) -> CarryOutcome:
        """One trial (module docstring).

        Parameters
        ----------
        start : (4, 4) float
            The active object's pose at the start, passive frame.
        grasp : (4, 4) float
            The hand's ee_link pose in the active asset's frame (a grasp of its bank).
        path : sequence of (4, 4) float
            The object's poses the hand carries it through after ``start``.
        segment_steps : sequence of int
            Steps of each segment of ``path`` (one per pose).
        """
        self.require_open()
        if self.obj < 0 or self.passive < 0:
            raise SimulationError("set_object and set_partner first")
        pr, hand, a_ee = self.protocol, self.hand, np.asarray(self._g.approach_axis, float)
        self.set_step(0.0)
        self.put_object(start)
        first = start @ grasp
        hand.place(first[:3, 3], matrix_to_quat(first[:3, :3]), pr.finger_open)
        hand.move_target(first[:3, 3], matrix_to_quat(first[:3, :3]))
        p.performCollisionDetection(physicsClientId=self.cid)
        steps = 0

        def outcome(failure, at_end=None, settled=None, final=None, penetration=0.0, max_force=0.0,
                    held=False) -> CarryOutcome:
            now = self.object_pose()
            result = CarryOutcome(
                failure=failure, steps=steps, at_path_end=now if at_end is None else at_end,
                settled=now if settled is None else settled, final=now if final is None else final,
                penetration=float(min(penetration, self._distance(self.obj, self.passive))),
                max_force=float(max_force), on_passive=self._touches(self.obj, self.passive),
                on_ground=self._touches(self.obj, self.ground), held_at_end=held)
            hand.to_park(pr.finger_open)
            return result

        if self._distance(self.obj, self.passive) < -PENETRATION_TOL:
            return outcome("penetration_at_start")
        if hand.penetration(self.passive) < -PENETRATION_TOL:
            return outcome("penetration_at_start")
        if hand.penetration(self.obj) < -PENETRATION_TOL:
            return outcome("hand_in_object")
        speed = pr.finger_open / (CLOSE_SPEED_FRACTION * pr.close_steps * pr.time_step)
        # the object stays put while the fingers close, as one picked from a table or a fixture does: a free
        # object would be batted across the gap by whichever finger touches first, and a few millimetres
        # off in the hand is more than most clearances
        base = start @ self._rest()
        hold = p.createConstraint(self.obj, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                                  base[:3, 3].tolist(), childFrameOrientation=matrix_to_quat(base[:3, :3]).tolist(),
                                  physicsClientId=self.cid)
        p.changeConstraint(hold, maxForce=HOLD_FORCE, physicsClientId=self.cid)
        hand.drive_fingers(0.0, speed)
        for _ in range(pr.close_steps):
            self.step()
        p.removeConstraint(hold, physicsClientId=self.cid)
        steps += pr.close_steps
        if not all(f in hand.touching(self.obj) for f in hand.fingers):
            return outcome("not_held")
        # one drive for both fingers, as the real hand has (the URDF's mimic, which PyBullet ignores): two
        # independent force-limited fingers let the object slide along the closing axis under any side load
        hand.couple_fingers(pr.coupling_force, pr.coupling_erp)
        self.set_step(GRAVITY)
        for _ in range(pr.hold_steps):
            self.step()
        steps += pr.hold_steps
        target = start @ grasp
        max_force = 0.0
        for goal, n in zip(path, segment_steps):
            end = goal @ grasp
            quat = matrix_to_quat(end[:3, :3]).tolist()
            s = min_jerk(np.arange(1, n + 1) / n)
            positions = target[:3, 3] + s[:, None] * (end[:3, 3] - target[:3, 3])
            for pos in positions:
                hand.move_target(pos.tolist(), quat, max_force=pr.motion_force)
                self.step()
                max_force = max(max_force, float(np.linalg.norm(
                    p.getConstraintState(hand.constraint, physicsClientId=self.cid)[:3])))
            steps += n
            target = end
        held = hand.holds(self.obj)
        if not held:
            return outcome("dropped_in_transit", max_force=max_force)
        at_end = self.object_pose()
        penetration = self._distance(self.obj, self.passive)
        # release, then back off along the approach axis
        hand.drive_fingers(pr.finger_open, speed)
        for _ in range(pr.release_steps):
            self.step()
        back = target.copy()
        back[:3, 3] -= pr.retreat_distance * (target[:3, :3] @ a_ee)
        quat = matrix_to_quat(target[:3, :3]).tolist()
        s = min_jerk(np.arange(1, pr.retreat_steps + 1) / pr.retreat_steps)
        for pos in target[:3, 3] + s[:, None] * (back[:3, 3] - target[:3, 3]):
            hand.move_target(pos.tolist(), quat)
            self.step()
        # the hand leaves for good: nothing it does after this counts
        hand.to_park(pr.finger_open)
        for _ in range(pr.settle_steps):
            self.step()
        steps += pr.release_steps + pr.retreat_steps + pr.settle_steps
        settled = self.object_pose()
        if pr.perturb_speed > 0:
            for dx, dy in _DIRECTIONS:
                v, w = p.getBaseVelocity(self.obj, physicsClientId=self.cid)
                p.resetBaseVelocity(self.obj, [v[0] + pr.perturb_speed * dx, v[1] + pr.perturb_speed * dy, v[2]],
                                    w, physicsClientId=self.cid)
                for _ in range(pr.perturb_steps):
                    self.step()
                steps += pr.perturb_steps
        return outcome("", at_end, settled, None, penetration, max_force, held)

    def held_step_rate(self, start: np.ndarray, grasp: np.ndarray, seconds: float) -> float:
        """Raw steps/s with the fingers closed on the active object at ``start`` (the bench's bound)."""
        self.set_step(0.0)
        self.put_object(start)
        pose = start @ grasp
        quat = matrix_to_quat(pose[:3, :3])
        self.hand.place(pose[:3, 3], quat, self.protocol.finger_open)
        self.hand.move_target(pose[:3, 3], quat)
        self.hand.drive_fingers(0.0, self.protocol.finger_open / (0.5 * self.protocol.close_steps
                                                                   * self.protocol.time_step))
        for _ in range(self.protocol.close_steps):
            self.step()
        self.set_step(GRAVITY)
        try:
            return self.steps_per_second(seconds)
        finally:
            self.hand.to_park(self.protocol.finger_open)
