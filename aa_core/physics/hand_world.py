"""The PyBullet world both floating-gripper protocols run in: hands, object, resets.

A :class:`HandWorld` is one PyBullet DIRECT client holding one or more copies of
the embodiment's hand (the URDF subtree rooted at ``emb.gripper.ee_link``,
without the arm) and one free rigid body made of the asset's convex collision
parts, placed with its asset frame at the world origin, so poses given in the
asset frame are world poses. Each hand is a :class:`FloatingHand`, held by a
world-fixed constraint whose target frame is moved each step: the hand follows
a prescribed path but its contacts with the object are solved as forces, not
teleports. :mod:`aa_core.skills.grasp.protocol` (one hand) and
:mod:`aa_core.skills.bi_grasp.protocol` (two) run their protocols in it.
"""
from __future__ import annotations

import itertools
import logging
import os
import pathlib
import shutil
import tempfile
import time
import weakref
import xml.etree.ElementTree as ET
from collections import OrderedDict
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p
import trimesh

from aa_core.embodiment import Embodiment, resolve_data_uri
from aa_core.errors import AssetError, ConfigError, SimulationError
from aa_core.physics.gripper_collision import GripperModel, load_gripper_model
from aa_core.schema import Asset
from aa_core.se3 import compose, invert, matrix_to_quat

GRAVITY = -9.81
# Deeper than this (m) at the pre-grasp or the open grasp pose is a collision,
# not contact noise (PyBullet convex hulls carry a ~1 mm margin).
PENETRATION_TOL = 0.002
# The hand may brush the free-floating object on the way in; beyond this the
# approach itself has pushed it and the grasp is not the one that was asked for.
APPROACH_MOVE_TOL = 0.005          # m
APPROACH_TURN_TOL = np.deg2rad(5.0)  # rad
# A finger within this distance (m) of the object counts as touching it.
CONTACT_TOL = 0.001
# Constraint force (N) holding the hand on its path: far above any finger or
# contact force in the protocol, so the hand is not pushed around by the object.
HAND_CONSTRAINT_FORCE = 5000.0
# Error reduction of non-contact constraints (the hand constraint); see HandWorld.
HAND_ERP = 0.8
# The gear constraints standing in for the URDF <mimic> of a finger linkage:
# the real linkage is a rigid closed chain, so the coupling is far stronger
# than any pad load (the xArm gripper's 30 N on a 5.5 cm lever is 1.7 N m).
MIMIC_FORCE = 1000.0
MIMIC_ERP = 0.8
# Fingers reach the closed target in this fraction of close_steps at most, so
# even a thin part is squeezed (not still being approached) when closing ends.
CLOSE_SPEED_FRACTION = 0.75
# How often (steps) the protocols look for an early exit.
CHECK_EVERY = 10
# Peak acceleration of the minimum-jerk profile is this times distance / duration^2.
MIN_JERK_PEAK_ACC = 10.0 / np.sqrt(3.0)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)
_MESH_FILES = itertools.count()
# PyBullet's createCollisionShapeArray keeps the first 16 children of a compound and drops the rest
# without a word; an asset with more pieces is built from a URDF, whose reader has no such limit
MAX_COMPOUND_PIECES = 16


# ----------------------------------------------------------------------------
# URDF subtree extraction


def _resolve_mesh_filename(filename: str, urdf_dir: pathlib.Path) -> pathlib.Path:
    """Absolute path of a URDF mesh reference.

    ``package://rest`` is tried relative to the URDF's folder (the pybullet_data
    convention) and, ROS style, as ``<pkg>/<path>`` with ``<pkg>`` one of the
    URDF folder's ancestors.

    Raises
    ------
    ConfigError
        No candidate file exists.
    """
    if filename.startswith("file://"):
        candidates = [pathlib.Path(filename[len("file://"):])]
    elif filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, tail = rest.partition("/")
        candidates = [urdf_dir / rest]
        for ancestor in (urdf_dir, *urdf_dir.parents):
            if ancestor.name == pkg and tail:
                candidates.append(ancestor / tail)
            candidates.append(ancestor / rest)
    else:
        path = pathlib.Path(filename)
        candidates = [path if path.is_absolute() else urdf_dir / path]
    for cand in candidates:
        if cand.is_file():
            return cand.resolve()
    raise ConfigError(f"mesh {filename!r} referenced by the URDF in {urdf_dir} not found "
                      f"(tried {', '.join(str(c) for c in candidates[:4])})")


def extract_urdf_subtree(urdf_path: pathlib.Path, root_link: str, keep_visual: bool = False) -> str:
    """URDF text of the kinematic subtree rooted at ``root_link``.

    The subtree's links and joints are copied unchanged except that mesh
    filenames become absolute paths and, unless ``keep_visual``, visual
    elements are dropped (nothing is rendered in DIRECT mode). Materials that
    kept visuals reference by name but that were defined inside dropped links
    are re-declared at the top level.

    Parameters
    ----------
    urdf_path : pathlib.Path
        The full robot URDF.
    root_link : str
        Name of the link that becomes the new root (its parent joint is dropped).
    keep_visual : bool
        Keep ``<visual>`` elements.

    Returns
    -------
    str
        The new URDF document.

    Raises
    ------
    ConfigError
        Unreadable URDF, unknown ``root_link`` or a missing mesh file.
    """
    urdf_path = pathlib.Path(urdf_path)
    try:
        robot = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"cannot read URDF {urdf_path}: {exc}") from exc
    links = {el.get("name"): el for el in robot.findall("link")}
    if root_link not in links:
        raise ConfigError(f"{urdf_path}: no link {root_link!r} (links: {', '.join(sorted(links))})")
    children: Dict[str, List[ET.Element]] = {}
    for joint in robot.findall("joint"):
        parent = joint.find("parent")
        if parent is not None:
            children.setdefault(parent.get("link"), []).append(joint)

    kept_links, kept_joints, queue = [], [], [root_link]
    while queue:
        name = queue.pop(0)
        if name not in links:
            raise ConfigError(f"{urdf_path}: joint references unknown link {name!r}")
        kept_links.append(links[name])
        for joint in children.get(name, ()):
            kept_joints.append(joint)
            queue.append(joint.find("child").get("link"))

    urdf_dir = urdf_path.resolve().parent
    new = ET.Element("robot", {"name": f"{robot.get('name', 'robot')}_{root_link}"})
    defined = {m.get("name"): m for m in robot.iter("material") if len(m)}
    declared = set()
    for mat in robot.findall("material"):
        new.append(_copy(mat))
        declared.add(mat.get("name"))
    body = []
    for el in kept_links + kept_joints:
        el = _copy(el)
        if not keep_visual:
            for vis in el.findall("visual"):
                el.remove(vis)
        for mesh in el.iter("mesh"):
            if mesh.get("filename"):
                mesh.set("filename", str(_resolve_mesh_filename(mesh.get("filename"), urdf_dir)))
        for section in el.findall("visual"):
            for mat in section.findall("material"):
                name = mat.get("name")
                if not len(mat) and name in defined and name not in declared:
                    new.append(_copy(defined[name]))
                    declared.add(name)
        body.append(el)
    new.extend(body)
    return ET.tostring(new, encoding="unicode")


def _copy(el: ET.Element) -> ET.Element:
    return ET.fromstring(ET.tostring(el))


# ----------------------------------------------------------------------------
# Object geometry and inertia


def convex_pieces(asset: Asset, log: logging.Logger) -> List[trimesh.Trimesh]:
    """Convex hulls of the asset's collision parts, degenerate ones skipped."""
    hulls = []
    for i, part in enumerate(asset.collision_parts):
        v = np.asarray(part.vertices, dtype=float).reshape(-1, 3)
        if len(v) < 4 or not np.all(np.isfinite(v)):
            log.warning("asset %s: collision part %d has no usable vertices, skipped", asset.asset_id, i)
            continue
        try:
            hull = trimesh.convex.convex_hull(v)
        except MemoryError:
            raise
        except Exception as exc:  # qhull raises its own error types on flat input
            log.warning("asset %s: collision part %d is degenerate (%s), skipped", asset.asset_id, i, exc)
            continue
        hulls.append(hull)
    if not hulls:
        raise AssetError(f"asset {asset.asset_id}: no usable convex collision part")
    return hulls


def convex_inertia(pieces: Sequence[trimesh.Trimesh], mass: float,
                   center_of_mass: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
    """Inertia of a uniform-density union of convex pieces about ``center_of_mass``.

    Overlaps between pieces are counted twice, which matches how the physics
    engine treats a compound of hulls. Pieces without volume (flat) fall back
    to a box over the bounds of all pieces.

    Parameters
    ----------
    pieces : sequence of trimesh.Trimesh
        Closed convex pieces in the asset frame.
    mass : float
        Total mass (kg).
    center_of_mass : (3,) float
        Point the tensor is taken about, asset frame.

    Returns
    -------
    moments : (3,) float
        Principal moments (kg m^2).
    axes : (3, 3) float
        Columns are the principal axes in the asset frame (a rotation).
    """
    com = np.asarray(center_of_mass, dtype=float)
    volumes = np.array([max(float(pc.volume), 0.0) for pc in pieces])
    total = float(volumes.sum())
    if total > 1e-12:
        rho = mass / total
        tensor = np.zeros((3, 3))
        for pc, vol in zip(pieces, volumes):
            if vol <= 0.0:
                continue
            r = np.asarray(pc.center_mass) - com
            # trimesh gives the tensor at unit density about the piece's centroid
            tensor += rho * (np.asarray(pc.moment_inertia) + vol * (r @ r * np.eye(3) - np.outer(r, r)))
    else:
        pts = np.vstack([pc.vertices for pc in pieces])
        ext = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-3)
        tensor = mass / 12.0 * np.diag([ext[1] ** 2 + ext[2] ** 2, ext[0] ** 2 + ext[2] ** 2,
                                        ext[0] ** 2 + ext[1] ** 2])
        r = 0.5 * (pts.max(axis=0) + pts.min(axis=0)) - com
        tensor += mass * (r @ r * np.eye(3) - np.outer(r, r))
    moments, axes = np.linalg.eigh(0.5 * (tensor + tensor.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    # an exactly zero moment (an ideal rod) would make the solver divide by zero
    moments = np.maximum(moments, 1e-9 * max(mass, 1e-6))
    return moments, axes


def write_obj(path: pathlib.Path, mesh: trimesh.Trimesh) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


class DirectWorld:
    """A PyBullet DIRECT server and a scratch folder for the files it loads.

    :meth:`_start_server` sets ``cid`` and ``_tmp``; :meth:`close` disconnects and
    deletes the folder, which also goes when the object is dropped unclosed.
    """

    cid = -1

    def _start_server(self, prefix: str) -> int:
        self.cid = -1
        self._tmp = pathlib.Path(tempfile.mkdtemp(prefix=prefix))
        # the temp folder goes even if close() is never called
        self._rm_tmp = weakref.finalize(self, shutil.rmtree, str(self._tmp), True)
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise SimulationError("cannot start a PyBullet DIRECT server")
        self.cid = cid
        return cid

    def steps_per_second(self, seconds: float = 1.0) -> float:
        """Raw ``stepSimulation`` rate (steps / s) of the world in its current state.

        The state is saved before and restored after, so a following trial is
        unaffected (it resets everything anyway).
        """
        self.require_open()
        state = p.saveState(physicsClientId=self.cid)
        n, t0 = 0, time.perf_counter()
        try:
            while True:
                for _ in range(50):
                    p.stepSimulation(physicsClientId=self.cid)
                n += 50
                elapsed = time.perf_counter() - t0
                if elapsed >= seconds:
                    return n / elapsed
        finally:
            p.restoreState(stateId=state, physicsClientId=self.cid)
            p.removeState(state, physicsClientId=self.cid)

    def require_open(self) -> None:
        if self.cid < 0:
            raise SimulationError("the simulator is closed")

    def close(self) -> None:
        """Disconnect the physics server and delete the temporary files."""
        if self.cid >= 0:
            try:
                p.disconnect(physicsClientId=self.cid)
            except p.error:  # already gone with the process shutting down
                pass
            self.cid = -1
        rm = getattr(self, "_rm_tmp", None)
        if rm is not None:
            rm()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ShapeCache:
    """Compound collision shapes of assets in one PyBullet client, least recently used evicted.

    Parameters
    ----------
    cid : int
        PyBullet client.
    tmp : pathlib.Path
        Folder for the hull OBJ files PyBullet reads (deleted right after).
    logger : logging.Logger
    size : int
        Shapes kept.
    """

    def __init__(self, cid: int, tmp: pathlib.Path, logger: logging.Logger, size: int = 16):
        self.cid, self.tmp, self.log, self.size = cid, tmp, logger, size
        self._shapes: "OrderedDict[str, tuple]" = OrderedDict()

    def get(self, asset: Asset, keep: str = ""):
        """(shape id, centre of mass (3,), principal moments (3,), principal axes (3, 3)) of ``asset``.

        ``keep`` names an asset whose shape must not be evicted (the one a
        live body uses).
        """
        key = asset.asset_id
        if key in self._shapes:
            self._shapes.move_to_end(key)
            return self._shapes[key]
        hulls = convex_pieces(asset, self.log)
        files = []
        for hull in hulls:
            # Bullet caches meshes by file name for the life of the process,
            # so a name must never be reused for different geometry (a cache's
            # id() can be, once it is gone: the counter is process-wide)
            path = self.tmp / f"part_{os.getpid()}_{next(_MESH_FILES)}.obj"
            write_obj(path, hull)
            files.append(str(path))
        try:
            shape = p.createCollisionShapeArray(
                shapeTypes=[p.GEOM_MESH] * len(files), fileNames=files,
                meshScales=[[1.0, 1.0, 1.0]] * len(files), physicsClientId=self.cid)
        finally:
            for f in files:  # read by now; only the names must stay unique
                pathlib.Path(f).unlink(missing_ok=True)
        if shape < 0:
            raise SimulationError(f"PyBullet could not build collision shapes of asset {key}")
        moments, axes = convex_inertia(hulls, float(asset.mass), asset.center_of_mass)
        entry = (shape, np.asarray(asset.center_of_mass, dtype=float), moments, axes)
        self._shapes[key] = entry
        stale = [k for k in self._shapes if k not in (key, keep)]
        for old_key in stale[:max(0, len(self._shapes) - self.size)]:
            p.removeCollisionShape(self._shapes.pop(old_key)[0], physicsClientId=self.cid)
        return entry


# ----------------------------------------------------------------------------
# Motion profile


def min_jerk(s):
    """Minimum-jerk progress in [0, 1] for normalised time ``s`` in [0, 1] (float or array)."""
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)



# ----------------------------------------------------------------------------
# The world


class FloatingHand:
    """One floating hand: its body, finger joints and the constraint that carries it.

    Finger commands and readings are openings in metres (see
    :class:`~aa_core.physics.gripper_collision.FingerKinematics`): for a
    prismatic finger the joint position itself, for a revolute linkage the
    angle that puts the pad there. Joints the URDF ties to a finger with
    ``<mimic>`` (PyBullet ignores the tag) follow it through gear constraints
    that live as long as the hand, and their own motors are off.

    Parameters
    ----------
    cid : int
        PyBullet client.
    urdf : pathlib.Path
        The extracted hand subtree.
    emb : Embodiment
    park : sequence of float
        (3,) where the hand waits between trials, far from the object and
        from every other hand, so the broadphase drops all its contact
        manifolds (and their warm-start impulses) of the last trial.
    model : GripperModel, optional
        The hand's kinematics (:func:`~aa_core.physics.gripper_collision.load_gripper_model`
        of ``emb`` when not given).

    Attributes
    ----------
    finger_joints : list of int
        Joint index of each finger joint, in ``emb.gripper.finger_joints`` order.
    fingers : list of int
        Link index of each finger's pad (the link that touches), same order;
        for the Panda the finger joints' own links.

    Raises
    ------
    SimulationError, ConfigError
        PyBullet refused the URDF, or a finger joint is not below the ee_link.
    """

    def __init__(self, cid: int, urdf: pathlib.Path, emb: Embodiment, park: Sequence[float],
                 model: Optional[GripperModel] = None):
        self.cid, self.park, self._g = cid, tuple(float(x) for x in park), emb.gripper
        model = model or load_gripper_model(emb)
        body = p.loadURDF(str(urdf), basePosition=list(self.park), useFixedBase=False, physicsClientId=cid)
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
        self.finger_joints = [joints[n] for n in self._g.finger_joints]
        kin = {f.joint: f for f in model.fingers}
        self._kin = [kin[n] for n in self._g.finger_joints]
        self.fingers = [links[k.pad_link] for k in self._kin]
        self._mimics = [(joints[m.joint], joints[m.finger], m.ratio, m.offset) for m in model.mimics]
        # links that carry collision geometry, for the AABB of the whole hand
        self.collision_links = [l for l in [-1] + sorted(links.values())
                                if p.getCollisionShapeData(body, l, physicsClientId=cid)]
        # Bullet multiplies the two bodies' friction values: the fingers get 1.0
        # so the contact coefficient is the object's, i.e. the protocol's value.
        for f in sorted({*self.finger_joints, *self.fingers, *(m[0] for m in self._mimics)}):
            p.changeDynamics(body, f, lateralFriction=1.0, physicsClientId=cid)
        for j, f, ratio, offset in self._mimics:
            # PyBullet's default velocity motor would brake the follower
            p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, force=0.0, physicsClientId=cid)
            gear = p.createConstraint(body, f, body, j, p.JOINT_GEAR, [0.0, 1.0, 0.0],
                                      [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
            # Bullet's gear row keeps q_f + gearRatio q_j at relativePositionTarget:
            # with q_j = ratio q_f + offset that is -1 / ratio and -offset / ratio
            p.changeConstraint(gear, gearRatio=-1.0 / ratio, erp=MIMIC_ERP,
                               relativePositionTarget=-offset / ratio, maxForce=MIMIC_FORCE,
                               physicsClientId=cid)
        dyn = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        # PyBullet base poses and constraint frames refer to the inertial frame,
        # grasps to the link frame: keep both transforms at hand
        self.link_in_com = invert(np.asarray(dyn[3]), np.asarray(dyn[4]))
        self.com_in_link = (np.asarray(dyn[3], dtype=float), np.asarray(dyn[4], dtype=float))
        self.constraint = p.createConstraint(
            body, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0],
            parentFramePosition=self.link_in_com[0].tolist(), childFramePosition=list(self.park),
            parentFrameOrientation=self.link_in_com[1].tolist(),
            childFrameOrientation=list(_IDENTITY), physicsClientId=cid)
        p.changeConstraint(self.constraint, maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=cid)
        # finger couplings alive on this hand, oldest first
        self._gears: List[int] = []

    def pose(self) -> Tuple[np.ndarray, np.ndarray]:
        """Link-frame pose (position, x y z w quaternion)."""
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        return compose(pos, orn, *self.link_in_com)

    def place(self, pos, quat, finger: float) -> None:
        """Teleport (link frame at ``pos, quat``) at rest with every finger at opening ``finger`` (m)."""
        com_pos, com_orn = compose(pos, quat, *self.com_in_link)
        p.resetBasePositionAndOrientation(self.body, com_pos.tolist(), com_orn.tolist(), physicsClientId=self.cid)
        p.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)
        q = {}
        for f, kin in zip(self.finger_joints, self._kin):
            q[f] = kin.position(finger)
            p.resetJointState(self.body, f, q[f], 0.0, physicsClientId=self.cid)
        for j, f, ratio, offset in self._mimics:
            p.resetJointState(self.body, j, ratio * q[f] + offset, 0.0, physicsClientId=self.cid)

    def move_target(self, pos, quat, max_force: float = HAND_CONSTRAINT_FORCE) -> None:
        p.changeConstraint(self.constraint, jointChildPivot=list(pos), jointChildFrameOrientation=list(quat),
                           maxForce=max_force, physicsClientId=self.cid)

    def drive_fingers(self, target: float, max_velocity: float, force: Optional[float] = None) -> None:
        """Drive every finger towards opening ``target`` (m) at most ``max_velocity`` (m/s), pressing ``force`` (N).

        A revolute finger gets the angle of ``target`` (clamped to its range),
        the speed in its joint's mean rate over the stroke and a constant
        torque of ``force`` times its smallest lever, so the pad presses with
        at most ``force``, as a constant-torque drive through the linkage does.
        """
        # the speed clamp is always given: PyBullet keeps an omitted one from the
        # previous command, which would make a trial depend on its predecessors
        force = self._g.finger_force if force is None else force
        for f, kin in zip(self.finger_joints, self._kin):
            p.setJointMotorControl2(self.body, f, p.POSITION_CONTROL, targetPosition=kin.position(target),
                                    force=force * kin.min_lever, maxVelocity=max_velocity * kin.mean_rate,
                                    physicsClientId=self.cid)

    def finger_positions(self) -> List[float]:
        """Finger joint positions (m for prismatic, rad for revolute fingers)."""
        return [p.getJointState(self.body, f, physicsClientId=self.cid)[0] for f in self.finger_joints]

    def gap(self) -> float:
        """Finger gap: the sum of the finger openings (m), i.e. the distance between the pads."""
        return float(sum(kin.opening(q) for kin, q in zip(self._kin, self.finger_positions())))

    def penetration(self, other: int) -> float:
        """Deepest signed distance (m) to body ``other`` at the current poses; 0 if apart."""
        pts = p.getClosestPoints(self.body, other, 0.0, physicsClientId=self.cid)
        return min((pt[8] for pt in pts), default=0.0)

    def contact_state(self, other: int) -> Tuple[List[int], float]:
        """Links within :data:`CONTACT_TOL` of body ``other``, and the deepest distance (m).

        A finger touches when its pad link (in :attr:`fingers`) is among them.
        """
        pts = p.getClosestPoints(self.body, other, CONTACT_TOL, physicsClientId=self.cid)
        return sorted({pt[3] for pt in pts}), min((pt[8] for pt in pts), default=CONTACT_TOL)

    def touching(self, other: int) -> List[int]:
        """Links within :data:`CONTACT_TOL` of body ``other``."""
        return self.contact_state(other)[0]

    def holds(self, other: int) -> bool:
        """A finger touches body ``other``."""
        links = self.touching(other)
        return any(f in links for f in self.fingers)

    def min_z(self) -> float:
        return min(p.getAABB(self.body, l, physicsClientId=self.cid)[0][2] for l in self.collision_links)

    def couple_fingers(self, force: float, erp: float) -> None:
        """Tie every finger joint to the first one, at their current offset.

        PyBullet ignores the URDF mimic. Two independently force-limited
        fingers squeezing at the same force have no stiffness as a pair, so a
        load along the closing axis slides both (and the object) until one
        hits its open limit; the real hand's fingers share one drive.
        """
        q = self.finger_positions()
        for f, qf in zip(self.finger_joints[1:], q[1:]):
            gear = p.createConstraint(self.body, self.finger_joints[0], self.body, f, p.JOINT_GEAR, [0.0, 1.0, 0.0],
                                      [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)
            # the gear row keeps q0' = qf' (ratio -1 in Bullet's q0' + ratio qf' = 0)
            p.changeConstraint(gear, gearRatio=-1.0, erp=erp, relativePositionTarget=q[0] - qf,
                               maxForce=force, physicsClientId=self.cid)
            self._gears.append(gear)

    def to_park(self, finger: float) -> None:
        """Back at the parking spot, uncoupled, fingers at ``finger``."""
        # newest first: Bullet removes a constraint by swapping it with the last
        # one, so this keeps the order of the others (and with it the solver's)
        for gear in reversed(self._gears):
            p.removeConstraint(gear, physicsClientId=self.cid)
        self._gears.clear()
        self.place(self.park, _IDENTITY, finger)
        self.move_target(self.park, _IDENTITY)


class HandWorld(DirectWorld):
    """One PyBullet DIRECT client with floating hands parked at ``parks`` and one object.

    Engine settings: the embodiment's time step; deterministicOverlappingPairs
    so that re-creating bodies does not change the pair order the solver sees;
    ``erp`` = :data:`HAND_ERP` for non-contact constraints (the hand
    constraints): at PyBullet's default 0.2 the hand trails its target by up
    to ~4 cm during the lift and reaches the grasp pose only after closing has
    begun; at 0.8 the lag is ~2 mm. Contact and friction ERP stay at their
    defaults.

    Parameters
    ----------
    emb : Embodiment
    parks : sequence of (3,) float
        One parking spot per hand.
    logger : logging.Logger

    Raises
    ------
    SimulationError, ConfigError
        The physics server or the hand model could not be set up.
    """

    def __init__(self, emb: Embodiment, parks: Sequence[Sequence[float]], logger: logging.Logger):
        self._emb, self._g, self._v = emb, emb.gripper, emb.validation
        self.log = logger
        self.obj, self.asset = -1, None
        self._urdf_count = 0
        self.obj_rest = (np.zeros(3), np.array(_IDENTITY))
        self._gravity = None
        self._non_contact = None
        try:
            cid = self._start_server("aa_hand_world_")
            self._shapes = ShapeCache(cid, self._tmp, logger)
            p.resetSimulation(physicsClientId=cid)
            p.setTimeStep(self._v.time_step, physicsClientId=cid)
            p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, erp=HAND_ERP, physicsClientId=cid)
            self.set_step(0.0, 1)
            model = load_gripper_model(emb)
            hand_urdf = self._tmp / f"{self._g.name}_{self._g.ee_link}.urdf"
            hand_urdf.write_text(extract_urdf_subtree(resolve_data_uri(self._g.urdf), self._g.ee_link))
            self.hands = [FloatingHand(cid, hand_urdf, emb, park, model) for park in parks]
        except Exception:
            self.close()
            raise

    # -- object --------------------------------------------------------------

    def set_object(self, asset: Asset) -> None:
        """Build the body of ``asset`` (replacing the current object); the same ``asset_id`` is a no-op.

        Collision shapes of recent assets are cached, so switching back is cheap.

        Raises
        ------
        AssetError
            No usable collision part or a non-positive mass.
        SimulationError
            PyBullet refused the shape or the body, or the world is closed.
        """
        self.require_open()
        if self.asset is not None and asset.asset_id == self.asset.asset_id and self.obj >= 0:
            return
        if not asset.mass > 0.0 or not np.isfinite(asset.mass):
            raise AssetError(f"asset {asset.asset_id}: mass must be > 0, got {asset.mass}")
        cid = self.cid
        if len(asset.collision_parts) > MAX_COMPOUND_PIECES:
            self._remove_object()
            body = self.urdf_body(asset, fixed=False)
            p.changeDynamics(body, -1, lateralFriction=self._v.lateral_friction, physicsClientId=cid)
        else:
            shape, com, moments, axes = self._shapes.get(asset, keep=self.asset.asset_id if self.asset else "")
            self._remove_object()
            body = p.createMultiBody(
                baseMass=float(asset.mass), baseCollisionShapeIndex=shape, baseVisualShapeIndex=-1,
                basePosition=[0.0, 0.0, 0.0], baseOrientation=list(_IDENTITY),
                baseInertialFramePosition=com.tolist(),
                baseInertialFrameOrientation=matrix_to_quat(axes).tolist(), physicsClientId=cid)
            if body < 0:
                raise SimulationError(f"PyBullet could not create the body of asset {asset.asset_id}")
            p.changeDynamics(body, -1, lateralFriction=self._v.lateral_friction,
                             localInertiaDiagonal=moments.tolist(), physicsClientId=cid)
        self.obj, self.asset = body, asset
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        self.obj_rest = (np.asarray(pos), np.asarray(orn))
        self.log.debug("object %s: %d convex parts, mass %.3f kg", asset.asset_id,
                       len(asset.collision_parts), asset.mass)

    def _remove_object(self) -> None:
        if self.obj >= 0:
            p.removeBody(self.obj, physicsClientId=self.cid)
            self.obj, self.asset = -1, None

    def urdf_body(self, asset: Asset, fixed: bool) -> int:
        """``asset`` as one rigid body at its own frame, from a URDF of its convex pieces (no piece limit)."""
        self._urdf_count += 1
        folder = self._tmp / f"body_{self._urdf_count}"
        folder.mkdir()
        hulls = convex_pieces(asset, self.log)
        root = ET.Element("robot", name="body")
        link = ET.SubElement(root, "link", name="base")
        moments, axes = convex_inertia(hulls, float(asset.mass), asset.center_of_mass)
        inertial = ET.SubElement(link, "inertial")
        rpy = trimesh.transformations.euler_from_matrix(axes, "sxyz")
        ET.SubElement(inertial, "origin", xyz=" ".join(map(repr, map(float, asset.center_of_mass))),
                      rpy=" ".join(map(repr, map(float, rpy))))
        ET.SubElement(inertial, "mass", value=repr(0.0 if fixed else float(asset.mass)))
        ET.SubElement(inertial, "inertia", ixx=repr(float(moments[0])), iyy=repr(float(moments[1])),
                      izz=repr(float(moments[2])), ixy="0", ixz="0", iyz="0")
        for k, hull in enumerate(hulls):
            path = folder / f"piece_{k}.obj"
            write_obj(path, hull)
            ET.SubElement(ET.SubElement(ET.SubElement(link, "collision"), "geometry"), "mesh", filename=str(path))
        # PyBullet's URDF reader fails on very long lines
        ET.indent(root)
        urdf = folder / "body.urdf"
        urdf.write_text(ET.tostring(root, encoding="unicode"))
        body = p.loadURDF(str(urdf), useFixedBase=fixed, flags=p.URDF_USE_INERTIA_FROM_FILE,
                          physicsClientId=self.cid)
        if body < 0:
            raise SimulationError(f"PyBullet could not build the body of asset {asset.asset_id}")
        return body

    def obj_pose(self) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(self.obj, physicsClientId=self.cid)
        return np.asarray(pos), np.asarray(orn)

    def obj_in(self, hand: FloatingHand) -> np.ndarray:
        """(3,) the object's centre of mass in ``hand``'s link frame."""
        return compose(*invert(*hand.pose()), self.obj_pose()[0], _IDENTITY)[0]

    # -- stepping ------------------------------------------------------------

    def set_step(self, gravity_z: float, non_contact_iterations: int = 1) -> None:
        """World gravity (m/s^2 along z) and PyBullet ``numNonContactInnerIterations`` from now on."""
        if gravity_z != self._gravity:
            p.setGravity(0.0, 0.0, gravity_z, physicsClientId=self.cid)
            self._gravity = gravity_z
        if non_contact_iterations != self._non_contact:
            p.setPhysicsEngineParameter(numNonContactInnerIterations=int(non_contact_iterations),
                                        physicsClientId=self.cid)
            self._non_contact = non_contact_iterations

    def step(self) -> None:
        p.stepSimulation(physicsClientId=self.cid)

    def reset(self) -> None:
        """Object at rest at its asset pose, hands parked, no contact history, no gravity."""
        self.require_open()
        if self.obj < 0:
            raise SimulationError("no object: call set_object first")
        self.set_step(0.0, 1)
        for hand in self.hands:
            hand.to_park(self._v.finger_open)
        p.resetBasePositionAndOrientation(self.obj, self.obj_rest[0].tolist(), self.obj_rest[1].tolist(),
                                          physicsClientId=self.cid)
        p.resetBaseVelocity(self.obj, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)
        # with the hands parked far away the broadphase drops the pairs and with
        # them every cached contact (and its warm-start impulse) of earlier trials
        p.performCollisionDetection(physicsClientId=self.cid)

    def dropped_for_good(self, hands: Sequence[FloatingHand], obj_close: np.ndarray,
                         hand_start: np.ndarray) -> bool:
        """True once the lifted object can no longer reach ``pass_lift``.

        That is when it is entirely below every hand, falling relative to them,
        and already farther below its close-time height relative to the hands
        than ``lift_height - pass_lift``: nothing but gravity acts on it from
        then on.
        """
        cid = self.cid
        if p.getAABB(self.obj, -1, physicsClientId=cid)[1][2] >= min(h.min_z() for h in hands):
            return False
        obj_v = p.getBaseVelocity(self.obj, physicsClientId=cid)[0][2]
        if obj_v >= min(p.getBaseVelocity(h.body, physicsClientId=cid)[0][2] for h in hands):
            return False
        obj_z = p.getBasePositionAndOrientation(self.obj, physicsClientId=cid)[0][2]
        sag = (obj_z - obj_close[2]) - (hands[0].pose()[0][2] - hand_start[2])
        return sag < -(self._v.lift_height - self._v.pass_lift)

    # -- lifecycle -----------------------------------------------------------

