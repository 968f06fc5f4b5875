"""Two-hand lift test (protocol ``floating_bimanual_lift``) in PyBullet DIRECT.

Two copies of the embodiment's hand (the URDF subtree rooted at
``emb.gripper.ee_link``), each held by its own world-fixed JOINT_FIXED
constraint whose target frame moves every step, exactly as the single hand of
:mod:`aa_core.floating_gripper`. The object is one free rigid body made of the
asset's convex collision parts with its asset frame at the world origin, so
poses in the asset frame are world poses.

Protocol (numbers from ``emb.validation``, the single-hand protocol applied to
both hands at once):

1. friction: the object gets ``lateral_friction`` and the fingers 1.0 (Bullet
   multiplies the two, so the contact coefficient is the protocol's value);
2. gravity off; both hands open at ``finger_open`` at their pre-grasp poses
   (``pregrasp_distance`` back along each hand's approach axis); a hand that
   overlaps the object, or the two hands overlapping each other, at the
   pre-grasp or the grasp pose fails the trial before any step;
3. both approach their grasp poses in ``approach_steps`` steps (minimum jerk);
4. both close with ``finger_force`` per finger over ``close_steps`` steps;
   each hand must then touch the object;
5. gravity on, hold ``hold_steps`` steps;
6. both hands rise ``lift_height`` in +z over ``lift_steps`` steps;
7. pass when ``z_obj(lift end) - z_obj(close end) >= pass_lift``.

A trial may leave one hand out (``BimanualTrial.active``): it stays parked, so
the same grasp can be tried with one hand only.
"""
from __future__ import annotations

import logging
import os
import pathlib
import shutil
import tempfile
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p
import trimesh

from .embodiment import Embodiment, resolve_data_uri
from .errors import AssetError, ConfigError, SimulationError
from .floating_gripper import (APPROACH_MOVE_TOL, APPROACH_TURN_TOL, CHECK_EVERY, CLOSE_SPEED_FRACTION,
                               CONTACT_TOL, FAILURE_REASONS as SINGLE_HAND_FAILURES, GRAVITY,
                               HAND_CONSTRAINT_FORCE, HAND_ERP, PENETRATION_TOL, _angle_between,
                               _compose, _min_jerk, _quat_mul, _write_obj, convex_inertia,
                               extract_urdf_subtree)
from .schema import Asset, Candidate
from .se3 import matrix_to_quat, quat_to_matrix

_LOG = logging.getLogger(__name__)

PROTOCOL = "floating_bimanual_lift"
SIDES = ("left", "right")
FAILURE_REASONS = SINGLE_HAND_FAILURES + ("hands_collide_at_start",)
# Parking spots of the two hands between trials: far from the object and from
# each other, so the broadphase drops every contact manifold of the last trial.
PARK_POSITIONS = ((-50.0, 0.0, 100.0), (50.0, 0.0, 100.0))
# Peak acceleration of the minimum-jerk profile is this times distance / duration^2.
_MIN_JERK_PEAK_ACC = 10.0 / np.sqrt(3.0)


@dataclass(frozen=True)
class BimanualTrial:
    """One two-hand grasp to test.

    Attributes
    ----------
    left_position, right_position : tuple
        (3,) ee_link position of each hand in the asset frame, metres.
    left_quat, right_quat : tuple
        (4,) ee_link orientation x, y, z, w of each hand in the asset frame.
    widths : tuple
        (2,) expected openings at contact (m); informational only.
    active : tuple
        (2,) bool: which hands take part (an inactive one stays parked).
    """

    left_position: tuple
    left_quat: tuple
    right_position: tuple
    right_quat: tuple
    widths: tuple = (0.0, 0.0)
    active: tuple = (True, True)

    @classmethod
    def from_candidate(cls, c: Candidate, active: tuple = (True, True)) -> "BimanualTrial":
        """The trial of a ``bi_grasp`` candidate (``params.ee_poses`` = left, right)."""
        left, right = c.params.ee_poses
        widths = tuple(c.params.widths) if len(c.params.widths) == 2 else (0.0, 0.0)
        return cls(left.position, left.quat, right.position, right.quat, widths, tuple(active))


@dataclass(frozen=True)
class BimanualResult:
    """Outcome of one :class:`BimanualTrial`.

    Attributes
    ----------
    passed : bool
        ``lift >= pass_lift``.
    failure_reason : str
        ``""`` if passed, else one of :data:`FAILURE_REASONS`; ``"dropped"``:
        no active hand touches the object at the end; ``"slipped"``: one does
        but the object rose less than ``pass_lift``.
    lift : float
        z of the object's centre of mass at lift end minus at close end (m).
    slip : float
        Largest displacement of the object's centre of mass in an active
        hand's frame between close end and lift end (m).
    slips : tuple
        (2,) that displacement per hand (0 for an inactive hand).
    tilt : float
        Rotation of the object between close end and lift end (rad).
    final_widths : tuple
        (2,) finger gap of each hand at close end (m); the open gap for trials
        that end before closing.
    steps : int
        Physics steps simulated.
    """

    passed: bool
    failure_reason: str
    lift: float
    slip: float
    slips: tuple
    tilt: float
    final_widths: tuple
    steps: int


# ----------------------------------------------------------------------------
# Small pose helpers (x, y, z, w quaternions); the rest are floating_gripper's.






def _invert(pos, q) -> Tuple[np.ndarray, np.ndarray]:
    qi = np.array([-q[0], -q[1], -q[2], q[3]])
    return -(quat_to_matrix(qi) @ np.asarray(pos)), qi








def _convex_pieces(asset: Asset, log: logging.Logger) -> List[trimesh.Trimesh]:
    hulls = []
    for i, part in enumerate(asset.collision_parts):
        v = np.asarray(part.vertices, dtype=float).reshape(-1, 3)
        if len(v) < 4 or not np.all(np.isfinite(v)):
            log.warning("asset %s: collision part %d has no usable vertices, skipped", asset.asset_id, i)
            continue
        try:
            hulls.append(trimesh.convex.convex_hull(v))
        except Exception as exc:  # qhull raises its own error types on flat input
            log.warning("asset %s: collision part %d is degenerate (%s), skipped", asset.asset_id, i, exc)
    if not hulls:
        raise AssetError(f"asset {asset.asset_id}: no usable convex collision part")
    return hulls


def _check_pose(position, quat) -> Tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(position, dtype=float).reshape(-1)
    q = np.asarray(quat, dtype=float).reshape(-1)
    if pos.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(q))) \
            or np.linalg.norm(q) < 1e-9:
        raise ConfigError(f"bad hand pose: position {position}, quat {quat}")
    return pos, q / np.linalg.norm(q)


class _Hand:
    """One floating hand: its body, finger joints and the constraint that carries it."""

    def __init__(self, cid: int, urdf: pathlib.Path, emb: Embodiment, park: Sequence[float]):
        self.cid, self.park, self._g = cid, tuple(park), emb.gripper
        body = p.loadURDF(str(urdf), basePosition=list(park), useFixedBase=False, physicsClientId=cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not load the hand subtree {urdf}")
        self.body = body
        joints, links = {}, {}
        for j in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        missing = [n for n in self._g.finger_joints if n not in joints]
        if missing:
            raise ConfigError(f"{urdf}: finger joints {missing} not below {self._g.ee_link}")
        self.fingers = [joints[n] for n in self._g.finger_joints]
        self.collision_links = [l for l in [-1] + sorted(links.values())
                                if p.getCollisionShapeData(body, l, physicsClientId=cid)]
        for f in self.fingers:
            p.changeDynamics(body, f, lateralFriction=1.0, physicsClientId=cid)
        dyn = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        # base poses and constraint frames refer to the inertial frame, grasps to the link frame
        self.link_in_com = _invert(np.asarray(dyn[3]), np.asarray(dyn[4]))
        self.com_in_link = (np.asarray(dyn[3], dtype=float), np.asarray(dyn[4], dtype=float))
        self.constraint = p.createConstraint(
            body, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0],
            parentFramePosition=self.link_in_com[0].tolist(), childFramePosition=list(park),
            parentFrameOrientation=self.link_in_com[1].tolist(),
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0], physicsClientId=cid)
        p.changeConstraint(self.constraint, maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=cid)

    def pose(self) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        return _compose(pos, orn, *self.link_in_com)

    def place(self, pos, quat, finger: float) -> None:
        """Teleport (link frame at ``pos, quat``) at rest with the fingers at ``finger``."""
        com_pos, com_orn = _compose(pos, quat, *self.com_in_link)
        p.resetBasePositionAndOrientation(self.body, com_pos.tolist(), com_orn.tolist(), physicsClientId=self.cid)
        p.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)
        for f in self.fingers:
            p.resetJointState(self.body, f, finger, 0.0, physicsClientId=self.cid)

    def move_target(self, pos, quat) -> None:
        p.changeConstraint(self.constraint, jointChildPivot=list(pos), jointChildFrameOrientation=list(quat),
                           maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=self.cid)

    def drive_fingers(self, target: float, max_velocity: float) -> None:
        # the speed clamp is always given: PyBullet keeps an omitted one from the previous command
        for f in self.fingers:
            p.setJointMotorControl2(self.body, f, p.POSITION_CONTROL, targetPosition=target,
                                    force=self._g.finger_force, maxVelocity=max_velocity,
                                    physicsClientId=self.cid)

    def gap(self) -> float:
        return float(sum(p.getJointState(self.body, f, physicsClientId=self.cid)[0] for f in self.fingers))

    def penetration(self, other: int) -> float:
        """Deepest signed distance (m) to body ``other``; 0 if apart."""
        pts = p.getClosestPoints(self.body, other, 0.0, physicsClientId=self.cid)
        return min((pt[8] for pt in pts), default=0.0)

    def touching(self, other: int) -> List[int]:
        pts = p.getClosestPoints(self.body, other, CONTACT_TOL, physicsClientId=self.cid)
        return sorted({pt[3] for pt in pts})

    def min_z(self) -> float:
        return min(p.getAABB(self.body, l, physicsClientId=self.cid)[0][2] for l in self.collision_links)


class BimanualGripperSim:
    """One PyBullet DIRECT world holding two floating hands and one object.

    Parameters
    ----------
    emb : Embodiment
        Gripper of both hands and the lift protocol.
    logger : logging.Logger, optional

    Raises
    ------
    SimulationError
        The physics server or the hand model could not be set up.
    ConfigError
        The embodiment URDF lacks the ee_link, a finger joint or a mesh.
    """

    def __init__(self, emb: Embodiment, logger: Optional[logging.Logger] = None):
        self._emb, self._g, self._v = emb, emb.gripper, emb.validation
        self._log = logger or _LOG
        self._cid = -1
        self._tmp = pathlib.Path(tempfile.mkdtemp(prefix="aa_bimanual_"))
        self._rm_tmp = weakref.finalize(self, shutil.rmtree, str(self._tmp), True)
        self._shapes: "OrderedDict[str, tuple]" = OrderedDict()
        self._shape_cache_size = 16
        self._obj, self._obj_id = -1, ""
        self._obj_rest = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        self._file_counter = 0
        try:
            self._connect()
        except Exception:
            self.close()
            raise

    def _connect(self) -> None:
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise SimulationError("cannot start a PyBullet DIRECT server")
        self._cid = cid
        p.resetSimulation(physicsClientId=cid)
        p.setTimeStep(self._v.time_step, physicsClientId=cid)
        # same engine settings as the single hand (see floating_gripper): the
        # hand constraints correct HAND_ERP of their error per step
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, erp=HAND_ERP, physicsClientId=cid)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        urdf_path = resolve_data_uri(self._g.urdf)
        hand_urdf = self._tmp / f"{self._g.name}_{self._g.ee_link}.urdf"
        hand_urdf.write_text(extract_urdf_subtree(urdf_path, self._g.ee_link))
        self._hands = [_Hand(cid, hand_urdf, self._emb, park) for park in PARK_POSITIONS]

    # -- object --------------------------------------------------------------

    def set_object(self, asset: Asset) -> None:
        """Build the body of ``asset`` (replacing the current object); same ``asset_id`` is a no-op.

        Raises
        ------
        AssetError
            No usable collision part or a non-positive mass.
        SimulationError
            PyBullet refused the shape or the body, or the simulator is closed.
        """
        self._require_open()
        if asset.asset_id == self._obj_id and self._obj >= 0:
            return
        if not asset.mass > 0.0 or not np.isfinite(asset.mass):
            raise AssetError(f"asset {asset.asset_id}: mass must be > 0, got {asset.mass}")
        cid = self._cid
        shape, com, moments, axes = self._shape_for(asset)
        if self._obj >= 0:
            p.removeBody(self._obj, physicsClientId=cid)
            self._obj, self._obj_id = -1, ""
        body = p.createMultiBody(
            baseMass=float(asset.mass), baseCollisionShapeIndex=shape, baseVisualShapeIndex=-1,
            basePosition=[0.0, 0.0, 0.0], baseOrientation=[0.0, 0.0, 0.0, 1.0],
            baseInertialFramePosition=com.tolist(),
            baseInertialFrameOrientation=matrix_to_quat(axes).tolist(), physicsClientId=cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not create the body of asset {asset.asset_id}")
        p.changeDynamics(body, -1, lateralFriction=self._v.lateral_friction,
                         localInertiaDiagonal=moments.tolist(), physicsClientId=cid)
        self._obj, self._obj_id = body, asset.asset_id
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        self._obj_rest = (np.asarray(pos), np.asarray(orn))

    def _shape_for(self, asset: Asset):
        key = asset.asset_id
        if key in self._shapes:
            self._shapes.move_to_end(key)
            return self._shapes[key]
        hulls = _convex_pieces(asset, self._log)
        files = []
        for hull in hulls:
            # Bullet caches meshes by file name for the life of the process
            self._file_counter += 1
            path = self._tmp / f"part_{os.getpid()}_{id(self)}_{self._file_counter}.obj"
            _write_obj(path, hull)
            files.append(str(path))
        try:
            shape = p.createCollisionShapeArray(
                shapeTypes=[p.GEOM_MESH] * len(files), fileNames=files,
                meshScales=[[1.0, 1.0, 1.0]] * len(files), physicsClientId=self._cid)
        finally:
            for f in files:
                pathlib.Path(f).unlink(missing_ok=True)
        if shape < 0:
            raise SimulationError(f"PyBullet could not build collision shapes of asset {key}")
        moments, axes = convex_inertia(hulls, float(asset.mass), asset.center_of_mass)
        entry = (shape, np.asarray(asset.center_of_mass, dtype=float), moments, axes)
        self._shapes[key] = entry
        stale = [k for k in self._shapes if k not in (key, self._obj_id)]
        for old_key in stale[:max(0, len(self._shapes) - self._shape_cache_size)]:
            p.removeCollisionShape(self._shapes.pop(old_key)[0], physicsClientId=self._cid)
        return entry

    def _obj_pose(self) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(self._obj, physicsClientId=self._cid)
        return np.asarray(pos), np.asarray(orn)

    def _reset(self) -> None:
        """Object at rest at its asset pose, both hands parked, no contact history."""
        cid = self._cid
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        for hand in self._hands:
            hand.place(hand.park, (0.0, 0.0, 0.0, 1.0), self._v.finger_open)
            hand.move_target(hand.park, (0.0, 0.0, 0.0, 1.0))
        p.resetBasePositionAndOrientation(self._obj, self._obj_rest[0].tolist(), self._obj_rest[1].tolist(),
                                          physicsClientId=cid)
        p.resetBaseVelocity(self._obj, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        p.performCollisionDetection(physicsClientId=cid)

    # -- the protocol --------------------------------------------------------

    def run(self, trial: BimanualTrial) -> BimanualResult:
        """Run the two-hand lift protocol for one grasp on the current object.

        Raises
        ------
        SimulationError
            No object set, or the simulator was closed.
        ConfigError
            Malformed pose, or no active hand.
        """
        self._require_open()
        if self._obj < 0:
            raise SimulationError("BimanualGripperSim.run: call set_object first")
        active = tuple(bool(a) for a in trial.active)
        if len(active) != 2 or not any(active):
            raise ConfigError(f"bad active hands {trial.active}: need two flags, at least one set")
        v, cid, obj = self._v, self._cid, self._obj
        grasps = [_check_pose(trial.left_position, trial.left_quat),
                  _check_pose(trial.right_position, trial.right_quat)]
        hands = [h for h, a in zip(self._hands, active) if a]
        grasps = [g for g, a in zip(grasps, active) if a]
        a_ee = np.asarray(self._g.approach_axis, dtype=float)
        pres = [pos - v.pregrasp_distance * (quat_to_matrix(q) @ a_ee) for pos, q in grasps]

        self._reset()
        steps = 0

        def gaps() -> tuple:
            return tuple(h.gap() if a else 0.0 for h, a in zip(self._hands, active))

        def fail(reason: str, lift=0.0, slips=(0.0, 0.0), tilt=0.0, widths=None) -> BimanualResult:
            widths = gaps() if widths is None else widths
            return BimanualResult(False, reason, float(lift), float(max(slips)), tuple(map(float, slips)),
                                  float(tilt), widths, steps)

        # an open hand already overlapping the object or the other hand is infeasible as posed
        for pose_set in (grasps, [(pre, q) for pre, (_, q) in zip(pres, grasps)]):
            for hand, (pos, q) in zip(hands, pose_set):
                hand.place(pos, q, v.finger_open)
            if any(h.penetration(obj) < -PENETRATION_TOL for h in hands):
                return fail("penetration_at_start")
            if len(hands) == 2 and hands[0].penetration(hands[1].body) < -PENETRATION_TOL:
                return fail("hands_collide_at_start")

        finger_speed = v.finger_open / (CLOSE_SPEED_FRACTION * v.close_steps * v.time_step)
        for hand, pre, (_, q) in zip(hands, pres, grasps):
            hand.move_target(pre, q)
            hand.drive_fingers(v.finger_open, finger_speed)
        obj_p0, obj_q0 = self._obj_pose()
        for k in range(1, v.approach_steps + 1):
            s = _min_jerk(k / v.approach_steps)
            for hand, pre, (pos, q) in zip(hands, pres, grasps):
                hand.move_target(pre + s * (pos - pre), q)
            p.stepSimulation(physicsClientId=cid)
            steps += 1
            if k % CHECK_EVERY == 0 or k == v.approach_steps:
                obj_p, obj_q = self._obj_pose()
                if (np.linalg.norm(obj_p - obj_p0) > APPROACH_MOVE_TOL
                        or _angle_between(obj_q, obj_q0) > APPROACH_TURN_TOL):
                    return fail("object_moved_on_approach")

        for hand in hands:
            hand.drive_fingers(0.0, finger_speed)
        for _ in range(v.close_steps):
            p.stepSimulation(physicsClientId=cid)
            steps += 1
        widths = gaps()
        # every active hand has to hold: a bimanual grasp with one idle hand is a different grasp
        if not all(any(f in h.touching(obj) for f in h.fingers) for h in hands):
            return fail("no_contact_after_close", widths=widths)
        obj_close, q_close = self._obj_pose()
        in_hand_close = [_compose(*_invert(*h.pose()), obj_close, (0.0, 0.0, 0.0, 1.0))[0] for h in hands]

        p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
        for _ in range(v.hold_steps):
            p.stepSimulation(physicsClientId=cid)
            steps += 1

        duration = v.lift_steps * v.time_step
        # a free object below the hands only falls further from them if they never
        # decelerate harder than gravity pulls it (see floating_gripper)
        can_stop_early = _MIN_JERK_PEAK_ACC * v.lift_height / duration ** 2 < abs(GRAVITY)
        hand_start = hands[0].pose()[0]
        lift_dir = np.array([0.0, 0.0, 1.0])
        for k in range(1, v.lift_steps + 1):
            rise = v.lift_height * _min_jerk(k / v.lift_steps) * lift_dir
            for hand, (pos, q) in zip(hands, grasps):
                hand.move_target(pos + rise, q)
            p.stepSimulation(physicsClientId=cid)
            steps += 1
            if can_stop_early and k % CHECK_EVERY == 0 and k < v.lift_steps:
                if self._dropped_for_good(hands, obj_close, hand_start):
                    break

        obj_end, q_end = self._obj_pose()
        lift = float(obj_end[2] - obj_close[2])
        slip_active = [float(np.linalg.norm(_compose(*_invert(*h.pose()), obj_end, (0.0, 0.0, 0.0, 1.0))[0] - c))
                       for h, c in zip(hands, in_hand_close)]
        it = iter(slip_active)
        slips = tuple(next(it) if a else 0.0 for a in active)
        tilt = _angle_between(q_end, q_close)
        if lift >= v.pass_lift:
            return BimanualResult(True, "", lift, float(max(slips)), slips, float(tilt), widths, steps)
        reason = "slipped" if any(h.touching(obj) for h in hands) else "dropped"
        return fail(reason, lift, slips, tilt, widths)

    def _dropped_for_good(self, hands: Sequence[_Hand], obj_close: np.ndarray, hand_start: np.ndarray) -> bool:
        """True once the object is below every hand, falling relative to them and too low to pass."""
        cid = self._cid
        if p.getAABB(self._obj, -1, physicsClientId=cid)[1][2] >= min(h.min_z() for h in hands):
            return False
        obj_v = p.getBaseVelocity(self._obj, physicsClientId=cid)[0][2]
        if obj_v >= min(p.getBaseVelocity(h.body, physicsClientId=cid)[0][2] for h in hands):
            return False
        obj_z = p.getBasePositionAndOrientation(self._obj, physicsClientId=cid)[0][2]
        sag = (obj_z - obj_close[2]) - (hands[0].pose()[0][2] - hand_start[2])
        return sag < -(self._v.lift_height - self._v.pass_lift)

    # -- lifecycle -----------------------------------------------------------

    def _require_open(self) -> None:
        if self._cid < 0:
            raise SimulationError("BimanualGripperSim is closed")

    def close(self) -> None:
        """Disconnect the physics server and delete the temporary files."""
        if self._cid >= 0:
            try:
                p.disconnect(physicsClientId=self._cid)
            except p.error:  # already gone with the process shutting down
                pass
            self._cid = -1
        self._rm_tmp()

    def __enter__(self) -> "BimanualGripperSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
