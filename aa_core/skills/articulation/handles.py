"""Parallel-jaw grasps on a movable part's handle, from the grasp skill's own generator.

The grasp skill's antipodal pairs and hand poses
(:func:`aa_core.skills.grasp.generation.find_contact_pairs`,
:func:`~aa_core.skills.grasp.generation.hand_poses`) are computed on the
handle pieces alone (each piece as its convex hull), thinned by the grasp
skill's non-maximum suppression, and kept when the hand comes at the front,
against the part's outward normal
(:func:`aa_core.assets.articulation.outer_normal`), within ``approach_cone``
(rad). The fingers then close across the handle and the approach is along
the panel's normal: the panel-normal consistency the opening trajectory
needs (the waypoints carry the grasp with the part's rigid motion).

Accessibility and collision (the open hand at the grasp, at the pregrasp and
along the opening, against the rest of the body) are the optimizer's checks
(:mod:`.optimization`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List

import numpy as np
import trimesh

from aa_core.assets.articulation import Articulation, JointModel, handle_pieces, outer_normal
from aa_core.assets.convex_solid import ConvexSolid
from aa_core.embodiment import Embodiment
from aa_core.schema import MeshData
from aa_core.assets.sampling import non_maximum_suppression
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


def handle_proposals(art: Articulation, joint: JointModel, emb: Embodiment, rng: np.random.Generator,
                     approach_cone: float) -> List[HandleGrasp]:
    """Grasps across the handle of ``joint``'s part (module docstring), best first.

    Empty when the part has no handle (:func:`~aa_core.assets.articulation.handle_pieces`).
    """
    handles = handle_pieces(art, joint)
    if not handles:
        return []
    gen = emb.generation
    pairs = find_contact_pairs(ConvexSolid([_hull(pc.mesh) for pc in handles]), emb, rng)
    pairs = pairs.take(non_maximum_suppression(pairs.p, pairs.score, gen.nms_radius, gen.max_anchors))
    if len(pairs) == 0:
        return []
    depths = (0.0, 0.5 * emb.gripper.finger_length)
    index, rot, pos, _ = hand_poses(pairs, emb, gen.rolls, depths, rng)
    a_ee = np.asarray(emb.gripper.approach_axis, float)
    inward = -outer_normal(art, joint)
    ok = np.flatnonzero(np.einsum("nij,j,i->n", rot, a_ee, inward) >= np.cos(approach_cone))
    return best_grasps(pairs, index, rot, pos, ok)


def best_grasps(pairs, index: np.ndarray, rot: np.ndarray, pos: np.ndarray, ok: np.ndarray) -> List[HandleGrasp]:
    """The hand poses ``ok`` (of :func:`~aa_core.skills.grasp.generation.hand_poses`' output) as grasps,
    best pair score first."""
    out = []
    for i in ok[np.argsort(-pairs.score[index[ok]], kind="stable")]:
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot[i], pos[i]
        j = index[i]
        out.append(HandleGrasp(pose=pose, contacts=np.stack([pairs.p[j], pairs.q[j]]), width=float(pairs.width[j]),
                               score=float(pairs.score[j])))
    return out
