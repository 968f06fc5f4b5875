"""Full-robot execution of articulation banks: the Franka Panda opens a movable part along a bank trajectory.

One episode (:meth:`EpisodeRunner.run`):

1. **Task and scene.** From the episode seed: the movable part to open (one
   of the asset's joints), and where the articulated body stands: turned so
   the part's front faces the robot (within ``FACING_JITTER``), its handle
   (else its front's middle) at ``HANDLE_X`` x ``HANDLE_Y`` x ``HANDLE_Z`` in
   front of the arm. The body's base is fixed (furniture does not move); its
   joints are free under the validation protocol's friction and damping.
   The reference point is the middle of the handle's path from the start to
   ``q*``, so the arm stands in front of the whole motion, not only its start.
   As a robot chooses where to stand, up to ``PLACEMENT_TRIES`` placements are
   drawn and the first kept from which the arm can follow the handle's path
   with the gripper square to the part's front (either way round across it);
   this uses the part's geometry, not the bank, so both policies stand alike.
   The part starts where the bank's best opening candidate of that part
   starts, a handle grasp before an edge grasp (closed for a handle, ajar for
   an edge); the goal is that candidate's ``q*``.
2. **Retrieval with fallback.** That part's opening candidates of the same
   primitive and start, best first. Each is re-anchored to where the part
   is now (a failed attempt may have moved it): its contact moves with the
   part, and its waypoints are the analytic ones from the current position
   to ``q*`` (:func:`.candidates.joint_path`, with the candidate's spacing
   and pull tilt).
3. **Motions.** Goal-set IK for the contact and its half-turn about the
   approach axis (a parallel jaw's twin); a straight approach from the
   candidate's approach distance; the waypoints as a chain of IK solutions
   (Cartesian path following, each seeded by its neighbour); OMPL transit and
   TOPP-RA timing as for grasps (:meth:`~aa_core.rollout.episode.ArmEpisodeRunner._plan`),
   with the moving part the one thing the hand may touch and the rest of the
   body an obstacle for the whole arm along the waypoints.
4. **Execution** in PyBullet: the fingers close on the handle or edge, the
   arm tracks the waypoints under position control, and the world settles.
   Success: the joint moved at least the validation's ``pass_fraction`` of
   the way from the episode's start to ``q*``, the same criterion the bank
   was validated by. After a failure the hand opens and withdraws, and the
   next candidate starts from where the part now is.

The no-annotation baseline (policy ``"baseline"``) knows which part to open
but neither its handle nor its joint: it grasps random points of the part's
front, approaching along the front's normal, and pulls straight back by the
distance the bank's waypoints move their contact.
"""
from __future__ import annotations

import logging
import math
import time
from typing import List, Optional, Sequence, Tuple

import numpy as np

from aa_core.arm.composition import robot_urdf
from aa_core.arm.model import ArmModel, ArmSpec
from aa_core.arm.planning import box_obstacle, mesh_obstacle
from aa_core.arm.world import ArmWorld
from aa_core.assets.articulation import Articulation, articulation_of, handle_pieces, outer_normal, panel_piece
from aa_core.errors import ConfigError
from aa_core.physics.articulation_world import ArticulatedBody
from aa_core.rollout.episode import LINE_POINTS, RECORD_HZ, ArmEpisodeRunner, approach_side, no_ik
from aa_core.rollout.types import Rollout, RolloutAttempt
from aa_core.schema import Asset, Candidate, JointModel, Pose
from aa_core.se3 import matrix_to_quat, pose_matrix, quat_to_matrix, rotation_about
from aa_core.skills.articulation.candidates import GRASPING, contact_pose, joint_path, make_candidate, value
from aa_core.skills.articulation.config import ArticulationView

SKILL = "articulation"
# where the part's handle is put in front of the robot (m, robot base frame) and how far the front may turn
HANDLE_X, HANDLE_Y, HANDLE_Z = (0.50, 0.62), (-0.12, 0.12), (0.20, 0.40)
FACING_JITTER = math.radians(10.0)
OPEN_SPEED = 0.1          # m/s per finger when letting go
BASELINE_PULL = 0.25      # m a baseline pull goes when no bank trajectory says how far
FOLLOW_DENSITY = 3
PLACEMENT_TRIES = 8
STAND_CHECKS = 8          # points of the handle's path the placement check solves IK for


class ArticulatedArmWorld(ArmWorld):
    """The arm world with a fixed articulated body instead of a free object."""

    def set_articulated(self, art: Articulation, view: ArticulationView, position, quat,
                        start: Optional[dict] = None) -> None:
        self.require_open()
        self._build()
        self._scenes = getattr(self, "_scenes", 0) + 1
        folder = self._tmp / f"articulated_{self._scenes}"
        folder.mkdir()
        self.articulated = ArticulatedBody(self.cid, art, view.trial, folder, position, quat)
        self.obj = self.articulated.body
        self.pose = (np.asarray(position, float), np.asarray(quat, float))
        self.articulated.reset_joints(start=start)

    def object_pose(self) -> Tuple[np.ndarray, np.ndarray]:
        """The articulated body's base pose (fixed)."""
        return self.pose


class EpisodeRunner(ArmEpisodeRunner):
    """Runs articulation rollout episodes (module docstring) for one embodiment. One per process."""

    SKILL = SKILL

    def __init__(self, view: ArticulationView, logger: Optional[logging.Logger] = None):
        emb = view.hand
        if emb.arm is None or emb.execution is None or emb.scene is None:
            raise ConfigError(f"embodiment {emb.name!r} ({emb.source}) has no arm/execution/scene blocks: "
                              "it cannot run rollouts")
        arm, g = emb.arm, emb.gripper
        model = ArmModel(ArmSpec(urdf=robot_urdf(arm), base_position=arm.base_position, base_quat=arm.base_quat,
                                 ee_link=g.ee_link, tcp_offset=g.tcp_offset, arm_joints=arm.arm_joints,
                                 finger_joints=g.finger_joints, finger_open=view.trial.finger_open,
                                 home=arm.home, joint_margin=arm.joint_margin))
        world = ArticulatedArmWorld(arm, emb.scene, g.ee_link, g.finger_joints, view.trial.time_step,
                                    view.trial.lateral_friction, g.finger_force, logger=logger)
        self._setup(emb, model, world, g.ee_link, logger)
        self.view = view
        self.approach_axis = np.asarray(g.approach_axis, dtype=float)
        # the part and its position the planner's obstacles are built for (_obstacles), set per attempt
        self._state: Tuple[JointModel, float] = (None, 0.0)

    # -- scene -----------------------------------------------------------------

    def _handle_point(self, art: Articulation, joint: JointModel) -> np.ndarray:
        """The part's handle centre, else the middle of its panel's front (asset frame, at ``q0``)."""
        handles = handle_pieces(art, joint)
        if handles:
            return np.mean(np.vstack([pc.mesh.vertices for pc in handles]), axis=0)
        verts = panel_piece(art.pieces_of(joint.moving)).mesh.vertices
        n = outer_normal(art, joint)
        return verts[verts @ n >= (verts @ n).max() - 1e-3].mean(axis=0)

    def place(self, art: Articulation, joint: JointModel, start: float, goal: float, rng: np.random.Generator):
        """The first of ``PLACEMENT_TRIES`` drawn placements from which the handle's path is in reach (docstring)."""
        n = outer_normal(art, joint)
        t0 = joint.motion(start)
        point = t0[:3, :3] @ self._handle_point(art, joint) + t0[:3, 3]
        a, ee_a, ee_c = t0[:3, :3] @ -n, self.approach_axis, np.asarray(self.emb.gripper.closing_axis, float)
        across = np.cross(a, [0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.cross(a, [1.0, 0.0, 0.0])
        across /= np.linalg.norm(across)
        hands = []
        for closing in (across, np.cross(a, across)):
            rot = np.stack([np.cross(closing, a), closing, a], axis=1) @ np.stack(
                [np.cross(ee_c, ee_a), ee_c, ee_a], axis=1).T
            hand = np.eye(4)
            hand[:3, :3], hand[:3, 3] = rot, point - rot @ np.asarray(self.emb.gripper.tcp_offset)
            hands.append([hand] + joint_path(joint, hand, start, goal, STAND_CHECKS))
        drawn = None
        for _ in range(PLACEMENT_TRIES):
            drawn = self.draw_placement(art, joint, start, goal, rng)
            t_w = pose_matrix(drawn[0], drawn[1])
            for path in hands:
                world = [t_w @ x for x in path]
                first = self.model.ik(world[0][:3, 3], matrix_to_quat(world[0][:3, :3]), q0=self.model.home)
                if first.success and self._line(first.q, [x[:3, 3] for x in world[1:]],
                                                np.array([matrix_to_quat(x[:3, :3]) for x in world[1:]]), 0) is not None:
                    return drawn
        return drawn

    def draw_placement(self, art: Articulation, joint: JointModel, start: float, goal: float,
                       rng: np.random.Generator):
        """World pose of the asset frame: the part's front towards the robot, its handle's path in reach."""
        n = outer_normal(art, joint)
        base = quat_to_matrix(self.emb.arm.base_quat)
        # turned about the base's z so the outward normal points back at the robot (its base's -x)
        yaw = math.pi - math.atan2(n[1], n[0]) + float(rng.uniform(-FACING_JITTER, FACING_JITTER))
        rot = base @ rotation_about([0.0, 0.0, 1.0], yaw)
        where = np.array([rng.uniform(*HANDLE_X), rng.uniform(*HANDLE_Y), rng.uniform(*HANDLE_Z)])
        # the middle of the handle's path from start to goal goes there
        mid = joint.motion(0.5 * (start + goal))
        reference = mid[:3, :3] @ self._handle_point(art, joint) + mid[:3, 3]
        position = np.asarray(self.emb.arm.base_position) + base @ where - rot @ reference
        return position, matrix_to_quat(rot), (("part_x", float(where[0])), ("part_y", float(where[1])),
                                               ("part_z", float(where[2])), ("yaw", yaw))

    def _moved_pieces(self, art: Articulation, joint: JointModel, q: float):
        """(static, moving) piece meshes of the body with ``joint`` at ``q``, asset frame."""
        t = joint.motion(q)
        moving = set(joint.moving)
        static = [pc.mesh for pc in art.pieces if pc.link not in moving]
        parts = [(pc.mesh.vertices @ t[:3, :3].T + t[:3, 3], pc.mesh.faces) for pc in art.pieces if pc.link in moving]
        return static, parts

    def _obstacles(self, asset, obj_pose, box_poses, boxes):
        """Table, the body's parts that stay (for the whole arm) and the moving part (the hand may touch it)."""
        sc = self.sc
        t = np.eye(4)
        t[:3, 3] = [sc.table_center[0], sc.table_center[1], -sc.table_size[2] / 2.0]
        obs = [box_obstacle("table", sc.table_size, t)]
        joint, q = self._state
        static, moving = self._moved_pieces(self._art, joint, q)
        t_obj = pose_matrix(*obj_pose)
        obs += [mesh_obstacle(f"frame_{i}", m.vertices, m.faces, t_obj, convex=True) for i, m in enumerate(static)]
        obs += [mesh_obstacle(f"object_{i}", v, f, t_obj, convex=True) for i, (v, f) in enumerate(moving)]
        return obs

    # -- one episode -----------------------------------------------------------

    def run(self, asset: Asset, candidates: Sequence[Candidate], policy: str, episode: int, seed: int,
            dropped=()) -> Rollout:
        """Run one episode (module docstring) and return its record."""
        self._check_request(candidates, policy)
        if policy == "baseline":
            candidates = ()   # it knows the part to open, not the bank's starts or trajectories
        t0 = time.perf_counter()
        art = self._art = articulation_of(asset)
        rng = np.random.default_rng([int(seed), 0xA271])
        joint = art.joints[int(rng.integers(len(art.joints)))]
        # opening from closed by the handle first (the task as people set it), then from ajar by the edge
        pending = sorted((c for c in candidates if c.candidate_id not in frozenset(dropped)
                          and c.params.joint_names[0] == joint.name and c.sub_skill in GRASPING),
                         key=lambda c: GRASPING.index(c.sub_skill))
        if pending:
            best = pending[0]
            start, goal = best.params.joint_positions
            queue = [c for c in pending if c.sub_skill == best.sub_skill
                     and abs(c.params.joint_positions[0] - start) < 1e-9]
        else:
            start, goal, queue = joint.q0, joint.target(self.view.primitives.open_fraction), []
        position, quat, params = self.place(art, joint, start, goal, rng)
        if policy == "baseline":
            queue = self.baseline_candidates(asset, joint, start, goal, rng, self.ex.max_candidates)
        w, ex = self.world, self.ex
        w.steps = 0
        w.set_articulated(art, self.view, position, quat, {joint.name: start})
        self._reset_robot()
        times, samples, commands, object_poses, part = [], [], [], [], []
        every = max(1, int(round(1.0 / (RECORD_HZ * self.dt))))

        def recorder(world):
            if world.steps % every == 0:
                times.append(world.steps * self.dt)
                samples.append(tuple(float(x) for x in world.joint_positions()))
                commands.append(tuple(float(x) for x in world.joint_commands()))
                object_poses.append(Pose(tuple(map(float, position)), tuple(map(float, quat))))
                part.append(world.articulated.q(joint.name))

        w.step(ex.settle_steps, recorder)
        base = dict(asset_id=asset.asset_id, asset_uri=asset.uri, asset_name=asset.name, skill=self.SKILL,
                    embodiment=self.emb.name, policy=policy, episode=int(episode), seed=int(seed),
                    randomization=params + (("q_start", float(start)), ("q_goal", float(goal))),
                    joint_names=w.joint_names, part_joint=joint.name,
                    object_pose=Pose(tuple(map(float, position)), tuple(map(float, quat))))
        log: List[RolloutAttempt] = []
        attempts = considered = 0
        success, last, message = False, None, ""
        while queue and attempts < ex.max_attempts and considered < ex.max_candidates:
            c = queue.pop(0)
            considered += 1
            q_now = w.articulated.q(joint.name)
            self._state = (joint, q_now)
            motion = self._motions_for(asset, art, joint, c, q_now, goal, (position, quat), seed)
            if isinstance(motion, RolloutAttempt):
                log.append(RolloutAttempt(c.candidate_id, c.anchor_id, motion.outcome, motion.detail))
                continue
            attempts += 1
            ok, detail = self._execute_part(motion, c, joint, start, goal, recorder)
            last = (c, motion)
            log.append(RolloutAttempt(c.candidate_id, c.anchor_id, "succeeded" if ok else "failed", detail,
                                      executed=True))
            if ok:
                success = True
                break
            self._back_off(None, recorder)
        if not success:
            if not pending and policy == "bank":
                message = f"the bank holds no opening candidate for {joint.child} ({joint.name})"
            elif attempts == 0:
                message = f"no feasible candidate among {considered} considered"
            else:
                message = f"{attempts} executed candidate(s) failed: {[a for a in log if a.executed][-1].detail}"
        extra = {}
        if last is not None:
            c, motion = last
            g_pos, g_quat = motion["goal"]
            extra = dict(candidate_id=c.candidate_id, anchor_id=c.anchor_id, affordance=c.affordance,
                         approach_side=approach_side(quat_to_matrix(g_quat) @ self.approach_axis,
                                                     self.emb.arm.base_quat),
                         grasp_pose=Pose(tuple(map(float, g_pos)), tuple(map(float, g_quat))),
                         ik_solution=tuple(float(x) for x in motion["q_grasp"]))
        return Rollout(success=success, attempts=attempts, considered=considered, attempt_log=tuple(log),
                       message=message or "succeeded", wall_time=time.perf_counter() - t0, physics_steps=w.steps,
                       times=tuple(times), joint_positions=tuple(samples), joint_commands=tuple(commands),
                       object_poses=tuple(object_poses), part_positions=tuple(part), **base, **extra)

    def _paths(self, art, joint, c: Candidate, q_now: float, goal: float) -> Tuple[np.ndarray, List[np.ndarray]]:
        """The candidate's contact and waypoints (asset frame), re-anchored to the part at ``q_now``."""
        start = c.params.joint_positions[0]
        contact = joint.motion(q_now) @ np.linalg.inv(joint.motion(start)) @ contact_pose(c)
        pull, count = value(c, "linear_pull"), FOLLOW_DENSITY * self.view.primitives.waypoints
        if pull > 0:   # the baseline's straight pull back along its approach
            back = contact[:3, :3] @ self.approach_axis
            path = []
            for k in range(1, count + 1):
                t = contact.copy()
                t[:3, 3] -= pull * k / count * back
                path.append(t)
            return contact, path
        tilt = c.params.directions[1] if len(c.params.directions) > 1 else (0.0, 0.0, 0.0)
        return contact, joint_path(joint, contact, q_now, goal, count, value(c, "spacing", 1.0), tilt)

    def _motions_for(self, asset, art, joint, c, q_now, goal, placement, seed):
        model, t_w = self.model, pose_matrix(*placement)
        contact, path = self._paths(art, joint, c, q_now, goal)
        contact, path = t_w @ contact, [t_w @ x for x in path]
        best = None
        for roll in (0.0, math.pi):
            # a parallel jaw turned half about its approach is the same grasp, and so is its whole path
            r = np.eye(4)
            r[:3, :3] = rotation_about(self.approach_axis, roll)
            goal_t = contact @ r
            ik = model.ik(goal_t[:3, 3], matrix_to_quat(goal_t[:3, :3]), q0=self.world.arm_q(), seed=seed)
            if ik.success and (best is None or np.abs(ik.q - self.world.arm_q()).sum() < best[0]):
                best = (np.abs(ik.q - self.world.arm_q()).sum(), goal_t, [x @ r for x in path], ik)
        if best is None:
            return no_ik("the contact and its half-turn", ik)
        _, goal_t, path, ik = best
        quat = matrix_to_quat(goal_t[:3, :3])
        approach = goal_t[:3, :3] @ self.approach_axis
        distance = value(c, "approach_distance") or self.ex.pregrasp_distance
        back = [goal_t[:3, 3] - s * distance * approach for s in np.linspace(0, 1, LINE_POINTS)[1:]]
        chain = self._line(ik.q, back, quat, seed)
        if chain is None:
            return RolloutAttempt("", "", "ik_infeasible", "no straight approach within the joint limits")
        follow = self._line(ik.q, [x[:3, 3] for x in path], np.array([matrix_to_quat(x[:3, :3]) for x in path]), seed)
        if follow is None:
            return RolloutAttempt("", "", "ik_infeasible", "the waypoints leave the arm's reach or jump branches")
        motion = self._plan(asset, placement, [], [], self.world.arm_q(), chain[::-1], follow, seed)
        if isinstance(motion, dict):
            motion["q_grasp"], motion["goal"] = ik.q, (goal_t[:3, 3], quat)
        return motion

    def _execute_part(self, motion, c, joint, start, goal, recorder) -> Tuple[bool, str]:
        w, ex, trial = self.world, self.ex, self.view.trial
        grasp = c.sub_skill in GRASPING
        w.drive_fingers(trial.finger_open if grasp else 0.0)
        w.follow(motion["transit"].positions, motion["transit"].velocities, recorder)
        w.follow(motion["approach"].positions, motion["approach"].velocities, recorder)
        if grasp:
            w.drive_fingers(0.0, max_velocity=trial.finger_open / (0.75 * ex.close_steps * self.dt))
            w.step(ex.close_steps, recorder)
            if w.finger_contacts() < 2:
                return False, "no_contact_after_close"
        w.follow(motion["lift"].positions, motion["lift"].velocities, recorder)
        w.step(trial.settle_steps, recorder)
        q = w.articulated.q(joint.name)
        progress = (q - start) / (goal - start) if abs(goal - start) > 1e-12 else 0.0
        unit = "rad" if joint.type == "revolute" else "m"
        if progress < trial.pass_fraction:
            return False, f"part_not_opened ({100 * progress:.0f}% of {goal - start:+.3f} {unit})"
        return True, f"opened {100 * progress:.0f}% of {goal - start:+.3f} {unit}"

    # -- the base class's hooks (this executor runs its own episode) ----------

    def _reset_robot(self) -> None:
        self.world.reset_robot(self.model.home, self.view.trial.finger_open)

    def _back_off(self, target, recorder) -> None:
        w, trial = self.world, self.view.trial
        w.drive_fingers(trial.finger_open, max_velocity=OPEN_SPEED)
        w.step(int(trial.finger_open / OPEN_SPEED / self.dt) + 10, recorder)
        self._withdraw(self.approach_axis, recorder)

    def _targets(self, candidates, obj_pose, world_frame: bool):
        raise NotImplementedError("the articulation executor retrieves per movable part (run)")

    def _motions(self, asset, obj_pose, box_poses, boxes, target, q_now, seed):
        raise NotImplementedError("the articulation executor plans per movable part (run)")

    def _execute(self, motion, recorder):
        raise NotImplementedError("the articulation executor executes per movable part (run)")

    def _grasp_frame(self, target):
        raise NotImplementedError("the articulation executor records its grasp frame itself (run)")

    # -- baseline --------------------------------------------------------------

    def baseline_candidates(self, asset: Asset, joint: JointModel, start: float, goal: float,
                            rng: np.random.Generator, n: int) -> List[Candidate]:
        """``n`` grasps at random points of the part's front, pulled straight back (module docstring)."""
        art = self._art
        t = joint.motion(start)
        verts = np.vstack([pc.mesh.vertices for pc in art.pieces_of(joint.moving)]) @ t[:3, :3].T + t[:3, 3]
        normal = t[:3, :3] @ outer_normal(art, joint)
        front = float((verts @ normal).max())
        u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        cu, cv = verts @ u, verts @ v
        # how far the bank's waypoints carry a contact at the front's middle
        middle = front * normal + 0.5 * (cu.min() + cu.max()) * u + 0.5 * (cv.min() + cv.max()) * v
        reach = float(np.linalg.norm((joint.motion(goal) @ np.linalg.inv(t))[:3, :3] @ middle
                                     + (joint.motion(goal) @ np.linalg.inv(t))[:3, 3] - middle)) or BASELINE_PULL
        g = self.emb.gripper
        tcp = np.asarray(g.tcp_offset)
        out = []
        for k in range(int(n)):
            point = (front * normal + rng.uniform(cu.min(), cu.max()) * u + rng.uniform(cv.min(), cv.max()) * v
                     - rng.uniform(0.0, 0.02) * normal)
            a, roll = -normal, rng.uniform(-math.pi, math.pi)
            closing = math.cos(roll) * u + math.sin(roll) * v
            rot = np.stack([np.cross(closing, a), closing, a], axis=1) @ np.stack(
                [np.cross(g.closing_axis, g.approach_axis), g.closing_axis, g.approach_axis], axis=1).T
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = rot, point - rot @ tcp
            c = make_candidate(f"baseline-{k}", asset.asset_id, "", joint, "open_by_handle", pose, g.max_width,
                               (point,), start, goal, a, self.ex.pregrasp_distance, g.ee_link, 0.0)
            values = c.params.values + (("linear_pull", reach),)
            out.append(c.replace(params=c.params.__class__(**{**c.params.__dict__, "values": values})))
        return out

