"""Full-robot execution of pairwise banks (insertion, hanging): the Franka Panda picks, carries, inserts or hangs.

One episode (:meth:`EpisodeRunner.run`), for the active asset (a peg, a ring,
a mug) and the passive partner its bank's poses are in (a hole block, a hook):

1. **Scene**, from the episode seed and the two objects' geometry (where
   they stand does not depend on the bank). The passive object is fixed where it would stand
   in its validation world: its floor (its lowest point, or its frame's
   z = 0 for a fixture that hangs above it, as
   :class:`~aa_core.physics.pair_world.PairWorld` puts the floor) on the
   table top. Its task frame (the best hole of :func:`~.frames.insertion_frames`,
   the best hook or peg of :func:`~.frames.support_frames`; from its
   geometry) goes to ``TASK_X`` x ``TASK_Y`` in front of the robot, on the
   side drawn; a hole block turns by a uniform yaw, a support so that its
   axis points back at the robot (within ``FACING_JITTER``), its tip towards
   the arm. The active object rests on the table on the other side
   (``ACTIVE_X`` x ``ACTIVE_Y``, clear of the passive's footprint), with a
   drawn yaw and mass scale.
2. **The resting face.** The object lies on one of its stable faces
   (:func:`stable_faces` of its hull): for each candidate the face whose up
   direction is nearest the one the object has at the path's start, among
   those on which the candidate's holding grasp, at its grasp and its
   pre-grasp, keeps the open hand above the table. The episode starts with
   the object on the face of the first candidate that can take it, dropped
   at the drawn place and yaw and settled; before a candidate that needs
   another face, and after every executed attempt, it is reset there, as a
   person or a reset routine would between trials (there is no regrasping:
   the object is presented so that its holding grasp can take it). A
   candidate no face serves is cut before the fallback starts, as the
   grasp executor cuts grasps whose hand would be in the table: it is not
   counted among the ``max_candidates`` considered.
3. **Motions**, all planned before the arm moves: goal-set IK for the pick
   grasp and its half-turn about the approach axis (the same grasp of a
   parallel jaw, kept through the whole motion), the straight approach and
   lift as IK chains and OMPL transit to the pre-grasp
   (:meth:`~aa_core.rollout.episode.ArmEpisodeRunner._plan`); then the carry
   to the path's start, planned by OMPL with the held object attached to the
   hand (against the table and the passive object), the candidate's path
   moved into the world by the passive's pose as a chain of IK solutions
   (Cartesian path following, ``FOLLOW_SPACING`` apart), and the retreat
   along the approach axis. Each path segment takes at least the steps it
   was validated with (minimum-jerk, as the validation's carrier moves), so
   the insertion or the lowering is as slow as in validation.
4. **Execution** in PyBullet: transit, approach, close, lift, hold. The
   object's pose in the hand is then measured (perfect perception, as the
   scene's settled pose is) and the carry planned again from the grasp as
   it really is; at the path's start it is measured once more and the path
   and the retreat are planned from there. Then the path, release (fingers
   open over ``release_steps``), retreat, the arm back home out of the way,
   ``settle_steps`` alone and the validation's four horizontal pushes of
   ``perturb_speed``. The two objects are built as the validation world
   builds them (compound bodies with its friction and collision margin),
   and the solver runs ``HOLD_SOLVER_ITERATIONS`` passes while the arm
   holds the object (see there).
5. **Verdict**: the object's poses at the path's end, after settling and at
   the end, in the passive frame, with its penetration into the passive
   object and whether it touches it and the table (the validation's floor),
   make a :class:`~aa_core.physics.pair_world.CarryOutcome` that the skill's
   own judge (:func:`~aa_core.skills.insertion.validation.judge_insertion`,
   :func:`~aa_core.skills.hanging.validation.judge_hanging`) decides: Exec
   uses the criteria the bank was validated by.
6. **Fallback.** An infeasible candidate (IK, planning) is skipped
   without moving; after a failed execution the hand opens, withdraws and
   the arm goes home, the object is reset, and the next ranked candidate is
   tried, up to ``max_attempts`` executed and ``max_candidates`` considered.

The no-annotation baseline is not implemented for the pairwise skills: it
would need a pairwise target to judge by, which only the bank has.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p
import trimesh

from aa_core.arm.composition import robot_urdf
from aa_core.arm.model import ArmModel, ArmSpec
from aa_core.arm.planning import CollisionChecker, Trajectory, box_obstacle, mesh_obstacle, plan, time_parameterize
from aa_core.arm.world import ArmWorld
from aa_core.errors import ConfigError, SimulationError
from aa_core.physics.hand_world import CLOSE_SPEED_FRACTION, MAX_COMPOUND_PIECES, HandWorld, convex_pieces, min_jerk
from aa_core.physics.pair_world import TOUCH, CarryOutcome
from aa_core.rollout.episode import DROP_CLEARANCE, LINE_POINTS, OFF_TABLE_Z, RECORD_HZ, Motion, approach_side, no_ik
from aa_core.rollout.resting import TABLE_CLEARANCE, rolled, stable_faces, takeable_faces
from aa_core.rollout.types import Rollout, RolloutAttempt
from aa_core.schema import Asset, Candidate, Pose
from aa_core.se3 import compose, invert, matrix_to_quat, pose_matrix, rotation_about
from aa_core.skills.grasp.executor import EpisodeRunner as GraspEpisodeRunner
from aa_core.skills.hanging.validation import judge_hanging
from aa_core.skills.insertion.validation import judge_insertion
from aa_core.skills.pairwise.candidates import grasp_in_object, object_path, segment_steps
from aa_core.skills.pairwise.config import PairView
from aa_core.skills.pairwise.frames import insertion_frames, support_frames

# the skills' own verdicts on a trial: the rollout judges by the same
JUDGES = {"insertion": judge_insertion, "hanging": judge_hanging}
# where the passive's task frame goes (m, robot base frame; y on the side drawn) and how far a support may turn
TASK_X, TASK_Y = (0.45, 0.58), (0.0, 0.12)
FACING_JITTER = math.radians(20.0)
# where the active object rests (m, robot base frame; y on the other side) and its margin to the passive's footprint
ACTIVE_X, ACTIVE_Y = (0.40, 0.58), (0.12, 0.26)
FOOTPRINT_MARGIN = 0.03
# a passive object whose lowest point is this far above the table is a fixture in the air (a wall hook)
MOUNTED = 0.10
# m between IK solutions along a path segment (at least LINE_POINTS per segment)
FOLLOW_SPACING = 0.004
# of the velocity and acceleration limits while holding the object
HOLD_SPEED = 0.5
# minimum-jerk profile: peak speed and acceleration per unit travel (T = 1)
MJ_PEAK_SPEED, MJ_PEAK_ACCEL = 1.875, 5.7735
# m/s per finger when letting go after a failure
OPEN_SPEED = 0.1
# draws of the active object's place before giving up on keeping it clear of the passive's footprint
PLACE_TRIES = 20
# m the object is lifted straight off the table before the carry (at most the embodiment's lift_height):
# enough to clear the table; a fixture hanging above it leaves less room than a grasp-and-lift
LIFT = 0.10
# PyBullet's constraint solver passes: its default, and while the arm holds the object. At 50 passes the
# contacts of the flat finger pads on the held object do not converge against the seven joint motors, and
# the object creeps about the closing axis as soon as the arm moves (a 14 deg turn for a 2 rad turn of the
# wrist); at 300 it stays put, as under a real grip. The floating hand of validation does not need it.
SOLVER_ITERATIONS, HOLD_SOLVER_ITERATIONS = 50, 300


@dataclass(frozen=True)
class PairScene:
    """What was drawn for one episode: the passive's world pose and where the active object rests."""

    passive: np.ndarray                 # (4, 4) the passive asset's frame in the world
    active_xy: Tuple[float, float]      # m, the centre of the active object's footprint
    active_yaw: float
    mass_scale: float
    parameters: Tuple[Tuple[str, float], ...]


class PairArmWorld(ArmWorld):
    """The arm world with the passive object fixed in the scene and the active one free on the table."""

    def set_pair(self, active: Asset, partner: Asset, passive_pose: np.ndarray, mass_scale: float,
                 friction: float, margin: float) -> None:
        """A fresh world: robot, table, ``partner`` fixed at ``passive_pose``, ``active`` parked above the table.

        Both objects get the validation's ``friction`` and collision ``margin``
        (PyBullet's default ~1 mm margin would close a 2 mm clearance).
        """
        self.require_open()
        self._build()
        self.solver_iterations(SOLVER_ITERATIONS)
        self._urdf_count = getattr(self, "_urdf_count", 0)
        # the validation world's own builder (HandWorld.urdf_body: a URDF of the convex pieces, whatever
        # their count), run in this client; it reads only cid, _tmp, log and _urdf_count
        self.passive = HandWorld.urdf_body(self, partner, fixed=True)
        mass = float(active.mass) * float(mass_scale)
        if len(active.collision_parts) > MAX_COMPOUND_PIECES:
            self.obj = HandWorld.urdf_body(self, active, fixed=False)
            inertia = np.asarray(p.getDynamicsInfo(self.obj, -1, physicsClientId=self.cid)[2], dtype=float)
        else:
            # a compound body, as the validation world builds it: the collision margin set below reaches its
            # pieces (a URDF's mesh pieces keep PyBullet's ~1 mm, which would eat a 2 mm clearance by half)
            shape, com, inertia, axes = self._shapes.get(active)
            self.obj = p.createMultiBody(baseMass=float(active.mass), baseCollisionShapeIndex=shape,
                                         baseVisualShapeIndex=-1, basePosition=[0.0, 0.0, 0.0],
                                         baseInertialFramePosition=com.tolist(),
                                         baseInertialFrameOrientation=matrix_to_quat(axes).tolist(),
                                         physicsClientId=self.cid)
            if self.obj < 0:
                raise SimulationError(f"PyBullet could not create the body of asset {active.asset_id}")
        self.asset = active
        for body in (self.passive, self.obj):
            p.changeDynamics(body, -1, lateralFriction=friction, collisionMargin=margin, physicsClientId=self.cid)
        p.changeDynamics(self.obj, -1, mass=mass, localInertiaDiagonal=(np.asarray(inertia) * mass_scale).tolist(),
                         physicsClientId=self.cid)
        self._com_in_link = self._inertial(self.obj)
        self._link_in_com = invert(*self._com_in_link)
        com = compose(passive_pose[:3, 3], matrix_to_quat(passive_pose[:3, :3]), *self._inertial(self.passive))
        p.resetBasePositionAndOrientation(self.passive, com[0].tolist(), com[1].tolist(), physicsClientId=self.cid)
        self.place_object((0.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0))

    def _inertial(self, body: int) -> Tuple[np.ndarray, np.ndarray]:
        dyn = p.getDynamicsInfo(body, -1, physicsClientId=self.cid)
        # the base pose PyBullet reports is the inertial frame's; the asset frame is the link frame
        return np.asarray(dyn[3], dtype=float), np.asarray(dyn[4], dtype=float)

    def object_matrix(self) -> np.ndarray:
        """(4, 4) world pose of the active asset's frame."""
        return pose_matrix(*self.object_pose())

    def distance(self) -> float:
        """Deepest signed distance (m, negative inside) between the active and the passive object; inf apart."""
        pts = p.getClosestPoints(self.obj, self.passive, 0.0, physicsClientId=self.cid)
        return min((pt[8] for pt in pts), default=math.inf)

    def touches(self, other: int) -> bool:
        return bool(p.getClosestPoints(self.obj, other, TOUCH, physicsClientId=self.cid))

    def push(self, velocity) -> None:
        """Add ``velocity`` (3,) m/s to the active object's."""
        v, w = p.getBaseVelocity(self.obj, physicsClientId=self.cid)
        p.resetBaseVelocity(self.obj, (np.asarray(v) + np.asarray(velocity, float)).tolist(), w,
                            physicsClientId=self.cid)

    def solver_iterations(self, n: int) -> None:
        p.setPhysicsEngineParameter(numSolverIterations=int(n), physicsClientId=self.cid)

    def finger_positions(self) -> np.ndarray:
        return self.joint_positions()[len(self.arm_joints):]


def _yaw(angle: float) -> np.ndarray:
    return rotation_about([0.0, 0.0, 1.0], angle)


def _angle(a, b) -> float:
    return float(np.arccos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))


def _interpolate(a: np.ndarray, b: np.ndarray, n: int) -> List[np.ndarray]:
    """``n`` poses (4, 4) from just after ``a`` to ``b``: positions on the line, rotations slerped."""
    from scipy.spatial.transform import Rotation, Slerp

    turn = Slerp([0.0, 1.0], Rotation.from_matrix([a[:3, :3], b[:3, :3]]))
    out = []
    for s in np.arange(1, n + 1) / n:
        t = np.eye(4)
        t[:3, :3] = turn(s).as_matrix()
        t[:3, 3] = a[:3, 3] + s * (b[:3, 3] - a[:3, 3])
        out.append(t)
    return out


class EpisodeRunner(GraspEpisodeRunner):
    """Runs insertion or hanging rollout episodes (module docstring) for one embodiment. One per process.

    Parameters
    ----------
    view : PairView
        The pairwise skill's view of an embodiment with ``arm``, ``execution``
        and ``scene`` blocks; its ``skill`` says which skill's candidates run.
    logger : logging.Logger, optional
    """

    SKILL = ""

    def __init__(self, view: PairView, logger: Optional[logging.Logger] = None):
        emb = view.hand
        if emb.arm is None or emb.execution is None or emb.scene is None:
            raise ConfigError(f"embodiment {emb.name!r} ({emb.source}) has no arm/execution/scene blocks: "
                              "it cannot run rollouts")
        if view.skill not in JUDGES:
            raise ConfigError(f"the pairwise executor runs {', '.join(JUDGES)} candidates, not {view.skill!r}")
        arm, g, trial = emb.arm, emb.gripper, view.trial
        model = ArmModel(ArmSpec(urdf=robot_urdf(arm), base_position=arm.base_position, base_quat=arm.base_quat,
                                 ee_link=g.ee_link, tcp_offset=g.tcp_offset, arm_joints=arm.arm_joints,
                                 finger_joints=g.finger_joints, finger_open=trial.finger_open,
                                 home=arm.home, joint_margin=arm.joint_margin))
        world = PairArmWorld(arm, emb.scene, g.ee_link, g.finger_joints, trial.time_step, trial.lateral_friction,
                             g.finger_force, coupling=(trial.coupling_force, trial.coupling_erp), logger=logger)
        self._setup(emb, model, world, g.ee_link, logger)
        self.view, self.trial, self.SKILL = view, trial, view.skill
        self.judge = JUDGES[view.skill]
        self.approach_axis = np.asarray(g.approach_axis, dtype=float)
        self.tcp = np.asarray(g.tcp_offset, dtype=float)
        self._hand_points = self._hand_points_in_ee()
        self._cache: Dict[Tuple[str, str], object] = {}
        self._passive_obs: list = []

    # -- geometry of the two objects (cached per asset) -------------------------

    def _cached(self, kind: str, asset: Asset, make):
        key = (kind, asset.asset_id)
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def _hull(self, asset: Asset) -> trimesh.Trimesh:
        return self._cached("hull", asset, lambda: trimesh.convex.convex_hull(
            np.vstack([np.asarray(h.vertices) for h in convex_pieces(asset, self.log)])))

    def _faces(self, asset: Asset) -> List[np.ndarray]:
        """(3, 3) rotations of the object's stable resting faces on a plane, likeliest first."""
        return self._cached("faces", asset, lambda: stable_faces(self._hull(asset), asset.center_of_mass))

    def _task_frame(self, partner: Asset) -> Tuple[np.ndarray, np.ndarray]:
        """(point, axis) of the passive's best hole or support (its geometry), else its top centre and down."""
        def make():
            if self.SKILL == "insertion":
                frames = insertion_frames(partner, "passive")
            else:
                frames = [s for s in support_frames(partner) if s.kind != "rail"]
            if frames:
                best = max(frames, key=lambda f: f.score)
                return np.asarray(best.point, float), np.asarray(best.axis, float)
            lo, hi = self._bounds(partner)
            return np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]]), np.array([0.0, 0.0, -1.0])
        return self._cached("task", partner, make)

    def _bounds(self, asset: Asset) -> np.ndarray:
        v = np.asarray(self._hull(asset).vertices)
        return np.stack([v.min(axis=0), v.max(axis=0)])

    # -- scene -----------------------------------------------------------------

    def draw_pair_scene(self, asset: Asset, partner: Asset, seed: int) -> PairScene:
        """The episode's placement of both objects, from ``seed`` and their geometry alone (module docstring)."""
        rng = np.random.default_rng([int(seed), 0x9A12])
        point, axis = self._task_frame(partner)
        lo, hi = self._bounds(partner)
        # the validation's floor: the passive's lowest point, or its frame's z = 0 when it hangs above that
        lift = -min(float(lo[2]), 0.0)
        side = float(rng.choice([-1.0, 1.0]))
        x, y = float(rng.uniform(*TASK_X)), side * float(rng.uniform(*TASK_Y))
        jitter = float(rng.uniform(-FACING_JITTER, FACING_JITTER))
        # where the task is entered from: a support's tip (its axis runs root to tip), a hole's mouth (its
        # axis runs inwards)
        out = -axis if self.SKILL == "insertion" else axis
        if np.linalg.norm(out[:2]) > 0.3:
            # a support, or a hole in a side: turned to face the robot's base
            to_base = np.asarray(self.emb.arm.base_position[:2], float) - np.array([x, y])
            yaw = math.atan2(to_base[1], to_base[0]) - math.atan2(out[1], out[0]) + jitter
        else:
            yaw = float(rng.uniform(-math.pi, math.pi))
        passive = np.eye(4)
        passive[:3, :3] = _yaw(yaw)
        passive[:3, 3] = np.array([x, y, lift]) - _yaw(yaw) @ np.array([point[0], point[1], 0.0])
        # the passive's footprint on the table (none for a fixture in the air)
        corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
        world = corners @ passive[:3, :3].T + passive[:3, 3]
        standing = float(world[:, 2].min()) < MOUNTED
        # the active object's footprint radius, whichever face it lies on
        reach = float(np.linalg.norm(np.diff(self._bounds(asset), axis=0))) / 2.0
        ax = ay = 0.0
        for _ in range(PLACE_TRIES):
            ax, ay = float(rng.uniform(*ACTIVE_X)), -side * float(rng.uniform(*ACTIVE_Y))
            gap = np.maximum(np.maximum(world[:, :2].min(axis=0) - (ax, ay), 0.0), np.array([ax, ay])
                             - world[:, :2].max(axis=0))
            if not standing or float(np.linalg.norm(gap)) > reach + FOOTPRINT_MARGIN:
                break
        a_yaw = float(rng.uniform(-math.pi, math.pi))
        mass_scale = float(rng.uniform(*self.sc.mass_scale))
        params = (("passive_x", x), ("passive_y", y), ("passive_z", float(passive[2, 3])), ("passive_yaw", yaw),
                  ("object_x", ax), ("object_y", ay), ("object_yaw", a_yaw), ("mass_scale", mass_scale))
        return PairScene(passive, (ax, ay), a_yaw, mass_scale, params)

    def _rest_pose(self, asset: Asset, scene: PairScene, face: np.ndarray) -> np.ndarray:
        """(4, 4) the active object on ``face`` at the drawn place and yaw, a hair above the table."""
        rot = _yaw(scene.active_yaw) @ face
        v = np.asarray(self._hull(asset).vertices) @ rot.T
        t = np.eye(4)
        t[:3, :3] = rot
        t[:3, 3] = [scene.active_xy[0] - 0.5 * (v[:, 0].min() + v[:, 0].max()),
                    scene.active_xy[1] - 0.5 * (v[:, 1].min() + v[:, 1].max()), -v[:, 2].min() + DROP_CLEARANCE]
        return t

    def resting_faces(self, asset: Asset, grasp: np.ndarray) -> List[int]:
        """Indices into the object's resting faces from which the hand can take it by ``grasp`` (ee_link pose in
        the object's frame)."""
        return takeable_faces(self._hull(asset), self._faces(asset), grasp, self._hand_points, self.approach_axis,
                              self.tcp, self.ex.pregrasp_distance, TABLE_CLEARANCE)

    def face_for(self, asset: Asset, c: Candidate, scene: PairScene) -> int:
        """The resting face ``c``'s grasp takes the object from (index into its faces), or -1 (module docstring).

        Of the faces the grasp can take it from, the one whose up direction is
        nearest the object's at the path's start (the likelier face on a tie).
        """
        faces = self._faces(asset)
        up = (scene.passive @ object_path(c)[0])[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        usable = self.resting_faces(asset, grasp_in_object(c))
        return min(usable, key=lambda k: _angle(faces[k].T @ [0.0, 0.0, 1.0], up), default=-1)

    def _obstacles(self, asset, obj_pose, box_poses, boxes):
        """The table, the passive object (the whole robot keeps off it) and the active object (the hand may touch)."""
        sc = self.sc
        t = np.eye(4)
        t[:3, 3] = [sc.table_center[0], sc.table_center[1], -sc.table_size[2] / 2.0]
        obs = [box_obstacle("table", sc.table_size, t)] + list(self._passive_obs)
        t_obj = pose_matrix(*obj_pose)
        for i, (v, f) in enumerate(self._pieces(asset)):
            obs.append(mesh_obstacle(f"object_{i}", v, f, t_obj, convex=True))
        return obs

    # -- one episode -----------------------------------------------------------

    def run(self, asset: Asset, candidates: Sequence[Candidate], policy: str, episode: int, seed: int,
            dropped=(), partner: Optional[Asset] = None) -> Rollout:
        """Run one episode (module docstring) and return its record.

        Parameters
        ----------
        asset : Asset
            The active object.
        candidates : sequence of Candidate
            Ranked, best first, poses in ``partner``'s frame.
        policy : str
            ``"bank"`` (``"baseline"`` is refused: see the module docstring).
        episode, seed : int
        dropped : collection of str
            Candidate ids not to try.
        partner : Asset
            The passive object the candidates' poses are in.

        Raises
        ------
        ConfigError
            No partner, the baseline policy, an unknown policy or candidates of another skill.
        """
        self._check_request(candidates, policy)
        if policy == "baseline":
            raise ConfigError(f"the {self.SKILL} executor has no no-annotation baseline (its verdict needs a "
                              "bank candidate's target): collect without baseline")
        if partner is None:
            raise ConfigError(f"{self.SKILL} rollouts need the passive partner object the bank's poses are in")
        t0 = time.perf_counter()
        w, ex, trial = self.world, self.ex, self.trial
        w.steps = 0
        scene = self.draw_pair_scene(asset, partner, seed)
        w.set_pair(asset, partner, scene.passive, scene.mass_scale, trial.lateral_friction, trial.collision_margin)
        self._passive_obs = [mesh_obstacle(f"passive_{i}", np.asarray(h.vertices), np.asarray(h.faces),
                                           scene.passive, convex=True)
                             for i, h in enumerate(self._cached("pieces", partner,
                                                                lambda: convex_pieces(partner, self.log)))]
        self._reset_robot()
        times, samples, commands, object_poses = [], [], [], []
        every = max(1, int(round(1.0 / (RECORD_HZ * self.dt))))

        def recorder(world: ArmWorld):
            if world.steps % every == 0:
                times.append(world.steps * self.dt)
                samples.append(tuple(float(x) for x in world.joint_positions()))
                commands.append(tuple(float(x) for x in world.joint_commands()))
                pos, quat = world.object_pose()
                object_poses.append(Pose(tuple(map(float, pos)), tuple(map(float, quat))))

        pending = [c for c in candidates if c.candidate_id not in frozenset(dropped)]
        # the table cut, before anything counts as considered (as the grasp executor cuts hands in the table):
        # a candidate whose holding grasp no resting face leaves open is not looked at
        faces = {c.candidate_id: self.face_for(asset, c, scene) for c in pending}
        table_cut = sum(k < 0 for k in faces.values())
        pending = [c for c in pending if faces[c.candidate_id] >= 0]

        def put(k: int) -> bool:
            """The object on face ``k`` at the drawn place, settled; False if it fell off the table."""
            rest = self._rest_pose(asset, scene, self._faces(asset)[k])
            w.place_object(rest[:3, 3], matrix_to_quat(rest[:3, :3]))
            w.step(ex.settle_steps, recorder)
            return w.object_pose()[0][2] >= OFF_TABLE_Z

        # the scene as it starts: the object on the face the first candidate needs
        face = faces[pending[0].candidate_id] if pending else 0
        settled = put(face)
        first_pose = w.object_pose()
        log: List[RolloutAttempt] = []
        attempts = considered = 0
        success, last, disturbed = False, None, False
        message = "" if settled else "object fell off the table while settling"
        while settled and pending and attempts < ex.max_attempts and considered < ex.max_candidates:
            c = pending.pop(0)
            considered += 1
            k = faces[c.candidate_id]
            if k != face or disturbed:
                # reset between trials: the object back at its place, on the face this candidate takes it from
                face, disturbed = k, False
                if not put(k):
                    message = "object fell off the table while settling"
                    break
            motion = self._motions_for(asset, c, scene, w.object_matrix(), w.arm_q(), seed)
            if isinstance(motion, RolloutAttempt):
                log.append(RolloutAttempt(c.candidate_id, c.anchor_id, motion.outcome, motion.detail))
                continue
            attempts += 1
            disturbed = True
            ok, detail = self._execute_pair(motion, c, scene, seed, recorder)
            last = (c, motion)
            log.append(RolloutAttempt(c.candidate_id, c.anchor_id, "succeeded" if ok else "failed", detail,
                                      executed=True))
            if ok:
                success = True
                break
            if not motion.get("released"):   # still holding the object, or about to
                self._back_off(None, recorder)
                self._go_home(asset, seed, recorder)
        if not success and not message:
            if attempts == 0:
                message = (f"no feasible candidate among {considered} considered ({table_cut} more hold the object "
                           "by a grasp no resting face of it lets the hand take)")
            else:
                message = f"{attempts} executed candidate(s) failed: {[a for a in log if a.executed][-1].detail}"
        base = dict(asset_id=asset.asset_id, asset_uri=asset.uri, asset_name=asset.name, skill=self.SKILL,
                    embodiment=self.emb.name, policy=policy, episode=int(episode), seed=int(seed),
                    randomization=scene.parameters, joint_names=w.joint_names,
                    object_pose=Pose(tuple(map(float, first_pose[0])), tuple(map(float, first_pose[1]))))
        extra = {}
        if last is not None:
            c, motion = last
            g_pos, g_quat = motion["pick"]
            extra = dict(candidate_id=c.candidate_id, anchor_id=c.anchor_id, affordance=c.affordance,
                         approach_side=approach_side(motion["approach_dir"], self.emb.arm.base_quat),
                         grasp_pose=Pose(tuple(map(float, g_pos)), tuple(map(float, g_quat))),
                         ik_solution=tuple(float(x) for x in motion["q_grasp"]))
        return Rollout(success=success, attempts=attempts, considered=considered, attempt_log=tuple(log),
                       message=message or "succeeded", wall_time=time.perf_counter() - t0, physics_steps=w.steps,
                       times=tuple(times), joint_positions=tuple(samples), joint_commands=tuple(commands),
                       object_poses=tuple(object_poses), **base, **extra)

    # -- motions -----------------------------------------------------------------

    def _motions_for(self, asset: Asset, c: Candidate, scene: PairScene, obj: np.ndarray, q_now: np.ndarray,
                     seed: int) -> Motion:
        """Pick (transit, approach, lift) and, from the lift's end, carry, path and retreat; or why not.

        Both half-turns of the hand about its approach axis are tried, the
        cheaper pick first; the one chosen holds for the whole motion.
        """
        ex, model = self.ex, self.model
        g = grasp_in_object(c)
        picks = [rolled(obj @ g, roll, self.approach_axis, self.tcp) for roll in (0.0, math.pi)]
        solved = []
        for roll, pick in zip((0.0, math.pi), picks):
            ik = model.ik(pick[:3, 3], matrix_to_quat(pick[:3, :3]), q0=q_now, seed=seed)
            if ik.success:
                solved.append((ik.cost, roll, pick, ik))
        if not solved:
            return no_ik("the pick grasp and its half-turn", ik)
        why: Optional[RolloutAttempt] = None
        for _, roll, pick, ik in sorted(solved, key=lambda s: s[0]):
            quat = matrix_to_quat(pick[:3, :3])
            approach = pick[:3, :3] @ self.approach_axis
            back = [pick[:3, 3] - s * ex.pregrasp_distance * approach for s in np.linspace(0, 1, LINE_POINTS)[1:]]
            chain = self._line(ik.q, back, quat, seed)
            if chain is None:
                why = RolloutAttempt("", "", "ik_infeasible", "no straight approach within the joint limits")
                continue
            rise = min(LIFT, ex.lift_height)
            up = [pick[:3, 3] + np.array([0.0, 0.0, s * rise]) for s in np.linspace(0, 1, LINE_POINTS)[1:]]
            lift = self._line(ik.q, up, quat, seed)
            if lift is None:
                why = RolloutAttempt("", "", "ik_infeasible", "no straight lift within the joint limits")
                continue
            motion = self._plan(asset, (obj[:3, 3], matrix_to_quat(obj[:3, :3])), [], (), q_now, chain[::-1],
                                lift, seed)
            if isinstance(motion, RolloutAttempt):
                why = motion
                continue
            lifted = obj.copy()
            lifted[2, 3] += rise
            held = rolled(g, roll, self.approach_axis, self.tcp)
            width = 0.5 * float(c.params.widths[0]) if c.params.widths else self.trial.finger_open
            fingers = np.full(2, width)
            carry = self._carry(asset, c, scene, lift[-1], lifted, held, fingers, seed)
            if isinstance(carry, RolloutAttempt):
                why = carry
                continue
            at_start = scene.passive @ object_path(c)[0]
            path = self._follow(asset, c, scene, carry["q_start"], at_start, held, fingers, seed)
            if isinstance(path, RolloutAttempt):
                why = path
                continue
            motion.update(q_grasp=ik.q, roll=roll, pick=(pick[:3, 3], quat), approach_dir=approach)
            return motion
        return why

    def _carry(self, asset: Asset, c: Candidate, scene: PairScene, q_from: np.ndarray, obj: np.ndarray,
               grasp: np.ndarray, fingers: np.ndarray, seed: int) -> Motion:
        """The held object from ``obj`` (at ``q_from``) to the start of ``c``'s path, planned; or why not.

        ``grasp`` is the hand's ee_link pose in the object's frame (as
        planned, or as measured), ``fingers`` the finger joint positions
        holding it. The planner keeps the arm and the object it holds off the
        table and the passive object.
        """
        ex = self.ex
        start = scene.passive @ object_path(c)[0] @ grasp
        ik0 = self.model.ik(start[:3, 3], matrix_to_quat(start[:3, :3]), q0=q_from, seed=seed)
        if not ik0.success:
            return no_ik("the path's start", ik0)
        checker = self._holding_checker(asset, q_from, obj, fingers, ex.collision_margin, ignore_passive=False)
        transit = plan(checker, q_from, ik0.q, time_limit=ex.planning_time, seed=int(seed) % (2**31),
                       resolution=ex.planning_resolution)
        if not transit.success:
            return RolloutAttempt("", "", "plan_failed", f"carry: {transit.reason} ({transit.detail})")
        try:
            carry = time_parameterize(transit.waypoints, self.vlim * HOLD_SPEED, self.alim * HOLD_SPEED, self.dt)
        except SimulationError as exc:
            return RolloutAttempt("", "", "plan_failed", f"timing: {exc}")
        return {"carry": carry, "q_start": ik0.q}

    def _follow(self, asset: Asset, c: Candidate, scene: PairScene, q_from: np.ndarray, obj: np.ndarray,
                grasp: np.ndarray, fingers: np.ndarray, seed: int) -> Motion:
        """From ``q_from`` (the object at ``obj``, held by ``grasp``) along ``c``'s path, then the hand's retreat.

        The path's poses, moved into the world by the passive's pose, become a
        chain of IK solutions ``FOLLOW_SPACING`` apart, seeded each by its
        neighbour; each segment is timed by :meth:`_timed` with its validated
        steps. Along the path the held object meets the passive one, as
        validated; the robot may not. Returns ``{"path": [Trajectory per
        segment], "retreat": Trajectory}`` or why not.
        """
        trial = self.trial
        path = [scene.passive @ t @ grasp for t in object_path(c)]
        steps = segment_steps(c)
        here = pose_matrix(*self.model.fk(q_from))
        points, bounds = [], []
        # a few mm from where the hand is to the path's start (the object as measured), then the path
        for a, b in zip([here] + path[:-1], path):
            n = max(LINE_POINTS - 1, int(math.ceil(np.linalg.norm(b[:3, 3] - a[:3, 3]) / FOLLOW_SPACING)))
            points += _interpolate(a, b, n)
            bounds.append(len(points))
        follow = self._line(q_from, [t[:3, 3] for t in points], np.array([matrix_to_quat(t[:3, :3]) for t in points]),
                            seed)
        if follow is None:
            return RolloutAttempt("", "", "ik_infeasible", "the path leaves the arm's reach or jumps branches")
        end = path[-1]
        out = end.copy()
        out[:3, 3] -= trial.retreat_distance * (end[:3, :3] @ self.approach_axis)
        retreat = self._line(follow[-1], [t[:3, 3] for t in _interpolate(end, out, LINE_POINTS - 1)],
                             matrix_to_quat(end[:3, :3]), seed)
        if retreat is None:
            return RolloutAttempt("", "", "ik_infeasible", "no straight retreat within the joint limits")
        # the hand's own path was checked against the passive object when the candidate was optimized and
        # validated there (its fingers may graze it, as they did then); the arm's was not
        near = self._holding_checker(asset, q_from, obj, fingers, 0.0, ignore_passive=True, hand_may_touch=True)
        hit = near.first_collision(follow[1:])
        if hit is not None:
            pairs = near.colliding_pairs(follow[1 + hit])
            return RolloutAttempt("", "", "plan_failed", "the path collides: " +
                                  ", ".join(f"{a}/{b}" for a, b in pairs[:3]))
        near.detach()
        if near.first_collision(retreat[1:]) is not None:
            return RolloutAttempt("", "", "plan_failed", "the retreat collides with the scene")
        segments, start = [], 0
        # the first stretch closes the gap to the path's start at the approach's pace
        for stop, n in zip(bounds, [0] + list(steps)):
            segments.append(self._timed(follow[start:stop + 1], n * trial.time_step))
            start = stop
        return {"path": segments, "retreat": self._timed(retreat, trial.retreat_steps * trial.time_step)}

    def _holding_checker(self, asset: Asset, q: np.ndarray, obj: np.ndarray, fingers: np.ndarray, margin: float,
                         ignore_passive: bool, hand_may_touch: bool = False) -> CollisionChecker:
        """The arm with its fingers at ``fingers`` holding the active object (at ``obj`` when at ``q``), in the scene.

        ``ignore_passive``: the held object may meet the passive one;
        ``hand_may_touch``: so may the hand (never the rest of the arm).
        """
        holding = self.model.with_fingers(fingers)
        scene_obs = [o for o in self._obstacles(asset, (obj[:3, 3], matrix_to_quat(obj[:3, :3])), [], ())
                     if not o.name.startswith("object_")]
        hull = self._hull(asset)
        shape = self._cached("held", asset, lambda: mesh_obstacle(
            "held", np.asarray(hull.vertices), np.asarray(hull.faces), np.eye(4), convex=True).geometry)
        passive = [o.name for o in scene_obs if o.name.startswith("passive_")]
        allowed = [(b, "table") for b in self._base_geoms]
        if hand_may_touch:
            allowed += [(h, o) for h in self._hand_geoms for o in passive]
        checker = CollisionChecker(holding, scene_obs, self._self_pairs, margin=margin, allowed_contacts=allowed)
        ignore = passive if ignore_passive else ()
        checker.attach("held", shape, self.emb.gripper.ee_link, q, obj, ignore_obstacles=ignore)
        return checker

    def _timed(self, chain: np.ndarray, duration: float) -> Trajectory:
        """Minimum-jerk motion along the joint-space polyline ``chain`` (k, n) in at least ``duration`` s.

        As the validation's carrier moves along a segment; slowed further when
        the held-object limits (``HOLD_SPEED`` of the arm's) ask for it.
        """
        chain = np.asarray(chain, dtype=float)
        travel = np.abs(np.diff(chain, axis=0)).sum(axis=0)
        vlim, alim = self.vlim * HOLD_SPEED, self.alim * HOLD_SPEED
        needed = max(MJ_PEAK_SPEED * float(np.max(travel / vlim)),
                     math.sqrt(MJ_PEAK_ACCEL * float(np.max(travel / alim))))
        n = max(1, int(math.ceil(max(duration, needed) / self.dt - 1e-9)))
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(chain, axis=0), axis=1))])
        s = min_jerk(np.arange(n + 1) / n) * arc[-1]
        pos = np.column_stack([np.interp(s, arc, chain[:, j]) for j in range(chain.shape[1])]) if arc[-1] > 0 \
            else np.repeat(chain[:1], n + 1, axis=0)
        vel = np.gradient(pos, self.dt, axis=0)
        vel[0] = vel[-1] = 0.0
        acc = np.gradient(vel, self.dt, axis=0)
        times = np.arange(n + 1) * self.dt
        return Trajectory(times, pos, vel, acc, float(times[-1]), float(self.dt), "min_jerk")

    # -- execution ---------------------------------------------------------------

    def _execute_pair(self, motion: dict, c: Candidate, scene: PairScene, seed: int, recorder) -> Tuple[bool, str]:
        w, ex, trial = self.world, self.ex, self.trial
        w.drive_fingers(trial.finger_open)
        w.follow(motion["transit"].positions, motion["transit"].velocities, recorder)
        w.follow(motion["approach"].positions, motion["approach"].velocities, recorder)
        speed = trial.finger_open / (CLOSE_SPEED_FRACTION * ex.close_steps * self.dt)
        w.drive_fingers(0.0, max_velocity=speed)
        w.step(ex.close_steps, recorder)
        if w.finger_contacts() < 2:
            return False, "not_held (a finger missed the object at the pick)"
        w.couple_fingers()
        w.solver_iterations(HOLD_SOLVER_ITERATIONS)
        w.follow(motion["lift"].positions, motion["lift"].velocities, recorder)
        w.step(trial.hold_steps, recorder)
        if w.finger_contacts() < 2:
            return False, "not_held (the object slipped out at the lift)"
        # where the object really is in the hand (measured again at the path's start: it may shift a
        # little on the way); the path is followed with that grasp
        carry = self._carry(w.asset, c, scene, *self._held(), seed)
        if isinstance(carry, RolloutAttempt):
            return False, f"not_carried (replanned with the grasp as held: {carry.detail})"
        w.follow(carry["carry"].positions, carry["carry"].velocities, recorder)
        w.step(trial.hold_steps, recorder)
        carry = self._follow(w.asset, c, scene, *self._held(), seed)
        if isinstance(carry, RolloutAttempt):
            return False, f"not_followed (replanned with the grasp as held: {carry.detail})"
        for seg in carry["path"]:
            w.follow(seg.positions, seg.velocities, recorder)
        inv = np.linalg.inv(scene.passive)
        held = w.finger_contacts() >= 2
        at_end, penetration = inv @ w.object_matrix(), w.distance()
        failure = "" if held else "dropped_in_transit"
        w.uncouple_fingers()
        w.drive_fingers(trial.finger_open, max_velocity=trial.finger_open / (0.5 * trial.release_steps * self.dt))
        w.step(trial.release_steps, recorder)
        w.solver_iterations(SOLVER_ITERATIONS)
        w.follow(carry["retreat"].positions, carry["retreat"].velocities, recorder)
        motion["released"] = True
        # the arm leaves for good, as the validation's hand does: nothing it does after this counts
        self._go_home(self.world.asset, seed, recorder)
        w.step(trial.settle_steps, recorder)
        settled = inv @ w.object_matrix()
        if trial.perturb_speed > 0:
            for dx, dy in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)):
                w.push(trial.perturb_speed * (scene.passive[:3, :3] @ np.array([dx, dy, 0.0])))
                w.step(trial.perturb_steps, recorder)
        outcome = CarryOutcome(failure=failure, steps=w.steps, at_path_end=at_end, settled=settled,
                               final=inv @ w.object_matrix(), penetration=float(min(penetration, w.distance())),
                               max_force=0.0, on_passive=w.touches(w.passive), on_ground=w.touches(w.table),
                               held_at_end=held)
        passed, reason, metrics = self.judge(c, outcome, self.view)
        if outcome.failure:
            passed, reason = False, outcome.failure
        shown = ", ".join(f"{k} {v:.3f}" for k, v in metrics if k in ("depth", "depth_after_release", "across",
                                                                           "align_err", "stability"))
        return passed, (f"{self.SKILL} succeeded ({shown})" if passed else f"{reason} ({shown})")

    def _held(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(q, object pose (4, 4), grasp = ee_link pose in the object frame (4, 4), finger positions), measured."""
        w = self.world
        q, obj = w.arm_q(), w.object_matrix()
        return q, obj, np.linalg.inv(obj) @ pose_matrix(*self.model.fk(q)), w.finger_positions()

    def _go_home(self, asset: Asset, seed: int, recorder) -> None:
        """Plan back to the home configuration around the scene and go; stay where it is if no path is found."""
        w, ex = self.world, self.ex
        q = w.arm_q()
        m = self.model.spec.joint_margin
        q = np.clip(q, self.model.lower, self.model.upper) if np.all(q >= self.model.lower - m) and \
            np.all(q <= self.model.upper + m) else q
        obstacles = self._obstacles(asset, w.object_pose(), [], ())
        objects = [o.name for o in obstacles if o.name.startswith("object_")]
        allowed = [(b, "table") for b in self._base_geoms] + [(h, o) for h in self._hand_geoms for o in objects]
        checker = CollisionChecker(self.model, obstacles, self._self_pairs, margin=0.0, allowed_contacts=allowed)
        way = plan(checker, q, self.model.home, time_limit=ex.planning_time, seed=int(seed) % (2**31),
                   resolution=ex.planning_resolution)
        if not way.success:
            self.log.debug("no way home: %s", way.detail)
            return
        traj = time_parameterize(way.waypoints, self.vlim, self.alim, self.dt)
        w.follow(traj.positions, traj.velocities, recorder)

    def _back_off(self, target, recorder) -> None:
        """Open the hand and withdraw along its approach (no planning: it leaves the way it came)."""
        w = self.world
        w.uncouple_fingers()
        w.drive_fingers(self.trial.finger_open, max_velocity=OPEN_SPEED)
        w.step(int(self.trial.finger_open / OPEN_SPEED / self.dt) + 10, recorder)
        w.solver_iterations(SOLVER_ITERATIONS)
        self._withdraw(self.approach_axis, recorder)

    def baseline_candidates(self, asset, obj_pose, rng, n, prefix="baseline"):
        raise ConfigError(f"the {self.SKILL} executor has no no-annotation baseline")
