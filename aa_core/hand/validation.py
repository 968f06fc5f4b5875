"""Physics validation of an optimized multi-finger grasp: a floating hand lifts the object in PyBullet.

A :class:`HandValidationWorld` is one PyBullet DIRECT client with the hand's
URDF and one free rigid body built from the asset's convex collision parts
(asset frame at the world origin, so grasp poses in the asset frame are world
poses). The hand's root is held by a world-fixed constraint whose target is
moved each step, as the parallel-jaw hand world does, so the hand follows the
protocol's path while its contacts with the object are solved as forces. Its
16 joints are position-controlled with at most :data:`JOINT_TORQUE` each.

:meth:`HandValidationWorld.validate` runs, with the numbers of the skill's
``validation`` block (:class:`HandValidationParams`):

0. refusals before any step: joints outside their limits (grasp or
   pregrasp), hand-object penetration deeper than ``penetration_tol`` (PyBullet
   closest points, and the field's sphere depth when an SDF is given), links
   of different fingers overlapping (:data:`SELF_COLLISION_TOL`);
1. gravity off, object free: the hand stands at the pregrasp wrist and joints
   for ``pregrasp_steps``, then moves to the grasp in ``grasp_steps``
   (minimum-jerk timing, wrist and joints together); an object pushed beyond
   ``APPROACH_MOVE_TOL`` fails the trial;
2. gravity off, object pinned where the approach left it: joint targets move
   :data:`SQUEEZE_ANGLE` past the grasp towards the contacts over
   ``squeeze_steps``; a hand touching nothing then fails;
3. the object is released; ``settle_steps`` gravity off, ``hold_steps``
   gravity on (-9.81 z), then a ``lift_height`` rise in +z over ``lift_steps``;
4. pass when the object still touches the hand at the end and never fell more
   than ``max_drop`` below where it was at release, relative to the hand.

:meth:`HandValidationWorld.robustness` then loads a passed grasp along
random directions (``robustness`` block).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation, Slerp

from aa_core.errors import AssetError, ConfigError, SimulationError
from aa_core.hand.kinematics import HandKinematics
# the blocks' readers live apart so that reading an embodiment file does not load PyBullet
from aa_core.hand.protocol import HandValidationParams, RobustnessParams  # noqa: F401
from aa_core.hand.optimizer import HandGrasp, closing_direction
from aa_core.hand.sdf import ObjectSdf
from aa_core.physics.hand_world import (APPROACH_MOVE_TOL, GRAVITY, HAND_CONSTRAINT_FORCE, HAND_ERP, DirectWorld,
                                        ShapeCache, min_jerk)
from aa_core.schema import Asset
from aa_core.se3 import matrix_to_quat

# N m per joint. The URDF's 10 N m is a placeholder far above the real motors,
# and a validation stronger than the hand passes grasps the hand cannot hold.
# 0.7 N m is an assumption: the figure usually quoted for the Allegro Hand v4's
# joints, not checked against Wonik Robotics' manual.
JOINT_TORQUE = 0.7
# rad the squeeze targets go past the grasp along the closing direction: far
# enough that a blocked finger saturates at JOINT_TORQUE (the motor's gain
# turns even 0.02 rad of error into more than that), small enough that a
# finger losing its contact does not swing across the object.
SQUEEZE_ANGLE = 0.1
# Bullet multiplies the two bodies' coefficients; the hand gets 1.0 so the
# contact has the object's. 1.0: rubber pads on a dry rigid surface.
LATERAL_FRICTION = 1.0
# m two links of different fingers may overlap at the grasp or pregrasp
# (PyBullet's convex margin shows as ~1 mm between touching boxes).
SELF_COLLISION_TOL = 0.001
# rad a joint may stand outside its limit: float noise from the optimizer's clip
LIMIT_TOL = 1e-6
# Links without <inertial> (the fixed palm and wrist frames) get 1 kg each from
# PyBullet; they carry no geometry and stand for no mass, so they get this (kg).
MASSLESS_LINK_MASS = 1e-3
# A hand link within this distance (m) of the object counts as touching it.
CONTACT_TOL = 0.001
# m, where the hand waits between trials: far from any object
PARK = (0.0, 0.0, 10.0)

FAILURES = ("joint_limits", "penetration_at_start", "self_collision", "object_moved_on_approach",
            "no_contact_after_squeeze", "dropped")
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class HandVerdict:
    """What :meth:`HandValidationWorld.validate` measured.

    Attributes
    ----------
    passed : bool
    failure_reason : str
        ``""`` if passed, else one of :data:`FAILURES`.
    drop : float
        Largest fall of the object relative to the hand between release and
        lift end (m); 0 for trials that end before release.
    slip : float
        Displacement of the object's centre in the hand frame between release
        and lift end (m).
    contacts_held : int
        Hand links touching the object at lift end (after the squeeze for a
        trial that ends there).
    contact_links : tuple of str
        Their names.
    penetration : float
        Deepest initial hand-object overlap at the grasp or pregrasp (m, >= 0).
    self_penetration : float
        Deepest overlap between links of different fingers (m, >= 0).
    approach_shift : float
        How far the approach pushed the object (m).
    steps : int
        Physics steps simulated.
    """

    passed: bool
    failure_reason: str
    drop: float = 0.0
    slip: float = 0.0
    contacts_held: int = 0
    contact_links: Tuple[str, ...] = ()
    penetration: float = 0.0
    self_penetration: float = 0.0
    approach_shift: float = 0.0
    steps: int = 0


@dataclass(frozen=True)
class RobustnessResult:
    """Per load direction (unit (3,) each): slip of the object in the hand frame (m) and whether it held."""

    directions: Tuple[Tuple[float, float, float], ...]
    slips: Tuple[float, ...]
    held: Tuple[bool, ...]

    @property
    def passed(self) -> bool:
        return all(self.held)


def squeeze_targets(kin: HandKinematics, grasp: HandGrasp, angle: float = SQUEEZE_ANGLE) -> np.ndarray:
    """(m,) joint targets ``angle`` past ``grasp.q`` along each contacting finger's closing direction.

    :func:`~aa_core.hand.optimizer.closing_direction` scaled so each finger's
    largest joint moves ``angle``; fingers without a contact keep their grasp
    joints. Targets stay within the limits.
    """
    delta = angle * closing_direction(kin, grasp.wrist, grasp.q, grasp.contacts)
    return np.clip(grasp.q + delta, kin.lower, kin.upper)


class HandValidationWorld(DirectWorld):
    """One PyBullet DIRECT client with the floating hand of ``kin`` and one object (module docstring).

    Engine settings as the parallel-jaw hand world: ``erp`` :data:`HAND_ERP`
    for the hand constraint, deterministic overlapping pairs.

    Parameters
    ----------
    kin : HandKinematics
    params : HandValidationParams
    logger : logging.Logger
    joint_torque : float
        N m per joint.

    Raises
    ------
    SimulationError
        The physics server or the hand could not be set up.
    """

    def __init__(self, kin: HandKinematics, params: HandValidationParams, logger: logging.Logger,
                 joint_torque: float = JOINT_TORQUE):
        self.kin, self.params, self.log, self.joint_torque = kin, params, logger, float(joint_torque)
        self.obj, self.asset = -1, None
        self._pin = None
        try:
            cid = self._start_server("aa_hand_validation_")
            self._shapes = ShapeCache(cid, self._tmp, logger)
            p.setTimeStep(params.time_step, physicsClientId=cid)
            p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, erp=HAND_ERP, physicsClientId=cid)
            p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
            self._load_hand()
        except Exception:
            self.close()
            raise

    def _load_hand(self) -> None:
        cid = self.cid
        # no URDF_USE_INERTIA_FROM_FILE: with it PyBullet zeroes the finger
        # links' inertia; without it the inertia comes from the collision shapes
        body = p.loadURDF(str(self.kin.urdf_path), useFixedBase=False, physicsClientId=cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not load the hand {self.kin.urdf_path}")
        self.hand = body
        joint_of, link_of, parent = {}, {}, {}
        for j in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            joint_of[info[1].decode()] = j
            link_of[info[12].decode()] = j
            parent[j] = info[16]
            p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, force=0.0, physicsClientId=cid)
        self.link_names = {v: k for k, v in link_of.items()}
        self.link_names[-1] = p.getBodyInfo(body, physicsClientId=cid)[0].decode()
        self.joints = [joint_of[n] for n in self.kin.hand.joints]
        for link in [-1] + list(parent):
            if not p.getCollisionShapeData(body, link, physicsClientId=cid):
                p.changeDynamics(body, link, mass=MASSLESS_LINK_MASS,
                                 localInertiaDiagonal=[1e-9] * 3, physicsClientId=cid)
            p.changeDynamics(body, link, lateralFriction=1.0, physicsClientId=cid)
        # each link's finger: the finger of the first actuated joint on its way to the root
        finger_of_joint = {joint_of[j]: f for f, js in self.kin.hand.fingers.items() for j in js}
        self.finger_of: Dict[int, str] = {}
        for link in parent:
            k = link
            while k >= 0 and k not in finger_of_joint:
                k = parent[k]
            if k >= 0:
                self.finger_of[link] = finger_of_joint[k]
        ee = link_of.get(self.kin.hand.ee_link, -1) if self.kin.hand.ee_link != self.link_names[-1] else -1
        p.resetBasePositionAndOrientation(body, [0.0, 0.0, 0.0], list(_IDENTITY), physicsClientId=cid)
        # grasps give the ee_link pose; PyBullet bases and constraints take the root's inertial frame
        com_world = self._matrix(*p.getBasePositionAndOrientation(body, physicsClientId=cid))
        ee_world = com_world if ee < 0 else self._matrix(*p.getLinkState(body, ee, physicsClientId=cid)[4:6])
        self._com_in_ee = np.linalg.inv(ee_world) @ com_world
        self.constraint = p.createConstraint(body, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0],
                                             [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        p.changeConstraint(self.constraint, maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=cid)

    @staticmethod
    def _matrix(pos, quat) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(quat).as_matrix()
        m[:3, 3] = pos
        return m

    # -- object ----------------------------------------------------------------

    def set_object(self, asset: Optional[Asset]) -> None:
        """Build the body of ``asset`` at the world origin (replacing the current one); ``None`` leaves no object.

        Raises
        ------
        AssetError
            No usable collision part or a non-positive mass.
        """
        self.require_open()
        if self.obj >= 0:
            p.removeBody(self.obj, physicsClientId=self.cid)
            self.obj, self.asset = -1, None
        if asset is None:
            return
        if not asset.mass > 0.0 or not np.isfinite(asset.mass):
            raise AssetError(f"asset {asset.asset_id}: mass must be > 0, got {asset.mass}")
        shape, com, moments, axes = self._shapes.get(asset)
        body = p.createMultiBody(
            baseMass=float(asset.mass), baseCollisionShapeIndex=shape, baseVisualShapeIndex=-1,
            basePosition=[0.0, 0.0, 0.0], baseOrientation=list(_IDENTITY), baseInertialFramePosition=com.tolist(),
            baseInertialFrameOrientation=matrix_to_quat(axes).tolist(), physicsClientId=self.cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not create the body of asset {asset.asset_id}")
        p.changeDynamics(body, -1, lateralFriction=LATERAL_FRICTION, localInertiaDiagonal=moments.tolist(),
                         physicsClientId=self.cid)
        self.obj, self.asset = body, asset
        self._obj_rest = p.getBasePositionAndOrientation(body, physicsClientId=self.cid)

    # -- hand ------------------------------------------------------------------

    def _com_pose(self, wrist: np.ndarray) -> Tuple[List[float], List[float]]:
        m = np.asarray(wrist, dtype=float) @ self._com_in_ee
        # called every step of every move: scipy's Rotation costs a fifth of the stepping itself
        return m[:3, 3].tolist(), matrix_to_quat(m[:3, :3]).tolist()

    def _place(self, wrist: np.ndarray, q: np.ndarray) -> None:
        pos, quat = self._com_pose(wrist)
        p.resetBasePositionAndOrientation(self.hand, pos, quat, physicsClientId=self.cid)
        p.resetBaseVelocity(self.hand, [0.0] * 3, [0.0] * 3, physicsClientId=self.cid)
        for j, v in zip(self.joints, q):
            p.resetJointState(self.hand, j, float(v), 0.0, physicsClientId=self.cid)
        self._move(wrist)
        self._drive(q)

    def _move(self, wrist: np.ndarray) -> None:
        pos, quat = self._com_pose(wrist)
        p.changeConstraint(self.constraint, jointChildPivot=pos, jointChildFrameOrientation=quat,
                           maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=self.cid)

    def _drive(self, q) -> None:
        n = len(self.joints)
        p.setJointMotorControlArray(self.hand, self.joints, p.POSITION_CONTROL, targetPositions=list(map(float, q)),
                                    forces=[self.joint_torque] * n, physicsClientId=self.cid)

    def _hand_z(self) -> float:
        return p.getBasePositionAndOrientation(self.hand, physicsClientId=self.cid)[0][2]

    def _obj_in_hand(self) -> np.ndarray:
        hand = self._matrix(*p.getBasePositionAndOrientation(self.hand, physicsClientId=self.cid))
        obj = p.getBasePositionAndOrientation(self.obj, physicsClientId=self.cid)[0]
        return (np.linalg.inv(hand) @ np.append(obj, 1.0))[:3]

    def _touching(self) -> Tuple[str, ...]:
        if self.obj < 0:
            return ()
        pts = p.getClosestPoints(self.hand, self.obj, CONTACT_TOL, physicsClientId=self.cid)
        return tuple(sorted({self.link_names[c[3]] for c in pts}))

    def _penetration(self) -> float:
        if self.obj < 0:
            return 0.0
        pts = p.getClosestPoints(self.hand, self.obj, 0.0, physicsClientId=self.cid)
        return max([0.0] + [-c[8] for c in pts])

    def _self_penetration(self) -> float:
        links = sorted(self.finger_of)
        depth = 0.0
        for a in links:
            for b in links:
                if a < b and self.finger_of[a] != self.finger_of[b]:
                    pts = p.getClosestPoints(self.hand, self.hand, 0.0, linkIndexA=a, linkIndexB=b,
                                             physicsClientId=self.cid)
                    depth = max([depth] + [-c[8] for c in pts])
        return depth

    # -- protocol --------------------------------------------------------------

    def validate(self, grasp: HandGrasp, sdf: Optional[ObjectSdf] = None) -> HandVerdict:
        """Run the protocol (module docstring) for ``grasp`` on the world's object.

        Parameters
        ----------
        grasp : HandGrasp
            Wrist (ee_link) poses in the asset frame, joints in the hand's order.
        sdf : ObjectSdf, optional
            The object's field; when given, the hand's spheres are checked
            against it too at the start.

        Returns
        -------
        HandVerdict
            Refusals and failed lifts are verdicts, not exceptions.

        Raises
        ------
        ConfigError
            Joint vectors of the wrong length or malformed wrist poses.
        """
        self.require_open()
        v, kin, cid = self.params, self.kin, self.cid
        for name, q in (("q", grasp.q), ("pregrasp_q", grasp.pregrasp_q)):
            if np.shape(q) != (kin.n_joints,):
                raise ConfigError(f"grasp.{name}: expected {kin.n_joints} joints, got shape {np.shape(q)}")
        for name in ("wrist", "pregrasp_wrist"):
            kin.sphere_centers(getattr(grasp, name), grasp.q)  # raises on a malformed pose
        for q in (grasp.q, grasp.pregrasp_q):
            if np.any(q < kin.lower - LIMIT_TOL) or np.any(q > kin.upper + LIMIT_TOL):
                return HandVerdict(False, "joint_limits")

        self._reset()
        depth, self_depth = 0.0, 0.0
        for wrist, q in ((grasp.wrist, grasp.q), (grasp.pregrasp_wrist, grasp.pregrasp_q)):
            self._place(wrist, q)
            p.performCollisionDetection(physicsClientId=cid)
            depth = max(depth, self._penetration())
            if sdf is not None:
                centers = kin.sphere_centers(wrist, q)
                depth = max(depth, float(np.max(kin.sphere_radii - sdf.distance(centers))))
            self_depth = max(self_depth, self._self_penetration())
        # the hand alone first: a hand folded into itself is refused whatever it touches
        if self_depth > SELF_COLLISION_TOL:
            return HandVerdict(False, "self_collision", penetration=depth, self_penetration=self_depth)
        if depth > v.penetration_tol:
            return HandVerdict(False, "penetration_at_start", penetration=depth, self_penetration=self_depth)

        def fail(reason, **kw):
            return HandVerdict(False, reason, penetration=depth, self_penetration=self_depth, steps=steps, **kw)

        # pregrasp, then approach, gravity off, object free
        steps = 0
        self._place(grasp.pregrasp_wrist, grasp.pregrasp_q)
        for _ in range(v.pregrasp_steps):
            p.stepSimulation(physicsClientId=cid)
            steps += 1
        s = min_jerk(np.arange(1, v.grasp_steps + 1) / v.grasp_steps)
        turns = Slerp([0.0, 1.0], Rotation.from_matrix([grasp.pregrasp_wrist[:3, :3], grasp.wrist[:3, :3]]))(s)
        for k in range(v.grasp_steps):
            w = np.eye(4)
            w[:3, :3] = turns[k].as_matrix()
            w[:3, 3] = grasp.pregrasp_wrist[:3, 3] + s[k] * (grasp.wrist[:3, 3] - grasp.pregrasp_wrist[:3, 3])
            self._move(w)
            self._drive(grasp.pregrasp_q + s[k] * (grasp.q - grasp.pregrasp_q))
            p.stepSimulation(physicsClientId=cid)
            steps += 1
        shift = 0.0
        if self.obj >= 0:
            shift = float(np.linalg.norm(np.subtract(p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0],
                                                     self._obj_rest[0])))
            if shift > APPROACH_MOVE_TOL:
                return fail("object_moved_on_approach", approach_shift=shift)

        # squeeze against the pinned object: a free object in zero gravity would
        # be pushed off by the first finger to arrive, which says nothing of the grasp
        self._pin_object(True)
        target = squeeze_targets(kin, grasp)
        for k in range(1, v.squeeze_steps + 1):
            self._drive(grasp.q + (k / v.squeeze_steps) * (target - grasp.q))
            p.stepSimulation(physicsClientId=cid)
            steps += 1
        touching = self._touching()
        if not touching:
            self._pin_object(False)
            return fail("no_contact_after_squeeze", approach_shift=shift)
        self._pin_object(False)

        # release, settle, hold, lift; the drop is relative to the hand
        obj_z0, hand_z0 = p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0][2], self._hand_z()
        in_hand0 = self._obj_in_hand()
        drop = 0.0

        def step_and_measure():
            """One step; False once the object has fallen ``max_drop`` behind the hand (the lift has failed)."""
            nonlocal drop, steps
            p.stepSimulation(physicsClientId=cid)
            steps += 1
            z = p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0][2]
            drop = max(drop, (self._hand_z() - hand_z0) - (z - obj_z0))
            return drop <= v.max_drop

        def lift():
            for _ in range(v.settle_steps):
                if not step_and_measure():
                    return
            p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
            for _ in range(v.hold_steps):
                if not step_and_measure():
                    return
            rise = v.lift_height * min_jerk(np.arange(1, v.lift_steps + 1) / v.lift_steps)
            for dz in rise:
                w = np.array(grasp.wrist, dtype=float)
                w[2, 3] += dz
                self._move(w)
                if not step_and_measure():
                    return

        # a drop beyond max_drop decides the verdict: the rest of the lift is not simulated
        lift()
        touching = self._touching()
        slip = float(np.linalg.norm(self._obj_in_hand() - in_hand0))
        passed = bool(touching) and drop <= v.max_drop
        return HandVerdict(passed, "" if passed else "dropped", drop=float(drop), slip=slip,
                           contacts_held=len(touching), contact_links=touching, penetration=depth,
                           self_penetration=self_depth, approach_shift=shift, steps=steps)

    def robustness(self, params: RobustnessParams, seed: int) -> RobustnessResult:
        """Load the grasp :meth:`validate` just lifted along ``params.gravity_directions`` random directions.

        Each direction starts from the state the lift left (saved once and
        restored), with gravity ``gravity_scale`` g along it for
        ``gravity_steps``; it holds when the object still touches the hand and
        moved at most ``slip_tol`` in the hand frame. Directions are uniform on
        the sphere, drawn from ``seed``. The grasp passes only if every
        direction holds, so the tests stop at the first that does not (as the
        parallel-jaw world's do): the result lists the directions tried.
        """
        self.require_open()
        if self.obj < 0:
            raise SimulationError("no object: call set_object and validate first")
        rng = np.random.default_rng(seed)
        dirs = rng.normal(size=(params.gravity_directions, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        state = p.saveState(physicsClientId=self.cid)
        slips, held = [], []
        try:
            for d in dirs:
                p.restoreState(stateId=state, physicsClientId=self.cid)
                start = self._obj_in_hand()
                g = params.gravity_scale * abs(GRAVITY) * d
                p.setGravity(*g.tolist(), physicsClientId=self.cid)
                for _ in range(params.gravity_steps):
                    p.stepSimulation(physicsClientId=self.cid)
                slip = float(np.linalg.norm(self._obj_in_hand() - start))
                slips.append(slip)
                held.append(bool(self._touching()) and slip <= params.slip_tol)
                if not held[-1]:
                    break
        finally:
            p.restoreState(stateId=state, physicsClientId=self.cid)
            p.removeState(state, physicsClientId=self.cid)
            p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=self.cid)
        return RobustnessResult(tuple(tuple(float(x) for x in d) for d in dirs[:len(held)]), tuple(slips),
                                tuple(held))

    # -- state -----------------------------------------------------------------

    def _pin_object(self, on: bool) -> None:
        if on and self._pin is None and self.obj >= 0:
            pos, quat = p.getBasePositionAndOrientation(self.obj, physicsClientId=self.cid)
            p.resetBaseVelocity(self.obj, [0.0] * 3, [0.0] * 3, physicsClientId=self.cid)
            self._pin = p.createConstraint(self.obj, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                                           pos, childFrameOrientation=quat, physicsClientId=self.cid)
            p.changeConstraint(self._pin, maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=self.cid)
        elif not on and self._pin is not None:
            p.removeConstraint(self._pin, physicsClientId=self.cid)
            self._pin = None

    def _reset(self) -> None:
        """Object at rest at its asset pose, no gravity, no pin, no contact history."""
        self._pin_object(False)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=self.cid)
        park = np.eye(4)
        park[:3, 3] = PARK
        self._place(park, self.kin.lower)
        if self.obj >= 0:
            p.resetBasePositionAndOrientation(self.obj, *self._obj_rest, physicsClientId=self.cid)
            p.resetBaseVelocity(self.obj, [0.0] * 3, [0.0] * 3, physicsClientId=self.cid)
        # with the hand parked far away the broadphase drops the pair and with it
        # every cached contact (and warm-start impulse) of an earlier trial
        p.performCollisionDetection(physicsClientId=self.cid)

