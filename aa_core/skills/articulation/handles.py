"""Parallel-jaw grasps on a movable part's handle, from the grasp skill's own generator.

The grasp skill's antipodal pairs and hand poses
(:func:`aa_core.skills.grasp.generation.find_contact_pairs`,
:func:`~aa_core.skills.grasp.generation.hand_poses`) are computed on the
handle pieces alone (each piece as its convex hull), then filtered for
opening the part:

- **approach**: the hand comes at the front, against its outward normal
  (:func:`aa_core.assets.articulation.outer_normal`), within
  ``approach_cone`` (rad);
- **accessibility and collision**: the open hand at the grasp and at the
  pregrasp stays clear of every collision piece of the articulated body at
  ``q0`` (coal, the grasp skill's gripper model), so no grasp reaches
  through the panel, the cabinet frame or a neighbouring door.

The fingers then close across the handle and the approach is along the
panel's normal: the panel-normal consistency the opening trajectory needs
(the waypoints carry the grasp with the part's rigid motion).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import List

import numpy as np
import trimesh

from aa_core.assets.articulation import Articulation, JointModel, handle_pieces, outer_normal
from aa_core.assets.convex_solid import ConvexSolid
from aa_core.embodiment import Embodiment
from aa_core.physics.gripper_collision import GripperCollisionChecker, GripperModel
from aa_core.schema import MeshData
from aa_core.skills.grasp.generation import find_contact_pairs, hand_poses


@dataclass(frozen=True)
class HandleGrasp:
    """An ee_link pose (4, 4, asset frame) closing the fingers across a handle, with its contacts and score."""

    pose: np.ndarray
    contacts: np.ndarray
    width: float
    score: float


def _hull(mesh: MeshData) -> MeshData:
    hull = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).convex_hull
    return MeshData(np.asarray(hull.vertices, float), np.asarray(hull.faces, np.int64))


def handle_grasps(art: Articulation, joint: JointModel, emb: Embodiment, model: GripperModel, rng: np.random.Generator,
                  approach_cone: float = 0.5, pregrasp_distance: float = 0.10, limit: int = 64) -> List[HandleGrasp]:
    """Grasps across the handle of ``joint``'s part (module docstring), best first, at most ``limit``.

    Empty when the part has no handle (:func:`~aa_core.assets.articulation.handle_pieces`).
    """
    handles = handle_pieces(art, joint)
    if not handles:
        return []
    # the handle alone is sampled densely: it is a few centimetres of the whole part
    gen = dataclasses.replace(emb.generation, surface_samples=min(emb.generation.surface_samples, 20000))
    pairs = find_contact_pairs(ConvexSolid([_hull(pc.mesh) for pc in handles]),
                               dataclasses.replace(emb, generation=gen), rng)
    if len(pairs) == 0:
        return []
    depths = (0.0, 0.5 * emb.gripper.finger_length)
    index, rot, pos, _ = hand_poses(pairs, emb, gen.rolls, depths, rng)
    a_ee = np.asarray(emb.gripper.approach_axis, float)
    inward = -outer_normal(art, joint)
    ok = np.einsum("nij,j,i->n", rot, a_ee, inward) >= np.cos(approach_cone)
    # the checker takes each piece's hull itself
    checker = GripperCollisionChecker(model, [pc.mesh for pc in art.pieces], emb.validation.finger_open)
    out = []
    for i in np.flatnonzero(ok)[np.argsort(-pairs.score[index[np.flatnonzero(ok)]], kind="stable")]:
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot[i], pos[i]
        pre = pose.copy()
        pre[:3, 3] -= pregrasp_distance * (rot[i] @ a_ee)
        if checker.in_collision(pose) or checker.in_collision(pre):
            continue
        j = index[i]
        out.append(HandleGrasp(pose=pose, contacts=np.stack([pairs.p[j], pairs.q[j]]), width=float(pairs.width[j]),
                               score=float(pairs.score[j])))
        if len(out) >= limit:
            break
    return out
