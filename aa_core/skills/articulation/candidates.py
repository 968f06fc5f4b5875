"""The articulation candidate: which joint, which primitive, where the gripper meets the part, and its waypoints.

A candidate stores, beyond the schema's common fields:

- ``target``: ``kind`` the joint type, ``points`` ``(pivot,)``, ``normals``
  ``(axis,)`` (asset frame);
- ``params``: ``joint_names`` ``(joint,)``, ``joint_positions``
  ``(q_start, q_target)``, ``joint_range`` ``(q_min, q_max)``, ``ee_poses``
  ``(contact,)`` (the ee_link where it grasps or touches the part),
  ``widths`` (the handle's width; 0 for a push), ``contacts`` (the grasp's
  two contact points, or the push point), ``directions`` ``(approach,
  pull tilt)`` (the tilt a rotation vector turning the analytic path about
  the contact; zero for none), and the ``values`` ``q0``,
  ``open_direction``, ``approach_distance`` (m back from the contact the
  approach starts), ``spacing`` (waypoint ``k`` of ``n`` is at
  ``alpha_k = (k / n) ** spacing`` of the joint change) and
  ``proposal_score``;
- ``sub_skill``: the primitive, one of :data:`PRIMITIVES`;
- ``trajectory`` (set by the optimizer): ``pregrasp``, ``contact``, ``close``
  (grasps), ``motion_1`` .. ``motion_n``, ``release``.
"""
from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np

from aa_core.schema import (Candidate, Diversity, JointModel, Params, Pose, STAGE_GENERATED, Target,
                            Waypoint)
from aa_core.se3 import matrix_to_quat, pose_matrix, rotation_about

PRIMITIVES = ("open_by_handle", "open_on_edge", "close_by_push")
AFFORDANCE = {"open_by_handle": "grasp-for-opening", "open_on_edge": "edge-for-opening",
              "close_by_push": "push-to-close"}
GRASPING = ("open_by_handle", "open_on_edge")


def _t(v) -> tuple:
    return tuple(float(x) for x in v)


def make_candidate(candidate_id: str, object_id: str, anchor_id: str, joint: JointModel, primitive: str,
                   contact: np.ndarray, width: float, contacts: Sequence, start: float, target: float,
                   approach: np.ndarray, approach_distance: float, ee_link: str, score: float,
                   spacing: float = 1.0, tilt=(0.0, 0.0, 0.0), source: str = "original",
                   parent_id: str = "") -> Candidate:
    """A generated (stage 0) candidate of the module docstring's format."""
    values = (("q0", joint.q0), ("open_direction", joint.open_direction), ("approach_distance", approach_distance),
              ("spacing", spacing), ("proposal_score", score))
    return Candidate(
        candidate_id=candidate_id, skill="articulation", object_id=object_id, anchor_id=anchor_id,
        affordance=AFFORDANCE[primitive], sub_skill=primitive,
        target=Target(kind=joint.type, points=(_t(joint.pivot),), normals=(_t(joint.axis),),
                      frame=Pose(_t(contact[:3, 3]), _t(matrix_to_quat(contact[:3, :3])))),
        params=Params(end_effectors=(ee_link,), ee_poses=(Pose(_t(contact[:3, 3]), _t(matrix_to_quat(contact[:3, :3]))),),
                      widths=(float(width),), joint_names=(joint.name,), joint_positions=(float(start), float(target)),
                      joint_range=(joint.lower, joint.upper), contacts=tuple(_t(c) for c in contacts),
                      directions=(_t(approach), _t(tilt)), values=values),
        trajectory_family=f"{joint.type}_{'opening' if primitive in GRASPING else 'closing'}",
        diversity=Diversity(approach_direction=_t(approach), contact_mode=primitive,
                            trajectory_family=f"{joint.type}_{primitive}", source=source, parent_id=parent_id),
        score=float(score), stage=STAGE_GENERATED)


def value(c: Candidate, name: str, default: float = 0.0) -> float:
    return float(dict(c.params.values).get(name, default))


def contact_pose(c: Candidate) -> np.ndarray:
    pose = c.params.ee_poses[0]
    return pose_matrix(pose.position, pose.quat)


def joint_path(joint: JointModel, contact: np.ndarray, start: float, target: float, count: int,
               spacing: float = 1.0, tilt=(0.0, 0.0, 0.0)) -> List[np.ndarray]:
    """The paper's analytic waypoints: ``contact`` carried by the part's rigid motion from ``start`` to ``target``.

    Revolute: ``G_k = Exp(alpha_k dtheta [a]x)``, ``p_k = c + G_k (p0 - c)``,
    ``R_k = G_k R0``; prismatic: ``p_k = p0 + alpha_k dd a``; ``alpha_k =
    (k / count) ** spacing``. A nonzero ``tilt`` (rotation vector) turns each
    waypoint's displacement from the contact by that rotation (a pull off
    the joint's own path).
    """
    back = np.linalg.inv(joint.motion(start))
    angle = float(np.linalg.norm(tilt))
    turn = rotation_about(np.asarray(tilt) / angle, angle) if angle > 1e-9 else np.eye(3)
    out = []
    for k in range(1, count + 1):
        alpha = (k / count) ** spacing
        t = joint.motion(start + alpha * (target - start)) @ back @ contact
        t[:3, 3] = contact[:3, 3] + turn @ (t[:3, 3] - contact[:3, 3])
        out.append(t)
    return out


def trajectory(c: Candidate, joint: JointModel, waypoints: Sequence[np.ndarray], approach_axis: np.ndarray,
               open_width: float, protocol) -> Tuple[Waypoint, ...]:
    """The candidate's waypoints as the validator runs them (times from its step counts)."""
    dt = protocol.time_step
    contact = contact_pose(c)
    grasp = c.sub_skill in GRASPING
    width = open_width if grasp else 0.0
    pre = contact.copy()
    pre[:3, 3] -= value(c, "approach_distance") * (contact[:3, :3] @ approach_axis)

    def pose(t):
        return (Pose(_t(t[:3, 3]), _t(matrix_to_quat(t[:3, :3]))),)

    start, target = c.params.joint_positions
    time = protocol.approach_steps * dt
    out = [Waypoint("pregrasp", 0.0, pose(pre), (width,), (start,)),
           Waypoint("contact", time, pose(contact), (width,), (start,))]
    if grasp:
        time += protocol.close_steps * dt
        out.append(Waypoint("close", time, pose(contact), (0.0,), (start,)))
    n = len(waypoints)
    spacing = value(c, "spacing", 1.0)
    for k, t in enumerate(waypoints, 1):
        q = start + (k / n) ** spacing * (target - start)
        out.append(Waypoint(f"motion_{k}", time + protocol.motion_steps * dt * k / n, pose(t), (0.0,), (q,)))
    time += (protocol.motion_steps + protocol.settle_steps) * dt
    out.append(Waypoint("release", time, pose(waypoints[-1]), (width,), (target,)))
    return tuple(out)


def motion_poses(c: Candidate) -> List[np.ndarray]:
    """The ``motion_k`` waypoints of an optimized candidate as (4, 4) ee_link poses."""
    return [pose_matrix(w.ee_poses[0].position, w.ee_poses[0].quat) for w in c.trajectory
            if w.label.startswith("motion_")]
