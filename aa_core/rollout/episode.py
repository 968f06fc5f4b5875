"""What every full-robot executor shares: the scene, retrieval with fallback, IK lines, planning, the record.

:class:`ArmEpisodeRunner` runs one episode (:meth:`ArmEpisodeRunner.run`)
in its :class:`~aa_core.arm.world.ArmWorld`; a skill's executor subclasses
it and supplies what is particular to its end effector (a parallel-jaw grasp
in :mod:`aa_core.skills.grasp.executor`, a multi-finger hand in
:mod:`aa_core.skills.dex_grasp.executor`):

1. **Scene** (:meth:`~ArmEpisodeRunner.draw_scene`). From the episode seed:
   the object's position on the table (``scene.object_x`` / ``object_y``), a
   yaw about the vertical, a mass scale and 0..``max_distractors`` boxes kept
   clear of the object's footprint. The object is dropped from just above the
   table and the scene settles under gravity for ``execution.settle_steps``;
   the settled pose is what the robot is told (perfect perception).
2. **Retrieval.** The ranked candidates (best first; those dropped by earlier
   episodes skipped) are moved from the asset frame into the world by the
   settled pose and cut where the hand would be inside the table
   (``_targets``).
3. **Motions** (``_motions``): goal-set IK and the straight approach and
   lift as chains of IK solutions (:meth:`~ArmEpisodeRunner._line`), then
   :meth:`~ArmEpisodeRunner._plan`: OMPL (straight line first) from the
   current configuration to the start of the approach against table,
   distractors and object with coal (the approach may bring the hand, never
   the arm, into contact with the object: that contact was validated), timed
   by TOPP-RA/ruckig within the scaled joint limits.
4. **Execution** (``_execute``) in PyBullet under position control.
5. **Fallback.** An infeasible candidate is skipped; after a failed execution
   the hand backs off (``_back_off``), the object's new pose is read, the
   remaining candidates are moved with it (the baseline samples again from
   what it now sees), and the next one is tried, until one succeeds,
   ``max_attempts`` have been executed, ``max_candidates`` have been looked
   at or the bank is exhausted.

From the settling on, every 1 / ``RECORD_HZ`` s of simulated time the
record gets the measured joint positions, the joint targets last commanded
and the object's world pose, all three at the same physics step.
"""
from __future__ import annotations

import abc
import logging
import math
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Collection, List, Optional, Sequence, Tuple, Union

import numpy as np

from aa_core.arm.model import ArmModel
from aa_core.arm.planning import (CollisionChecker, box_obstacle, mesh_obstacle, plan, self_collision_pairs,
                                  time_parameterize)
from aa_core.arm.world import ArmWorld, Box
from aa_core.errors import ConfigError, SimulationError
from aa_core.physics.hand_world import convex_pieces
from aa_core.rollout.types import POLICIES, Rollout, RolloutAttempt
from aa_core.schema import Asset, Candidate, Pose
from aa_core.se3 import axis_angle_quat, pose_matrix, quat_to_matrix

# Samples (joints, commands, object pose) recorded per second of simulated time.
RECORD_HZ = 30.0
# IK points along a straight approach or lift (ends included).
LINE_POINTS = 6
# A chain of IK solutions along a line may not jump more than this (rad) between
# neighbours: a jump is a different arm branch, not the straight line.
LINE_MAX_JUMP = 0.35
# Extra height (m) the object is dropped from when the scene is set.
DROP_CLEARANCE = 0.003
# A settled object below this height (m) has fallen off the table.
OFF_TABLE_Z = -0.05

# What _motions returns: the timed motions ("q_grasp" among them), or why not.
Motion = Union[dict, RolloutAttempt]


@dataclass(frozen=True)
class Scene:
    """What was drawn for one episode."""

    position: Tuple[float, float, float]
    quat: Tuple[float, float, float, float]
    mass_scale: float
    boxes: Tuple[Box, ...]
    parameters: Tuple[Tuple[str, float], ...]


def approach_side(approach_world, base_quat=(0.0, 0.0, 0.0, 1.0)) -> str:
    """Where the hand comes from, seen from the robot base: top, front, back, left or right.

    ``approach_world`` points from the hand towards the object (palm to
    fingertips for a gripper, the palm normal for a hand); the hand sits on
    the opposite side of the object.
    """
    a = quat_to_matrix(base_quat).T @ np.asarray(approach_world, dtype=float)
    if a[2] < -0.7:
        return "top"
    if a[2] > 0.7:
        return "bottom"
    side = -a
    if abs(side[0]) >= abs(side[1]):
        return "front" if side[0] < 0 else "back"
    return "left" if side[1] > 0 else "right"


def no_ik(what: str, ik) -> RolloutAttempt:
    """The attempt record of an IK goal (set) that no solve reached; ``ik`` the closest solve."""
    return RolloutAttempt("", "", "ik_infeasible", f"no IK solution for {what} (closest "
                          f"{ik.position_error * 1000:.0f} mm, {math.degrees(ik.rotation_error):.0f} deg)")


def links_below(urdf_path, link: str) -> set:
    """``link`` and every link below it in the URDF tree (a hand and its fingers)."""
    # the reduced pinocchio model loses the parents of the locked finger frames: ask the URDF
    root = ET.parse(urdf_path).getroot()
    children: dict = {}
    for j in root.iter("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j.find("child").get("link"))
    below, todo = set(), [link]
    while todo:
        k = todo.pop()
        if k not in below:
            below.add(k)
            todo.extend(children.get(k, []))
    return below


class ArmEpisodeRunner(abc.ABC):
    """Rollout episodes of one embodiment in its own PyBullet world (module docstring).

    Subclasses set :attr:`SKILL`, call :meth:`_setup` from their constructor
    and implement ``_reset_robot``, ``_targets``, ``_motions``, ``_execute``,
    ``_back_off``, ``_grasp_frame`` and ``baseline_candidates``. Not
    thread-safe; one per process.
    """

    # the skill whose candidates the executor runs (and that its baseline samples)
    SKILL = ""

    def _setup(self, emb, model: ArmModel, world: ArmWorld, hand_root: str,
               logger: Optional[logging.Logger]) -> None:
        """Keep the embodiment view, the arm model and the world; derive the planning sets.

        ``hand_root`` is the end effector's top link: it and the links below
        it are the hand, the one part of the robot allowed to touch the
        object.
        """
        self.emb, self.log = emb, logger or logging.getLogger(type(self).__module__)
        self.ex, self.sc = emb.execution, emb.scene
        self.model, self.world = model, world
        self.vlim = model.velocity_limits * emb.arm.velocity_scale
        self.alim = np.asarray(emb.arm.acceleration_limits) * emb.arm.acceleration_scale
        self.dt = world.time_step
        self.hand_links = links_below(model.urdf_path, hand_root)
        objects = model.collision_objects()
        self._self_pairs = self_collision_pairs(model, [model.home])
        self._hand_geoms = [o.name for o in objects if o.link in self.hand_links]
        root = model.model.frames[1].name
        self._base_geoms = [o.name for o in objects if o.link == root]
        self._pieces_cache: Tuple[str, list] = ("", [])

    def close(self) -> None:
        self.world.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- scene ---------------------------------------------------------------

    def _pieces(self, asset: Asset):
        if self._pieces_cache[0] != asset.asset_id:
            hulls = convex_pieces(asset, self.log)
            self._pieces_cache = (asset.asset_id, [(np.asarray(h.vertices), np.asarray(h.faces)) for h in hulls])
        return self._pieces_cache[1]

    def world_bounds(self, asset: Asset, obj_pose) -> np.ndarray:
        """(2, 3) world bounding box of the object's collision parts at ``obj_pose``."""
        t = pose_matrix(*obj_pose)
        verts = np.vstack([v for v, _ in self._pieces(asset)]) @ t[:3, :3].T + t[:3, 3]
        return np.stack([verts.min(axis=0), verts.max(axis=0)])

    def draw_scene(self, asset: Asset, seed: int) -> Scene:
        """The episode's randomisation, from ``seed`` alone."""
        rng = np.random.default_rng([int(seed), 0x5CE7E])
        sc = self.sc
        yaw = float(rng.uniform(-math.pi, math.pi))
        quat = axis_angle_quat(np.array([0.0, 0.0, 1.0]), yaw)
        x, y = float(rng.uniform(*sc.object_x)), float(rng.uniform(*sc.object_y))
        verts = np.vstack([v for v, _ in self._pieces(asset)]) @ quat_to_matrix(quat).T
        z = float(-verts[:, 2].min() + DROP_CLEARANCE)
        footprint = float(np.linalg.norm(verts[:, :2] - verts[:, :2].mean(axis=0), axis=1).max())
        center = np.array([x, y]) + verts[:, :2].mean(axis=0)
        mass_scale = float(rng.uniform(*sc.mass_scale))
        n_boxes = int(rng.integers(0, sc.max_distractors + 1))
        boxes: List[Box] = []
        for _ in range(n_boxes):
            for _try in range(20):
                size = rng.uniform(*sc.distractor_size, size=3)
                bx, by = float(rng.uniform(*sc.object_x)), float(rng.uniform(sc.object_y[0] - 0.1,
                                                                            sc.object_y[1] + 0.1))
                r_box = 0.5 * float(np.linalg.norm(size[:2]))
                clear = np.linalg.norm(np.array([bx, by]) - center) > footprint + r_box + sc.distractor_clearance
                apart = all(np.linalg.norm(np.array([bx, by]) - np.array(b.position[:2]))
                            > r_box + 0.5 * np.linalg.norm(b.size[:2]) + 0.01 for b in boxes)
                if clear and apart:
                    byaw = float(rng.uniform(-math.pi, math.pi))
                    boxes.append(Box(tuple(map(float, size)), (bx, by, float(size[2] / 2.0 + 1e-4)),
                                     tuple(map(float, axis_angle_quat(np.array([0.0, 0.0, 1.0]), byaw)))))
                    break
        params = (("object_x", x), ("object_y", y), ("object_yaw", yaw), ("mass_scale", mass_scale),
                  ("distractors", float(len(boxes))))
        return Scene((x, y, z), tuple(map(float, quat)), mass_scale, tuple(boxes), params)

    def _obstacles(self, asset: Asset, obj_pose, box_poses, boxes):
        sc = self.sc
        t = np.eye(4)
        t[:3, 3] = [sc.table_center[0], sc.table_center[1], -sc.table_size[2] / 2.0]
        obs = [box_obstacle("table", sc.table_size, t)]
        for i, (b, (pos, quat)) in enumerate(zip(boxes, box_poses)):
            obs.append(box_obstacle(f"distractor_{i}", b.size, pose_matrix(pos, quat)))
        t_obj = pose_matrix(*obj_pose)
        for i, (v, f) in enumerate(self._pieces(asset)):
            obs.append(mesh_obstacle(f"object_{i}", v, f, t_obj, convex=True))
        return obs

    # -- one episode ---------------------------------------------------------

    def run(self, asset: Asset, candidates: Sequence[Candidate], policy: str, episode: int, seed: int,
            dropped: Collection[str] = ()) -> Rollout:
        """Run one episode (module docstring) and return its record.

        Parameters
        ----------
        asset : Asset
        candidates : sequence of Candidate
            Ranked, best first, poses in the asset frame; ignored by the
            baseline.
        policy : str
            ``"bank"`` or ``"baseline"``.
        episode, seed : int
            The scene and every random choice come from ``seed``.
        dropped : collection of str
            Candidate ids not to try.

        Raises
        ------
        ConfigError
            Unknown policy, or candidates of another skill.
        AssetError, SimulationError
            The asset cannot be simulated.
        """
        self._check_request(candidates, policy)
        t0 = time.perf_counter()
        w, ex = self.world, self.ex
        w.steps = 0
        scene = self.draw_scene(asset, seed)
        w.set_scene(asset, scene.position, scene.quat, scene.mass_scale, scene.boxes)
        self._reset_robot()

        times: List[float] = []
        samples: List[Tuple[float, ...]] = []
        commands: List[Tuple[float, ...]] = []
        object_poses: List[Pose] = []
        every = max(1, int(round(1.0 / (RECORD_HZ * self.dt))))

        def recorder(world: ArmWorld):
            if world.steps % every == 0:
                times.append(world.steps * self.dt)
                samples.append(tuple(float(x) for x in world.joint_positions()))
                commands.append(tuple(float(x) for x in world.joint_commands()))
                pos, quat = world.object_pose()
                object_poses.append(Pose(tuple(map(float, pos)), tuple(map(float, quat))))

        def record():
            return dict(times=tuple(times), joint_positions=tuple(samples), joint_commands=tuple(commands),
                        object_poses=tuple(object_poses))

        w.step(ex.settle_steps, recorder)
        obj_pose = w.object_pose()
        base = dict(asset_id=asset.asset_id, asset_uri=asset.uri, asset_name=asset.name, skill=self.SKILL,
                    embodiment=self.emb.name, policy=policy, episode=int(episode), seed=int(seed),
                    randomization=scene.parameters, joint_names=w.joint_names,
                    distractor_poses=tuple(Pose(tuple(map(float, pp)), tuple(map(float, qq)))
                                           for pp, qq in w.box_poses()),
                    object_pose=Pose(tuple(map(float, obj_pose[0])), tuple(map(float, obj_pose[1]))))
        if obj_pose[0][2] < OFF_TABLE_Z:
            return Rollout(success=False, attempts=0, considered=0, message="object fell off the table while settling",
                           wall_time=time.perf_counter() - t0, physics_steps=w.steps, **base, **record())

        rng = np.random.default_rng([int(seed), 0xBA5E])
        # the baseline samples its own (retrieve) and sees nothing of the bank
        pending = [c for c in candidates if c.candidate_id not in frozenset(dropped) and policy == "bank"]
        rounds = 0

        def retrieve(pose):
            """The untried candidates in the world at the object's current pose, table cut applied."""
            nonlocal pending, rounds
            if policy == "baseline":
                # sampled from what the robot sees now, so again after the object has moved
                pending = self.baseline_candidates(asset, pose, rng, ex.max_candidates - considered,
                                                   prefix=f"baseline-{seed}-{rounds}")
            rounds += 1
            if not pending:
                return [], 0
            return self._targets(pending, pose, policy == "baseline")

        log: List[RolloutAttempt] = []
        attempts = considered = 0
        last: Optional[tuple] = None
        success = False
        queue, table_cut = retrieve(obj_pose)
        message = "" if queue or table_cut else "no candidates"
        while queue and attempts < ex.max_attempts and considered < ex.max_candidates:
            cand, target = queue.pop(0)
            pending = [c for c in pending if c.candidate_id != cand.candidate_id]
            considered += 1
            motion = self._motions(asset, obj_pose, w.box_poses(), scene.boxes, target, w.arm_q(), seed)
            if isinstance(motion, RolloutAttempt):
                log.append(RolloutAttempt(cand.candidate_id, cand.anchor_id, motion.outcome, motion.detail))
                continue
            attempts += 1
            ok, detail = self._execute(motion, recorder)
            last = (cand, target, motion["q_grasp"])
            log.append(RolloutAttempt(cand.candidate_id, cand.anchor_id, "succeeded" if ok else "failed", detail,
                                      executed=True))
            if ok:
                success = True
                break
            self._back_off(target, recorder)
            obj_pose = w.object_pose()
            if obj_pose[0][2] < OFF_TABLE_Z:
                message = "object knocked off the table"
                break
            # the failed grasp may have moved the object: the rest of the ranking follows it
            queue, table_cut = retrieve(obj_pose)
        if not success and not message:
            if attempts == 0:
                message = (f"no feasible candidate among {considered} considered "
                           f"({table_cut} more would put the hand in the table)")
            else:
                failed = [a for a in log if a.executed]
                message = f"{attempts} executed candidate(s) failed: {failed[-1].detail}"
        extra = {}
        if last is not None:
            cand, target, q_grasp = last
            g_pos, g_quat, approach = self._grasp_frame(target)
            extra = dict(candidate_id=cand.candidate_id, anchor_id=cand.anchor_id, affordance=cand.affordance,
                         approach_side=approach_side(approach, self.emb.arm.base_quat),
                         grasp_pose=Pose(tuple(map(float, g_pos)), tuple(map(float, g_quat))),
                         ik_solution=tuple(float(x) for x in q_grasp))
        return Rollout(success=success, attempts=attempts, considered=considered, attempt_log=tuple(log),
                       message=message or "succeeded", wall_time=time.perf_counter() - t0, physics_steps=w.steps,
                       **base, **extra, **record())

    def _check_request(self, candidates: Sequence[Candidate], policy: str) -> None:
        """Refuse an unknown policy or candidates of another skill (ConfigError)."""
        if policy not in POLICIES:
            raise ConfigError(f"unknown rollout policy {policy!r} (choose from {', '.join(POLICIES)})")
        others = sorted({c.skill for c in candidates} - {self.SKILL})
        if others:
            raise ConfigError(f"the {self.SKILL} executor cannot run {others} candidates")

    # -- kinematics and planning ----------------------------------------------

    def _line(self, q_start, positions, quats, seed, model: Optional[ArmModel] = None) -> Optional[np.ndarray]:
        """IK chain along ``positions`` (ee_link origins) seeded from ``q_start``; None on a failure or jump.

        ``quats`` is one (4,) orientation for every point or (k, 4), one each.
        """
        model = model or self.model
        quats = np.asarray(quats, dtype=float)
        quats = np.broadcast_to(quats, (len(positions), 4)) if quats.ndim == 1 else quats
        qs = [np.asarray(q_start, dtype=float)]
        for pos, quat in zip(positions, quats):
            r = model.ik(pos, quat, q0=qs[-1], seed=seed, restarts=0)
            if not r.success or float(np.max(np.abs(r.q - qs[-1]))) > LINE_MAX_JUMP:
                return None
            qs.append(r.q)
        return np.array(qs)

    def _plan(self, asset, obj_pose, box_poses, boxes, q_now, approach_path, lift_path, seed,
              model: Optional[ArmModel] = None) -> Motion:
        """Collision checks, the transit to ``approach_path[0]`` and the timing of all three motions.

        ``approach_path`` ends at the grasp and ``lift_path`` starts there
        (joint configurations); ``model`` (the executor's own by default) is
        the arm with the hand as it is during these motions.
        """
        ex, model = self.ex, model or self.model
        # the measured arm may stand a hair outside the limits planning keeps to (the URDF's less
        # joint_margin), e.g. after tracking a path along them: within the URDF's, start at the nearest
        m = model.spec.joint_margin
        if np.all(q_now >= model.lower - m) and np.all(q_now <= model.upper + m):
            q_now = np.clip(q_now, model.lower, model.upper)
        obstacles = self._obstacles(asset, obj_pose, box_poses, boxes)
        obj_names = [o.name for o in obstacles if o.name.startswith("object_")]
        allowed = [(b, "table") for b in self._base_geoms]
        full = CollisionChecker(model, obstacles, self._self_pairs, margin=ex.collision_margin,
                                allowed_contacts=allowed)
        # the validated approach may touch the object with the hand, never with the arm
        near = CollisionChecker(model, obstacles, self._self_pairs, margin=0.0,
                                allowed_contacts=allowed + [(h, o) for h in self._hand_geoms for o in obj_names])
        hit = near.first_collision(approach_path)
        if hit is not None:
            pairs = near.colliding_pairs(approach_path[hit])
            return RolloutAttempt("", "", "plan_failed", "approach collides: " +
                                  ", ".join(f"{a}/{b}" for a, b in pairs[:3]))
        checker = full
        if full.in_collision(q_now):
            checker = near  # after a failed grasp the hand may still touch the object
        transit = plan(checker, q_now, approach_path[0], time_limit=ex.planning_time, seed=int(seed) % (2**31),
                       resolution=ex.planning_resolution)
        if not transit.success:
            return RolloutAttempt("", "", "plan_failed", f"transit: {transit.reason} ({transit.detail})")
        lift_obs = [o for o in obstacles if not o.name.startswith("object_")]
        lift_check = CollisionChecker(model, lift_obs, self._self_pairs, margin=0.0, allowed_contacts=allowed)
        if lift_check.first_collision(lift_path[1:]) is not None:
            return RolloutAttempt("", "", "plan_failed", "lift path collides with the scene")
        try:
            t_transit = time_parameterize(transit.waypoints, self.vlim, self.alim, self.dt)
            t_approach = time_parameterize(approach_path, self.vlim * 0.5, self.alim * 0.5, self.dt,
                                           stop_at_waypoints=False)
            t_lift = time_parameterize(lift_path, self.vlim * 0.5, self.alim * 0.5, self.dt,
                                       stop_at_waypoints=False)
        except SimulationError as exc:
            return RolloutAttempt("", "", "plan_failed", f"timing: {exc}")
        return {"transit": t_transit, "approach": t_approach, "lift": t_lift}

    def _withdraw(self, approach_axis, recorder) -> None:
        """Back the hand out against ``approach_axis`` (``ee_link`` frame) and a little up; no planning.

        It leaves the way it came.
        """
        q = self.world.arm_q()
        pos, quat = self.model.fk(q)
        approach = quat_to_matrix(quat) @ np.asarray(approach_axis, dtype=float)
        out = [pos - s * self.ex.pregrasp_distance * approach + np.array([0, 0, s * 0.05])
               for s in np.linspace(0, 1, LINE_POINTS)[1:]]
        chain = self._line(q, out, quat, 0)
        if chain is None:
            return
        traj = time_parameterize(chain, self.vlim * 0.5, self.alim * 0.5, self.dt, stop_at_waypoints=False)
        self.world.follow(traj.positions, traj.velocities, recorder)

    # -- what an executor supplies --------------------------------------------

    @abc.abstractmethod
    def _reset_robot(self) -> None:
        """The robot at home, its end effector in its starting posture (teleported: before the episode)."""

    @abc.abstractmethod
    def _targets(self, candidates: Sequence[Candidate], obj_pose, world_frame: bool) -> Tuple[list, int]:
        """``[(candidate, target)]`` in the world for the object at ``obj_pose``, and how many the table cut.

        ``world_frame``: the candidates' poses are world poses already (the baseline's).
        """

    @abc.abstractmethod
    def _motions(self, asset, obj_pose, box_poses, boxes, target, q_now, seed) -> Motion:
        """Timed motions for a world target (a dict with ``"q_grasp"``), or the RolloutAttempt saying why not."""

    @abc.abstractmethod
    def _execute(self, motion: dict, recorder) -> Tuple[bool, str]:
        """Run the motions in the world: (success, detail)."""

    @abc.abstractmethod
    def _back_off(self, target, recorder) -> None:
        """Release the object and withdraw after a failed execution."""

    @abc.abstractmethod
    def _grasp_frame(self, target) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(3,) position and (4,) quaternion of ``ee_link`` at the grasp, and the (3,) world approach direction."""

    @abc.abstractmethod
    def baseline_candidates(self, asset: Asset, obj_pose, rng: np.random.Generator, n: int,
                            prefix: str = "baseline") -> List[Candidate]:
        """``n`` candidates sampled without the bank from the object's world pose, poses in the world."""
