"""Full-robot execution of navigation banks: the mobile manipulator drives to a bank pose and reaches its target.

One episode (:meth:`EpisodeRunner.run`):

1. **Task and start.** From the episode seed: one of the targets the bank
   holds poses for (a scene object or movable part; the bank's targets, so
   both policies get the same tasks), and where the base starts: a random
   traversable cell of the base's costmap in the region the bank's poses were
   planned in, at least :data:`START_DISTANCE` from the target, with a random
   heading. The scene is the asset's collision pieces, static, as the
   validation has them (:class:`~aa_core.skills.navigation.world.NavWorld`).
2. **Retrieval with fallback.** The target's retained poses, best first
   (those dropped by earlier episodes skipped), until one succeeds,
   ``max_attempts`` have been executed or ``max_candidates`` looked at.
3. **Motions**, planned from where the robot is, never taken from the bank:
   the optimizer's planner (A* on the inflated costmap, then the DWB-style
   refinement under the embodiment's base model and planning block) from the
   base's current pose to the candidate's pose; when it finds no drive, nav2's
   spin recovery (:data:`RECOVERY_TURNS`: the first turn on the spot from
   whose end a drive is found is made, and the drive planned again), else the
   pose is skipped (``plan_failed``). Once the base has stopped: IK of the arm
   for the candidate's target point from there (the validation's
   :meth:`~aa_core.skills.navigation.world.NavWorld.reach`, in a kinematic
   copy of the world), an OMPL RRTConnect path from the tucked arm to it
   (:func:`aa_core.arm.planning.plan`; the arm's links may not touch the
   scene, the hand only within :data:`HAND_FREE` of the target) and TOPP-RA
   timing; no IK or no path fails the attempt (the base has driven).
4. **Execution** in PyBullet with dynamics. The base is the URDF's three
   virtual joints (``root_x_axis_joint``, ``root_y_axis_joint``,
   ``root_z_rotation_joint``), driven as ManiSkill drives its mobile robots:
   joint motors under position control track the refined poses (the
   commands integrated), interpolated between control periods; every other
   joint holds its home position, then the arm follows its path. Success: no
   robot link but the hand touched the scene during the episode (contact
   points, every physics step), the base stopped within the validation's goal
   tolerance of the pose, and the end effector came to rest within the arm's
   reach tolerance of the target point. After a failure the arm tucks again
   and the next pose is tried from where the base now is.

The no-annotation baseline (policy ``"baseline"``) is what a navigation stack
does with an object's position alone: the goal is the target's centre moved
to the nearest traversable cell within :data:`BASELINE_SHIFT` (nav2 moves a
goal that lies in an obstacle), facing the centre, then the next nearest
cells at least :data:`BASELINE_SPACING` apart; from there the arm reaches for
the nearest of the target's points the bank acts on. So it is told which
object and where a hand would act on it; it is not told where to stand.

Every 1 / ``RECORD_HZ`` s of simulated time the record gets every movable
joint of the robot (the three virtual joints first: a robot_state_publisher
replaying them moves the base) and the joint targets last commanded; the
scene does not move, so no object poses are recorded. Poses are in the
scene's frame, which is the world: the URDF's root link stays where
:func:`root_pose` says.
"""
from __future__ import annotations

import logging
import math
import time
from typing import Collection, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pybullet as p

from aa_core.errors import ConfigError
from aa_core.rollout.episode import RECORD_HZ, approach_side
from aa_core.rollout.types import POLICIES, Rollout, RolloutAttempt
from aa_core.schema import Asset, Candidate, Pose
from aa_core.se3 import axis_angle_quat
from aa_core.skills.navigation.config import NavView
from aa_core.skills.navigation.generation import AFFORDANCE, goal_of, reach_of, scene_of, start_of
from aa_core.skills.navigation.types import wrap_angle
from aa_core.skills.navigation.world import NavWorld

SKILL = "navigation"
VIRTUAL_JOINTS = ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint")
TIME_STEP = 1.0 / 240.0
# m the start keeps from the target's centre, so every episode drives somewhere
START_DISTANCE = 1.5
# s held after the drive and after the arm's motion before the outcome is measured
SETTLE = 0.5
# the arm's planner (OMPL RRTConnect through aa_core.arm.planning): s per plan, rad between checked states
ARM_PLAN_TIME, ARM_RESOLUTION = 5.0, 0.03
# m from the target point within which the hand may touch the scene (its last approach)
HAND_FREE = 0.08
# of each joint's URDF velocity limit the arm moves at; acceleration limit per unit of that speed (1/s)
ARM_SPEED, ARM_ACCEL = 0.5, 2.0
DEFAULT_JOINT_SPEED = 1.0       # rad/s or m/s for a joint whose URDF gives none
DEFAULT_EFFORT = 200.0          # N or N m for a joint whose URDF gives none
BASE_FORCE = 1e4                # N (N m): the virtual joints' motors, stiff like the rigid base they stand for
MAX_ATTEMPTS, MAX_CANDIDATES, DROP_AFTER = 3, 12, 3
# rad the base turns on the spot when no drive from where it stands reaches the pose (nav2's spin recovery)
RECOVERY_TURNS = (math.pi / 2, -math.pi / 2, math.pi)
BASELINE_SHIFT = 2.0            # m the baseline's goal may move from the target's centre
BASELINE_SPACING = 0.3          # m between successive baseline goals
BASELINE_POINTS = 3             # of the target's points the baseline's arm tries, the nearest


def root_pose(robot) -> Pose:
    """World pose of the URDF's root link during episodes (where :meth:`NavWorld.place` puts it for (0, 0, 0))."""
    return Pose((0.0, 0.0, float(robot.base_height)), tuple(float(x) for x in axis_angle_quat(
        np.array([0.0, 0.0, 1.0]), robot.base_yaw)))


class DriveWorld(NavWorld):
    """The navigation world with dynamics: the base moves through its URDF's virtual joints (module docstring)."""

    def __init__(self, view: NavView, logger: Optional[logging.Logger] = None):
        super().__init__(view.robot, logger)
        missing = [j for j in VIRTUAL_JOINTS if j not in self._joint]
        if missing:
            self.close()
            raise ConfigError(f"robot {view.robot.name!r}: rollouts drive the base through the virtual joints "
                              f"{', '.join(VIRTUAL_JOINTS)}; the URDF has no {', '.join(missing)}")
        p.setGravity(0, 0, -9.81, physicsClientId=self.cid)
        p.setTimeStep(TIME_STEP, physicsClientId=self.cid)
        # the wheels stand on the floor; a fixed base pressing on it would only cost contact solving
        for link in [-1] + list(range(p.getNumJoints(self.body, physicsClientId=self.cid))):
            p.setCollisionFilterPair(self.body, self.floor, link, -1, 0, physicsClientId=self.cid)
        infos = [p.getJointInfo(self.body, i, physicsClientId=self.cid) for i in self._dofs]
        self.joint_names = tuple(info[1].decode() for info in infos)
        self._effort = np.array([info[10] if info[10] > 0 else DEFAULT_EFFORT for info in infos])
        self._effort[[self._dofs.index(self._joint[j]) for j in VIRTUAL_JOINTS]] = BASE_FORCE
        self._col = {name: k for k, name in enumerate(self.joint_names)}
        self.commands = np.zeros(len(self._dofs))
        self.steps = 0

    def speeds(self, names: Sequence[str]) -> np.ndarray:
        out = []
        for name in names:
            v = p.getJointInfo(self.body, self._joint[name], physicsClientId=self.cid)[11]
            out.append(v * ARM_SPEED if v > 0 else DEFAULT_JOINT_SPEED)
        return np.array(out)

    def reset(self, base_pose) -> None:
        """The robot at home with its base at ``base_pose`` (x, y, yaw), the URDF root at the origin, at rest."""
        self._set_home()
        self.place((0.0, 0.0, 0.0))
        for name, q in zip(VIRTUAL_JOINTS, self._virtual(base_pose)):
            p.resetJointState(self.body, self._joint[name], float(q), physicsClientId=self.cid)
        self.commands = self.positions()
        self._command()

    def _virtual(self, pose) -> np.ndarray:
        # place() turns the root by base_yaw: the virtual joints' axes turn with it
        x, y, yaw = (float(v) for v in pose)
        c, s = math.cos(self.robot.base_yaw), math.sin(self.robot.base_yaw)
        return np.array([c * x + s * y, -s * x + c * y, yaw])

    def base_pose(self) -> np.ndarray:
        """(x, y, yaw) of the base now."""
        jx, jy, yaw = (self.positions()[self._col[j]] for j in VIRTUAL_JOINTS)
        c, s = math.cos(self.robot.base_yaw), math.sin(self.robot.base_yaw)
        return np.array([c * jx - s * jy, s * jx + c * jy, float(wrap_angle(yaw))])

    def positions(self) -> np.ndarray:
        return np.array([s[0] for s in p.getJointStates(self.body, self._dofs, physicsClientId=self.cid)])

    def arm_q(self) -> np.ndarray:
        q = self.positions()
        return np.array([q[self._col[j]] for j in self.robot.arm.joints])

    def ee_position(self) -> np.ndarray:
        return np.asarray(p.getLinkState(self.body, self._ee, computeForwardKinematics=True,
                                         physicsClientId=self.cid)[4], float)

    def set_targets(self, names: Sequence[str], values) -> None:
        for name, v in zip(names, values):
            self.commands[self._col[name]] = float(v)

    def _command(self) -> None:
        p.setJointMotorControlArray(self.body, self._dofs, p.POSITION_CONTROL, targetPositions=self.commands.tolist(),
                                    forces=self._effort.tolist(), physicsClientId=self.cid)

    def step(self, contacts: Dict[str, int], recorder) -> None:
        """One physics step under the current targets; contacts with the scene counted as ``hand`` or ``body``."""
        self._command()
        p.stepSimulation(physicsClientId=self.cid)
        self.steps += 1
        for c in p.getContactPoints(bodyA=self.body, physicsClientId=self.cid):
            if c[2] in self._scene_ids and c[8] < 0.0:
                contacts["hand" if c[3] in self._hand_links else "body"] += 1
        recorder(self)


class EpisodeRunner:
    """Runs navigation rollout episodes (module docstring) for one embodiment. One per process."""

    SKILL = SKILL

    def __init__(self, view: NavView, logger: Optional[logging.Logger] = None):
        from aa_core.skills import get

        get(SKILL).rollout_robot(view)   # refuses a base without an arm
        self.view, self.log = view, logger or logging.getLogger(__name__)
        self.world = DriveWorld(view, self.log)
        # the planner's own copy: IK and path checks never disturb the simulation
        self.model = DriveWorld(view, self.log)

    def close(self) -> None:
        self.world.close()
        self.model.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- task ------------------------------------------------------------------

    def draw_task(self, asset: Asset, candidates: Sequence[Candidate], seed: int):
        """(anchor id, target centre, start pose, its parameters, the target's candidates) from ``seed`` and the
        bank's targets."""
        rng = np.random.default_rng([int(seed), 0x4A7])
        by_anchor: Dict[str, List[Candidate]] = {}
        for c in candidates:
            by_anchor.setdefault(c.anchor_id, []).append(c)
        anchors = sorted(by_anchor)
        if not anchors:
            raise ConfigError("navigation rollouts need the bank's candidates (its targets) for either policy")
        k = int(rng.integers(len(anchors)))
        anchor = anchors[k]
        first = by_anchor[anchor][0]
        centre = np.asarray(first.target.points[0], float)
        _, _, cmap = scene_of(asset, self.view)
        region = cmap.component(start_of(first)[:2])
        free = np.argwhere(~np.asarray(cmap.lethal))
        cells = cmap.grid.centre_of(free)
        keep = (cmap.component(cells) == region) & (np.linalg.norm(cells - centre[:2], axis=1) >= START_DISTANCE)
        cells = cells[keep] if keep.any() else cells[cmap.component(cells) == region]
        xy = cells[int(rng.integers(len(cells)))]
        start = np.array([xy[0], xy[1], float(rng.uniform(-math.pi, math.pi))])
        params = (("target", float(k)), ("start_x", float(start[0])), ("start_y", float(start[1])),
                  ("start_yaw", float(start[2])))
        return anchor, centre, start, params, by_anchor[anchor]

    def baseline_goals(self, asset: Asset, centre: np.ndarray, n: int) -> List[np.ndarray]:
        """Goals (x, y, yaw) nearest the target's centre on traversable cells, facing it (module docstring)."""
        _, _, cmap = scene_of(asset, self.view)
        free = np.argwhere(~np.asarray(cmap.lethal))
        cells = cmap.grid.centre_of(free)
        d = np.linalg.norm(cells - centre[:2], axis=1)
        order = np.argsort(d, kind="stable")
        goals: List[np.ndarray] = []
        for i in order:
            if d[i] > BASELINE_SHIFT or len(goals) >= n:
                break
            xy = cells[i]
            if all(np.linalg.norm(xy - g[:2]) >= BASELINE_SPACING for g in goals):
                to = centre[:2] - xy
                goals.append(np.array([xy[0], xy[1], math.atan2(to[1], to[0])]))
        return goals

    # -- one episode -------------------------------------------------------------

    def run(self, asset: Asset, candidates: Sequence[Candidate], policy: str, episode: int, seed: int,
            dropped: Collection[str] = ()) -> Rollout:
        """Run one episode (module docstring) and return its record.

        Raises
        ------
        ConfigError
            Unknown policy, candidates of another skill or none at all.
        """
        if policy not in POLICIES:
            raise ConfigError(f"unknown rollout policy {policy!r} (choose from {', '.join(POLICIES)})")
        others = sorted({c.skill for c in candidates} - {SKILL})
        if others:
            raise ConfigError(f"the {SKILL} executor cannot run {others} candidates")
        t0 = time.perf_counter()
        view, w = self.view, self.world
        anchor, centre, start, params, own = self.draw_task(asset, candidates, seed)
        points = [reach_of(c) for c in own]
        if policy == "bank":
            queue = [(c.candidate_id, goal_of(c), [reach_of(c)], c)
                     for c in own if c.candidate_id not in frozenset(dropped)]
        else:
            queue = [(f"baseline-{seed}-{k}", g, _nearest(points, g), None)
                     for k, g in enumerate(self.baseline_goals(asset, centre, MAX_CANDIDATES))]
        w.set_scene(asset)
        self.model.set_scene(asset)
        w.steps = 0
        w.reset(start)

        times, samples, commands = [], [], []
        every = max(1, int(round(1.0 / (RECORD_HZ * TIME_STEP))))

        def recorder(world: DriveWorld):
            if world.steps % every == 0:
                times.append(world.steps * TIME_STEP)
                samples.append(tuple(float(x) for x in world.positions()))
                commands.append(tuple(float(x) for x in world.commands))

        recorder(w)
        log: List[RolloutAttempt] = []
        attempts = considered = 0
        success, last, message = False, None, ""
        contacts = {"hand": 0, "body": 0}
        while queue and attempts < MAX_ATTEMPTS and considered < MAX_CANDIDATES:
            cid, goal, targets, cand = queue.pop(0)
            considered += 1
            before = dict(contacts)
            motion, spun = self._drive_plan(asset, w.base_pose(), goal), 0.0
            if isinstance(motion, str):
                motion, spun = self._recover(asset, goal, motion, contacts, recorder)
            if isinstance(motion, str):
                log.append(RolloutAttempt(cid, anchor, "plan_failed", motion))
                continue
            attempts += 1
            self._drive(motion.poses, motion.dt, contacts, recorder)
            end = w.base_pose()
            xy_err = float(np.linalg.norm(end[:2] - goal[:2]))
            yaw_err = abs(float(wrap_angle(end[2] - goal[2])))
            failure, notes = "", []
            if spun:
                notes.append(f"after turning {math.degrees(spun):.0f} deg on the spot to replan")
            if contacts["body"] > before["body"]:
                failure = "collision while driving"
            elif xy_err > view.validation.xy_tolerance or yaw_err > view.validation.yaw_tolerance:
                failure = f"goal not reached ({xy_err * 100:.1f} cm, {math.degrees(yaw_err):.1f} deg off)"
            q_arm, target, path = None, None, None
            if not failure:
                arm = self._arm_plan(end, targets, seed)
                if isinstance(arm, str):
                    failure = arm
                else:
                    q_arm, target, path = arm
                    before = dict(contacts)
                    self._follow(path, contacts, recorder)
                    err = float(np.linalg.norm(w.ee_position() - target))
                    if contacts["body"] > before["body"]:
                        failure = "the arm touched the scene"
                    elif err > view.robot.arm.tolerance:
                        failure = f"target not reached ({err * 1000:.0f} mm off)"
                    elif contacts["hand"] > before["hand"]:
                        notes.append(f"the hand touching the scene for {contacts['hand'] - before['hand']} steps "
                                     "at the end")
            ok = not failure
            last = (cid, goal, target if target is not None else targets[0][0], q_arm, cand)
            detail = (failure or "reached") + (f" ({'; '.join(notes)})" if notes else "")
            log.append(RolloutAttempt(cid, anchor, "succeeded" if ok else "failed", detail, executed=True))
            if ok:
                success = True
                break
            if path is not None:
                self._tuck(path, contacts, recorder)
        if not success:
            if attempts == 0:
                message = f"no feasible pose among {considered} considered" if considered else "no candidates"
            else:
                message = f"{attempts} executed pose(s) failed: {[a for a in log if a.executed][-1].detail}"
        extra = {}
        if last is not None:
            cid, goal, target, q_arm, cand = last
            quat = tuple(float(x) for x in axis_angle_quat(np.array([0.0, 0.0, 1.0]), float(goal[2])))
            facing = np.array([target[0] - goal[0], target[1] - goal[1], 0.0])
            extra = dict(candidate_id=cid, anchor_id=anchor, affordance=cand.affordance if cand else AFFORDANCE,
                         approach_side=approach_side(facing / max(np.linalg.norm(facing), 1e-9), quat),
                         grasp_pose=Pose(tuple(float(x) for x in target), quat),
                         ik_solution=tuple(float(x) for x in q_arm) if q_arm is not None else ())
        return Rollout(asset_id=asset.asset_id, asset_uri=asset.uri, asset_name=asset.name, skill=SKILL,
                       embodiment=view.name, policy=policy, episode=int(episode), seed=int(seed), success=success,
                       attempts=attempts, considered=considered, joint_names=w.joint_names, times=tuple(times),
                       joint_positions=tuple(samples), joint_commands=tuple(commands),
                       randomization=params,
                       attempt_log=tuple(log), message=message or "succeeded",
                       wall_time=time.perf_counter() - t0, physics_steps=w.steps, **extra)

    # -- motions -----------------------------------------------------------------

    def _drive_plan(self, asset: Asset, start: np.ndarray, goal: np.ndarray):
        """The refined drive from ``start`` to ``goal``, or why there is none."""
        from aa_core.skills.navigation.planning import plan

        _, _, cmap = scene_of(asset, self.view)
        if not cmap.free(start[:2]):
            return "the base stands where its costmap is lethal"
        refined = plan(self.view.robot.base, cmap, start, goal, self.view.planning)
        if not refined.reached:
            return f"no drive to the pose ({refined.reason or 'not reached'})"
        return refined

    def _recover(self, asset: Asset, goal: np.ndarray, why: str, contacts, recorder):
        """nav2's spin recovery: the first of :data:`RECOVERY_TURNS` from whose end the planner reaches ``goal``
        is turned on the spot and the drive planned again from where the base then is; (drive, turn) or
        (why not, 0)."""
        w = self.world
        for turn in RECOVERY_TURNS:
            here = w.base_pose()
            if isinstance(self._drive_plan(asset, here + np.array([0.0, 0.0, turn]), goal), str):
                continue
            rate = 0.5 * self.view.robot.base.max_yaw_rate
            steps = max(2, int(math.ceil(abs(turn) / rate / self.view.planning.dt)))
            spin = here + np.outer(np.linspace(0.0, 1.0, steps + 1), [0.0, 0.0, turn])
            self._drive(spin, self.view.planning.dt, contacts, recorder)
            motion = self._drive_plan(asset, w.base_pose(), goal)
            if not isinstance(motion, str):
                return motion, turn
        return why, 0.0

    def _drive(self, poses, dt: float, contacts, recorder) -> None:
        """The base through ``poses`` (n, 3), one every ``dt`` s, then held while the world settles."""
        w = self.world
        poses = np.asarray(poses, float).copy()
        poses[:, 2] = np.unwrap(poses[:, 2])
        # the virtual yaw joint is continuous: the path starts where the joint is, not at its wrapped value
        poses[:, 2] += w.positions()[w._col[VIRTUAL_JOINTS[2]]] - poses[0, 2]
        n = max(1, int(round(dt / TIME_STEP)))
        for a, b in zip(poses[:-1], poses[1:]):
            for s in range(1, n + 1):
                w.set_targets(VIRTUAL_JOINTS, w._virtual(a + (b - a) * s / n))
                w.step(contacts, recorder)
        for _ in range(int(SETTLE / TIME_STEP)):
            w.step(contacts, recorder)

    def _arm_plan(self, pose: np.ndarray, targets: Sequence[np.ndarray], seed: int):
        """(IK solution, the target it reaches, timed joint trajectory) from the tucked arm at ``pose``, or why not."""
        from aa_core.arm.planning import plan, time_parameterize

        m = self.model
        points = np.array([t for t, _ in targets], float)
        approaches = None if any(a is None for _, a in targets) else np.array([a for _, a in targets], float)
        r = m.reach(pose, points, approaches=approaches)
        if not r.reached:
            return f"no IK for the target from where the base stopped ({r.reason}, {r.error * 1000:.0f} mm)"
        home = self.world.arm_q()
        goal = np.array([q for _, q in r.joints])
        # a continuous joint turns the short way round
        goal = np.where(m._continuous, home + np.asarray(wrap_angle(goal - home)), goal)
        target = points[r.target_index]
        checker = _ArmChecker(m, pose, home, goal, target)
        found = plan(checker, home, goal, time_limit=ARM_PLAN_TIME, seed=int(seed), resolution=ARM_RESOLUTION)
        if not found.success:
            return f"no arm path to the IK solution ({found.reason}: {found.detail})"
        speed = self.world.speeds(self.view.robot.arm.joints)
        timed = time_parameterize(found.waypoints, speed, speed * ARM_ACCEL, dt=TIME_STEP)
        return goal, target, timed.positions

    def _follow(self, positions: np.ndarray, contacts, recorder) -> None:
        """The arm through ``positions`` (one per physics step), then held while the world settles."""
        w, names = self.world, self.view.robot.arm.joints
        for q in positions:
            w.set_targets(names, q)
            w.step(contacts, recorder)
        for _ in range(int(SETTLE / TIME_STEP)):
            w.step(contacts, recorder)

    def _tuck(self, path: np.ndarray, contacts, recorder) -> None:
        """Back along the arm's last trajectory to the tucked arm."""
        self._follow(path[::-1], contacts, recorder)


class _ArmChecker:
    """:func:`aa_core.arm.planning.plan`'s collision checker on the kinematic world, the base at one pose.

    A configuration collides when an arm link is inside the scene, or a hand link is while the end effector is
    more than :data:`HAND_FREE` (m) from the target: the hand may touch what it reaches for, as the validation
    allows, nothing else.
    """

    def __init__(self, world: DriveWorld, pose, start, goal, target):
        self.world, self.target = world, np.asarray(target, float)
        lower, upper = np.array(world._lower), np.array(world._upper)
        span = np.maximum(np.abs(start), np.abs(goal)) + math.pi
        self.lower = np.where(np.isfinite(lower), lower, -span)
        self.upper = np.where(np.isfinite(upper), upper, span)
        world._set_home()
        world.place(pose)

    def colliding_pairs(self, q) -> List[Tuple[str, str]]:
        return [("arm", "scene")] if self.in_collision(q) else []

    def in_collision(self, q) -> bool:
        w = self.world
        w._set_arm(np.asarray(q, float))
        if w._distance(w._arm_links, 0.0) < 0.0:
            return True
        if w._distance(sorted(w._hand_links), 0.0) >= 0.0:
            return False
        return float(np.linalg.norm(w.ee_position() - self.target)) > HAND_FREE

    def first_collision(self, path) -> Optional[int]:
        for k, q in enumerate(np.asarray(path, float)):
            if self.in_collision(q):
                return k
        return None


def _nearest(points: Sequence[tuple], goal: np.ndarray) -> List[tuple]:
    """The :data:`BASELINE_POINTS` distinct (point, approach) nearest the base at ``goal``, nearest first."""
    distinct: List[tuple] = []
    for q in sorted(points, key=lambda q: float(np.linalg.norm(q[0][:2] - goal[:2]))):
        if all(np.linalg.norm(q[0] - d[0]) > 1e-3 for d in distinct):
            distinct.append(q)
    return distinct[:BASELINE_POINTS]


