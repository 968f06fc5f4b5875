"""Physics validation of a two-hand dexterous grasp: both floating hands lift the object together.

A :class:`BimanualHandWorld` is one PyBullet DIRECT client with a left and a
right hand and one free rigid body, set up as
:class:`~aa_core.hand.validation.HandValidationWorld` sets up its one hand and
object (the same loading, constraint-driven wrists, joint torque, friction and
refusal tolerances; its methods do the work here, on each hand). The two hands
collide with each other as with the object.

:meth:`BimanualHandWorld.validate` runs the single-hand protocol with both
hands at once, with the numbers of the same ``validation`` block:

0. refusals before any step: joints outside their limits, a hand
   penetrating the object deeper than ``penetration_tol``, links of different
   fingers of one hand overlapping, or the two hands overlapping each other
   by more than :data:`HAND_OVERLAP_TOL` (``hands_overlap``), at the grasp or
   the pregrasp;
1. gravity off, object free: both hands at their pregrasps, then both move to
   their grasps together; an object pushed beyond ``APPROACH_MOVE_TOL`` fails;
2. the object pinned: both hands squeeze; a pair where no hand touches fails
   with ``no_contact_after_squeeze``, one where one hand touches nothing with
   ``one_hand_off_object``;
3. released: settle, hold with gravity, then both wrists rise ``lift_height``
   together;
4. pass when the object still touches both hands and never fell more than
   ``max_drop`` relative to them (``dropped`` otherwise; ``one_hand_off_object``
   when it is still held but by one hand only).

:meth:`BimanualHandWorld.robustness` is the single-hand world's: the object
counts as held while it touches both hands.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation, Slerp

from aa_core.errors import ConfigError
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import HandGrasp
from aa_core.hand.sdf import ObjectSdf
from aa_core.hand.validation import (JOINT_TORQUE, LIMIT_TOL, PARK, SELF_COLLISION_TOL, HandValidationParams,
                                     HandValidationWorld, squeeze_targets)
from aa_core.physics.hand_world import APPROACH_MOVE_TOL, GRAVITY, HAND_ERP, DirectWorld, ShapeCache, min_jerk

SIDES = ("left", "right")
# m the two hands may overlap at the grasp or pregrasp: as links of one hand may
HAND_OVERLAP_TOL = SELF_COLLISION_TOL
# m between the hands' parking spots: parked hands never touch each other
PARK_SPACING = 1.0
FAILURES = ("joint_limits", "penetration_at_start", "self_collision", "hands_overlap", "object_moved_on_approach",
            "no_contact_after_squeeze", "one_hand_off_object", "dropped")


class _FloatingHand:
    """One floating hand in a world's client, run by :class:`HandValidationWorld`'s own hand methods.

    Those methods read only the hand's attributes (``cid``, ``kin``,
    ``joint_torque``, ``obj`` and what ``_load_hand`` sets), so one hand of
    that class and each hand here behave the same.
    """

    _matrix = staticmethod(HandValidationWorld._matrix)
    _load_hand = HandValidationWorld._load_hand
    _com_pose = HandValidationWorld._com_pose
    _place = HandValidationWorld._place
    _move = HandValidationWorld._move
    _drive = HandValidationWorld._drive
    _hand_z = HandValidationWorld._hand_z
    _obj_in_hand = HandValidationWorld._obj_in_hand
    _touching = HandValidationWorld._touching
    _penetration = HandValidationWorld._penetration
    _self_penetration = HandValidationWorld._self_penetration

    def __init__(self, world: "BimanualHandWorld", kin: HandKinematics, joint_torque: float):
        self._world, self.cid, self.kin, self.joint_torque = world, world.cid, kin, joint_torque
        self._load_hand()

    @property
    def obj(self) -> int:
        return self._world.obj


@dataclass(frozen=True)
class BimanualVerdict:
    """The outcome of :meth:`BimanualHandWorld.validate`; per-hand pairs are (left, right).

    ``failure_reason`` is empty for a pass, else one of :data:`FAILURES`;
    ``hand`` names the side a one-hand failure is about (``"left"``,
    ``"right"``, else ``""``). ``drop`` and ``slip`` are measured as the single
    hand's are (:class:`~aa_core.hand.validation.HandVerdict`), against the
    hands' mean height and in the left hand's frame. ``contacts_held`` counts
    each hand's links touching the object at the end, ``contact_links`` names
    them ``"<side>/<link>"``. ``penetration`` and ``self_penetration`` are each
    hand's deepest overlap with the object and between its own fingers at the
    grasp or pregrasp, ``hands_overlap`` the deepest between the two hands
    there (m). ``approach_shift`` is how far the approach pushed the object (m),
    ``steps`` the physics steps run.
    """

    passed: bool
    failure_reason: str
    hand: str = ""
    drop: float = 0.0
    slip: float = 0.0
    contacts_held: Tuple[int, int] = (0, 0)
    contact_links: Tuple[str, ...] = ()
    penetration: Tuple[float, float] = (0.0, 0.0)
    self_penetration: Tuple[float, float] = (0.0, 0.0)
    hands_overlap: float = 0.0
    approach_shift: float = 0.0
    steps: int = 0


def approach_path(grasp: HandGrasp, steps: int):
    """(wrists (steps, 4, 4), joints (steps, m)) from the pregrasp to the grasp, minimum-jerk timed."""
    s = min_jerk(np.arange(1, steps + 1) / steps)
    wrists = np.tile(np.eye(4), (steps, 1, 1))
    wrists[:, :3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix(
        [grasp.pregrasp_wrist[:3, :3], grasp.wrist[:3, :3]]))(s).as_matrix()
    wrists[:, :3, 3] = grasp.pregrasp_wrist[:3, 3] + s[:, None] * (grasp.wrist[:3, 3] - grasp.pregrasp_wrist[:3, 3])
    return wrists, grasp.pregrasp_q + s[:, None] * (grasp.q - grasp.pregrasp_q)


class BimanualHandWorld(DirectWorld):
    """One PyBullet DIRECT client with a left and a right floating hand and one object (module docstring).

    Parameters
    ----------
    kin_left, kin_right : HandKinematics
    params : HandValidationParams
    logger : logging.Logger
    joint_torque : float
        N m per joint of both hands.

    Raises
    ------
    SimulationError
        The physics server or a hand could not be set up.
    """

    set_object = HandValidationWorld.set_object
    _pin_object = HandValidationWorld._pin_object
    robustness = HandValidationWorld.robustness

    def __init__(self, kin_left: HandKinematics, kin_right: HandKinematics, params: HandValidationParams,
                 logger: logging.Logger, joint_torque: float = JOINT_TORQUE):
        self.params, self.log = params, logger
        self.obj, self.asset, self._pin = -1, None, None
        try:
            cid = self._start_server("aa_bimanual_validation_")
            self._shapes = ShapeCache(cid, self._tmp, logger)
            # the single-hand world's engine: its time step, constraint error reduction and pair order
            p.setPhysicsEngineParameter(fixedTimeStep=params.time_step, deterministicOverlappingPairs=1, erp=HAND_ERP,
                                        physicsClientId=cid)
            p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
            self.hands = tuple(_FloatingHand(self, kin, float(joint_torque)) for kin in (kin_left, kin_right))
        except Exception:
            self.close()
            raise

    # -- what the single-hand world's robustness reads ------------------------------------------

    def _obj_in_hand(self) -> np.ndarray:
        return self.hands[0]._obj_in_hand()

    def _touching(self) -> Tuple[str, ...]:
        """Links touching the object, ``"<side>/<link>"``; none unless both hands touch it."""
        per_hand = [h._touching() for h in self.hands]
        if not all(per_hand):
            return ()
        return tuple(f"{side}/{link}" for side, links in zip(SIDES, per_hand) for link in links)

    # -- protocol -------------------------------------------------------------------------------

    def _hands_overlap(self) -> float:
        pts = p.getClosestPoints(self.hands[0].hand, self.hands[1].hand, 0.0, physicsClientId=self.cid)
        return max([0.0] + [-c[8] for c in pts])

    def _reset(self) -> None:
        """Object at rest at its asset pose, no gravity, no pin, the hands parked apart."""
        self._pin_object(False)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=self.cid)
        for k, h in enumerate(self.hands):
            park = np.eye(4)
            park[:3, 3] = np.add(PARK, (k * PARK_SPACING, 0.0, 0.0))
            h._place(park, h.kin.lower)
        if self.obj >= 0:
            p.resetBasePositionAndOrientation(self.obj, *self._obj_rest, physicsClientId=self.cid)
            p.resetBaseVelocity(self.obj, [0.0] * 3, [0.0] * 3, physicsClientId=self.cid)
        # parked far away, every pair and its cached contacts of an earlier trial go
        p.performCollisionDetection(physicsClientId=self.cid)

    def _start_depths(self, grasps, sdf):
        """(penetration per hand, self-penetration per hand, hand-hand overlap) at the grasps and pregrasps."""
        depth, self_depth, between = [0.0, 0.0], [0.0, 0.0], 0.0
        for stage in ("grasp", "pregrasp"):
            for h, g in zip(self.hands, grasps):
                h._place(*((g.wrist, g.q) if stage == "grasp" else (g.pregrasp_wrist, g.pregrasp_q)))
            p.performCollisionDetection(physicsClientId=self.cid)
            for k, (h, g) in enumerate(zip(self.hands, grasps)):
                wrist, q = (g.wrist, g.q) if stage == "grasp" else (g.pregrasp_wrist, g.pregrasp_q)
                depth[k] = max(depth[k], h._penetration())
                if sdf is not None:
                    depth[k] = max(depth[k], float(np.max(h.kin.sphere_radii - sdf.distance(
                        h.kin.sphere_centers(wrist, q)))))
                self_depth[k] = max(self_depth[k], h._self_penetration())
            between = max(between, self._hands_overlap())
        return tuple(depth), tuple(self_depth), between

    def validate(self, left: HandGrasp, right: HandGrasp, sdf: Optional[ObjectSdf] = None) -> BimanualVerdict:
        """Run the protocol (module docstring) for the pair on the world's object.

        Parameters
        ----------
        left, right : HandGrasp
            Each for its hand's kinematics; wrist poses in the asset frame.
        sdf : ObjectSdf, optional
            The object's field; when given, each hand's spheres are checked
            against it too at the start.

        Raises
        ------
        ConfigError
            Joint vectors of the wrong length or malformed wrist poses.
        """
        self.require_open()
        v, cid = self.params, self.cid
        grasps = (left, right)
        for side, h, g in zip(SIDES, self.hands, grasps):
            for name, q in (("q", g.q), ("pregrasp_q", g.pregrasp_q)):
                if np.shape(q) != (h.kin.n_joints,):
                    raise ConfigError(f"{side}.{name}: expected {h.kin.n_joints} joints, got shape {np.shape(q)}")
            for name in ("wrist", "pregrasp_wrist"):
                h.kin.sphere_centers(getattr(g, name), g.q)  # raises on a malformed pose
        for side, h, g in zip(SIDES, self.hands, grasps):
            if any(np.any(q < h.kin.lower - LIMIT_TOL) or np.any(q > h.kin.upper + LIMIT_TOL)
                   for q in (g.q, g.pregrasp_q)):
                return BimanualVerdict(False, "joint_limits", hand=side)

        self._reset()
        depth, self_depth, between = self._start_depths(grasps, sdf)
        start = dict(penetration=depth, self_penetration=self_depth, hands_overlap=between)
        # each hand alone first, as one hand is refused; then the two against each other
        if max(self_depth) > SELF_COLLISION_TOL:
            return BimanualVerdict(False, "self_collision", hand=SIDES[int(np.argmax(self_depth))], **start)
        if between > HAND_OVERLAP_TOL:
            return BimanualVerdict(False, "hands_overlap", **start)
        if max(depth) > v.penetration_tol:
            return BimanualVerdict(False, "penetration_at_start", hand=SIDES[int(np.argmax(depth))], **start)

        steps, drop = 0, 0.0
        obj_z0 = hand_z0 = 0.0

        def run(n: int, drive=None, measure: bool = False) -> bool:
            """``n`` steps, ``drive(k)`` before step ``k``; ``measure`` tracks the drop after each.

            False as soon as the drop exceeds ``max_drop``: that decides the
            verdict, so the rest of the lift is not simulated.
            """
            nonlocal steps, drop
            for k in range(n):
                if drive is not None:
                    drive(k)
                p.stepSimulation(physicsClientId=cid)
                steps += 1
                if measure:
                    z = p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0][2]
                    drop = max(drop, (np.mean([h._hand_z() for h in self.hands]) - hand_z0) - (z - obj_z0))
                    if drop > v.max_drop:
                        return False
            return True

        def fail(reason, hand="", **kw):
            return BimanualVerdict(False, reason, hand=hand, steps=steps, **start, **kw)

        for h, g in zip(self.hands, grasps):
            h._place(g.pregrasp_wrist, g.pregrasp_q)
        run(v.pregrasp_steps)
        paths = [approach_path(g, v.grasp_steps) for g in grasps]

        def approach(k):
            for h, (wrists, qs) in zip(self.hands, paths):
                h._move(wrists[k])
                h._drive(qs[k])

        run(v.grasp_steps, approach)
        at = p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0] if self.obj >= 0 else None
        shift = 0.0 if at is None else float(np.linalg.norm(np.subtract(at, self._obj_rest[0])))
        if shift > APPROACH_MOVE_TOL:
            return fail("object_moved_on_approach", approach_shift=shift)

        # squeeze against the pinned object, as one hand does
        self._pin_object(True)
        targets = [squeeze_targets(h.kin, g) for h, g in zip(self.hands, grasps)]

        def squeeze(k):
            for h, g, target in zip(self.hands, grasps, targets):
                h._drive(g.q + ((k + 1) / v.squeeze_steps) * (target - g.q))

        run(v.squeeze_steps, squeeze)
        touching = [h._touching() for h in self.hands]
        self._pin_object(False)
        if not any(touching):
            return fail("no_contact_after_squeeze", approach_shift=shift)
        if not all(touching):
            return fail("one_hand_off_object", hand=SIDES[touching.index(())], approach_shift=shift)

        # release, settle, hold, lift both wrists together; the drop is relative to the hands
        obj_z0 = p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0][2]
        hand_z0 = float(np.mean([h._hand_z() for h in self.hands]))
        in_hand0 = self._obj_in_hand()
        rise = v.lift_height * min_jerk(np.arange(1, v.lift_steps + 1) / v.lift_steps)

        def lift(k):
            for h, g in zip(self.hands, grasps):
                w = np.array(g.wrist, dtype=float)
                w[2, 3] += rise[k]
                h._move(w)

        if run(v.settle_steps, measure=True):
            p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
            if run(v.hold_steps, measure=True):
                run(v.lift_steps, lift, measure=True)
        touching = [h._touching() for h in self.hands]
        slip = float(np.linalg.norm(self._obj_in_hand() - in_hand0))
        held = dict(drop=float(drop), slip=slip, contacts_held=tuple(len(t) for t in touching),
                    contact_links=tuple(f"{s}/{link}" for s, t in zip(SIDES, touching) for link in t),
                    approach_shift=shift, steps=steps)
        if drop > v.max_drop or not any(touching):
            return BimanualVerdict(False, "dropped", **start, **held)
        if not all(touching):
            return BimanualVerdict(False, "one_hand_off_object", hand=SIDES[touching.index(())], **start, **held)
        return BimanualVerdict(True, "", **start, **held)
