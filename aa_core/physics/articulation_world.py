"""A floating parallel-jaw gripper opening and closing the parts of an articulated URDF in PyBullet.

The articulated body is built from the articulation alone (the asset's
collision pieces by link and its movable joints; :func:`body_urdf`), with a
fixed base at the asset frame: one PyBullet link per movable joint, holding
every piece that joint moves and no deeper joint does, so links joined by
fixed joints are one body, as they move as one. Its links get mass
properties from their collision geometry at
:attr:`ArticulationProtocol.density`, each piece solid up to a wall of
:data:`SHELL` and hollow beyond (generated furniture often carries a
placeholder mass and a unit inertia, which would make a door weigh like a
flywheel; a solid 7 cm refrigerator door would weigh 44 kg), and each
movable joint is free but not frictionless: a velocity motor at zero
target with ``joint_friction`` as its force stands in for Coulomb friction,
and PyBullet's joint damping for viscous losses (a frictionless door swings
on at a touch and passes any push).

A trial (:meth:`ArticulationWorld.run`): the hand, fingers open, at
``pregrasp_distance`` behind the contact pose; it approaches over
``approach_steps``, closes its fingers over ``close_steps`` (or, for a push,
keeps them closed from the start), then its carrier follows the waypoints
over ``motion_steps`` with at most ``pull_force`` newtons, and the world
settles for ``settle_steps``. Gravity is on throughout; the gripper's carrier
holds it up. It passes when the joint moved at least ``pass_fraction`` of the
commanded change in the commanded direction and, for a grasp, the fingers
still touch a moving link.
"""
from __future__ import annotations

import logging
import pathlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, Optional, Sequence

import numpy as np
import pybullet as p
import trimesh

from aa_core.assets.articulation import Articulation, JointModel
from aa_core.embodiment import Embodiment
from aa_core.errors import SimulationError
from aa_core.physics.articulation_protocol import ArticulationProtocol
from aa_core.physics.hand_world import GRAVITY, HandWorld, convex_inertia
from aa_core.se3 import matrix_to_quat

PARK = (0.0, 0.0, -5.0)
# a joint held by a motor this strong does not move under a hand
LOCK_FORCE = 1.0e5
# m of wall: a piece holds at most its surface area times this of material
SHELL = 0.01
# m the hand may start inside the articulated body
PENETRATION_TOL = 0.005
# m the hand may sink into the body while it pulls or pushes (a finger driven through a board)
PENETRATION_MOTION_TOL = 0.01
FAILURES = ("penetration_at_start", "penetration", "contact_lost", "not_reached")


@dataclass(frozen=True)
class ArticulationVerdict:
    passed: bool
    failure_reason: str
    q_final: float
    progress: float         # (q_T - start) / (q* - start): 1 reached the target, < 0 went the other way
    contact_kept: bool
    steps: int
    max_force: float = 0.0  # N, largest force of the gripper's carrier while following the waypoints


def _body_of(art: Articulation) -> Dict[str, str]:
    """Link name -> the movable joint whose body it rides on ("" for the fixed base)."""
    out: Dict[str, str] = {}
    # the deepest joint wins: a drawer inside a door rides on the drawer's joint
    for j in sorted(art.joints, key=lambda j: -len(j.moving)):
        for link in j.moving:
            out[link] = j.name
    return out


def body_urdf(art: Articulation, density: float, folder: pathlib.Path) -> str:
    """A URDF of ``art``'s bodies (module docstring), its piece meshes written to ``folder``.

    Every body's frame sits at its joint's pivot with the asset frame's
    orientation (the base's at the asset origin), and every joint's zero is
    the initial state ``q0``: PyBullet's joint position is ``q - q0``.
    """
    body_of = _body_of(art)
    bodies = {"": "base"} | {j.name: f"body_{k}" for k, j in enumerate(art.joints)}
    origin = {"": np.zeros(3)} | {j.name: np.asarray(j.pivot, float) for j in art.joints}
    root = ET.Element("robot", name=art.name or "articulated")
    links = {key: ET.SubElement(root, "link", name=name) for key, name in bodies.items()}
    pieces: Dict[str, list] = {key: [] for key in bodies}
    for k, pc in enumerate(art.pieces):
        key = body_of.get(pc.link, "")
        mesh = trimesh.Trimesh(pc.mesh.vertices - origin[key], pc.mesh.faces, process=False).convex_hull
        path = folder / f"piece_{k}.obj"
        mesh.export(path)
        collision = ET.SubElement(links[key], "collision", name=pc.name)
        ET.SubElement(ET.SubElement(collision, "geometry"), "mesh", filename=str(path))
        pieces[key].append(mesh)
    for key, own in pieces.items():
        if own:
            _inertial(links[key], own, density)
    for j in art.joints:
        parent = body_of.get(j.parent, "")
        joint = ET.SubElement(root, "joint", name=j.name, type=j.type)
        ET.SubElement(joint, "parent", link=bodies[parent])
        ET.SubElement(joint, "child", link=bodies[j.name])
        ET.SubElement(joint, "origin", xyz=" ".join(map(repr, map(float, origin[j.name] - origin[parent]))),
                      rpy="0 0 0")
        ET.SubElement(joint, "axis", xyz=" ".join(map(repr, map(float, j.axis))))
        ET.SubElement(joint, "limit", lower=repr(j.lower - j.q0), upper=repr(j.upper - j.q0), effort="1000",
                      velocity="10")
    # PyBullet's URDF reader fails on very long lines (a 30 kB one-line file of 200 pieces)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def _inertial(link: ET.Element, pieces: Sequence[trimesh.Trimesh], density: float) -> None:
    volume = sum(max(float(pc.volume), 0.0) for pc in pieces)
    # a thick piece is a hollow shell (a refrigerator door, an oven front), a thin one a solid board
    material = sum(min(max(float(pc.volume), 0.0), float(pc.area) * SHELL) for pc in pieces)
    mass = max(density * material, 1e-3)
    com = (sum(pc.volume * np.asarray(pc.center_mass) for pc in pieces) / volume if volume > 1e-12
           else np.mean(np.vstack([pc.vertices for pc in pieces]), axis=0))
    moments, axes = convex_inertia(pieces, mass, com)
    rpy = trimesh.transformations.euler_from_matrix(axes, "sxyz")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(map(repr, map(float, com))),
                  rpy=" ".join(map(repr, map(float, rpy))))
    ET.SubElement(inertial, "mass", value=repr(float(mass)))
    ET.SubElement(inertial, "inertia", ixx=repr(float(moments[0])), iyy=repr(float(moments[1])),
                  izz=repr(float(moments[2])), ixy="0", ixz="0", iyz="0")


class ArticulatedBody:
    """``art`` built in PyBullet client ``cid`` (:func:`body_urdf`), its base fixed at ``position, quat``.

    Every link has the protocol's lateral friction, every movable joint its
    damping and, through a velocity motor at zero target, its friction.
    """

    def __init__(self, cid: int, art: Articulation, protocol: ArticulationProtocol, folder: pathlib.Path,
                 position=(0.0, 0.0, 0.0), quat=(0.0, 0.0, 0.0, 1.0)):
        self.cid, self.art, self.protocol = cid, art, protocol
        urdf = folder / "body.urdf"
        urdf.write_text(body_urdf(art, protocol.density, folder))
        self.body = p.loadURDF(str(urdf), basePosition=list(position), baseOrientation=list(quat), useFixedBase=True,
                               physicsClientId=cid)
        if self.body < 0:
            raise SimulationError(f"PyBullet could not build the articulated body of {art.name}")
        body = self.body
        infos = [p.getJointInfo(body, i, physicsClientId=cid) for i in range(p.getNumJoints(body, physicsClientId=cid))]
        self.joint_index = {info[1].decode(): i for i, info in enumerate(infos)}
        # a PyBullet link's index is that of the joint it is the child of; an asset link, that of its body
        body_of = _body_of(art)
        self.link_index = {link: (self.joint_index[body_of[link]] if link in body_of else -1)
                           for link in {pc.link for pc in art.pieces}}
        for link in [-1, *self.joint_index.values()]:
            p.changeDynamics(body, link, lateralFriction=protocol.lateral_friction, physicsClientId=cid)
        self._nominal = {i: p.getDynamicsInfo(body, i, physicsClientId=cid)[:3:2]
                         for i in self.joint_index.values()}
        self.load = 1.0
        self.set_load(1.0)

    def set_load(self, scale: float) -> None:
        """Every moving link ``scale`` times as heavy (mass and inertia), joint friction and damping ``scale``
        times the protocol's; the joints reset (the margin re-test of a passing trial)."""
        self.load = float(scale)
        for i, (mass, inertia) in self._nominal.items():
            p.changeDynamics(self.body, i, mass=mass * scale, localInertiaDiagonal=[x * scale for x in inertia],
                             jointDamping=self.protocol.joint_damping * scale, physicsClientId=self.cid)
        self.reset_joints()

    def reset_joints(self, locked: Sequence[str] = (), start: Optional[Dict[str, float]] = None) -> None:
        """Every movable joint at its ``q0`` (or ``start``'s value), at rest, with friction; ``locked`` ones held."""
        start = start or {}
        for j in self.art.joints:
            i = self.joint_index[j.name]
            p.resetJointState(self.body, i, start.get(j.name, j.q0) - j.q0, 0.0, physicsClientId=self.cid)
            force = LOCK_FORCE if j.name in locked else self.protocol.joint_friction * self.load
            p.setJointMotorControl2(self.body, i, p.VELOCITY_CONTROL, targetVelocity=0.0, force=force,
                                    physicsClientId=self.cid)

    def q(self, joint: str) -> float:
        """The joint's position in the asset's own terms (PyBullet's is ``q - q0``)."""
        return float(p.getJointState(self.body, self.joint_index[joint], physicsClientId=self.cid)[0]) + \
            self.art.joint(joint).q0

    def remove(self) -> None:
        p.removeBody(self.body, physicsClientId=self.cid)


class ArticulationWorld(HandWorld):
    """One floating gripper of ``emb`` and one articulated body (:meth:`set_articulation`).

    ``emb.validation`` gives the hand's friction, time step and open fingers (the articulation
    skill's view passes ``protocol`` there too).
    """

    def __init__(self, emb: Embodiment, protocol: ArticulationProtocol, logger: logging.Logger):
        super().__init__(emb, [PARK], logger)
        self.protocol = protocol
        self.hand = self.hands[0]
        self.body, self.art, self.articulated = -1, None, None
        self.joint_index: Dict[str, int] = {}
        self.link_index: Dict[str, int] = {}
        self._count = 0

    def set_articulation(self, art: Articulation) -> None:
        """Load ``art`` (replacing the current one) with computed masses and joint friction."""
        self.require_open()
        if self.articulated is not None:
            self.articulated.remove()
            self.body, self.art, self.articulated = -1, None, None
        self._count += 1
        folder = self._tmp / f"articulation_{self._count}"
        folder.mkdir()
        self.articulated = ArticulatedBody(self.cid, art, self.protocol, folder)
        self.body, self.art = self.articulated.body, art
        self.joint_index, self.link_index = self.articulated.joint_index, self.articulated.link_index
        self.reset_joints()

    def reset_joints(self, locked: Sequence[str] = (), start: Optional[Dict[str, float]] = None) -> None:
        """Every movable joint at its ``q0`` (or ``start``'s value), at rest, with friction; ``locked`` ones held."""
        self.articulated.reset_joints(locked, start)

    def q(self, joint: str) -> float:
        return self.articulated.q(joint)

    def run(self, joint: JointModel, target: float, contact: np.ndarray, waypoints: Sequence[np.ndarray],
            grasp: bool = True, locked: Sequence[str] = (), start: Optional[float] = None,
            approach_distance: Optional[float] = None) -> ArticulationVerdict:
        """One trial (module docstring): ``contact`` and ``waypoints`` are (4, 4) ee_link poses, asset frame.

        ``target`` is the joint position the waypoints are meant to reach from
        ``start`` (default ``q0``; a closing trial starts with the part open);
        the approach starts ``approach_distance`` back from the contact
        (default the protocol's ``pregrasp_distance``).
        """
        self.require_open()
        if self.body < 0:
            raise SimulationError("no articulated body loaded")
        pr, g, hand = self.protocol, self._g, self.hand
        start = joint.q0 if start is None else float(start)
        self.reset_joints(locked, {joint.name: start})
        self.set_step(GRAVITY)
        approach = contact[:3, :3] @ np.asarray(g.approach_axis, float)
        pre = contact.copy()
        pre[:3, 3] -= (pr.pregrasp_distance if approach_distance is None else approach_distance) * approach
        opening = self._v.finger_open
        hand.place(pre[:3, 3], matrix_to_quat(pre[:3, :3]), opening if grasp else 0.0)
        hand.move_target(pre[:3, 3], matrix_to_quat(pre[:3, :3]))
        hand.drive_fingers(opening if grasp else 0.0, 1.0)
        steps = 0
        if hand.penetration(self.body) < -PENETRATION_TOL:
            return self._verdict(joint, start, target, False, "penetration_at_start", False, steps)
        for k in range(1, pr.approach_steps + 1):
            s = k / pr.approach_steps
            hand.move_target(pre[:3, 3] + s * (contact[:3, 3] - pre[:3, 3]), matrix_to_quat(contact[:3, :3]))
            self.step()
        steps += pr.approach_steps
        if grasp:
            # closed in half the closing steps, as the lift protocol's fingers close
            hand.drive_fingers(0.0, opening / (0.5 * pr.close_steps * self._v.time_step))
            for _ in range(pr.close_steps):
                self.step()
            steps += pr.close_steps
        path = [contact, *waypoints]
        max_force = 0.0
        for k in range(1, pr.motion_steps + 1):
            x = k / pr.motion_steps * (len(path) - 1)
            i = min(int(x), len(path) - 2)
            s = x - i
            a, b = path[i], path[i + 1]
            pos = (1 - s) * a[:3, 3] + s * b[:3, 3]
            quat = matrix_to_quat(b[:3, :3] if s > 0.5 else a[:3, :3])
            hand.move_target(pos, quat, max_force=pr.pull_force)
            self.step()
            max_force = max(max_force, float(np.linalg.norm(
                p.getConstraintState(hand.constraint, physicsClientId=self.cid)[:3])))
        sunk = hand.penetration(self.body) < -PENETRATION_MOTION_TOL
        for _ in range(pr.settle_steps):
            self.step()
        steps += pr.motion_steps + pr.settle_steps
        if sunk:
            return self._verdict(joint, start, target, True, "penetration", False, steps, grasp, max_force)
        moving = {self.link_index[name] for name in joint.moving if name in self.link_index}
        kept = any(pt[4] in moving and pt[3] in hand.fingers
                   for pt in p.getClosestPoints(hand.body, self.body, 0.002, physicsClientId=self.cid))
        return self._verdict(joint, start, target, True, "", kept, steps, grasp, max_force)

    def held_step_rate(self, joint: JointModel, contact: np.ndarray, seconds: float) -> float:
        """Raw steps/s with the fingers closed on the part at ``contact`` (the bench's bound)."""
        self.reset_joints()
        self.set_step(GRAVITY)
        quat = matrix_to_quat(contact[:3, :3])
        self.hand.place(contact[:3, 3], quat, self._v.finger_open)
        self.hand.move_target(contact[:3, 3], quat)
        self.hand.drive_fingers(0.0, self._v.finger_open / (0.5 * self.protocol.close_steps * self._v.time_step))
        for _ in range(self.protocol.close_steps):
            self.step()
        try:
            return self.steps_per_second(seconds)
        finally:
            self.hand.to_park(0.0)

    def _verdict(self, joint, start, target, ran, reason, kept, steps, grasp=True,
                 max_force=0.0) -> ArticulationVerdict:
        q = self.q(joint.name)
        wanted = target - start
        progress = (q - start) / wanted if abs(wanted) > 1e-12 else 0.0
        if ran and not reason:
            if progress < self.protocol.pass_fraction:
                reason = "not_reached"
            elif grasp and not kept:
                reason = "contact_lost"
        self.hand.to_park(0.0)
        return ArticulationVerdict(passed=not reason, failure_reason=reason, q_final=q, progress=float(progress),
                                   contact_kept=bool(kept), steps=steps, max_force=max_force)
