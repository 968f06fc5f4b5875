"""Candidate banks as ``moveit_msgs/Grasp`` messages, for MoveIt's pick pipelines.

Only parallel-jaw skills (``grasp``, ``bi_grasp``) have a MoveIt form: a
``Grasp`` is one end effector's pose, approach, finger postures and retreat.
A multi-finger hand's bank (``dex_grasp``) is refused by name. Its validated
approach (the wrist straight in along the palm normal while the fingers close
from the opened pregrasp joints to the grasp's, then the squeeze) would fit a
Grasp's approach and two postures, but that mapping is not built yet.
Everything a ``Grasp`` states comes from the bank and the embodiment file the
bank was validated with, so the approach, closing and lift are the ones the
physics check ran.
"""
from __future__ import annotations

import copy
from functools import lru_cache
from typing import List, Optional, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from moveit_msgs.msg import Grasp, GripperTranslation
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aa_core.embodiment import Embodiment, EmbodimentFile
from aa_core.physics.gripper_collision import GripperModel, load_gripper_model
from aa_core.skills import REGISTRY
from aa_core.skills.parallel_jaw import ParallelJawSkill
from aa_interfaces.msg import ActionCandidate, CandidateBank
from aa_ros.conversions import duration_msg, pose_from_msg, pose_msg, vector_msg

# MoveIt settles for a shorter approach or retreat than desired when the arm cannot make the
# whole one. Any start on the validated straight approach lies on the path the hand was
# simulated along (and any part of the lift on the lift), so a shorter one is still validated;
# half keeps it a real approach along the fingers rather than a hand placed next to the object.
MIN_DISTANCE_FRACTION = 0.5
# The lift protocol raises the hands along +z of the asset frame, which is the world frame
# of the validation (gravity along -z).
LIFT_DIRECTION = (0.0, 0.0, 1.0)


def normalized_quality(scores: Sequence[float]) -> np.ndarray:
    """Rank scores mapped linearly onto [0, 1] over a bank.

    Parameters
    ----------
    scores : (n,) float
        Candidate scores, higher is better.

    Returns
    -------
    (n,) float
        ``(s - min) / (max - min)``: the best candidate 1, the worst 0, order
        kept. All 1 when every score is equal (a single candidate included):
        the bank then says nothing to tell them apart.

    Raises
    ------
    ValueError
        A score is not finite.
    """
    s = np.asarray(scores, dtype=float).reshape(-1)
    if not np.all(np.isfinite(s)):
        raise ValueError(f"scores must be finite, got {s[~np.isfinite(s)].tolist()}")
    if s.size == 0:
        return s
    span = s.max() - s.min()
    if span <= 0.0:
        return np.ones_like(s)
    return (s - s.min()) / span


def finger_positions(model: GripperModel, opening: float) -> np.ndarray:
    """(k,) position of each finger joint (``model.finger_joints`` order) at a per-finger opening.

    ``opening`` (m) is one finger's distance from the gripper's centre plane:
    the joint position itself for a prismatic finger, the tabulated linkage
    angle (rad) for a revolute one.
    """
    q = model.joint_positions(opening)
    return np.array([q[j] for j in model.finger_joints], dtype=float)


def finger_efforts(model: GripperModel, force: float) -> np.ndarray:
    """(k,) joint effort of each finger joint that presses its pad with at most ``force`` (N).

    N for a prismatic finger; for a revolute linkage N m, ``force`` times the
    linkage's smallest lever, the torque the validation drove it with.
    """
    lever = {f.joint: f.min_lever for f in model.fingers}
    return np.array([force * lever.get(j, 1.0) for j in model.finger_joints], dtype=float)


@lru_cache(maxsize=16)
def _gripper_model(view: Embodiment) -> GripperModel:
    # a bag holds many banks of the same embodiment; the xArm's opening table takes ~0.2 s
    return load_gripper_model(view)


def bank_grasps(bank: CandidateBank, embodiment: EmbodimentFile) -> List[Grasp]:
    """The retained candidates of ``bank`` as ``moveit_msgs/Grasp`` messages, best first.

    Parameters
    ----------
    bank : aa_interfaces/CandidateBank
        A parallel-jaw bank (``grasp`` or ``bi_grasp``); candidates below
        ``STAGE_RETAINED`` are left out.
    embodiment : EmbodimentFile
        ``load_embodiment(bank.embodiment, config_dir)``: the file the bank
        was validated with.

    Returns
    -------
    list of moveit_msgs/Grasp
        One per end effector of each retained candidate, in bank order:

        - ``id``: the candidate id; for a two-hand candidate
          ``<id>/<end effector>`` (``<id>/left``, ``<id>/right``, the order of
          ``params.ee_poses``).
        - ``grasp_pose``: that hand's ``bank.ee_link`` pose in
          ``bank.header.frame_id`` (stamp of the bank). It is the link the
          embodiment file names, not necessarily the end-effector parent link
          of a MoveIt SRDF.
        - ``pre_grasp_approach``: the embodiment's ``approach_axis`` in the
          ee_link frame; ``desired_distance`` the validation's
          ``pregrasp_distance``, ``min_distance`` :data:`MIN_DISTANCE_FRACTION`
          of it.
        - ``post_grasp_retreat``: the validated lift, +z of the bank frame;
          ``desired_distance`` the validation's ``lift_height``,
          ``min_distance`` :data:`MIN_DISTANCE_FRACTION` of it.
        - ``pre_grasp_posture``: one point over the embodiment's
          ``finger_joints``, every finger at the validation's ``finger_open``
          opening.
        - ``grasp_posture``: one point, every finger at half the hand's
          ``params.widths`` entry (the contact width; closed where the
          candidate has none), ``effort`` of :func:`finger_efforts` for
          ``finger_force``. The validation closed the fingers towards 0 with
          that force and let the object stop them.
        - Both postures reach their point after the validation's closing time
          (``close_steps * time_step``).
        - ``grasp_quality``: :func:`normalized_quality` of the retained
          candidates' scores (min-max over this bank, best 1); both hands of a
          candidate share it.
        - ``max_contact_force``: ``finger_force`` (N per finger).
        - ``post_place_retreat``, ``allowed_touch_objects``: empty.

    The two Grasps of a two-hand candidate were validated together only:
    executed one without the other they are not a validated grasp.

    Raises
    ------
    ValueError
        The bank's skill has no parallel-jaw form, the bank was recorded with
        another embodiment or ee_link, or a candidate's end effectors and
        poses disagree.
    ConfigError
        The embodiment file does not serve the bank's skill or is malformed.
    """
    view = _parallel_jaw_view(bank, embodiment)
    g, v = view.gripper, view.validation
    model = _gripper_model(view)
    retained = [c for c in bank.candidates if c.stage == ActionCandidate.STAGE_RETAINED]
    quality = normalized_quality([c.score for c in retained])
    out = []
    for c, q in zip(retained, quality):
        hands, poses, widths = list(c.params.end_effectors), list(c.params.ee_poses), list(c.params.widths)
        if not poses or len(poses) != len(hands):
            raise ValueError(f"bank {bank.bank_id}: candidate {c.candidate_id} has {len(poses)} ee poses "
                             f"for end effectors {hands}")
        for i, (hand, pose) in enumerate(zip(hands, poses)):
            grasp = Grasp()
            grasp.id = c.candidate_id if len(poses) == 1 else f"{c.candidate_id}/{hand}"
            grasp.grasp_pose = PoseStamped(header=copy.deepcopy(bank.header), pose=pose_msg(pose_from_msg(pose)))
            grasp.pre_grasp_posture = _posture(model, v.finger_open, v.close_steps * v.time_step)
            # the openings of the two fingers add up to the gap, and the contacts are centred
            # on the gripper's centre plane
            closing = 0.5 * widths[i] if len(widths) == len(poses) else 0.0
            grasp.grasp_posture = _posture(model, closing, v.close_steps * v.time_step,
                                           finger_efforts(model, g.finger_force))
            grasp.grasp_quality = float(q)
            grasp.pre_grasp_approach = _translation(bank.ee_link, g.approach_axis, v.pregrasp_distance)
            grasp.post_grasp_retreat = _translation(bank.header.frame_id, LIFT_DIRECTION, v.lift_height)
            grasp.max_contact_force = float(g.finger_force)
            out.append(grasp)
    return out


def _parallel_jaw_view(bank: CandidateBank, embodiment: EmbodimentFile) -> Embodiment:
    if bank.embodiment != embodiment.name:
        raise ValueError(f"bank {bank.bank_id} was validated with embodiment {bank.embodiment!r}, "
                         f"not {embodiment.name!r}")
    skill = REGISTRY.get(bank.skill)
    if not isinstance(skill, ParallelJawSkill):
        raise ValueError(f"bank {bank.bank_id}: skill {bank.skill!r} has no moveit_msgs/Grasp form; only "
                         f"parallel-jaw skills ({', '.join(n for n, s in REGISTRY.items() if isinstance(s, ParallelJawSkill))}) do")
    view = skill.configure(embodiment)
    if not isinstance(view, Embodiment):
        raise ValueError(f"bank {bank.bank_id}: skill {bank.skill!r} has no parallel-jaw gripper view")
    if view.gripper.ee_link != bank.ee_link:
        raise ValueError(f"bank {bank.bank_id} gives poses of {bank.ee_link!r}, but embodiment "
                         f"{embodiment.name!r} names ee_link {view.gripper.ee_link!r} for {bank.skill}")
    return view


def _posture(model: GripperModel, opening: float, seconds: float,
             effort: Optional[np.ndarray] = None) -> JointTrajectory:
    point = JointTrajectoryPoint(positions=finger_positions(model, opening).tolist(),
                                 time_from_start=duration_msg(seconds))
    if effort is not None:
        point.effort = effort.tolist()
    return JointTrajectory(joint_names=list(model.finger_joints), points=[point])


def _translation(frame_id: str, direction, distance: float) -> GripperTranslation:
    t = GripperTranslation(desired_distance=float(distance),
                           min_distance=float(MIN_DISTANCE_FRACTION * distance))
    t.direction = Vector3Stamped(vector=vector_msg(direction))
    t.direction.header.frame_id = frame_id
    return t
