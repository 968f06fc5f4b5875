"""Kinematics and collision geometry of a full arm (default: the Franka Panda).

An :class:`ArmModel` is a pinocchio model of the URDF with only the arm joints
free; the finger joints are locked at ``ArmSpec.finger_open`` (the hand stays
open while the arm moves to a grasp), so the fingers are rigid parts of the
last arm link. The arm base sits at ``ArmSpec.base_position`` /
``base_quat`` in the world; every pose this module takes or returns is a world
pose unless it says otherwise.

Collision geometry is one coal :class:`coal.Convex` per URDF collision
element: the convex hull of the mesh, which is how PyBullet treats a collision
OBJ too (one of the Panda's, ``link6.obj``, is not a closed convex mesh; its
hull is what both engines collide with). :meth:`ArmModel.link_placements`
gives their world poses at a configuration, so a planner can test robot against
scene with ``coal.collide`` / ``coal.distance``.

Inverse kinematics is damped least squares on the SE(3) log error of the
``ee_link`` frame (Levenberg-Marquardt with Sugihara's error-dependent
damping), clamped to the joint limits (less ``joint_margin``) at every step,
restarted from seeded random configurations when the first start fails.
:meth:`ArmModel.goal_set_ik` solves several equivalent goals (a grasp and its
symmetric or roll variants) and keeps the cheapest solution.

An :class:`ArmModel` holds one pinocchio ``Data``: it is not thread-safe; use
one instance per thread.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import coal
import numpy as np
import pinocchio as pin

from aa_core.embodiment import resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.se3 import check_pose, matrix_to_quat, quat_to_matrix, rotation_about

PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_HOME = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)

# Levenberg-Marquardt damping floor: keeps the step bounded at singular
# configurations once the error (and with it Sugihara's damping term) is tiny.
IK_DAMPING = 1e-6
# Largest joint change (rad or m) of one IK step: the linearisation is poor
# beyond this, and a huge step at a near-singular pose throws the arm far away.
IK_MAX_STEP = 0.4
# An attempt whose error has not improved by IK_STALL_GAIN over this many
# iterations is stuck (on a limit or in a local minimum): give up and restart.
IK_STALL_ITERS = 25
IK_STALL_GAIN = 0.99
# Random restarts tried after the first start fails.
IK_RESTARTS = 8
# rad or m a locked finger value may stand outside its limit (an optimizer's
# clip, a YAML round trip, a finger measured in PyBullet, whose joint limits
# give by a few micrometres: 0.0400036 m seen on the Panda's 0.04 m); it is
# clipped onto the limit.
FINGER_LIMIT_TOL = 1e-4


@dataclass(frozen=True)
class ArmSpec:
    """What :class:`ArmModel` is built from.

    Attributes
    ----------
    urdf : str
        Robot URDF, a path or a ``pybullet_data://`` uri.
    base_position : tuple
        (3,) position of the URDF root link in the world (m).
    base_quat : tuple
        (4,) orientation x, y, z, w of the root link in the world; stored
        normalised.
    ee_link : str
        Link whose pose a grasp gives (and IK targets).
    tcp_offset : tuple
        (3,) grasp centre in the ``ee_link`` frame (m).
    arm_joints : tuple of str
        The free joints, in the order of every joint vector of the model.
    finger_joints : tuple of str
        Joints locked at ``finger_open``; every other movable joint of the
        URDF must be listed in ``arm_joints`` or here.
    finger_open : float or tuple
        Position the finger joints are locked at (m for the Panda's prismatic
        fingers: 0.04 each is fully open), or one per finger joint (a
        multi-finger hand's posture; :meth:`ArmModel.with_fingers` changes it).
    home : tuple
        Joint values (one per arm joint) IK starts from and measures cost
        against when no ``q0`` is given.
    joint_margin : float
        Kept away from each URDF joint limit (rad or m): the limits the model
        reports and IK respects are the URDF ones shrunk by this much.
    joint_weights : tuple or None
        Per-joint weights of the IK cost (distance from ``q0`` / home);
        ``None`` weights all joints 1.
    """

    urdf: str = "pybullet_data://franka_panda/panda.urdf"
    base_position: tuple = (0.0, 0.0, 0.0)
    base_quat: tuple = (0.0, 0.0, 0.0, 1.0)
    ee_link: str = "panda_hand"
    tcp_offset: tuple = (0.0, 0.0, 0.105)
    arm_joints: tuple = PANDA_ARM_JOINTS
    finger_joints: tuple = PANDA_FINGER_JOINTS
    finger_open: float = 0.04
    home: tuple = PANDA_HOME
    joint_margin: float = 0.01
    joint_weights: Optional[tuple] = None

    def __post_init__(self):
        if not isinstance(self.urdf, str) or not self.urdf:
            raise ConfigError(f"ArmSpec.urdf must be a non-empty path or uri, got {self.urdf!r}")
        object.__setattr__(self, "base_position", _vector(self.base_position, 3, "base_position"))
        quat = _vector(self.base_quat, 4, "base_quat")
        norm = math.sqrt(sum(x * x for x in quat))
        if norm < 1e-9:
            raise ConfigError(f"ArmSpec.base_quat must not be zero, got {self.base_quat}")
        object.__setattr__(self, "base_quat", tuple(x / norm for x in quat))
        if not isinstance(self.ee_link, str) or not self.ee_link:
            raise ConfigError(f"ArmSpec.ee_link must be a link name, got {self.ee_link!r}")
        object.__setattr__(self, "tcp_offset", _vector(self.tcp_offset, 3, "tcp_offset"))
        arm = _names(self.arm_joints, "arm_joints")
        fingers = _names(self.finger_joints, "finger_joints", allow_empty=True)
        if not arm:
            raise ConfigError("ArmSpec.arm_joints must name at least one joint")
        both = sorted(set(arm) & set(fingers))
        if both:
            raise ConfigError(f"ArmSpec: joints {both} are listed both as arm and finger joints")
        object.__setattr__(self, "arm_joints", arm)
        object.__setattr__(self, "finger_joints", fingers)
        object.__setattr__(self, "home", _vector(self.home, len(arm), "home"))
        if isinstance(self.finger_open, (int, float)) and math.isfinite(self.finger_open):
            object.__setattr__(self, "finger_open", float(self.finger_open))
        elif isinstance(self.finger_open, (tuple, list, np.ndarray)):
            object.__setattr__(self, "finger_open", _vector(self.finger_open, len(fingers), "finger_open"))
        else:
            raise ConfigError(f"ArmSpec.finger_open must be a finite number or one per finger joint, "
                              f"got {self.finger_open!r}")
        if not (isinstance(self.joint_margin, (int, float)) and math.isfinite(self.joint_margin)
                and self.joint_margin >= 0.0):
            raise ConfigError(f"ArmSpec.joint_margin must be a finite number >= 0, got {self.joint_margin!r}")
        object.__setattr__(self, "joint_margin", float(self.joint_margin))
        if self.joint_weights is not None:
            w = _vector(self.joint_weights, len(arm), "joint_weights")
            if min(w) <= 0.0:
                raise ConfigError(f"ArmSpec.joint_weights must all be > 0, got {self.joint_weights}")
            object.__setattr__(self, "joint_weights", w)


def _vector(value, n: int, name: str) -> tuple:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"ArmSpec.{name} must be {n} numbers, got {value!r}") from exc
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"ArmSpec.{name} must be {n} finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)


def _names(value, name: str, allow_empty: bool = False) -> tuple:
    if isinstance(value, str) or not isinstance(value, (tuple, list)):
        raise ConfigError(f"ArmSpec.{name} must be a sequence of joint names, got {value!r}")
    names = tuple(value)
    if not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"ArmSpec.{name} must hold non-empty strings, got {value!r}")
    if len(set(names)) != len(names):
        raise ConfigError(f"ArmSpec.{name} names a joint twice: {value!r}")
    if not names and not allow_empty:
        raise ConfigError(f"ArmSpec.{name} must not be empty")
    return names


@dataclass(frozen=True)
class IkResult:
    """Outcome of an IK solve.

    Attributes
    ----------
    success : bool
        Both errors within their tolerances.
    q : numpy.ndarray
        (n,) joint values, arm-joint order, within the model's limits; for a
        failed solve the best configuration found.
    position_error : float
        Distance (m) between the reached and the target ``ee_link`` origin.
    rotation_error : float
        Angle (rad) between the reached and the target orientation.
    iterations : int
        Iterations over all attempts.
    attempts : int
        Starts tried (1 = the first start converged).
    cost : float
        Weighted joint distance ``sqrt(sum(w * (q - q_ref)^2))`` from the
        ``q0`` given to the solver, home without one.
    """

    success: bool
    q: np.ndarray
    position_error: float
    rotation_error: float
    iterations: int
    attempts: int
    cost: float


@dataclass(frozen=True)
class LinkGeometry:
    """One collision geometry of the arm.

    Attributes
    ----------
    name : str
        Geometry name (``<link>_<index>``, pinocchio's naming).
    link : str
        URDF link it belongs to.
    geometry : coal.CollisionGeometry
        The shape in its own frame (a :class:`coal.Convex` for a mesh); its
        world pose comes from :meth:`ArmModel.link_placements`.
    """

    name: str
    link: str
    geometry: coal.CollisionGeometry


def roll_variants(position, quat, axis, angles, pivot=(0.0, 0.0, 0.0)) -> List[Tuple[np.ndarray, np.ndarray]]:
    """The same hand pose turned about a hand-frame axis through a hand-frame point.

    Parameters
    ----------
    position, quat : array_like
        (3,) and (4,) x, y, z, w pose of the hand.
    axis : array_like
        (3,) rotation axis in the hand frame (need not be unit length).
    angles : sequence of float
        Rotation angles (rad); one pose per angle, in order.
    pivot : array_like
        (3,) point of the axis in the hand frame (the TCP for a grasp); it
        stays where it is in the world.

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        (3,) position and (4,) quaternion per angle.

    Raises
    ------
    ConfigError
        Malformed pose, zero axis or non-finite angle.
    """
    pos, q = check_pose(position, quat)
    a = np.asarray(axis, dtype=float).reshape(-1)
    c = np.asarray(pivot, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise ConfigError(f"roll axis must be a non-zero 3-vector, got {axis!r}")
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ConfigError(f"roll pivot must be a finite 3-vector, got {pivot!r}")
    r = quat_to_matrix(q)
    out = []
    for ang in angles:
        ang = float(ang)
        if not math.isfinite(ang):
            raise ConfigError(f"roll angle must be finite, got {ang}")
        r_new = r @ rotation_about(a, ang)
        # the pivot's world point p + R c must not move
        out.append((pos + r @ c - r_new @ c, matrix_to_quat(r_new)))
    return out


def _se3(position, quat) -> pin.SE3:
    return pin.SE3(quat_to_matrix(quat), np.asarray(position, dtype=float))


def _to_pose(m: pin.SE3) -> Tuple[np.ndarray, np.ndarray]:
    return np.array(m.translation), matrix_to_quat(m.rotation)


class ArmModel:
    """Pinocchio kinematics and coal collision shapes of the arm in :class:`ArmSpec`.

    Parameters
    ----------
    spec : ArmSpec

    Attributes
    ----------
    spec : ArmSpec
    lower, upper : numpy.ndarray
        (n,) joint limits in arm-joint order: the URDF limits shrunk by
        ``joint_margin``.
    velocity_limits, effort_limits : numpy.ndarray
        (n,) from the URDF.
    home : numpy.ndarray
        (n,) ``spec.home``.
    finger_positions : numpy.ndarray
        (m,) where the finger joints are locked, ``spec.finger_joints`` order.
    model : pinocchio.Model
        The reduced model (arm joints only, base at the origin: world poses
        are ``base * model poses``).
    geometry_model : pinocchio.GeometryModel
        Its collision geometry (the fingers attached to the last arm joint).

    Raises
    ------
    ConfigError
        Unreadable URDF or mesh, unknown link or joint, a movable joint that
        is neither an arm nor a finger joint, an arm joint that does not move
        ``ee_link``, ``finger_open`` outside the finger limits, a margin
        leaving no range, or ``home`` outside the limits.
    """

    def __init__(self, spec: ArmSpec):
        if not isinstance(spec, ArmSpec):
            raise ConfigError(f"ArmModel needs an ArmSpec, got {type(spec).__name__}")
        self.spec = spec
        urdf = resolve_data_uri(spec.urdf)
        if not urdf.is_file():
            raise ConfigError(f"arm URDF {spec.urdf!r} not found ({urdf})")
        urdf = urdf.resolve()
        self.urdf_path = urdf
        try:
            full = pin.buildModelFromUrdf(str(urdf))
        except Exception as exc:  # pinocchio raises ValueError / RuntimeError with the parser's message
            raise ConfigError(f"cannot build a model from {urdf}: {exc}") from exc
        try:
            full_geom = pin.buildGeomFromUrdf(full, str(urdf), pin.GeometryType.COLLISION,
                                              package_dirs=[str(urdf.parent)])
        except Exception as exc:
            raise ConfigError(f"cannot load the collision geometry of {urdf}: {exc}") from exc
        self._check_geometry(urdf, full, full_geom)

        names = list(full.names)
        missing = [n for n in spec.arm_joints + spec.finger_joints if n not in names]
        if missing:
            raise ConfigError(f"{urdf}: no joints {missing} (movable joints: {', '.join(names[1:])})")
        others = [n for n in names[1:] if n not in spec.arm_joints and n not in spec.finger_joints]
        if others:
            raise ConfigError(f"{urdf}: movable joints {others} are neither arm_joints nor finger_joints")
        for n in spec.arm_joints + spec.finger_joints:
            j = full.joints[full.getJointId(n)]
            if j.nq != 1 or j.nv != 1:
                raise ConfigError(f"{urdf}: joint {n!r} is not a bounded 1-dof joint "
                                  f"(continuous and multi-dof joints are not supported)")

        self._full, self._full_geom = full, full_geom
        # coal hulls by geometry name, shared with every with_fingers() copy: the shapes do not change
        self._hulls: dict = {}
        self._lock(spec)

    def with_fingers(self, positions) -> "ArmModel":
        """The same arm with its finger joints locked at ``positions`` (one per finger joint).

        The URDF is not read again and the collision shapes are shared; only
        the reduced model (and with it the fingers' collision placements) is
        new. Arm kinematics, limits and home are unchanged.

        Raises
        ------
        ConfigError
            Not one finite value per finger joint, or a value outside its limits.
        """
        new = copy.copy(self)
        new._lock(dataclasses.replace(self.spec, finger_open=tuple(np.asarray(positions, dtype=float).reshape(-1))))
        return new

    def _lock(self, spec: ArmSpec) -> None:
        """Build the reduced model with the finger joints locked at ``spec.finger_open``."""
        full, full_geom, urdf = self._full, self._full_geom, self.urdf_path
        self.spec = spec
        values = np.broadcast_to(np.asarray(spec.finger_open, dtype=float), (len(spec.finger_joints),))
        q_lock = pin.neutral(full)
        lock_ids, locked = [], []
        for n, v in zip(spec.finger_joints, values):
            jid = full.getJointId(n)
            iq = full.joints[jid].idx_q
            lo, hi = full.lowerPositionLimit[iq], full.upperPositionLimit[iq]
            if not lo - FINGER_LIMIT_TOL <= v <= hi + FINGER_LIMIT_TOL:
                raise ConfigError(f"ArmSpec.finger_open {float(v)} outside the limits "
                                  f"[{lo}, {hi}] of finger joint {n!r}")
            q_lock[iq] = min(max(float(v), lo), hi)
            lock_ids.append(jid)
            locked.append(q_lock[iq])
        self.finger_positions = np.array(locked)
        if lock_ids:
            model, geom = pin.buildReducedModel(full, full_geom, lock_ids, q_lock)
        else:
            model, geom = full, full_geom
        self.model, self.geometry_model = model, geom
        self._data = model.createData()
        self._gdata = pin.GeometryData(geom)

        if not model.existFrame(spec.ee_link):
            raise ConfigError(f"{urdf}: no link {spec.ee_link!r}")
        self._ee = model.getFrameId(spec.ee_link)
        ee_joint = model.frames[self._ee].parentJoint
        support = list(model.supports[ee_joint])
        jids = [model.getJointId(n) for n in spec.arm_joints]
        not_moving = [n for n, j in zip(spec.arm_joints, jids) if j not in support]
        if not_moving:
            raise ConfigError(f"{urdf}: arm joints {not_moving} do not move {spec.ee_link!r}")
        # a model vector is in pinocchio's tree order, a caller's in arm_joints order
        self._iq = np.array([model.joints[j].idx_q for j in jids])
        self._iv = np.array([model.joints[j].idx_v for j in jids])
        n = len(jids)
        if model.nq != n:
            raise ConfigError(f"{urdf}: reduced model has {model.nq} coordinates for {n} arm joints")

        m = spec.joint_margin
        lo = np.asarray(model.lowerPositionLimit)[self._iq]
        hi = np.asarray(model.upperPositionLimit)[self._iq]
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ConfigError(f"{urdf}: arm joints need finite position limits, got {lo}, {hi}")
        if np.any(hi - lo <= 2.0 * m):
            bad = [spec.arm_joints[i] for i in np.flatnonzero(hi - lo <= 2.0 * m)]
            raise ConfigError(f"ArmSpec.joint_margin {m} leaves no range for joints {bad}")
        self.lower, self.upper = lo + m, hi - m
        self.velocity_limits = np.asarray(model.velocityLimit)[self._iv].copy()
        self.effort_limits = np.asarray(model.effortLimit)[self._iv].copy()
        self.home = np.array(spec.home)
        outside = [spec.arm_joints[i] for i in range(n)
                   if not self.lower[i] <= self.home[i] <= self.upper[i]]
        if outside:
            raise ConfigError(f"ArmSpec.home {spec.home} is outside the limits (with margin {m}) "
                              f"of joints {outside}")
        self._weights = np.ones(n) if spec.joint_weights is None else np.array(spec.joint_weights)
        self._base = _se3(spec.base_position, spec.base_quat)
        self._base_inv = self._base.inverse()
        self._tcp = pin.SE3(np.eye(3), np.array(spec.tcp_offset))
        self._anchor, self._reach = self._reach_bound(support)
        self._objects = self._build_collision_objects()

    # ------------------------------------------------------------------
    # construction helpers

    @staticmethod
    def _check_geometry(urdf: pathlib.Path, model: pin.Model, geom: pin.GeometryModel) -> None:
        """Every URDF ``<collision>`` has loaded into a usable shape."""
        try:
            robot = ET.parse(urdf).getroot()
        except (OSError, ET.ParseError) as exc:
            raise ConfigError(f"cannot read URDF {urdf}: {exc}") from exc
        expected = {}
        for link in robot.findall("link"):
            k = len(link.findall("collision"))
            if k:
                expected[link.get("name")] = k
        loaded = {}
        for go in geom.geometryObjects:
            g = go.geometry
            if g is None:
                raise ConfigError(f"{urdf}: collision geometry {go.name!r} did not load")
            if isinstance(g, coal.BVHModelBase) and g.num_vertices < 4:
                raise ConfigError(f"{urdf}: collision mesh {go.meshPath!r} of {go.name!r} has "
                                  f"{g.num_vertices} vertices")
            link = model.frames[go.parentFrame].name
            loaded[link] = loaded.get(link, 0) + 1
        short = {lk: (k, loaded.get(lk, 0)) for lk, k in expected.items() if loaded.get(lk, 0) < k}
        if short:
            raise ConfigError(f"{urdf}: collision geometry missing for links "
                              + ", ".join(f"{lk} ({got} of {k})" for lk, (k, got) in sorted(short.items())))

    def _reach_bound(self, support: Sequence[int]) -> Tuple[np.ndarray, float]:
        """Fixed point and radius (model frame) outside which ``ee_link`` cannot be.

        The ee origin is the first arm joint's origin plus a chain of rotated
        fixed offsets, so the sum of their lengths bounds its distance from
        that point (triangle inequality). Only for revolute chains: a
        prismatic joint makes the bound infinite.
        """
        model = self.model
        chain = [j for j in support if j > 0]
        if any(not model.joints[j].shortname().startswith("JointModelR") for j in chain):
            return np.zeros(3), math.inf
        first = chain[0]
        anchor = np.array(model.jointPlacements[first].translation)
        if model.parents[first] != 0:
            return np.zeros(3), math.inf
        reach = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in chain[1:])
        reach += float(np.linalg.norm(model.frames[self._ee].placement.translation))
        return anchor, reach

    def _build_collision_objects(self) -> Tuple[LinkGeometry, ...]:
        out = []
        for go in self.geometry_model.geometryObjects:
            g = self._hulls.get(go.name)
            if g is None:
                g = go.geometry
                if isinstance(g, coal.BVHModelBase):
                    pts = coal.StdVec_Vec3s()
                    pts.extend(list(np.asarray(g.vertices(), dtype=float)))
                    # the hull, as PyBullet collides with it; GJK needs a convex shape anyway
                    try:
                        # "Qt": triangulated facets, which keeping the triangles needs for meshes
                        # with coplanar hull points (the Allegro fingertips)
                        g = coal.Convex.convexHull(pts, True, "Qt")
                    except Exception as exc:  # qhull's errors come through as RuntimeError
                        raise ConfigError(f"convex hull of {go.meshPath!r} ({go.name}) failed: {exc}") from exc
                self._hulls[go.name] = g
            out.append(LinkGeometry(go.name, self.model.frames[go.parentFrame].name, g))
        return tuple(out)

    # ------------------------------------------------------------------
    # joint vectors

    @property
    def n_joints(self) -> int:
        return len(self._iq)

    def _q(self, q, name: str = "q") -> np.ndarray:
        """Caller's (n,) arm-joint vector as a pinocchio configuration."""
        arr = np.asarray(q, dtype=float).reshape(-1)
        if arr.shape != (self.n_joints,) or not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name} must be {self.n_joints} finite joint values, got {q!r}")
        out = np.empty(self.model.nq)
        out[self._iq] = arr
        return out

    def _arm_q(self, qm: np.ndarray) -> np.ndarray:
        return np.array(qm[self._iq])

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        """``q`` is within ``lower`` / ``upper`` (with ``tol``)."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def cost(self, q, q_ref=None) -> float:
        """Weighted joint distance of ``q`` from ``q_ref`` (home when None)."""
        ref = self.home if q_ref is None else np.asarray(q_ref, dtype=float)
        d = np.asarray(q, dtype=float) - ref
        return float(np.sqrt(np.sum(self._weights * d * d)))

    # ------------------------------------------------------------------
    # kinematics

    def _ee_model(self, q) -> pin.SE3:
        qm = self._q(q)
        pin.forwardKinematics(self.model, self._data, qm)
        return pin.updateFramePlacement(self.model, self._data, self._ee)

    def fk(self, q) -> Tuple[np.ndarray, np.ndarray]:
        """World pose of ``ee_link``: (3,) position, (4,) x, y, z, w quaternion."""
        return _to_pose(self._base * self._ee_model(q))

    def tcp(self, q) -> Tuple[np.ndarray, np.ndarray]:
        """World pose of the TCP (``ee_link`` moved by ``tcp_offset``, same orientation)."""
        return _to_pose(self._base * self._ee_model(q) * self._tcp)

    def jacobian(self, q) -> np.ndarray:
        """(6, n) ``ee_link`` Jacobian, rows linear then angular velocity in world axes.

        The linear rows are the velocity of the ``ee_link`` origin
        (``pin.LOCAL_WORLD_ALIGNED``); columns in arm-joint order.
        """
        qm = self._q(q)
        j = pin.computeFrameJacobian(self.model, self._data, qm, self._ee, pin.LOCAL_WORLD_ALIGNED)
        r = self._base.rotation
        out = np.vstack([r @ j[:3], r @ j[3:]])
        return out[:, self._iv]

    def link_placements(self, q) -> List[Tuple[str, np.ndarray]]:
        """(name, (4, 4) world pose) of every collision geometry, in :meth:`collision_objects` order."""
        qm = self._q(q)
        pin.forwardKinematics(self.model, self._data, qm)
        pin.updateGeometryPlacements(self.model, self._data, self.geometry_model, self._gdata)
        return [(go.name, (self._base * self._gdata.oMg[i]).homogeneous)
                for i, go in enumerate(self.geometry_model.geometryObjects)]

    def collision_objects(self) -> Tuple[LinkGeometry, ...]:
        """Every collision geometry of the arm (the locked fingers included).

        The shapes are shared, not copied: do not modify them.
        """
        return self._objects

    # ------------------------------------------------------------------
    # inverse kinematics

    def ik(self, target_position, target_quat, q0=None, max_iters: int = 200, tol_pos: float = 1e-4,
           tol_rot: float = 1e-3, seed: int = 0, restarts: int = IK_RESTARTS) -> IkResult:
        """Joint values that put ``ee_link`` at a world pose.

        Parameters
        ----------
        target_position, target_quat : array_like
            (3,) and (4,) x, y, z, w world pose of ``ee_link``.
        q0 : array_like, optional
            (n,) first start and cost reference; home when None. Clamped into
            the limits before use.
        max_iters : int
            Iteration budget of each start.
        tol_pos, tol_rot : float
            Convergence: position error (m) and rotation error (rad).
        seed : int
            Seeds ``np.random.default_rng`` for the restart configurations
            (uniform within the limits): same seed, same answer.
        restarts : int
            Random starts tried after the first one fails. None are tried
            when the target is provably out of reach.

        Returns
        -------
        IkResult
            The first converged start's solution, else the start that came
            closest (position error in ``tol_pos`` units plus rotation error
            in ``tol_rot`` units).

        Raises
        ------
        ConfigError
            Malformed target or ``q0``, non-positive tolerances or budget.
        """
        pos, quat = check_pose(target_position, target_quat)
        if int(max_iters) < 1 or not (tol_pos > 0 and tol_rot > 0) or int(restarts) < 0:
            raise ConfigError(f"ik needs max_iters >= 1, tol_pos, tol_rot > 0 and restarts >= 0, got "
                              f"{max_iters}, {tol_pos}, {tol_rot}, {restarts}")
        q_ref = self.home if q0 is None else self._arm_q(self._q(q0, "q0"))
        target = self._base_inv * _se3(pos, quat)
        starts = [np.clip(q_ref, self.lower, self.upper)]
        if float(np.linalg.norm(target.translation - self._anchor)) <= self._reach:
            rng = np.random.default_rng(seed)
            starts += [rng.uniform(self.lower, self.upper) for _ in range(int(restarts))]

        best, best_score, total = None, math.inf, 0
        for k, start in enumerate(starts):
            q, pe, re, it = self._solve(target, start, int(max_iters), tol_pos, tol_rot)
            total += it
            ok = pe <= tol_pos and re <= tol_rot
            score = pe / tol_pos + re / tol_rot
            if ok or score < best_score:
                best, best_score = (ok, q, pe, re), score
            if ok:
                break
        ok, q, pe, re = best
        return IkResult(ok, q, pe, re, total, k + 1, self.cost(q, q_ref))

    def _solve(self, target: pin.SE3, start: np.ndarray, max_iters: int, tol_pos: float,
               tol_rot: float) -> Tuple[np.ndarray, float, float, int]:
        """One damped-least-squares descent in the model frame.

        Returns (q, position error, rotation error, iterations) of the best
        configuration seen.
        """
        model, data, fid = self.model, self._data, self._ee
        lo, hi = np.empty(model.nq), np.empty(model.nq)
        lo[self._iq], hi[self._iq] = self.lower, self.upper
        qm = np.empty(model.nq)
        qm[self._iq] = start
        eye = np.eye(6)
        best_q, best_e, best_pe, best_re = qm.copy(), math.inf, math.inf, math.inf
        stall_ref, stall_it = math.inf, 0
        it = 0
        for it in range(max_iters + 1):
            # computeJointJacobians runs the forward kinematics too (but leaves oMf alone)
            pin.computeJointJacobians(model, data, qm)
            i_m_t = pin.updateFramePlacement(model, data, fid).actInv(target)
            err = pin.log6(i_m_t).vector
            pe = float(np.linalg.norm(i_m_t.translation))
            re = float(np.linalg.norm(err[3:]))
            e2 = float(err @ err)
            if e2 < best_e:
                best_q, best_e, best_pe, best_re = qm.copy(), e2, pe, re
            if (pe <= tol_pos and re <= tol_rot) or it == max_iters:
                break
            if e2 < IK_STALL_GAIN * stall_ref:
                stall_ref, stall_it = e2, it
            elif it - stall_it >= IK_STALL_ITERS:
                break
            # error of the frame w.r.t. the target, as a function of q: d err / dq = -Jlog6 J
            jj = pin.Jlog6(i_m_t.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            lam = 0.5 * e2 + IK_DAMPING
            dq = jj.T @ np.linalg.solve(jj @ jj.T + lam * eye, err)
            # a joint on its limit that the step pushes further out would only be
            # clamped back and stall the descent: solve again without it
            blocked = ((qm <= lo) & (dq < 0.0)) | ((qm >= hi) & (dq > 0.0))
            if blocked.any():
                jj[:, blocked] = 0.0
                dq = jj.T @ np.linalg.solve(jj @ jj.T + lam * eye, err)
            step = float(np.max(np.abs(dq)))
            if step > IK_MAX_STEP:
                dq *= IK_MAX_STEP / step
            qm = np.clip(qm + dq, lo, hi)
        return self._arm_q(best_q), best_pe, best_re, it

    def goal_set_ik(self, goals: Sequence[Tuple[Sequence[float], Sequence[float]]], q0=None, seed: int = 0,
                    **ik_kwargs) -> Tuple[int, IkResult]:
        """Cheapest IK solution over equivalent goals.

        Parameters
        ----------
        goals : sequence of (position, quat)
            World poses of ``ee_link``, any of which will do (a grasp and its
            symmetric / roll variants).
        q0 : array_like, optional
            Start and cost reference of every solve; home when None.
        seed : int
            Restart seed, the same for every goal.
        **ik_kwargs
            Passed to :meth:`ik` (``max_iters``, ``tol_pos``, ...).

        Returns
        -------
        (int, IkResult)
            Index of the goal whose solution has the lowest cost and that
            solution (the first such goal on a tie); ``(-1, r)`` with ``r`` the
            closest failed solve when no goal converges.

        Raises
        ------
        ConfigError
            No goals, or a malformed goal.
        """
        goals = list(goals)
        if not goals:
            raise ConfigError("goal_set_ik needs at least one goal")
        best_i, best, fail, fail_score = -1, None, None, math.inf
        tol_pos = ik_kwargs.get("tol_pos", 1e-4)
        tol_rot = ik_kwargs.get("tol_rot", 1e-3)
        for i, goal in enumerate(goals):
            try:
                position, quat = goal
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"goal {i} must be a (position, quat) pair, got {goal!r}") from exc
            r = self.ik(position, quat, q0=q0, seed=seed, **ik_kwargs)
            if r.success:
                if best is None or r.cost < best.cost:
                    best_i, best = i, r
            else:
                score = r.position_error / tol_pos + r.rotation_error / tol_rot
                if score < fail_score:
                    fail, fail_score = r, score
        return (best_i, best) if best is not None else (-1, fail)

    def roll_variants(self, position, quat, axis=(0.0, 0.0, 1.0),
                      angles: Sequence[float] = (0.0, math.pi)) -> List[Tuple[np.ndarray, np.ndarray]]:
        """``ee_link`` poses of the same grasp turned about a hand axis through the TCP.

        A parallel-jaw grasp turned 180 deg about its approach axis is the
        same grasp; pass the variants to :meth:`goal_set_ik`. See
        :func:`roll_variants`; the pivot is ``spec.tcp_offset``.
        """
        return roll_variants(position, quat, axis, angles, pivot=self.spec.tcp_offset)
