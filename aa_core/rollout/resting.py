"""How an object lies on a table, and from which of its resting faces a held grasp can take it.

Pure geometry, shared by the pairwise executor (which face to present the
object on) and the pairwise generators (which holding grasps a robot can
take from a table: a pairwise candidate held by a grasp no resting face
allows validates on the floating hand and can never be executed).
"""
from __future__ import annotations

import math
from typing import List, Sequence

import numpy as np
import trimesh

from aa_core.se3 import rotation_about

# Lowest point (m) of the hand allowed at a grasp or pre-grasp: above the table top.
TABLE_CLEARANCE = 0.002


def stable_faces(hull: trimesh.Trimesh, com) -> List[np.ndarray]:
    """Rotations that lay a convex body on each face it can rest on, likeliest first.

    A planar region of the hull (a facet, or a lone triangle) is a resting
    face when the centre of mass ``com`` (3,) projects into it along its
    normal; its likelihood is the solid angle it subtends from ``com`` (the
    quasi-static chance of landing on it). Written out because trimesh's
    ``compute_stable_poses`` does not return on some hulls (pybullet_data's mug).

    Parameters
    ----------
    hull : trimesh.Trimesh
        Closed and convex.
    com : (3,) float

    Returns
    -------
    rotations : list of (3, 3) float
        Each turns its face's outward normal to (0, 0, -1) (the face down, in the body's frame otherwise).
    """
    com = np.asarray(com, dtype=float)
    faces = np.asarray(hull.faces)
    tri = np.asarray(hull.vertices)[faces] - com                    # (m, 3, 3) corners seen from the com
    normals = np.asarray(hull.face_normals)
    # solid angle of each triangle from the com (Van Oosterom and Strackee)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb \
        + np.einsum("ij,ij->i", b, c) * la
    omega = np.abs(2.0 * np.arctan2(num, den))
    grouped = set(int(k) for f in hull.facets for k in f)
    regions = [np.asarray(f) for f in hull.facets] + [np.array([k]) for k in range(len(faces)) if k not in grouped]
    out = []
    for region in regions:
        n = normals[region[0]]
        # the com projected onto the region's plane, as barycentric coordinates in each of its triangles
        foot = -np.dot(tri[region[0], 0], n) * n
        bary = trimesh.triangles.points_to_barycentric(tri[region], np.tile(foot, (len(region), 1)))
        if not np.any(np.all(bary >= -1e-9, axis=1)):
            continue
        out.append((float(omega[region].sum()), turn_onto(n, np.array([0.0, 0.0, -1.0]))))
    return [r for _, r in sorted(out, key=lambda x: -x[0])]


def turn_onto(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking unit ``u`` onto unit ``v``."""
    axis = np.cross(u, v)
    s, c = float(np.linalg.norm(axis)), float(np.dot(u, v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        other = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotation_about(other / np.linalg.norm(other), math.pi)
    return rotation_about(axis / s, math.atan2(s, c))


def rolled(ee: np.ndarray, roll: float, axis, tcp) -> np.ndarray:
    """(4, 4) the ee_link pose ``ee`` turned by ``roll`` about its ``axis`` through its ``tcp``."""
    r = np.eye(4)
    r[:3, :3] = rotation_about(axis, roll)
    r[:3, 3] = np.asarray(tcp, float) - r[:3, :3] @ np.asarray(tcp, float)
    return ee @ r


def hand_clear_of_table(ee: np.ndarray, hand_points: np.ndarray, approach_axis, pregrasp: float,
                        clearance: float) -> np.ndarray:
    """(n,) bool: the open hand at the ``ee_link`` poses ``ee`` (n, 4, 4) and at their pre-grasps is above z = 0.

    ``hand_points`` (k, 3) are the open hand's hull vertices in the ee_link
    frame; the pre-grasp is ``pregrasp`` (m) back along the approach axis;
    the lowest point must stay ``clearance`` (m) above the table top.
    """
    rot = ee[:, :3, :3]
    low = np.einsum("nij,kj->nki", rot, hand_points)[..., 2].min(axis=1)
    z = ee[:, 2, 3] + low
    z_pre = z - pregrasp * (rot[:, 2, :] @ np.asarray(approach_axis, float))
    return (z >= clearance) & (z_pre >= clearance)


def takeable_faces(hull: trimesh.Trimesh, faces: Sequence[np.ndarray], grasp: np.ndarray, hand_points: np.ndarray,
                   approach_axis, tcp, pregrasp: float, clearance: float) -> List[int]:
    """Indices into ``faces`` (rotations of :func:`stable_faces`) on which the hand can take the object by ``grasp``.

    ``grasp`` (4, 4) is the ee_link pose in the object's frame. With the
    object on a face, the open hand at the grasp and at its pre-grasp must
    stay above the table, for the grasp or its half-turn about the approach
    axis (the same grasp of a parallel jaw). A face's verdict does not depend
    on where on the table or at which yaw the object lies.
    """
    v = np.asarray(hull.vertices)
    out = []
    for k, face in enumerate(faces):
        rest = np.eye(4)
        rest[:3, :3] = face
        rest[2, 3] = -float((v @ np.asarray(face).T)[:, 2].min())
        hands = np.stack([rolled(rest @ grasp, roll, approach_axis, tcp) for roll in (0.0, math.pi)])
        if hand_clear_of_table(hands, hand_points, approach_axis, pregrasp, clearance).any():
            out.append(k)
    return out
