"""The navigation skill's validation world: a mobile robot placed along its path through a static scene.

:class:`NavWorld` owns one PyBullet DIRECT client holding

- the scene: one static body per convex collision piece of the asset
  (``asset.collision_parts``; the asset frame is the map frame). The scene's
  URDF is not loaded: assets are untrusted, and these pieces are what loading
  and checking them produced. Pieces lying wholly within
  :data:`FLOOR_TOLERANCE` of z = 0 are the scene's own floor and are left out;
- a floor plane at z = 0, never measured against (the wheels stand on it);
- the robot, loaded once from its URDF without its visual shapes, its joints
  at the embodiment's home positions.

Nothing is simulated. The robot is placed kinematically (:meth:`NavWorld.place`)
and ``getClosestPoints`` measures how far its links are from the scene: along a
path (:meth:`NavWorld.drive`) and, for a mobile manipulator, with the arm at an
IK solution for a target (:meth:`NavWorld.reach`).

PyBullet never frees a convex shape built from vertices: about 200 bytes per
vertex stay allocated for the life of the process whether the shape, its body,
the whole simulation (``resetSimulation``) or the client is removed (measured on
pybullet 3.2.7; it prints "TODO: dealloc"). So a scene is built once:
:meth:`NavWorld.set_scene` with the same pieces again keeps what is there, and
each piece is given only its distinct vertices.

Placement: the base pose ``(x, y, yaw)`` (map frame, :mod:`.types`) puts the
URDF's root link at ``(x, y, base_height)`` with yaw ``yaw + base_yaw``. URDFs
that model a holonomic base as virtual joints ahead of the real base (ManiSkill's
Fetch and mobile Panda: ``root_x_axis_joint``, ``root_y_axis_joint``,
``root_z_rotation_joint``) keep those joints at 0 and are placed the same way, so
a base pose means one thing for every robot.
"""
from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Set, Tuple

import numpy as np
import pybullet as p

from aa_core.embodiment import resolve_data_uri
from aa_core.errors import AssetError, ConfigError, SimulationError
from aa_core.schema import Asset
from aa_core.skills.navigation.types import Robot

# m beyond the asked clearance that drive() still measures: a pose's min_clearance is exact up to
# clearance + SEARCH_MARGIN and reported as that bound beyond it
SEARCH_MARGIN = 0.05
# m: a piece whose top is at most this high is floor (a slab, a rug): the robot drives on it
FLOOR_TOLERANCE = 0.01
# m PyBullet keeps around the scene's convex pieces; its default (about 1 mm) would be counted as clearance lost.
# The robot's links keep the 1 mm the URDF loader gives its meshes and cylinders (changeDynamics cannot reach the
# shapes inside a link's compound), so its distances come out up to 1 mm short: on the safe side.
COLLISION_MARGIN = 1e-4
# IK: restarts per target (the home configuration, then random ones within the joint limits). Position-only IK
# lands anywhere on the arm's self-motion; a target just above a surface is reached without touching it from a
# few of those only (Fetch over a table top: 8 of 12 base poses with 4 restarts, 12 of 12 with 12 or 16)
IK_SEEDS = 12
# a target still this far (m) from every one of the first IK_GIVE_UP_SEEDS restarts is out of the arm's reach:
# more restarts would only cost time
IK_GIVE_UP = 0.1
IK_GIVE_UP_SEEDS = 3
IK_ITERATIONS = 200          # outer iterations per restart, each one calculateInverseKinematics call
IK_CONVERGED = 1e-4          # m: closer than this ends a restart
IK_STALL = 1e-5              # m gained over IK_STALL_WINDOW iterations: the restart has converged as far as it will
IK_STALL_WINDOW = 10
IK_SEED = 0                  # of the restarts' random generator: the same pose and targets give the same answer
# calculateInverseKinematics moves every movable joint of the URDF; a heavy damping on the joints IK may not
# move keeps its steps on the arm (those joints are reset after each step anyway)
ARM_DAMPING = 0.1
HELD_DAMPING = 1e4
# m the hand may be inside the scene at a reach (pressing on a surface); deeper, it would be through it
HAND_DEPTH = 0.01
# a reach along a target's approach: turns of the hand about it tried, rad it may be off
APPROACH_ROLLS, APPROACH_TOLERANCE = 4, math.radians(15.0)


@dataclass(frozen=True)
class DriveResult:
    """What :meth:`NavWorld.drive` measured along a path.

    Attributes
    ----------
    collided : bool
        Some checked pose has a robot link touching or inside the scene (distance <= 0).
    first_collision : int
        Index into the poses of the first such pose, -1 if none (checking stops there).
    min_clearance : float
        m, the smallest distance of any robot link to the scene over the checked
        poses; at most ``clearance + SEARCH_MARGIN`` (nothing nearer was found).
    clearance_ok : bool
        No collision and ``min_clearance >= clearance``.
    checked : int
        Poses checked.
    """

    collided: bool
    first_collision: int
    min_clearance: float
    clearance_ok: bool
    checked: int


@dataclass(frozen=True)
class ReachResult:
    """What :meth:`NavWorld.reach` found from one base pose.

    Attributes
    ----------
    reached : bool
        An IK solution puts the end effector within the tolerance of a target
        with the arm out of the scene.
    target_index : int
        The first target reached, -1 if none.
    error : float
        m between the end effector and the target: the accepted solution's, else
        the best any attempt achieved (inf for a bare base).
    joints : tuple of (str, float)
        The arm joints of that solution (or attempt), in ``arm.joints`` order.
    reason : str
        ``""`` when reached, else ``"out_of_reach"`` (no attempt within the
        tolerance), ``"arm_collision"`` (every attempt within it put an arm link
        into the scene, or the hand deeper than :data:`HAND_DEPTH`) or ``"no_arm"``
        (a bare base; judge it by distance).
    """

    reached: bool
    target_index: int
    error: float
    joints: Tuple[Tuple[str, float], ...]
    reason: str


def _yaw_quat(yaw: float) -> Tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


class NavWorld:
    """A PyBullet world of one mobile robot and a static scene (module docstring).

    Parameters
    ----------
    robot : Robot
        The robot (:func:`aa_core.skills.navigation.robots.robot_of`).
    logger : logging.Logger, optional

    Raises
    ------
    ConfigError
        The robot's URDF is missing, or names no joint or link the robot's
        home, arm joints or end-effector link refer to.
    SimulationError
        PyBullet cannot load the URDF.
    """

    def __init__(self, robot: Robot, logger: Optional[logging.Logger] = None):
        self.robot = robot
        self.log = logger or logging.getLogger(__name__)
        path = resolve_data_uri(robot.urdf)
        if not path.is_file():
            hint = " (run `make setup`)" if robot.urdf.startswith("aa_assets://") else ""
            raise ConfigError(f"robot {robot.name!r}: no URDF at {path} for {robot.urdf!r}{hint}")
        self.cid: Optional[int] = p.connect(p.DIRECT)
        try:
            self.body = p.loadURDF(str(path), useFixedBase=True, flags=p.URDF_IGNORE_VISUAL_SHAPES,
                                   physicsClientId=self.cid)
            self._index(path)
        except p.error as exc:
            self.close()
            raise SimulationError(f"robot {robot.name!r}: PyBullet cannot load {path}: {exc}") from exc
        except ConfigError:
            self.close()
            raise
        self._scene: List[int] = []                  # one body per piece
        self._scene_ids: Set[int] = set()
        self._scene_key = ""
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.cid)
        self.floor = p.createMultiBody(0.0, plane, -1, [0.0, 0.0, 0.0], physicsClientId=self.cid)
        p.changeDynamics(self.floor, -1, collisionMargin=COLLISION_MARGIN, physicsClientId=self.cid)
        self._set_home()

    # -- the robot's joints and links --

    def _index(self, path) -> None:
        cid, body = self.cid, self.body
        infos = [p.getJointInfo(body, i, physicsClientId=cid) for i in range(p.getNumJoints(body, physicsClientId=cid))]
        self._joint = {info[1].decode(): i for i, info in enumerate(infos)}
        self._link = {info[12].decode(): i for i, info in enumerate(infos)}
        self._link[p.getBodyInfo(body, physicsClientId=cid)[0].decode()] = -1
        parent = {i: info[16] for i, info in enumerate(infos)}
        fixed = {i for i, info in enumerate(infos) if info[2] == p.JOINT_FIXED}
        # calculateInverseKinematics returns one value per movable joint, in joint order
        self._dofs = [i for i in range(len(infos)) if i not in fixed]
        movable = {infos[i][1].decode() for i in self._dofs}
        where = f"robot {self.robot.name!r} ({path})"
        for what, names in (("home", [j for j, _ in self.robot.home]),
                            ("arm", list(self.robot.arm.joints) if self.robot.arm else [])):
            bad = sorted(set(names) - movable)
            if bad:
                raise ConfigError(f"{where}: {what} joints {bad} are no movable joint of the URDF "
                                  f"(movable: {', '.join(sorted(movable))})")
        self._links = [i for i in [-1] + list(range(len(infos)))
                       if p.getCollisionShapeData(body, i, physicsClientId=cid)]
        dyn = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        # PyBullet places a body by its base's inertial frame, not the URDF link frame
        self._inertial = (tuple(dyn[3]), tuple(dyn[4]))
        self._arm_links: List[int] = []
        self._hand_links: Set[int] = set()
        self._ee = -1
        arm = self.robot.arm
        if arm is None:
            return
        if arm.ee_link not in self._link:
            raise ConfigError(f"{where}: arm_ee_link {arm.ee_link!r} is no link of the URDF")
        self._ee = self._link[arm.ee_link]
        children: Dict[int, List[int]] = {}
        for child, up in parent.items():
            children.setdefault(up, []).append(child)

        def subtree(link: int) -> Set[int]:
            out, todo = set(), [link]
            while todo:
                out.add(todo[-1])
                todo.extend(children.get(todo.pop(), []))
            return out

        # the hand: the end-effector link's subtree, from the link carrying geometry when the end effector is a
        # bare frame (a TCP) fixed to it; it is what touches the target, so it is left out of the arm's check
        hand = self._ee
        while hand >= 0 and hand in fixed and not p.getCollisionShapeData(body, hand, physicsClientId=cid):
            hand = parent[hand]
        moved = set().union(*(subtree(self._joint[j]) for j in arm.joints)) - subtree(hand)
        self._arm_links = [i for i in self._links if i in moved]
        self._hand_links = {i for i in self._links if i in subtree(hand)}
        self._arm_dofs = [self._dofs.index(self._joint[j]) for j in arm.joints]
        lower = np.array([infos[self._joint[j]][8] for j in arm.joints], float)
        upper = np.array([infos[self._joint[j]][9] for j in arm.joints], float)
        # PyBullet gives a continuous joint lower 0 > upper -1
        self._continuous = upper < lower
        self._lower = np.where(self._continuous, -np.inf, lower)
        self._upper = np.where(self._continuous, np.inf, upper)
        self._seed_lower = np.where(self._continuous, -np.pi, lower)
        self._seed_upper = np.where(self._continuous, np.pi, upper)
        self._damping = [HELD_DAMPING] * len(self._dofs)
        for k in self._arm_dofs:
            self._damping[k] = ARM_DAMPING

    def _set_home(self) -> None:
        # every movable joint to 0 first, so nothing an earlier reach left stays
        for i in self._dofs:
            p.resetJointState(self.body, i, 0.0, physicsClientId=self.cid)
        for name, q in self.robot.home:
            p.resetJointState(self.body, self._joint[name], q, physicsClientId=self.cid)
        if self.robot.arm is not None:
            self._home_arm = np.array([p.getJointState(self.body, self._joint[j], physicsClientId=self.cid)[0]
                                       for j in self.robot.arm.joints])

    def _set_arm(self, q: np.ndarray) -> None:
        for name, v in zip(self.robot.arm.joints, q):
            p.resetJointState(self.body, self._joint[name], float(v), physicsClientId=self.cid)

    def _require_open(self) -> None:
        if self.cid is None:
            raise SimulationError("the navigation world is closed")

    # -- the scene --

    @property
    def scene_bodies(self) -> Tuple[int, ...]:
        """PyBullet ids of the current scene's bodies, one per piece built."""
        return tuple(self._scene)

    def set_scene(self, asset: Asset) -> None:
        """Build ``asset``'s collision pieces as the static scene, replacing the current one.

        The same pieces as the current scene's (by content) keep the bodies there.

        Raises
        ------
        AssetError
            A piece's vertices are not a finite (n >= 4, 3) array, or PyBullet cannot build its convex shape.
        """
        self._require_open()
        pieces = []
        digest = hashlib.sha256()
        for k, part in enumerate(asset.collision_parts):
            v = np.asarray(part.vertices, float)
            if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.isfinite(v).all():
                raise AssetError(f"asset {asset.asset_id!r}: collision piece {k} is no finite (n >= 4, 3) vertex array")
            digest.update(np.ascontiguousarray(v).tobytes() + b"|")
            pieces.append(v)
        key = digest.hexdigest()
        if key == self._scene_key:
            return
        self._clear_scene()
        floor = 0
        for k, v in enumerate(pieces):
            if v[:, 2].max() <= FLOOR_TOLERANCE:
                floor += 1
                continue
            # vertices about the piece's centre: Bullet's convex hull is best conditioned near its origin
            centre = (v.min(axis=0) + v.max(axis=0)) / 2.0
            local = np.ascontiguousarray(v - centre)
            _, first = np.unique(local.view(np.dtype((np.void, 24))).ravel(), return_index=True)
            local = local[np.sort(first)]
            shape = p.createCollisionShape(p.GEOM_MESH, vertices=local.tolist(), physicsClientId=self.cid)
            if shape < 0:
                self._clear_scene()
                raise AssetError(f"asset {asset.asset_id!r}: PyBullet cannot build collision piece {k}")
            body = p.createMultiBody(0.0, shape, -1, centre.tolist(), physicsClientId=self.cid)
            p.changeDynamics(body, -1, collisionMargin=COLLISION_MARGIN, physicsClientId=self.cid)
            self._scene.append(body)
            self._scene_ids.add(body)
        self._scene_key = key
        self.log.debug("navigation world: scene %s as %d pieces (%d floor pieces left out)",
                       asset.asset_id, len(self._scene), floor)

    def _clear_scene(self) -> None:
        # the bodies only: PyBullet refuses to remove a shape a body has used (see the module docstring)
        for body in self._scene:
            p.removeBody(body, physicsClientId=self.cid)
        self._scene, self._scene_ids, self._scene_key = [], set(), ""

    # -- placing and measuring --

    def place(self, pose) -> None:
        """Put the base at ``pose`` = (x, y, yaw) in the map frame (the joints stay as they are)."""
        self._require_open()
        x, y, yaw = (float(v) for v in np.asarray(pose, float).reshape(3))
        link = ((x, y, self.robot.base_height), _yaw_quat(yaw + self.robot.base_yaw))
        pos, orn = p.multiplyTransforms(*link, *self._inertial)
        p.resetBasePositionAndOrientation(self.body, pos, orn, physicsClientId=self.cid)

    def _distance(self, links: Sequence[int], limit: float) -> float:
        """Smallest distance of the robot's ``links`` to the scene, ``limit`` if nothing is nearer."""
        if not links or not self._scene:
            return limit
        boxes = np.array([p.getAABB(self.body, i, physicsClientId=self.cid) for i in links])
        # the broadphase names the scene bodies near the robot; only those are measured
        near = p.getOverlappingObjects((boxes[:, 0].min(axis=0) - limit).tolist(),
                                       (boxes[:, 1].max(axis=0) + limit).tolist(), physicsClientId=self.cid)
        wanted, best = set(links), limit
        for body in {b for b, _ in near or ()} & self._scene_ids:
            for pt in p.getClosestPoints(self.body, body, limit, physicsClientId=self.cid):
                if pt[3] in wanted and pt[8] < best:
                    best = pt[8]
        return float(best)

    def drive(self, poses, clearance: float, stride: int = 1) -> DriveResult:
        """Place the robot, at home, at every ``stride``-th of ``poses`` (always the last) and measure its clearance.

        Parameters
        ----------
        poses : (n, 3) float
            Base poses (x, y, yaw) along the path, map frame.
        clearance : float
            m the robot must keep from the scene.
        stride : int
            Check every ``stride``-th pose; the last is always checked.

        Returns
        -------
        DriveResult
            Checking stops at the first pose in collision.

        Raises
        ------
        ConfigError
            ``poses`` is not a non-empty finite (n, 3) array, ``clearance < 0`` or ``stride < 1``.
        """
        self._require_open()
        poses = np.asarray(poses, float)
        if poses.ndim != 2 or poses.shape[1] != 3 or not len(poses) or not np.isfinite(poses).all():
            raise ConfigError(f"drive: poses must be a non-empty finite (n, 3) array, got shape {poses.shape}")
        if not clearance >= 0 or int(stride) != stride or stride < 1:
            raise ConfigError(f"drive: clearance must be >= 0 and stride a count >= 1, got {clearance}, {stride}")
        order = list(range(0, len(poses), int(stride)))
        if order[-1] != len(poses) - 1:
            order.append(len(poses) - 1)
        limit = float(clearance) + SEARCH_MARGIN
        self._set_home()
        best, first, checked = limit, -1, 0
        for i in order:
            self.place(poses[i])
            checked += 1
            best = min(best, self._distance(self._links, limit))
            if best <= 0.0:
                first = i
                break
        collided = first >= 0
        return DriveResult(collided=collided, first_collision=first, min_clearance=best,
                           clearance_ok=not collided and best >= clearance, checked=checked)

    # -- reaching --

    def _ik(self, target: np.ndarray, seed: np.ndarray, quat=None) -> Tuple[np.ndarray, float]:
        """The best arm configuration iterated damped least squares finds from ``seed``, and its m to ``target``
        (with ``quat``, the end effector asked to turn that way too)."""
        self._set_arm(seed)
        best_q, best_err, history = seed, math.inf, []
        turn = {} if quat is None else {"targetOrientation": list(quat)}
        for _ in range(IK_ITERATIONS):
            sol = p.calculateInverseKinematics(self.body, self._ee, target.tolist(), jointDamping=self._damping,
                                               maxNumIterations=5, residualThreshold=IK_CONVERGED / 10,
                                               physicsClientId=self.cid, **turn)
            q = np.clip(np.asarray(sol, float)[self._arm_dofs], self._lower, self._upper)
            self._set_arm(q)
            pos = p.getLinkState(self.body, self._ee, computeForwardKinematics=True, physicsClientId=self.cid)[4]
            err = float(np.linalg.norm(np.asarray(pos) - target))
            if err < best_err:
                best_q, best_err = q, err
            history.append(best_err)
            if best_err < IK_CONVERGED:
                break
            if len(history) > IK_STALL_WINDOW and history[-IK_STALL_WINDOW - 1] - best_err < IK_STALL:
                break
        return best_q, best_err

    def _axis_error(self, direction: np.ndarray) -> float:
        """rad between the end effector's approach axis now and ``direction``."""
        quat = p.getLinkState(self.body, self._ee, computeForwardKinematics=True, physicsClientId=self.cid)[5]
        axis = np.asarray(p.getMatrixFromQuaternion(quat), float).reshape(3, 3) @ np.asarray(
            self.robot.arm.approach_axis, float)
        return float(math.acos(np.clip(axis @ direction, -1.0, 1.0)))

    def _turns(self, direction: np.ndarray) -> List[Tuple[float, ...]]:
        """End-effector orientations (xyzw) putting the approach axis along ``direction``, :data:`APPROACH_ROLLS`
        turns about it."""
        from aa_core.se3 import matrix_to_quat, rotation_about

        e, a = np.asarray(self.robot.arm.approach_axis, float), direction / np.linalg.norm(direction)
        axis, cos = np.cross(e, a), float(np.clip(e @ a, -1.0, 1.0))
        if np.linalg.norm(axis) < 1e-9:   # parallel or opposite: any axis normal to e
            axis = np.cross(e, [1.0, 0.0, 0.0] if abs(e[0]) < 0.9 else [0.0, 1.0, 0.0])
        r0 = rotation_about(axis / np.linalg.norm(axis), math.acos(cos))
        return [tuple(float(x) for x in matrix_to_quat(rotation_about(a, 2 * math.pi * k / APPROACH_ROLLS) @ r0))
                for k in range(APPROACH_ROLLS)]

    def reach(self, pose, targets, tolerance: Optional[float] = None, approaches=None) -> ReachResult:
        """With the base at ``pose``, solve IK of the arm's end-effector link for each of ``targets`` in turn.

        A target is reached by the first configuration whose end-effector position is within
        ``tolerance``, whose arm links are out of the scene and whose hand is at most :data:`HAND_DEPTH`
        inside it. With ``approaches`` and an arm with an approach axis, the first tries put that axis along
        the target's approach (within :data:`APPROACH_TOLERANCE`; :data:`APPROACH_ROLLS` turns about it, from
        the home configuration); then position alone (home seed, then random restarts). The robot is back at
        home afterwards.

        Parameters
        ----------
        pose : (3,) float
            Base pose (x, y, yaw), map frame.
        targets : (k, 3) float
            Map-frame points, in order of preference.
        tolerance : float, optional
            m; the arm's ``tolerance`` when None.
        approaches : (k, 3) float, optional
            Per target, the direction a hand acts along there (into a face, down onto a top).

        Returns
        -------
        ReachResult
        """
        self._require_open()
        arm = self.robot.arm
        if arm is None:
            return ReachResult(reached=False, target_index=-1, error=math.inf, joints=(), reason="no_arm")
        targets = np.asarray(targets, float).reshape(-1, 3)
        if not np.isfinite(targets).all():
            raise ConfigError("reach: targets must be finite")
        tol = arm.tolerance if tolerance is None else float(tolerance)
        self._set_home()
        self.place(pose)
        rng = np.random.default_rng(IK_SEED)
        seeds = [self._home_arm] + [rng.uniform(self._seed_lower, self._seed_upper) for _ in range(IK_SEEDS - 1)]
        if approaches is not None:
            approaches = np.asarray(approaches, float).reshape(-1, 3)
            if len(approaches) != len(targets) or not np.isfinite(approaches).all():
                raise ConfigError("reach: approaches must be one finite direction per target")
        best_q, best_err, collided, hit = self._home_arm, math.inf, False, None
        for k, target in enumerate(targets):
            oriented: List[Tuple[np.ndarray, Optional[tuple]]] = []
            if approaches is not None and arm.approach_axis and np.linalg.norm(approaches[k]) > 0:
                direction = approaches[k] / np.linalg.norm(approaches[k])
                oriented = [(self._home_arm, quat) for quat in self._turns(direction)]
            nearest = math.inf
            for n, (seed, quat) in enumerate(oriented + [(seed, None) for seed in seeds]):
                if n - len(oriented) == IK_GIVE_UP_SEEDS and nearest > IK_GIVE_UP:
                    break
                q, err = self._ik(target, seed, quat)
                nearest = min(nearest, err)
                if err < best_err:
                    best_q, best_err = q, err
                if err > tol:
                    continue
                self._set_arm(q)
                if quat is not None and self._axis_error(direction) > APPROACH_TOLERANCE:
                    continue
                self._set_arm(q)
                # penetration fails, touching does not (the links' 1 mm margin makes "touching" a little early);
                # the hand may press on what it reaches, not go into it
                if (self._distance(self._arm_links, 0.0) < 0.0
                        or self._distance(sorted(self._hand_links), 0.0) < -HAND_DEPTH):
                    collided = True
                    continue
                hit = (k, q, err)
                break
            if hit is not None:
                break
        self._set_home()
        if hit is not None:
            k, q, err = hit
            return ReachResult(reached=True, target_index=k, error=err, joints=self._named(q), reason="")
        return ReachResult(reached=False, target_index=-1, error=best_err, joints=self._named(best_q),
                           reason="arm_collision" if collided else "out_of_reach")

    def _named(self, q: np.ndarray) -> Tuple[Tuple[str, float], ...]:
        # a continuous joint's angle is only defined modulo a turn
        q = np.where(self._continuous, (q + np.pi) % (2 * np.pi) - np.pi, q)
        return tuple((name, float(v)) for name, v in zip(self.robot.arm.joints, q))

    # -- lifetime --

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self.cid is not None:
            p.disconnect(physicsClientId=self.cid)
            self.cid = None

    def __enter__(self) -> "NavWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
