"""Open-on-edge contacts: the fingers straddling the outer edge of a part that stands ajar.

A closed door or drawer front sits flush with its frame, so nothing can get
behind its edge; a part a little open can be pinched there (a door without a
handle, a drawer pulled by the top of its front). The part starts at
``start`` (``edge_ajar`` of the way to the opening target); its panel's
(:func:`aa_core.assets.articulation.panel_piece`) outer edge is the band of
``edge_band`` (m) farthest from the hinge for a door or lid, the top band of
the front for a drawer. The grasp skill's antipodal pairs on the panel are
kept where both contacts lie in that band and the fingers close across the
board (along its normal, within the friction cone); the hand comes at the
edge from outside the panel, towards its middle, within ``approach_cone``.
"""
from __future__ import annotations

from typing import List

import numpy as np

from aa_core.assets.articulation import Articulation, JointModel, outer_normal, panel_piece
from aa_core.assets.convex_solid import ConvexSolid
from aa_core.assets.sampling import non_maximum_suppression
from aa_core.embodiment import Embodiment
from aa_core.schema import MeshData
from aa_core.skills.articulation.handles import HandleGrasp, _hull, best_grasps
from aa_core.skills.grasp.generation import find_contact_pairs, hand_poses


def edge_proposals(art: Articulation, joint: JointModel, emb: Embodiment, rng: np.random.Generator, start: float,
                   band: float, approach_cone: float) -> List[HandleGrasp]:
    """Grasps across the outer edge of ``joint``'s panel with the part at ``start``, best first."""
    t = joint.motion(start)
    panel = panel_piece(art.pieces_of(joint.moving)).mesh
    verts = panel.vertices @ t[:3, :3].T + t[:3, 3]
    n = t[:3, :3] @ outer_normal(art, joint)
    if joint.type == "revolute":
        a, c = np.asarray(joint.axis), np.asarray(joint.pivot)

        def reach(x):   # distance from the hinge
            return np.linalg.norm(np.cross(np.atleast_2d(x) - c, a), axis=1)
    else:
        def reach(x):   # height: a drawer is pulled by the top of its front
            return np.atleast_2d(x)[:, 2]
    top = float(reach(verts).max())
    pairs = find_contact_pairs(ConvexSolid([_hull(MeshData(verts, panel.faces))]), emb, rng)
    if len(pairs) == 0:
        return []
    across = np.abs(np.einsum("ij,j->i", pairs.q - pairs.p, n)) / np.maximum(pairs.width, 1e-9)
    keep = np.flatnonzero((reach(pairs.p) >= top - band) & (reach(pairs.q) >= top - band)
                          & (across >= np.cos(np.radians(emb.generation.friction_cone_deg))))
    pairs = pairs.take(keep)
    gen = emb.generation
    pairs = pairs.take(non_maximum_suppression(pairs.p, pairs.score, gen.nms_radius, gen.max_anchors))
    if len(pairs) == 0:
        return []
    index, rot, pos, _ = hand_poses(pairs, emb, gen.rolls, (0.0,), rng)
    # towards the panel's middle, in its plane
    middle = verts.mean(axis=0)
    a_ee = np.asarray(emb.gripper.approach_axis, float)
    approach = np.einsum("nij,j->ni", rot, a_ee)
    inward = middle - 0.5 * (pairs.p[index] + pairs.q[index])
    inward -= np.outer(inward @ n, n)
    inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-9)
    ok = np.flatnonzero(np.einsum("ni,ni->n", approach, inward) >= np.cos(approach_cone))
    return best_grasps(pairs, index, rot, pos, ok)
