"""Full-robot execution of dexterous grasps: the Allegro hand on the Panda's flange, one episode at a time.

The robot is the embodiment's ``arm:`` block with the hand of
``arm.hand_mount`` fixed on the flange (:mod:`aa_core.arm.composition`); the
episode's frame (scene, retrieval, planning, fallback, the record) is
:class:`aa_core.rollout.episode.ArmEpisodeRunner`'s. What a multi-finger
candidate adds (the format: ``params.ee_poses[0]`` the ``ee_link`` (wrist)
pose at the grasp, ``params.joint_names`` / ``joint_positions`` the hand
there; trajectory waypoints ``pregrasp`` (wrist and joints), ``grasp`` and
``squeeze`` (the joint targets driven past contact)):

- **Retrieval** moves the wrist poses into the world by the object's pose and
  cuts the candidates whose hand (its labelled collision spheres) would be
  below the table top at the pre-approach, the pregrasp, the grasp or the
  squeeze.
- **Goal-set IK** (pinocchio on the composed arm; the hand joints are not arm
  joints and do not move the wrist) for the grasp wrist pose, the cheapest
  solution from the arm's current configuration. The approach is straight:
  from ``pregrasp_distance`` behind the pregrasp wrist against the approach
  direction (the palm normal) to the pregrasp, then to the grasp (position
  along the line, orientation slerped); the lift straight up
  ``lift_height``; each a chain of IK solutions.
- **Planning** is the frame's, with the hand locked at its pregrasp joints as
  part of the arm's collision geometry (the hand may touch the object on the
  approach, as it did in validation; nothing else may).
- **Execution** in PyBullet: the hand goes to its pregrasp joints, the arm
  moves to the pre-approach and approaches; over the pregrasp-to-grasp part
  the joints move from the pregrasp to the grasp ones with the wrist, as in
  the floating validation. The joints are then ramped to the squeeze targets
  over half of ``close_steps`` and held there the other half (position
  control, at most :data:`aa_core.hand.validation.JOINT_TORQUE` per joint,
  as in the floating validation), the arm lifts ``lift_height`` and holds
  ``hold_steps``. **Success**: the object rose at least ``success_height``
  and still touches the hand.
- **Back-off** after a failure: the hand opens to its pregrasp joints and
  withdraws against the approach direction.

The no-annotation baseline (policy ``"baseline"``) runs the same pipeline on
grasps sampled without the bank: the palm facing down over a random point of
the top of the object's bounding box, the fingers pointing along a random
yaw, the hand relaxed at the pregrasp and curled at the grasp.
"""
from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from aa_core.arm.composition import robot_urdf
from aa_core.arm.description import root_link
from aa_core.arm.model import ArmModel, ArmSpec
from aa_core.arm.world import ArmWorld
from aa_core.embodiment import EmbodimentFile, resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import HandGrasp, relaxed_joints
from aa_core.hand.validation import JOINT_TORQUE, LATERAL_FRICTION
from aa_core.rollout.episode import LINE_POINTS, ArmEpisodeRunner, Motion, links_below, no_ik
from aa_core.rollout.resting import TABLE_CLEARANCE
from aa_core.rollout.types import RolloutAttempt
from aa_core.schema import Asset, Candidate
from aa_core.se3 import axis_angle_quat, matrix_to_quat, pose_matrix, quat_to_matrix
from aa_core.skills.dex_grasp.candidates import hand_params, hand_trajectory, joint_indices, wrist_matrix
from aa_core.skills.dex_grasp.config import dex_grasp_view
from aa_core.skills.dex_grasp.hand_model import frames

SKILL = "dex_grasp"

# Steps the hand gets to reach its pregrasp joints before the arm moves (0.25 s at 240 Hz).
PREGRASP_HAND_STEPS = 60
# Baseline grasps: fraction of each flexion joint's way from relaxed to its upper limit at
# the grasp and at the squeeze, the wrist raised this far (m) at the pregrasp, the deepest the
# curled fingers' midpoint goes below the object's top (m).
BASELINE_CURL = 0.45
BASELINE_SQUEEZE_CURL = 0.6
BASELINE_PREGRASP_LIFT = 0.04
BASELINE_MAX_DEPTH = 0.03


@dataclass(frozen=True)
class DexTarget:
    """A dexterous grasp in the world.

    Attributes
    ----------
    pre_approach, pregrasp, grasp : (4, 4) float
        World ``ee_link`` (wrist) poses: where the approach starts, the
        candidate's pregrasp and its grasp.
    pregrasp_q, grasp_q, squeeze_q : (m,) float
        Hand joints (the hand's joint order) at the pregrasp, at the grasp and
        the squeeze targets.
    approach : (3,) float
        World direction the hand moves in towards the object (the palm normal
        at the pregrasp).
    """

    pre_approach: np.ndarray
    pregrasp: np.ndarray
    grasp: np.ndarray
    pregrasp_q: np.ndarray
    grasp_q: np.ndarray
    squeeze_q: np.ndarray
    approach: np.ndarray


class EpisodeRunner(ArmEpisodeRunner):
    """Runs dexterous-grasp rollout episodes of a hand on an arm, in its own PyBullet world.

    Not thread-safe; one per process.

    Parameters
    ----------
    emb : DexGraspView or EmbodimentFile
        The dex_grasp skill's view of an embodiment file
        (:class:`aa_core.skills.dex_grasp.config.DexGraspView`, what the skill's
        ``configure`` returns), or the file itself; with ``arm`` (with a
        ``hand_mount``), ``execution`` and ``scene`` blocks.
    logger : logging.Logger, optional

    Raises
    ------
    ConfigError
        No full-robot blocks, no hand on the arm, or a hand the composed URDF
        does not match.
    """

    SKILL = SKILL

    def __init__(self, emb, logger: Optional[logging.Logger] = None):
        if isinstance(emb, EmbodimentFile):
            emb = dex_grasp_view(emb, SKILL)
        if emb.arm is None or emb.execution is None or emb.scene is None:
            raise ConfigError(f"embodiment {emb.name!r} ({emb.source}) has no arm/execution/scene blocks: "
                              "it cannot run rollouts")
        arm = emb.arm
        if arm.hand_mount is None:
            raise ConfigError(f"{emb.source}: arm has no hand_mount; the {SKILL} executor needs the hand on the arm")
        hand, self.validation = emb.hand, emb.validation
        self.hand, self.kin = hand, HandKinematics(hand)
        self.relaxed = relaxed_joints(self.kin)
        urdf = robot_urdf(arm)
        hand_root = root_link(ET.parse(resolve_data_uri(hand.urdf)).getroot(), hand.urdf)
        model = ArmModel(ArmSpec(urdf=urdf, base_position=arm.base_position, base_quat=arm.base_quat,
                                 ee_link=hand.ee_link, tcp_offset=(0.0, 0.0, 0.0), arm_joints=arm.arm_joints,
                                 finger_joints=hand.joints, finger_open=tuple(self.relaxed), home=arm.home,
                                 joint_margin=arm.joint_margin))
        # the whole hand grips: its links get friction 1.0, so that a contact has the object's, as in validation
        world = ArmWorld(arm, emb.scene, hand.ee_link, hand.joints, self.validation.time_step, LATERAL_FRICTION,
                         JOINT_TORQUE, friction_links=sorted(links_below(model.urdf_path, hand_root)), logger=logger)
        self._setup(emb, model, world, hand_root, logger)
        # the hand keeps one posture through a planned motion: its own pairs cannot change, and a
        # candidate's fingers may touch each other (validation checked them)
        hand_geoms = set(self._hand_geoms)
        self._self_pairs = tuple(pq for pq in self._self_pairs if not set(pq) <= hand_geoms)
        self.palm_normal = frames(hand).approach

    # -- retrieval -------------------------------------------------------------

    def target_of(self, c: Candidate, obj_pose, world_frame: bool = False) -> DexTarget:
        """The candidate's wrist poses and joints in the world for the object at ``obj_pose``.

        Without a ``pregrasp`` waypoint the grasp is its own pregrasp; without
        a ``squeeze`` one the grasp joints are the squeeze targets. Joints are
        clipped onto the hand's limits.

        Raises
        ------
        ConfigError
            ``c`` is not in the hand format for this hand
            (:mod:`aa_core.skills.dex_grasp.candidates`).
        """
        idx = joint_indices(c, self.hand, 0)
        if len(c.params.ee_poses) != 1:
            raise ConfigError(f"candidate {c.candidate_id}: {len(c.params.ee_poses)} ee_poses for one hand")

        def joints(values, what):
            if len(values) != len(c.params.joint_names):
                raise ConfigError(f"candidate {c.candidate_id}: {what} has {len(values)} joint positions for "
                                  f"{len(c.params.joint_names)} joints")
            return np.clip([values[i] for i in idx], self.kin.lower, self.kin.upper)

        t_obj = np.eye(4) if world_frame else pose_matrix(*obj_pose)
        grasp = t_obj @ wrist_matrix(c.params.ee_poses[0])
        grasp_q = joints(c.params.joint_positions, "params")
        way = {w.label: w for w in c.trajectory}
        pre, pregrasp_q, squeeze_q = grasp, grasp_q, grasp_q
        if "pregrasp" in way:
            pre = t_obj @ wrist_matrix(way["pregrasp"].ee_poses[0])
            pregrasp_q = joints(way["pregrasp"].joint_positions, "the pregrasp waypoint")
        if "squeeze" in way:
            squeeze_q = joints(way["squeeze"].joint_positions, "the squeeze waypoint")
        approach = pre[:3, :3] @ self.palm_normal
        start = pre.copy()
        start[:3, 3] -= self.ex.pregrasp_distance * approach
        return DexTarget(start, pre, grasp, pregrasp_q, grasp_q, squeeze_q, approach)

    def lowest_point(self, target: DexTarget) -> float:
        """Lowest world z (m) of the hand's collision spheres over the target's postures."""
        low = math.inf
        for wrist, q in ((target.pre_approach, target.pregrasp_q), (target.pregrasp, target.pregrasp_q),
                         (target.grasp, target.grasp_q), (target.grasp, target.squeeze_q)):
            low = min(low, float(np.min(self.kin.sphere_centers(wrist, q)[:, 2] - self.kin.sphere_radii)))
        return low

    def _targets(self, candidates, obj_pose, world_frame: bool):
        out, cut = [], 0
        for c in candidates:
            t = self.target_of(c, obj_pose, world_frame)
            if self.lowest_point(t) >= TABLE_CLEARANCE:
                out.append((c, t))
            else:
                cut += 1
        return out, cut

    def _grasp_frame(self, target: DexTarget):
        return target.grasp[:3, 3], matrix_to_quat(target.grasp[:3, :3]), target.approach

    # -- kinematics and planning ----------------------------------------------

    def _reset_robot(self) -> None:
        self.world.reset_robot(self.model.home, self.relaxed)

    def _motions(self, asset, obj_pose, box_poses, boxes, target: DexTarget, q_now, seed) -> Motion:
        """Timed transit, approach and lift for a world target, or the RolloutAttempt saying why not."""
        ex, model = self.ex, self.model
        g_pos, g_quat = target.grasp[:3, 3], matrix_to_quat(target.grasp[:3, :3])
        k, ik = model.goal_set_ik([(g_pos, g_quat)], q0=q_now, seed=seed)
        if k < 0:
            return no_ik("the grasp wrist", ik)
        # back from the grasp to the pregrasp (orientation slerped), then on to the pre-approach
        s = np.linspace(0.0, 1.0, LINE_POINTS)[1:]
        turn = Slerp([0.0, 1.0], Rotation.from_matrix([target.grasp[:3, :3], target.pregrasp[:3, :3]]))(s)
        points = [g_pos + f * (target.pregrasp[:3, 3] - g_pos) for f in s]
        points += [target.pregrasp[:3, 3] + f * (target.pre_approach[:3, 3] - target.pregrasp[:3, 3]) for f in s]
        quats = np.vstack([turn.as_quat(), np.tile(matrix_to_quat(target.pregrasp[:3, :3]), (len(s), 1))])
        chain = self._line(ik.q, points, quats, seed)
        if chain is None:
            return RolloutAttempt("", "", "ik_infeasible", "no straight approach within the joint limits")
        up = [g_pos + np.array([0.0, 0.0, f * ex.lift_height]) for f in s]
        lift_path = self._line(ik.q, up, g_quat, seed)
        if lift_path is None:
            return RolloutAttempt("", "", "ik_infeasible", "no straight lift within the joint limits")
        # the hand holds its pregrasp joints through the transit and the approach; the lift is
        # checked with them too, against the scene only
        posed = model.with_fingers(target.pregrasp_q)
        motion = self._plan(asset, obj_pose, box_poses, boxes, q_now, chain[::-1], lift_path, seed, posed)
        if isinstance(motion, RolloutAttempt):
            return motion
        motion["q_grasp"] = ik.q
        motion["hand"] = self._approach_hand(motion["approach"].positions, chain[LINE_POINTS - 1], target)
        motion["target"] = target
        return motion

    @staticmethod
    def _approach_hand(positions: np.ndarray, q_pregrasp: np.ndarray, target: DexTarget) -> np.ndarray:
        """(k, m) hand targets along the timed approach: pregrasp joints, then towards the grasp with the arm.

        Past the sample nearest the pregrasp configuration the joints move
        from the pregrasp to the grasp ones in proportion to the joint-space
        path covered.
        """
        i = int(np.argmin(np.linalg.norm(positions - q_pregrasp, axis=1)))
        steps = np.linalg.norm(np.diff(positions[i:], axis=0), axis=1)
        covered = np.concatenate([[0.0], np.cumsum(steps)])
        frac = covered / covered[-1] if covered[-1] > 0 else np.ones_like(covered)
        hand = np.tile(target.pregrasp_q, (len(positions), 1))
        hand[i:] = target.pregrasp_q + frac[:, None] * (target.grasp_q - target.pregrasp_q)
        return hand

    # -- execution -------------------------------------------------------------

    def _execute(self, motion, recorder) -> Tuple[bool, str]:
        w, ex = self.world, self.ex
        target: DexTarget = motion["target"]
        w.drive_fingers(target.pregrasp_q, max_velocity=None)
        w.step(PREGRASP_HAND_STEPS, recorder)
        w.follow(motion["transit"].positions, motion["transit"].velocities, recorder)
        w.follow(motion["approach"].positions, motion["approach"].velocities, recorder, fingers=motion["hand"])
        z0 = w.object_pose()[0][2]
        ramp = max(1, ex.close_steps // 2)
        for k in range(1, ramp + 1):
            w.drive_fingers(target.grasp_q + (k / ramp) * (target.squeeze_q - target.grasp_q), max_velocity=None)
            w.step(1, recorder)
        w.step(ex.close_steps - ramp, recorder)
        if not w.touching_links():
            return False, "no_contact_after_squeeze"
        w.follow(motion["lift"].positions, motion["lift"].velocities, recorder)
        w.step(ex.hold_steps, recorder)
        rise = w.object_pose()[0][2] - z0
        if rise < ex.success_height:
            return False, f"object_not_lifted ({rise * 100:.1f} cm)"
        if not w.touching_links():
            return False, "lost_contact"
        return True, f"lifted {rise * 100:.1f} cm"

    def _back_off(self, target: DexTarget, recorder) -> None:
        """Open the hand to its pregrasp joints and withdraw against the approach (the way it came)."""
        self.world.drive_fingers(target.pregrasp_q, max_velocity=None)
        self.world.step(PREGRASP_HAND_STEPS, recorder)
        self._withdraw(self.palm_normal, recorder)

    # -- baseline --------------------------------------------------------------

    def _curled(self, fraction: float) -> np.ndarray:
        """The relaxed hand with every flexion joint ``fraction`` of the way on to its upper limit."""
        # relaxed_joints flexes these and leaves the spreading joints at rest
        flex = self.relaxed != np.clip(0.0, self.kin.lower, self.kin.upper)
        return np.where(flex, self.relaxed + fraction * (self.kin.upper - self.relaxed), self.relaxed)

    def baseline_candidates(self, asset: Asset, obj_pose, rng: np.random.Generator, n: int,
                            prefix: str = "baseline") -> List[Candidate]:
        """``n`` palm-down grasps over the object's world bounding box, wrist poses in the world.

        The palm faces down, the fingers point along a random yaw; the
        midpoint of the thumb tip and the other fingertips of the curled hand
        goes to a random point of the middle of the box's top, up to
        :data:`BASELINE_MAX_DEPTH` below it. Ids are ``<prefix>-<k>``.
        """
        lo, hi = self.world_bounds(asset, obj_pose)
        grasp_q, squeeze_q = self._curled(BASELINE_CURL), self._curled(BASELINE_SQUEEZE_CURL)
        tips = dict(zip(self.kin.sphere_names, self.kin.sphere_centers(np.eye(4), grasp_q)))
        labels = dict(zip(self.kin.sphere_names, self.kin.sphere_labels))
        thumb = np.mean([tips[k] for k, lb in labels.items() if lb == "thumb_tip"], axis=0)
        fingers = np.mean([tips[k] for k, lb in labels.items() if lb == "finger_tip"], axis=0)
        mid = 0.5 * (thumb + fingers)                                   # ee_link frame
        down = _palm_down(self.palm_normal)
        out = []
        for k in range(int(n)):
            xy = lo[:2] + (0.3 + 0.4 * rng.random(2)) * (hi[:2] - lo[:2])
            depth = rng.uniform(0.0, min(BASELINE_MAX_DEPTH, 0.5 * (hi[2] - lo[2])))
            yaw = rng.uniform(-math.pi, math.pi)
            heading = quat_to_matrix(axis_angle_quat(np.array([0.0, 0.0, 1.0]), yaw))
            r = heading @ down
            grasp = np.eye(4)
            grasp[:3, :3] = r
            grasp[:3, 3] = np.array([xy[0], xy[1], hi[2] - depth]) - r @ mid
            pre = grasp.copy()
            pre[2, 3] += BASELINE_PREGRASP_LIFT
            hold = HandGrasp(wrist=grasp, q=grasp_q, pregrasp_wrist=pre, pregrasp_q=self.relaxed, contacts=(),
                             terms={}, stages=(), converged=False, max_penetration=0.0, wall_time=0.0)
            out.append(Candidate(candidate_id=f"{prefix}-{k}", skill=SKILL, object_id=asset.asset_id, anchor_id="",
                                 affordance="", params=hand_params([(self.hand.name, hold, self.hand)], prefix=False),
                                 trajectory=hand_trajectory([(hold, squeeze_q)], self.validation)))
        return out


def _palm_down(palm_normal: np.ndarray) -> np.ndarray:
    """(3, 3) ee_link rotation with the palm normal pointing down and ee_link z along world x.

    (The Allegro's fingers point along its ee_link z; z is first made normal
    to the palm normal.)
    """
    n = np.asarray(palm_normal, dtype=float)
    along = np.array([0.0, 0.0, 1.0]) - n[2] * n
    along /= np.linalg.norm(along)
    hand = np.stack([n, along, np.cross(n, along)])                      # rows: ee_link axes
    world = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # where they go: (-z) x (x) = -y
    return world.T @ hand
