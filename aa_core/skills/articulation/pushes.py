"""Close-by-push contacts: the closed gripper's fingertips on an open part's outer panel.

The part is open at ``start`` (the joint position a closing trial begins
from). Push points are a grid over its panel's (the part's largest piece)
outer face, inset ``inset`` from the face's edges; for a door or a lid only
the half of the face far from the hinge is used (a push near the hinge needs
a force the lever does not give). The hand approaches each point against
the face's outward normal, fingers closed, the fingertips ``standoff`` off
the face. The closing waypoints carry the push pose with the part's rigid
motion from ``start`` towards the closed limit; whether the hand is clear of
the body there, at the pregrasp and along the way is the optimizer's check.
"""
from __future__ import annotations

from typing import List, Tuple

import numpy as np

from aa_core.assets.articulation import Articulation, JointModel, outer_normal, panel_piece
from aa_core.embodiment import Embodiment
from aa_core.physics.gripper_collision import GripperModel
from aa_core.schema import MeshData
from aa_core.skills.grasp.template import fingertip_reach


def _moved(mesh: MeshData, t: np.ndarray) -> MeshData:
    # the collision checker takes the hull of the vertices itself
    return MeshData(np.asarray(mesh.vertices, float) @ t[:3, :3].T + t[:3, 3], mesh.faces)


def push_poses(art: Articulation, joint: JointModel, emb: Embodiment, model: GripperModel, start: float,
               inset: float, grid: int, standoff: float = 0.003) -> List[Tuple[np.ndarray, np.ndarray]]:
    """(ee_link pose (4, 4), push point (3,)) pairs, asset frame, pushing ``joint``'s part, open at ``start``.

    See the module docstring; at most ``grid`` x ``grid`` points, far ones from the hinge first.
    """
    open_t = joint.motion(start)
    panel = panel_piece(art.pieces_of(joint.moving)).mesh.vertices @ open_t[:3, :3].T + open_t[:3, 3]
    n = open_t[:3, :3] @ outer_normal(art, joint)
    front = float(np.max(panel @ n))
    # in-face axes: along the hinge for a door (so "far from the hinge" is one of them), else any
    a = np.asarray(joint.axis)
    u = a - (a @ n) * n if joint.type == "revolute" else np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    cu, cw = panel @ u, panel @ w
    if np.ptp(cu) < 2 * inset or np.ptp(cw) < 2 * inset:
        return []
    su = np.linspace(cu.min() + inset, cu.max() - inset, grid)
    sw = np.linspace(cw.min() + inset, cw.max() - inset, grid)
    points = np.array([front * n + x * u + y * w for x in su for y in sw])
    if joint.type == "revolute":
        # the pivot lies on the axis, which the door's own turn leaves in place
        lever = np.linalg.norm(np.cross(points - np.asarray(joint.pivot), a), axis=1)
        keep = lever >= 0.5 * lever.max()
        points = points[keep][np.argsort(-lever[keep], kind="stable")]
    a_ee, c_ee = np.asarray(emb.gripper.approach_axis, float), np.asarray(emb.gripper.closing_axis, float)
    # closed fingers reach as far along the approach as open ones
    reach = fingertip_reach(model, emb)
    rot = np.stack([np.cross(u, -n), u, -n], axis=1) @ np.stack([np.cross(c_ee, a_ee), c_ee, a_ee], axis=1).T
    out = []
    for pt in points:
        pose = np.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = pt + standoff * n - reach * (rot @ a_ee)
        out.append((pose, pt))
    return out


def moved_pieces(art: Articulation, joint: JointModel, q: float) -> List[MeshData]:
    """Every collision piece of ``art`` with ``joint`` at ``q`` (the others at ``q0``)."""
    t = joint.motion(q)
    moving = set(joint.moving)
    return [_moved(pc.mesh, t) if pc.link in moving else pc.mesh for pc in art.pieces]
