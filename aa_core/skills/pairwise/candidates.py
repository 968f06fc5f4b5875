"""The candidate format of the pairwise skills, and the holding grasps they start from.

A pairwise candidate moves the active object, held by one of its retained
grasps, along a path of object poses in the passive object's frame:

- ``anchor_id``: ``"<active anchor>><passive anchor>"`` (:func:`pair_anchor`);
- ``target``: ``kind`` the skill, ``points`` = (passive point, active point in
  the active asset's frame), ``normals`` = (passive axis, active axis, same
  frames), ``frame`` = the object's pose at the path's end;
- ``params.ee_poses[0]``: the hand's ee_link pose at the path's end, so the
  grasp is ``frame⁻¹ · ee_pose``; ``params.widths[0]`` the grasp's width;
  ``params.values``: the skill's numbers (depth, pre_distance, clearance, ...)
  and ``steps_<k>`` the trial steps of path segment k;
- ``diversity.contact_mode``: ``"grasp:<candidate id>"`` of the holding grasp.

The trajectory holds the hand's poses: the start, each path pose, the
release (fingers open) and the retreat.
"""
from __future__ import annotations

from typing import Callable, Dict, List, Sequence, Tuple

import numpy as np
import trimesh

from aa_core.physics.gripper_collision import load_gripper_model
from aa_core.rollout.resting import TABLE_CLEARANCE, stable_faces, takeable_faces
from aa_core.schema import Candidate, Pose, Waypoint
from aa_core.se3 import matrix_to_quat, pose_matrix, rotation_about

GRASP_PREFIX = "grasp:"


def pair_anchor(active: str, passive: str) -> str:
    return f"{active}>{passive}"


def value(c: Candidate, name: str, default: float = 0.0) -> float:
    return float(dict(c.params.values).get(name, default))


def pose_of(t: np.ndarray) -> Pose:
    return Pose(position=tuple(float(x) for x in t[:3, 3]),
                quat=tuple(float(x) for x in matrix_to_quat(t[:3, :3])))


def matrix_of(pose: Pose) -> np.ndarray:
    return pose_matrix(pose.position, pose.quat)


def final_pose(c: Candidate) -> np.ndarray:
    """(4, 4) the active object's pose at the path's end, passive frame."""
    return matrix_of(c.target.frame)


def grasp_in_object(c: Candidate) -> np.ndarray:
    """(4, 4) the hand's ee_link pose in the active asset's frame."""
    return np.linalg.inv(final_pose(c)) @ matrix_of(c.params.ee_poses[0])


def grasp_id(c: Candidate) -> str:
    mode = c.diversity.contact_mode
    return mode[len(GRASP_PREFIX):] if mode.startswith(GRASP_PREFIX) else ""


def grasp_centre(g: Candidate, tcp_offset) -> np.ndarray:
    """(3,) the grasp centre (the hand's tool-centre point) of grasp ``g``, in its asset's frame."""
    t = matrix_of(g.params.ee_poses[0])
    return t[:3, :3] @ np.asarray(tcp_offset, float) + t[:3, 3]


def holding_grasps(grasps: Sequence[Candidate], count: int, prefer: Sequence[Callable[[Candidate], bool]] = (),
                   free=None) -> List[Candidate]:
    """At most ``count`` of the active object's retained grasps to hold one pose by, spread over approach directions.

    Grasps come best first. ``prefer`` are predicates, most important first,
    that rank them (grasps passing the first come before those that fail it,
    then by the second, ...): whether the hand keeps out of the passive
    object's way (the fingers behind the part that goes in, away from the
    loop) and whether a robot can take the object by it from a table
    (:func:`table_takeable`). Taking them in turn from each approach
    direction keeps a pair's candidates from all holding the object the same way.
    ``free`` (a predicate asked in that order until ``count`` grasps pass it)
    keeps only the grasps whose hand stays off the passive object along the
    pose's path (the optimizer's ``hand_collision`` check): a pose no grasp
    is free for gets none.
    """
    rank = {g.candidate_id: tuple(not t(g) for t in prefer) for g in grasps}
    by_direction: Dict[Tuple, List[Candidate]] = {}
    for g in sorted(grasps, key=lambda g: rank[g.candidate_id]):
        key = tuple(np.round(np.asarray(g.diversity.approach_direction, float), 1))
        by_direction.setdefault(key, []).append(g)
    out: List[Candidate] = []
    queues = list(by_direction.values())
    while len(out) < count and any(queues):
        for q in queues:
            if q and len(out) < count:
                g = q.pop(0)
                if free is None or free(g):
                    out.append(g)
    out.sort(key=lambda g: rank[g.candidate_id])  # the best-ranked first, whichever direction they come from
    return out


def table_takeable(asset, view) -> Callable[[Candidate], bool]:
    """Predicate on the active object's grasps: some resting face of it on a table lets the open hand take it so.

    The test the rollout makes before it presents the object
    (:func:`aa_core.rollout.resting.takeable_faces`): the open hand, at the
    grasp and at its pre-grasp, above the table top. The object's resting
    faces are its hull's stable faces; the hand is the gripper's collision
    model at the trial's opening.
    """
    model = load_gripper_model(view.hand)
    placed = model.link_transforms(view.trial.finger_open)
    hand = np.vstack([np.asarray(g.hull.vertices) @ placed[g.link][:3, :3].T + placed[g.link][:3, 3]
                      for g in model.links])
    hull = trimesh.convex.convex_hull(np.vstack([np.asarray(p.vertices, float).reshape(-1, 3)
                                                 for p in asset.collision_parts]))
    faces = stable_faces(hull, asset.center_of_mass)
    pregrasp = (view.execution or view.hand.validation).pregrasp_distance
    g = view.gripper
    known: Dict[str, bool] = {}

    def takeable(c: Candidate) -> bool:
        if c.candidate_id not in known:
            known[c.candidate_id] = bool(takeable_faces(hull, faces, matrix_of(c.params.ee_poses[0]), hand,
                                                        g.approach_axis, g.tcp_offset, pregrasp, TABLE_CLEARANCE))
        return known[c.candidate_id]
    return takeable


def interleaved(options: Sequence[Sequence], budget: int, seed: int) -> List:
    """At most ``budget`` of the options, the first of every list before any second one, lists in a seeded order.

    Each list holds one pose's candidates (one per holding grasp, best first), so
    a small budget still covers every pose and pair.
    """
    rng = np.random.default_rng(seed)
    width = max((len(o) for o in options), default=0)
    picks = [(i, g) for g in range(width) for i in rng.permutation(len(options)) if g < len(options[i])]
    return [options[i][g] for i, g in picks[:budget]]


def reversed_roles(skill: str, asset, partner, has_passive: bool, has_active: bool, passive_what: str) -> str:
    """The message for a partner without the passive part: naming reversed roles when that is what they look like."""
    return (f"{skill}: the partner {partner.name} has no {passive_what}"
            + (f"; {asset.name} has one and {partner.name} the active part: the roles look reversed (the requested "
               "asset is the active object, the partner the passive one)" if has_passive and has_active else ""))


def aligned_rotation(u_act, roll_act, u_pas, roll_pas, turn: float) -> np.ndarray:
    """(3, 3) R with ``R u_act = u_pas`` and ``R roll_act`` = ``roll_pas`` turned by ``turn`` (rad) about ``u_pas``."""
    def frame(u, r):
        u = np.asarray(u, float) / np.linalg.norm(u)
        r = np.asarray(r, float) - np.dot(r, u) * u
        n = np.linalg.norm(r)
        if n < 1e-9:  # any vector across the axis
            r = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
            n = np.linalg.norm(r)
        r = r / n
        return np.column_stack([r, np.cross(u, r), u])

    u_pas = np.asarray(u_pas, float) / np.linalg.norm(u_pas)
    target = frame(u_pas, rotation_about(u_pas, turn) @ np.asarray(roll_pas, float))
    return target @ frame(u_act, roll_act).T


def path_trajectory(path: Sequence[np.ndarray], steps: Sequence[int], grasp: np.ndarray, width: float,
                    open_width: float, retreat: float, approach_axis,
                    time_step: float) -> Tuple[Waypoint, ...]:
    """Waypoints of the hand: start, each path pose (closed at ``width``), release (open), retreat.

    ``path[0]`` is the start; ``steps[k]`` the trial steps to ``path[k + 1]``.
    """
    hand = [t @ grasp for t in path]
    t, out = 0.0, [Waypoint(label="start", time_from_start=0.0, ee_poses=(pose_of(hand[0]),),
                            gripper_commands=(float(width),))]
    for k, (pose, n) in enumerate(zip(hand[1:], steps)):
        t += n * time_step
        out.append(Waypoint(label=f"path_{k + 1}", time_from_start=t, ee_poses=(pose_of(pose),),
                            gripper_commands=(float(width),)))
    release = hand[-1]
    out.append(Waypoint(label="release", time_from_start=t + 0.125, ee_poses=(pose_of(release),),
                        gripper_commands=(float(open_width),)))
    back = release.copy()
    back[:3, 3] -= retreat * (release[:3, :3] @ np.asarray(approach_axis, float))
    out.append(Waypoint(label="retreat", time_from_start=t + 0.375, ee_poses=(pose_of(back),),
                        gripper_commands=(float(open_width),)))
    return tuple(out)


def object_path(c: Candidate) -> List[np.ndarray]:
    """(4, 4) object poses of the path (start first), from the trajectory's hand poses and the grasp."""
    inv = np.linalg.inv(grasp_in_object(c))
    return [matrix_of(w.ee_poses[0]) @ inv for w in c.trajectory if w.label == "start" or
            w.label.startswith("path_")]


def segment_steps(c: Candidate) -> List[int]:
    values = dict(c.params.values)
    return [int(values[f"steps_{k}"]) for k in range(len([k for k in values if k.startswith("steps_")]))]
