"""Floating-gripper lift test (protocol ``floating_gripper_lift``) in PyBullet DIRECT.

The embodiment's hand (the URDF subtree rooted at ``emb.gripper.ee_link``,
without the arm) is held by a world-fixed constraint whose target frame is
moved each step, so the hand follows a prescribed path but its contacts with
the object are solved as forces, not teleports. The object is one free rigid
body made of the asset's convex collision parts, placed with its asset frame
at the world origin, so poses given in the asset frame are world poses.

Protocol (numbers from ``emb.validation``):

1. friction coefficient ``lateral_friction`` between object and fingers;
2. gravity off; fingers open at ``finger_open``; the hand starts at the
   pre-grasp pose, ``pregrasp_distance`` back along ``R_hand @ approach_axis``
   (an open hand overlapping the object there or at the grasp pose fails the
   trial before any step);
3. approach to the grasp pose in ``approach_steps`` steps (minimum-jerk timing
   along the straight line);
4. close both prismatic finger joints (the URDF mimic is ignored by PyBullet,
   so both are driven) with force ``finger_force`` over ``close_steps`` steps;
5. gravity on (-9.81 z), hold ``hold_steps`` steps with the fingers squeezing;
6. lift the hand ``lift_height`` in +z over ``lift_steps`` steps (minimum-jerk
   timing), gravity on;
7. pass when ``z_obj(lift end) - z_obj(close end) >= pass_lift``.
"""
from __future__ import annotations

import logging
import os
import pathlib
import shutil
import tempfile
import time
import weakref
import xml.etree.ElementTree as ET
from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p
import trimesh

from .embodiment import Embodiment, resolve_data_uri
from .errors import AssetError, ConfigError, SimulationError
from .schema import Asset
from .se3 import matrix_to_quat, quat_to_matrix

_LOG = logging.getLogger(__name__)

FAILURE_REASONS = ("penetration_at_start", "object_moved_on_approach",
                   "no_contact_after_close", "dropped", "slipped")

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
# Error reduction of non-contact constraints (the hand constraint); see _connect_and_load_hand.
HAND_ERP = 0.8
# Fingers reach the closed target in this fraction of close_steps at most, so
# even a thin part is squeezed (not still being approached) when closing ends.
CLOSE_SPEED_FRACTION = 0.75
# How often (steps) the approach and lift phases look for an early exit.
CHECK_EVERY = 10
# Where the hand waits between trials: far enough that no pair overlaps, which
# makes the broadphase drop every hand-object contact manifold.
PARK_POSITION = (0.0, 0.0, 100.0)
# Peak acceleration of the minimum-jerk profile is this times distance / duration^2.
_MIN_JERK_PEAK_ACC = 10.0 / np.sqrt(3.0)


@dataclass(frozen=True)
class GraspTrial:
    """One parallel-jaw grasp to test.

    Attributes
    ----------
    position : tuple
        (3,) ee_link position in the asset frame, metres.
    quat : tuple
        (4,) ee_link orientation x, y, z, w in the asset frame.
    width : float
        Expected opening at contact (m); informational only.
    """

    position: tuple
    quat: tuple
    width: float


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one :class:`GraspTrial`.

    Attributes
    ----------
    passed : bool
        ``lift >= pass_lift``.
    failure_reason : str
        ``""`` if passed, else one of :data:`FAILURE_REASONS`. ``"dropped"``:
        the object left the hand; ``"slipped"``: still touching the hand at the
        end but lifted less than ``pass_lift``.
    lift : float
        z of the object's centre of mass at lift end minus at close end (m);
        for a lift stopped early (object fallen clear of the hand) the value
        when stopping, which only overestimates the final one.
    slip : float
        Displacement of the object's centre of mass in the hand frame between
        close end and lift end (m).
    final_width : float
        Finger gap (sum of both finger joint positions) at close end (m); for
        trials that end before closing, the open gap.
    steps : int
        Physics steps simulated (trials stop early once the outcome is fixed).
    """

    passed: bool
    failure_reason: str
    lift: float
    slip: float
    final_width: float
    steps: int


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


def _convex_pieces(asset: Asset, log: logging.Logger) -> List[trimesh.Trimesh]:
    """Convex hulls of the asset's collision parts, degenerate ones skipped."""
    hulls = []
    for i, part in enumerate(asset.collision_parts):
        v = np.asarray(part.vertices, dtype=float).reshape(-1, 3)
        if len(v) < 4 or not np.all(np.isfinite(v)):
            log.warning("asset %s: collision part %d has no usable vertices, skipped", asset.asset_id, i)
            continue
        try:
            hull = trimesh.convex.convex_hull(v)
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


def _write_obj(path: pathlib.Path, mesh: trimesh.Trimesh) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


# ----------------------------------------------------------------------------
# Pose helpers (x, y, z, w quaternions)


def _quat_mul(a, b) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def _quat_conj(q) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def _compose(pa, qa, pb, qb) -> Tuple[np.ndarray, np.ndarray]:
    """Pose a * pose b."""
    return np.asarray(pa) + quat_to_matrix(qa) @ np.asarray(pb), _quat_mul(qa, qb)


def _invert(pos, q) -> Tuple[np.ndarray, np.ndarray]:
    qi = _quat_conj(q)
    return -(quat_to_matrix(qi) @ np.asarray(pos)), qi


def _angle_between(qa, qb) -> float:
    d = abs(float(np.dot(qa, qb)) / (np.linalg.norm(qa) * np.linalg.norm(qb)))
    return 2.0 * float(np.arccos(min(1.0, d)))


def _min_jerk(s: float) -> float:
    """Minimum-jerk progress in [0, 1] for normalised time ``s`` in [0, 1]."""
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


# ----------------------------------------------------------------------------


class FloatingGripperSim:
    """One PyBullet DIRECT world holding the floating hand and one object.

    Parameters
    ----------
    emb : Embodiment
        Gripper geometry (URDF, ee_link, finger joints, approach axis, force)
        and the lift protocol.
    logger : logging.Logger, optional
        Defaults to this module's logger.

    Raises
    ------
    SimulationError
        The physics server or the hand model could not be set up.
    ConfigError
        The embodiment URDF lacks the ee_link, a finger joint or a mesh.

    Notes
    -----
    The hand is driven by a JOINT_FIXED constraint from the world to its base
    link whose child frame is updated every step (maximum force
    :data:`HAND_CONSTRAINT_FORCE`). The hand keeps its URDF mass and gravity
    acts on it; the constraint carries that load, so the object sees a hand that
    moves with a physical velocity (friction can lift it) yet is not pushed
    off its path. Both path segments (approach and lift) follow a
    minimum-jerk profile (peak 8.3 m/s^2 for the default lift): a linear ramp
    jumps to full speed within one step (~290 m/s^2 for the default lift),
    which tests impact rather than grasp stability.
    """

    def __init__(self, emb: Embodiment, logger: Optional[logging.Logger] = None):
        self._emb = emb
        self._g = emb.gripper
        self._v = emb.validation
        self._log = logger or _LOG
        self._cid = -1
        self._tmp = pathlib.Path(tempfile.mkdtemp(prefix="aa_floating_gripper_"))
        # the temp folder goes even if close() is never called
        self._rm_tmp = weakref.finalize(self, shutil.rmtree, str(self._tmp), True)
        self._shapes: "OrderedDict[str, Tuple[int, np.ndarray, np.ndarray, np.ndarray]]" = OrderedDict()
        self._shape_cache_size = 16
        self._obj = -1
        self._obj_id = ""
        self._obj_rest: Tuple[np.ndarray, np.ndarray] = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        self._file_counter = 0
        try:
            self._connect_and_load_hand()
        except Exception:
            self.close()
            raise

    # -- setup ---------------------------------------------------------------

    def _connect_and_load_hand(self) -> None:
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise SimulationError("cannot start a PyBullet DIRECT server")
        self._cid = cid
        p.resetSimulation(physicsClientId=cid)
        p.setTimeStep(self._v.time_step, physicsClientId=cid)
        # deterministicOverlappingPairs: re-creating bodies must not change the
        # pair order the solver sees. erp: the hand constraint (a non-contact
        # constraint) corrects this fraction of its error per step; at the
        # default 0.2 the hand trails its target by up to ~4 cm during the lift
        # and reaches the grasp pose only after closing has begun; at 0.8 the
        # lag is ~2 mm. Contact and friction ERP stay at their defaults.
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, erp=HAND_ERP, physicsClientId=cid)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)

        urdf_path = resolve_data_uri(self._g.urdf)
        text = extract_urdf_subtree(urdf_path, self._g.ee_link)
        hand_urdf = self._tmp / f"{self._g.name}_{self._g.ee_link}.urdf"
        hand_urdf.write_text(text)
        hand = p.loadURDF(str(hand_urdf), basePosition=PARK_POSITION, useFixedBase=False,
                          physicsClientId=cid)
        if hand < 0:
            raise SimulationError(f"PyBullet could not load the hand subtree of {urdf_path}")
        self._hand = hand

        joints, links = {}, {}
        for j in range(p.getNumJoints(hand, physicsClientId=cid)):
            info = p.getJointInfo(hand, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        missing = [n for n in self._g.finger_joints if n not in joints]
        if missing:
            raise ConfigError(f"{urdf_path}: finger joints {missing} not below {self._g.ee_link}")
        self._fingers = [joints[n] for n in self._g.finger_joints]
        self._hand_links = [-1] + sorted(links.values())
        # links that carry collision geometry, for the AABB of the whole hand
        self._collision_links = [l for l in self._hand_links
                                 if p.getCollisionShapeData(hand, l, physicsClientId=cid)]
        # Bullet multiplies the two bodies' friction values: the fingers get 1.0
        # so the contact coefficient is the object's, i.e. the protocol's value.
        for f in self._fingers:
            p.changeDynamics(hand, f, lateralFriction=1.0, physicsClientId=cid)

        dyn = p.getDynamicsInfo(hand, -1, physicsClientId=cid)
        # PyBullet base poses and constraint frames refer to the inertial frame,
        # grasps to the link frame: keep both transforms at hand
        self._link_in_com = _invert(np.asarray(dyn[3]), np.asarray(dyn[4]))
        self._com_in_link = (np.asarray(dyn[3], dtype=float), np.asarray(dyn[4], dtype=float))
        self._constraint = p.createConstraint(
            hand, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0],
            parentFramePosition=self._link_in_com[0].tolist(),
            childFramePosition=list(PARK_POSITION),
            parentFrameOrientation=self._link_in_com[1].tolist(),
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0], physicsClientId=cid)
        p.changeConstraint(self._constraint, maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=cid)
        self._log.debug("floating hand %s loaded: fingers %s, links %s", self._g.ee_link,
                        self._fingers, self._hand_links)

    def set_object(self, asset: Asset) -> None:
        """Build the body of ``asset`` (replacing the current object).

        Setting the same ``asset_id`` again is a no-op; collision shapes of
        recent assets are cached, so switching back is cheap.

        Parameters
        ----------
        asset : Asset
            Needs ``collision_parts`` (closed convex pieces, asset frame),
            ``mass`` > 0 and ``center_of_mass``.

        Raises
        ------
        AssetError
            No usable collision part or a non-positive mass.
        SimulationError
            PyBullet refused the shape or the body.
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
        self._log.debug("object %s: body %d, %d convex parts, mass %.3f kg, inertia %s",
                        asset.asset_id, body, len(asset.collision_parts), asset.mass, moments)

    def _shape_for(self, asset: Asset):
        key = asset.asset_id
        if key in self._shapes:
            self._shapes.move_to_end(key)
            return self._shapes[key]
        hulls = _convex_pieces(asset, self._log)
        files = []
        for hull in hulls:
            # Bullet caches meshes by file name for the life of the process,
            # so a name must never be reused for different geometry
            self._file_counter += 1
            path = self._tmp / f"part_{os.getpid()}_{id(self)}_{self._file_counter}.obj"
            _write_obj(path, hull)
            files.append(str(path))
        try:
            shape = p.createCollisionShapeArray(
                shapeTypes=[p.GEOM_MESH] * len(files), fileNames=files,
                meshScales=[[1.0, 1.0, 1.0]] * len(files), physicsClientId=self._cid)
        finally:
            for f in files:  # read by now; only the names must stay unique
                pathlib.Path(f).unlink(missing_ok=True)
        if shape < 0:
            raise SimulationError(f"PyBullet could not build collision shapes of asset {key}")
        moments, axes = convex_inertia(hulls, float(asset.mass), asset.center_of_mass)
        entry = (shape, np.asarray(asset.center_of_mass, dtype=float), moments, axes)
        self._shapes[key] = entry
        # evict least recently used shapes, never the one the current body uses
        stale = [k for k in self._shapes if k not in (key, self._obj_id)]
        for old_key in stale[:max(0, len(self._shapes) - self._shape_cache_size)]:
            p.removeCollisionShape(self._shapes.pop(old_key)[0], physicsClientId=self._cid)
        return entry

    # -- state access --------------------------------------------------------

    def _hand_pose(self) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(self._hand, physicsClientId=self._cid)
        return _compose(pos, orn, *self._link_in_com)

    def _obj_pose(self) -> Tuple[np.ndarray, np.ndarray]:
        pos, orn = p.getBasePositionAndOrientation(self._obj, physicsClientId=self._cid)
        return np.asarray(pos), np.asarray(orn)

    def _place_hand(self, pos, quat, finger: float) -> None:
        """Teleport the hand (link frame at ``pos, quat``) at rest with open fingers."""
        cid = self._cid
        com_pos, com_orn = _compose(pos, quat, *self._com_in_link)
        p.resetBasePositionAndOrientation(self._hand, com_pos.tolist(), com_orn.tolist(),
                                          physicsClientId=cid)
        p.resetBaseVelocity(self._hand, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        for f in self._fingers:
            p.resetJointState(self._hand, f, finger, 0.0, physicsClientId=cid)

    def _move_target(self, pos, quat) -> None:
        p.changeConstraint(self._constraint, jointChildPivot=list(pos), jointChildFrameOrientation=list(quat),
                           maxForce=HAND_CONSTRAINT_FORCE, physicsClientId=self._cid)

    def _drive_fingers(self, target: float, max_velocity: float) -> None:
        # the speed clamp is always given: PyBullet keeps an omitted one from the
        # previous command, which would make a trial depend on its predecessors
        for f in self._fingers:
            p.setJointMotorControl2(self._hand, f, p.POSITION_CONTROL, targetPosition=target,
                                    force=self._g.finger_force, maxVelocity=max_velocity,
                                    physicsClientId=self._cid)

    def _finger_gap(self) -> float:
        return float(sum(p.getJointState(self._hand, f, physicsClientId=self._cid)[0] for f in self._fingers))

    def _penetration(self) -> float:
        """Deepest hand-object signed distance (m) at the current poses; 0 if apart."""
        pts = p.getClosestPoints(self._hand, self._obj, 0.0, physicsClientId=self._cid)
        return min((pt[8] for pt in pts), default=0.0)

    def _touching_links(self) -> List[int]:
        """Hand links within :data:`CONTACT_TOL` of the object."""
        pts = p.getClosestPoints(self._hand, self._obj, CONTACT_TOL, physicsClientId=self._cid)
        return sorted({pt[3] for pt in pts})

    def _hand_min_z(self) -> float:
        return min(p.getAABB(self._hand, l, physicsClientId=self._cid)[0][2] for l in self._collision_links)

    def _reset(self) -> None:
        """Object at rest at its asset pose, hand parked, no contact history."""
        cid = self._cid
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        self._place_hand(PARK_POSITION, (0.0, 0.0, 0.0, 1.0), self._v.finger_open)
        self._move_target(PARK_POSITION, (0.0, 0.0, 0.0, 1.0))
        p.resetBasePositionAndOrientation(self._obj, self._obj_rest[0].tolist(), self._obj_rest[1].tolist(),
                                          physicsClientId=cid)
        p.resetBaseVelocity(self._obj, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        # with the hand parked far away the broadphase drops the pair and with it
        # every cached contact (and its warm-start impulse) of the previous trial
        p.performCollisionDetection(physicsClientId=cid)

    # -- the protocol --------------------------------------------------------

    def run(self, trial: GraspTrial) -> TrialResult:
        """Run the lift protocol for one grasp on the current object.

        Parameters
        ----------
        trial : GraspTrial
            ee_link pose in the asset frame.

        Returns
        -------
        TrialResult

        Raises
        ------
        SimulationError
            No object set, or the simulator was closed.
        ConfigError
            Malformed pose (wrong length, non-finite, zero quaternion).
        """
        self._require_open()
        if self._obj < 0:
            raise SimulationError("FloatingGripperSim.run: call set_object first")
        grasp_pos = np.asarray(trial.position, dtype=float).reshape(-1)
        quat = np.asarray(trial.quat, dtype=float).reshape(-1)
        if grasp_pos.shape != (3,) or quat.shape != (4,) or not (
                np.all(np.isfinite(grasp_pos)) and np.all(np.isfinite(quat))) or np.linalg.norm(quat) < 1e-9:
            raise ConfigError(f"bad grasp pose: position {trial.position}, quat {trial.quat}")
        quat = quat / np.linalg.norm(quat)
        v, cid = self._v, self._cid
        approach = quat_to_matrix(quat) @ np.asarray(self._g.approach_axis, dtype=float)
        pre_pos = grasp_pos - v.pregrasp_distance * approach

        self._reset()
        steps = 0

        def fail(reason: str, lift: float = 0.0, slip: float = 0.0, width: Optional[float] = None):
            # before closing, the gap is that of the still open fingers
            if width is None:
                width = self._finger_gap()
            return TrialResult(False, reason, float(lift), float(slip), float(width), steps)

        # A grasp whose open hand already overlaps the object is infeasible as
        # posed; checking both ends of the approach catches a hand placed inside.
        for pose_pos in (grasp_pos, pre_pos):
            self._place_hand(pose_pos, quat, v.finger_open)
            depth = self._penetration()
            if depth < -PENETRATION_TOL:
                self._log.debug("penetration %.4f m at %s", depth, pose_pos)
                return fail("penetration_at_start")

        # approach, gravity off
        finger_speed = v.finger_open / (CLOSE_SPEED_FRACTION * v.close_steps * v.time_step)
        self._move_target(pre_pos, quat)
        self._drive_fingers(v.finger_open, finger_speed)
        obj_p0, obj_q0 = self._obj_pose()
        for k in range(1, v.approach_steps + 1):
            s = _min_jerk(k / v.approach_steps)
            self._move_target(pre_pos + s * (grasp_pos - pre_pos), quat)
            p.stepSimulation(physicsClientId=cid)
            steps += 1
            if k % CHECK_EVERY == 0 or k == v.approach_steps:
                obj_p, obj_q = self._obj_pose()
                if (np.linalg.norm(obj_p - obj_p0) > APPROACH_MOVE_TOL
                        or _angle_between(obj_q, obj_q0) > APPROACH_TURN_TOL):
                    return fail("object_moved_on_approach")

        # close, gravity off
        self._drive_fingers(0.0, finger_speed)
        for _ in range(v.close_steps):
            p.stepSimulation(physicsClientId=cid)
            steps += 1
        width = self._finger_gap()
        touching = self._touching_links()
        if not any(f in touching for f in self._fingers):
            return fail("no_contact_after_close", width=width)
        obj_close, _ = self._obj_pose()
        hand_close = self._hand_pose()
        rel_close = _invert(*hand_close)
        in_hand_close = _compose(*rel_close, obj_close, (0.0, 0.0, 0.0, 1.0))[0]

        # hold, gravity on, fingers keep squeezing (the motor target stays closed)
        p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
        for _ in range(v.hold_steps):
            p.stepSimulation(physicsClientId=cid)
            steps += 1

        # lift
        duration = v.lift_steps * v.time_step
        # a free object below the hand only falls further away from it if the
        # hand never decelerates harder than gravity pulls the object
        can_stop_early = _MIN_JERK_PEAK_ACC * v.lift_height / duration ** 2 < abs(GRAVITY)
        hand_start = self._hand_pose()[0]
        lift_dir = np.array([0.0, 0.0, 1.0])
        for k in range(1, v.lift_steps + 1):
            target = grasp_pos + v.lift_height * _min_jerk(k / v.lift_steps) * lift_dir
            self._move_target(target, quat)
            p.stepSimulation(physicsClientId=cid)
            steps += 1
            if can_stop_early and k % CHECK_EVERY == 0 and k < v.lift_steps:
                if self._dropped_for_good(obj_close, hand_start):
                    break

        obj_end, _ = self._obj_pose()
        lift = float(obj_end[2] - obj_close[2])
        rel_end = _invert(*self._hand_pose())
        in_hand_end = _compose(*rel_end, obj_end, (0.0, 0.0, 0.0, 1.0))[0]
        slip = float(np.linalg.norm(in_hand_end - in_hand_close))
        if lift >= v.pass_lift:
            return TrialResult(True, "", lift, slip, width, steps)
        reason = "slipped" if self._touching_links() else "dropped"
        return fail(reason, lift, slip, width)

    def _dropped_for_good(self, obj_close: np.ndarray, hand_start: np.ndarray) -> bool:
        """True once the object can no longer reach ``pass_lift``.

        That is when it is entirely below the hand, falling relative to it, and
        already farther below its close-time height relative to the hand than
        ``lift_height - pass_lift``: nothing but gravity acts on it from then on.
        """
        cid = self._cid
        obj_aabb = p.getAABB(self._obj, -1, physicsClientId=cid)
        if obj_aabb[1][2] >= self._hand_min_z():
            return False
        obj_v = p.getBaseVelocity(self._obj, physicsClientId=cid)[0][2]
        hand_v = p.getBaseVelocity(self._hand, physicsClientId=cid)[0][2]
        if obj_v >= hand_v:
            return False
        obj_z = p.getBasePositionAndOrientation(self._obj, physicsClientId=cid)[0][2]
        hand_z = self._hand_pose()[0][2]
        sag = (obj_z - obj_close[2]) - (hand_z - hand_start[2])
        return sag < -(self._v.lift_height - self._v.pass_lift)

    # -- utilities -----------------------------------------------------------

    def steps_per_second(self, seconds: float = 1.0) -> float:
        """Raw ``stepSimulation`` rate (steps / s) for the current scene.

        The world state is saved before and restored after, so a following
        :meth:`run` is unaffected (it resets everything anyway).
        """
        self._require_open()
        cid = self._cid
        state = p.saveState(physicsClientId=cid)
        n, t0 = 0, time.perf_counter()
        try:
            while True:
                for _ in range(50):
                    p.stepSimulation(physicsClientId=cid)
                n += 50
                elapsed = time.perf_counter() - t0
                if elapsed >= seconds:
                    return n / elapsed
        finally:
            p.restoreState(stateId=state, physicsClientId=cid)
            p.removeState(state, physicsClientId=cid)

    def _require_open(self) -> None:
        if self._cid < 0:
            raise SimulationError("FloatingGripperSim is closed")

    def close(self) -> None:
        """Disconnect the physics server and delete the temporary files."""
        if self._cid >= 0:
            try:
                p.disconnect(physicsClientId=self._cid)
            except p.error:  # already gone with the process shutting down
                pass
            self._cid = -1
        self._rm_tmp()

    def __enter__(self) -> "FloatingGripperSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
