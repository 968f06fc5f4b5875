"""Full-robot execution of parallel-jaw bank candidates: one randomised episode at a time.

The episode's frame (scene, retrieval, planning, fallback, the record) is
:class:`aa_core.rollout.episode.ArmEpisodeRunner`'s; what is particular to a
parallel-jaw gripper on the arm:

- **Retrieval** cuts the candidates whose open hand would be inside the table
  at the grasp or at the pre-grasp ``pregrasp_distance`` back along the
  approach axis (the bank is object-centric and knows no support surface).
- **Goal-set IK.** Pinocchio IK for the grasp and its half-turn roll about
  the approach axis (the same parallel-jaw grasp), keeping the cheapest
  solution from the arm's current configuration; then a straight Cartesian
  approach from ``pregrasp_distance`` back and a straight lift, each as a
  chain of IK solutions seeded by its neighbour.
- **Execution.** The arm tracks the trajectories in PyBullet (position
  control, URDF effort limits), closes with the embodiment's finger force,
  lifts ``lift_height`` and holds ``hold_steps``. Success: the object rose at
  least ``success_height`` and both fingers still touch it.
- **Back-off** after a failure: the hand opens and withdraws along its approach.

The no-annotation baseline (policy ``"baseline"``) runs the same pipeline on
grasps sampled without the bank: top-down grasps at random points of the top
of the object's bounding box, tilted up to 15 deg, with random yaw.
"""
from __future__ import annotations

import logging
import math
from typing import List, Optional, Tuple

import numpy as np

from aa_core.arm.composition import robot_urdf
from aa_core.arm.model import ArmModel, ArmSpec
from aa_core.arm.world import ArmWorld
from aa_core.embodiment import Embodiment
from aa_core.errors import ConfigError
from aa_core.rollout.episode import LINE_POINTS, ArmEpisodeRunner, Motion, no_ik
from aa_core.rollout.resting import TABLE_CLEARANCE, hand_clear_of_table
from aa_core.rollout.types import RolloutAttempt
from aa_core.schema import Asset, Candidate, Params, Pose
from aa_core.se3 import axis_angle_quat, compose, matrix_to_quat, pose_matrix, quat_to_matrix

# The skill whose candidates this executor runs (and that its baseline samples).
SKILL = "grasp"

# Baseline grasps: tilt from vertical and depth of the TCP below the top.
BASELINE_TILT = math.radians(15.0)
BASELINE_MAX_DEPTH = 0.03
# Hand opening speed (m/s per finger) when backing off after a failure.
OPEN_SPEED = 0.1


class EpisodeRunner(ArmEpisodeRunner):
    """Runs parallel-jaw rollout episodes for one embodiment in its own PyBullet world.

    Not thread-safe; one per process.

    Parameters
    ----------
    emb : Embodiment
        With ``arm``, ``execution`` and ``scene`` blocks.
    logger : logging.Logger, optional
    """

    SKILL = SKILL

    def __init__(self, emb: Embodiment, logger: Optional[logging.Logger] = None):
        if emb.arm is None or emb.execution is None or emb.scene is None:
            raise ConfigError(f"embodiment {emb.name!r} ({emb.source}) has no arm/execution/scene blocks: "
                              "it cannot run rollouts")
        arm, g = emb.arm, emb.gripper
        model = ArmModel(ArmSpec(urdf=robot_urdf(arm), base_position=arm.base_position, base_quat=arm.base_quat,
                                 ee_link=g.ee_link, tcp_offset=g.tcp_offset, arm_joints=arm.arm_joints,
                                 finger_joints=g.finger_joints, finger_open=emb.validation.finger_open,
                                 home=arm.home, joint_margin=arm.joint_margin))
        r = emb.robustness
        world = ArmWorld(arm, emb.scene, g.ee_link, g.finger_joints, emb.validation.time_step,
                         emb.validation.lateral_friction, g.finger_force,
                         coupling=None if r is None else (r.coupling_force, r.coupling_erp), logger=logger)
        self._setup(emb, model, world, g.ee_link, logger)
        self.approach_axis = np.asarray(g.approach_axis, dtype=float)
        self._hand_points = self._hand_points_in_ee()

    def _hand_points_in_ee(self) -> np.ndarray:
        """(k, 3) hull vertices of the open hand and fingers in the ``ee_link`` frame."""
        q = self.model.home
        placed = dict(self.model.link_placements(q))
        inv = np.linalg.inv(pose_matrix(*self.model.fk(q)))
        pts = []
        for o in self.model.collision_objects():
            if o.link in self.hand_links:
                v = np.asarray(o.geometry.points(), dtype=float)
                t = inv @ placed[o.name]
                pts.append(v @ t[:3, :3].T + t[:3, 3])
        return np.vstack(pts)

    def clear_of_table(self, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """(n,) bool: the open hand at these ``ee_link`` poses and at their pre-grasps is above the table.

        The cheap first cut of retrieval: a grasp whose hand would have to be
        inside the table (the bank is object-centric and knows no support) is
        not worth an IK solve.
        """
        ee = np.tile(np.eye(4), (len(positions), 1, 1))
        ee[:, :3, :3] = [quat_to_matrix(q) for q in quats]
        ee[:, :3, 3] = positions
        return hand_clear_of_table(ee, self._hand_points, self.approach_axis, self.ex.pregrasp_distance,
                                   TABLE_CLEARANCE)

    # -- the episode's hooks ---------------------------------------------------

    def _reset_robot(self) -> None:
        self.world.reset_robot(self.model.home, self.emb.validation.finger_open)

    def _targets(self, candidates, obj_pose, world_frame: bool):
        """World ``ee_link`` poses ``(position, quat)`` of the candidates whose open hand clears the table."""
        pos = np.array([c.params.ee_poses[0].position for c in candidates], dtype=float)
        quat = np.array([c.params.ee_poses[0].quat for c in candidates], dtype=float)
        if not world_frame:
            out = [compose(obj_pose[0], obj_pose[1], pp, qq) for pp, qq in zip(pos, quat)]
            pos, quat = np.array([o[0] for o in out]), np.array([o[1] for o in out])
        keep = self.clear_of_table(pos, quat)
        return ([(c, (pp, qq)) for c, pp, qq, k in zip(candidates, pos, quat, keep) if k],
                int(len(candidates) - keep.sum()))

    def _grasp_frame(self, target):
        g_pos, g_quat = target
        return g_pos, g_quat, quat_to_matrix(g_quat) @ self.approach_axis

    def _motions(self, asset, obj_pose, box_poses, boxes, target, q_now, seed) -> Motion:
        """Timed transit, approach and lift for a world grasp, or the RolloutAttempt saying why not."""
        ex, model = self.ex, self.model
        g_pos, g_quat = target
        goals = model.roll_variants(g_pos, g_quat, axis=tuple(self.approach_axis), angles=(0.0, math.pi))
        k, ik = model.goal_set_ik(goals, q0=q_now, seed=seed)
        if k < 0:
            return no_ik(f"{len(goals)} goals", ik)
        goal_pos, goal_quat = goals[k]
        goal_approach = quat_to_matrix(goal_quat) @ self.approach_axis
        # approach chain from the grasp back to the pre-grasp, then reversed
        back = [goal_pos - s * ex.pregrasp_distance * goal_approach for s in np.linspace(0, 1, LINE_POINTS)[1:]]
        chain = self._line(ik.q, back, goal_quat, seed)
        if chain is None:
            return RolloutAttempt("", "", "ik_infeasible", "no straight approach within the joint limits")
        up = [goal_pos + np.array([0.0, 0.0, s * ex.lift_height]) for s in np.linspace(0, 1, LINE_POINTS)[1:]]
        lift_path = self._line(ik.q, up, goal_quat, seed)
        if lift_path is None:
            return RolloutAttempt("", "", "ik_infeasible", "no straight lift within the joint limits")
        motion = self._plan(asset, obj_pose, box_poses, boxes, q_now, chain[::-1], lift_path, seed)
        if isinstance(motion, dict):
            motion["q_grasp"] = ik.q
        return motion

    def _execute(self, motion, recorder) -> Tuple[bool, str]:
        w, ex, v = self.world, self.ex, self.emb.validation
        w.drive_fingers(v.finger_open)
        w.follow(motion["transit"].positions, motion["transit"].velocities, recorder)
        w.follow(motion["approach"].positions, motion["approach"].velocities, recorder)
        z0 = w.object_pose()[0][2]
        speed = v.finger_open / (0.75 * ex.close_steps * self.dt)
        w.drive_fingers(0.0, max_velocity=speed)
        w.step(ex.close_steps, recorder)
        if w.finger_contacts() < 2:
            return False, "no_contact_after_close"
        w.couple_fingers()
        w.follow(motion["lift"].positions, motion["lift"].velocities, recorder)
        w.step(ex.hold_steps, recorder)
        rise = w.object_pose()[0][2] - z0
        if rise < ex.success_height:
            return False, f"object_not_lifted ({rise * 100:.1f} cm)"
        if w.finger_contacts() < 2:
            return False, "lost_contact"
        return True, f"lifted {rise * 100:.1f} cm"

    def _back_off(self, target, recorder) -> None:
        """Open the hand and withdraw along the approach (no planning: it leaves the way it came)."""
        w, v = self.world, self.emb.validation
        w.uncouple_fingers()
        w.drive_fingers(v.finger_open, max_velocity=OPEN_SPEED)
        w.step(int(v.finger_open / OPEN_SPEED / self.dt) + 10, recorder)
        self._withdraw(self.approach_axis, recorder)

    # -- baseline --------------------------------------------------------------

    def baseline_candidates(self, asset: Asset, obj_pose, rng: np.random.Generator, n: int,
                            prefix: str = "baseline") -> List[Candidate]:
        """``n`` top-down grasps sampled from the object's world bounding box, ee poses in the world.

        Ids are ``<prefix>-<k>``: the episode's seed goes into the prefix, so a
        sampled grasp is never confused with another episode's.
        """
        lo, hi = self.world_bounds(asset, obj_pose)
        tcp = np.asarray(self.emb.gripper.tcp_offset)
        out = []
        for k in range(int(n)):
            xy = lo[:2] + (0.2 + 0.6 * rng.random(2)) * (hi[:2] - lo[:2])
            depth = rng.uniform(0.0, min(BASELINE_MAX_DEPTH, 0.5 * (hi[2] - lo[2])))
            point = np.array([xy[0], xy[1], hi[2] - depth])
            tilt_axis = np.array([math.cos(a := rng.uniform(0, 2 * math.pi)), math.sin(a), 0.0])
            r = quat_to_matrix(axis_angle_quat(tilt_axis, rng.uniform(0.0, BASELINE_TILT)))
            yaw = rng.uniform(-math.pi, math.pi)
            # hand z (approach) down, then yaw about it, then tilt
            r_down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
            r_hand = r @ r_down @ quat_to_matrix(axis_angle_quat(np.array([0.0, 0.0, 1.0]), yaw))
            ee_pos = point - r_hand @ tcp
            out.append(Candidate(candidate_id=f"{prefix}-{k}", skill=SKILL, object_id=asset.asset_id,
                                 anchor_id="", affordance="",
                                 params=Params(ee_poses=(Pose(tuple(map(float, ee_pos)),
                                                              tuple(map(float, matrix_to_quat(r_hand)))),))))
        return out
