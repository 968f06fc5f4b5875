"""The PyBullet world a rollout runs in: the full arm on a table, the object, distractors.

An :class:`ArmWorld` is one PyBullet DIRECT client with the embodiment's
complete robot (arm and end effector: ``arm.urdf``, or the arm with the hand
of ``arm.hand_mount`` on its flange) fixed at ``arm.base_*``, a static table
whose top is the plane z = 0, and per episode the asset as a free rigid body
(the same convex parts and mass model as the floating end-effector
validation) plus box distractors. The arm follows timed joint trajectories
under position control with the URDF's effort limits, so it can be blocked or
deflected by contact; nothing is teleported once an episode has started. The
end effector's joints (a gripper's fingers, a hand's 16 joints) are position
controlled with the effort the executor gives.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p

from aa_core.arm.composition import robot_urdf
from aa_core.embodiment import ArmSetup, SceneRandomization, resolve_data_uri
from aa_core.errors import ConfigError, SimulationError
from aa_core.physics.hand_world import CONTACT_TOL, GRAVITY, DirectWorld, ShapeCache
from aa_core.schema import Asset
from aa_core.se3 import compose, invert, matrix_to_quat

_IDENTITY = (0.0, 0.0, 0.0, 1.0)
# Bullet multiplies the friction of the two bodies in contact. The fingers get
# 1.0, so a finger contact has the object's coefficient (the validation's);
# the table gets this, so object on table is lateral_friction x TABLE_FRICTION.
TABLE_FRICTION = 0.5
DISTRACTOR_DENSITY = 400.0  # kg/m^3


@dataclass(frozen=True)
class Box:
    """A box distractor: full edge lengths ``size`` (m), world pose of its centre."""

    size: Tuple[float, float, float]
    position: Tuple[float, float, float]
    quat: Tuple[float, float, float, float]


class ArmWorld(DirectWorld):
    """PyBullet DIRECT client holding the arm, the table, an object and distractors.

    Parameters
    ----------
    arm : ArmSetup
        The robot (its URDF, see :func:`aa_core.arm.composition.robot_urdf`),
        its base pose, joints and gains.
    scene : SceneRandomization
        The table.
    ee_link : str
        Link whose pose grasps give.
    finger_joints : sequence of str
        The end effector's joints: a gripper's fingers or a hand's joints.
    time_step : float
        s per physics step.
    object_friction : float
        Lateral friction of the object (the validation's).
    finger_force : float
        Default effort (N or N m) of every finger joint motor.
    friction_links : sequence of str, optional
        Links given friction 1.0, so that their contacts have the object's
        coefficient (Bullet multiplies the two); the finger joints' links when
        None.
    coupling : (float, float), optional
        Force and erp of the finger coupling (:meth:`couple_fingers`); None: no coupling.
    logger : logging.Logger, optional

    Attributes
    ----------
    cid : int
    robot : int
        Body id of the arm.
    arm_joints, finger_joints : list of int
        PyBullet joint indices in the embodiment's order.
    joint_names : tuple of str
        Arm joints then finger joints.

    Raises
    ------
    ConfigError
        The URDF lacks a named joint or link.
    SimulationError
        PyBullet could not start or load the robot.
    """

    def __init__(self, arm: ArmSetup, scene: SceneRandomization, ee_link: str, finger_joints: Sequence[str],
                 time_step: float, object_friction: float, finger_force: float,
                 friction_links: Optional[Sequence[str]] = None, coupling: Optional[Tuple[float, float]] = None,
                 logger: Optional[logging.Logger] = None):
        self.arm, self.scene, self.ee_link = arm, scene, ee_link
        self.urdf = resolve_data_uri(robot_urdf(arm))
        self.finger_names = tuple(finger_joints)
        self.time_step, self.object_friction = float(time_step), float(object_friction)
        self.finger_force = float(finger_force)
        self.friction_links, self.coupling = friction_links, coupling
        self.log = logger or logging.getLogger(__name__)
        self.obj, self.asset = -1, None
        self.distractors: List[int] = []
        self.steps = 0
        try:
            self._start_server("aa_arm_world_")
            self._build()
        except Exception:
            self.close()
            raise

    def _build(self) -> None:
        """An empty world with the robot and the table, as after construction."""
        arm, cid = self.arm, self.cid
        p.resetSimulation(physicsClientId=cid)
        self.obj, self.asset, self.distractors = -1, None, []
        self._shapes = ShapeCache(cid, self._tmp, self.log)
        p.setTimeStep(self.time_step, physicsClientId=cid)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
        urdf = self.urdf
        robot = p.loadURDF(str(urdf), basePosition=list(arm.base_position), baseOrientation=list(arm.base_quat),
                           useFixedBase=True, physicsClientId=cid)
        if robot < 0:
            raise SimulationError(f"PyBullet could not load the arm {urdf}")
        self.robot = robot
        joints, links = {}, {}
        for j in range(p.getNumJoints(robot, physicsClientId=cid)):
            info = p.getJointInfo(robot, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        names = tuple(arm.arm_joints) + self.finger_names
        missing = [n for n in names if n not in joints]
        if missing:
            raise ConfigError(f"{urdf}: no joints {missing}")
        unknown = [k for k in (self.ee_link, *(self.friction_links or ())) if k not in links]
        if unknown:
            raise ConfigError(f"{urdf}: no links {unknown}")
        self.ee = links[self.ee_link]
        self.link_names = {j: name for name, j in links.items()}
        self.arm_joints = [joints[n] for n in arm.arm_joints]
        self.finger_joints = [joints[n] for n in self.finger_names]
        self.joint_names = names
        self._all = self.arm_joints + self.finger_joints
        self.effort = np.array([p.getJointInfo(robot, j, physicsClientId=cid)[10] for j in self.arm_joints])
        self._finger_speed = [p.getJointInfo(robot, j, physicsClientId=cid)[11] for j in self.finger_joints]
        grip = self.finger_joints if self.friction_links is None else [links[k] for k in self.friction_links]
        for link in grip:
            p.changeDynamics(robot, link, lateralFriction=1.0, physicsClientId=cid)
        self._gears: List[int] = []
        # NaN until reset_robot: zeros would read as real targets
        self._commands = np.full(len(self._all), np.nan)

        s = self.scene
        half = np.asarray(s.table_size) / 2.0
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
        self.table = p.createMultiBody(0.0, shape, -1, [s.table_center[0], s.table_center[1], -half[2]],
                                       physicsClientId=cid)
        p.changeDynamics(self.table, -1, lateralFriction=TABLE_FRICTION, physicsClientId=cid)

    def require_open(self) -> None:
        if self.cid < 0:
            raise SimulationError("the arm world is closed")

    # -- scene ---------------------------------------------------------------

    def set_scene(self, asset: Asset, position, quat, mass_scale: float, boxes: Sequence[Box]) -> None:
        """Reset the world to the robot, the table, ``asset`` at ``position, quat`` at rest, and ``boxes``.

        Raises
        ------
        AssetError
            No usable collision part or a non-positive mass.
        SimulationError
            PyBullet refused a body.
        """
        self.require_open()
        cid = self.cid
        # a fresh world per scene: an episode's physics never depends on what ran before it
        self._build()
        shape, com, moments, axes = self._shapes.get(asset)
        mass = float(asset.mass) * float(mass_scale)
        body = p.createMultiBody(baseMass=mass, baseCollisionShapeIndex=shape, baseVisualShapeIndex=-1,
                                 basePosition=[0.0, 0.0, 0.0], baseOrientation=list(_IDENTITY),
                                 baseInertialFramePosition=com.tolist(),
                                 baseInertialFrameOrientation=matrix_to_quat(axes).tolist(), physicsClientId=cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not create the body of asset {asset.asset_id}")
        p.changeDynamics(body, -1, lateralFriction=self.object_friction,
                         localInertiaDiagonal=(moments * mass_scale).tolist(), physicsClientId=cid)
        self.obj, self.asset = body, asset
        dyn = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        # the base pose PyBullet reports is the inertial frame's; the asset frame is the link frame
        self._com_in_link = (np.asarray(dyn[3], dtype=float), np.asarray(dyn[4], dtype=float))
        self._link_in_com = invert(*self._com_in_link)
        self.place_object(position, quat)
        for b in boxes:
            half = (np.asarray(b.size) / 2.0).tolist()
            shape_b = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            mass_b = DISTRACTOR_DENSITY * float(np.prod(b.size))
            body_b = p.createMultiBody(mass_b, shape_b, -1, list(b.position), list(b.quat), physicsClientId=cid)
            if body_b < 0:
                raise SimulationError("PyBullet could not create a distractor")
            self.distractors.append(body_b)

    def place_object(self, position, quat) -> None:
        com_pos, com_quat = compose(position, quat, *self._com_in_link)
        p.resetBasePositionAndOrientation(self.obj, com_pos.tolist(), com_quat.tolist(), physicsClientId=self.cid)
        p.resetBaseVelocity(self.obj, [0.0] * 3, [0.0] * 3, physicsClientId=self.cid)

    def object_pose(self) -> Tuple[np.ndarray, np.ndarray]:
        """World pose of the object's asset frame."""
        pos, orn = p.getBasePositionAndOrientation(self.obj, physicsClientId=self.cid)
        return compose(pos, orn, *self._link_in_com)

    def box_poses(self) -> List[Tuple[np.ndarray, np.ndarray]]:
        return [tuple(np.asarray(x) for x in p.getBasePositionAndOrientation(b, physicsClientId=self.cid))
                for b in self.distractors]

    # -- robot ---------------------------------------------------------------

    def reset_robot(self, q, finger) -> None:
        """Teleport the arm to ``q`` at rest with the fingers at ``finger`` (only between episodes).

        ``finger``: one value for every finger joint, or one each.
        """
        self.uncouple_fingers()
        for j, v in zip(self.arm_joints, q):
            p.resetJointState(self.robot, j, float(v), 0.0, physicsClientId=self.cid)
        for f, v in zip(self.finger_joints, self._per_finger(finger)):
            p.resetJointState(self.robot, f, float(v), 0.0, physicsClientId=self.cid)
        self._command(np.asarray(q, dtype=float), np.zeros(len(self.arm_joints)))
        self.drive_fingers(finger)

    def _per_finger(self, value) -> np.ndarray:
        return np.broadcast_to(np.asarray(value, dtype=float), (len(self.finger_joints),))

    def _command(self, q, dq) -> None:
        arm = self.arm
        n = len(self.arm_joints)
        self._commands[:n] = np.asarray(q, dtype=float)
        p.setJointMotorControlArray(self.robot, self.arm_joints, p.POSITION_CONTROL,
                                    targetPositions=list(map(float, q)), targetVelocities=list(map(float, dq)),
                                    forces=self.effort.tolist(), positionGains=[arm.position_gain] * n,
                                    velocityGains=[arm.velocity_gain] * n, physicsClientId=self.cid)

    def drive_fingers(self, target, force: Optional[float] = None, max_velocity: Optional[float] = 0.1) -> None:
        """Position targets for the finger joints: one for all or one each.

        ``max_velocity`` None: each joint's URDF velocity limit. (Leaving the
        argument out would not do: the motor keeps the last speed it was given.)
        """
        force = self.finger_force if force is None else force
        targets = self._per_finger(target)
        self._commands[len(self.arm_joints):] = targets
        speeds = self._finger_speed if max_velocity is None else [max_velocity] * len(targets)
        for f, t, v in zip(self.finger_joints, targets, speeds):
            p.setJointMotorControl2(self.robot, f, p.POSITION_CONTROL, targetPosition=float(t), force=force,
                                    maxVelocity=float(v), physicsClientId=self.cid)

    def couple_fingers(self) -> None:
        """Tie the fingers together (PyBullet ignores the URDF mimic; see FloatingHand.couple_fingers)."""
        if self.coupling is None:
            raise SimulationError("this arm world has no finger coupling")
        force, erp = self.coupling
        q = [p.getJointState(self.robot, f, physicsClientId=self.cid)[0] for f in self.finger_joints]
        for f, qf in zip(self.finger_joints[1:], q[1:]):
            gear = p.createConstraint(self.robot, self.finger_joints[0], self.robot, f, p.JOINT_GEAR,
                                      [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)
            p.changeConstraint(gear, gearRatio=-1.0, erp=erp, relativePositionTarget=q[0] - qf,
                               maxForce=force, physicsClientId=self.cid)
            self._gears.append(gear)

    def uncouple_fingers(self) -> None:
        for gear in reversed(self._gears):
            p.removeConstraint(gear, physicsClientId=self.cid)
        self._gears.clear()

    def joint_positions(self) -> np.ndarray:
        """(n_arm + n_finger,) measured positions, ``joint_names`` order."""
        return np.array([s[0] for s in p.getJointStates(self.robot, self._all, physicsClientId=self.cid)])

    def joint_commands(self) -> np.ndarray:
        """(n_arm + n_finger,) position targets last sent to the controllers, ``joint_names`` order.

        What the arm was asked to do, beside what it did (:meth:`joint_positions`).
        Every finger has the target :meth:`drive_fingers` last sent it; NaN
        before :meth:`reset_robot`.
        """
        return self._commands.copy()

    def arm_q(self) -> np.ndarray:
        return self.joint_positions()[:len(self.arm_joints)]

    def _touching(self) -> set:
        return {pt[3] for pt in p.getClosestPoints(self.robot, self.obj, CONTACT_TOL, physicsClientId=self.cid)}

    def finger_contacts(self) -> int:
        """Fingers within contact tolerance of the object."""
        links = self._touching()
        return sum(f in links for f in self.finger_joints)

    def touching_links(self) -> Tuple[str, ...]:
        """Names of the robot links within contact tolerance of the object, sorted."""
        return tuple(sorted(self.link_names.get(j, "") for j in self._touching()))

    def step(self, n: int = 1, recorder=None) -> None:
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self.cid)
            self.steps += 1
            if recorder is not None:
                recorder(self)

    def follow(self, positions: np.ndarray, velocities: np.ndarray, recorder=None,
               fingers: Optional[np.ndarray] = None) -> None:
        """Track a timed trajectory sampled at the time step.

        The targets are sent one sample per step; after the last one the arm
        gets as many extra steps as it needs (up to 0.5 s) to settle on it.
        ``fingers``, (k, n_finger) with one row per sample, moves the finger
        targets along (at the URDF speed limits, the default force).
        """
        for k, (q, dq) in enumerate(zip(positions, velocities)):
            self._command(q, dq)
            if fingers is not None:
                self.drive_fingers(fingers[k], max_velocity=None)
            self.step(recorder=recorder)
        goal = positions[-1]
        zero = np.zeros_like(goal)
        for _ in range(int(0.5 / self.time_step)):
            if float(np.max(np.abs(self.arm_q() - goal))) < 2e-3:
                break
            self._command(goal, zero)
            self.step(recorder=recorder)

