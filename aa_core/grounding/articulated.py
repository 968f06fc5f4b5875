"""Movable-part anchors and affordance regions of an articulated asset.

For every movable joint the asset carries (:mod:`aa_core.assets.articulation`)
the grounding adds:

- an anchor of kind ``movable_part`` (``<prefix>/joint/<name>``), the part a
  bank is made for, whose description states the joint tuple (type, axis,
  pivot, range, initial state, opening direction) and how its handles were
  found: from the geometry (a protrusion on the part's front,
  :func:`~aa_core.assets.articulation.handle_pieces`), from the file's names
  (:attr:`~aa_core.assets.articulation.CollisionPiece.named_handle`), or both;
- affordance regions: ``grasp-for-opening`` on each handle (geometric or
  named), ``push-to-close`` on the outer panel, and, for a door or lid,
  ``edge-for-opening`` on the panel's outer edge far from the hinge.

A region's faces are the surface faces whose centroids lie in (within
:data:`FACE_TOL` of) the region's collision pieces; its normal the part's
outward normal.
"""
from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from aa_core.assets.articulation import (Articulation, CollisionPiece, articulation_of, handle_pieces,
                                         outer_normal, panel_piece)
from aa_core.grounding.affordances import affordance_skills
from aa_core.schema import AffordanceRegion, Anchor, Asset, JointModel

FACE_TOL = 0.003        # m outside a piece a face centroid may lie and still be on it
EDGE_BAND = 0.15        # of the panel's extent away from the hinge: its outer edge


def _faces_in(asset: Asset, pieces: Sequence[CollisionPiece]) -> np.ndarray:
    v, f = asset.surface.vertices, asset.surface.faces
    if not len(f):
        return np.zeros(0, dtype=np.int64)
    centres = v[f].mean(axis=1)
    inside = np.zeros(len(f), dtype=bool)
    for pc in pieces:
        try:
            eq = ConvexHull(pc.mesh.vertices).equations
        except QhullError:
            continue
        inside |= np.all(centres @ eq[:, :3].T + eq[:, 3] <= FACE_TOL, axis=1)
    return np.flatnonzero(inside)


def _area(asset: Asset, faces: np.ndarray) -> float:
    v, f = asset.surface.vertices, asset.surface.faces[faces]
    return float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def describe_joint(joint: JointModel, found: str) -> str:
    unit = "rad" if joint.type == "revolute" else "m"
    return (f"{joint.type} joint {joint.name}: moves {joint.child} (on {joint.parent}) about axis {_fmt(joint.axis)}"
            f" through pivot {_fmt(joint.pivot)}, range [{joint.lower:.3f}, {joint.upper:.3f}] {unit}, initial "
            f"{joint.q0:.3f}, opens towards {joint.q_open:.3f}; handle: {found}")


def handle_source(art: Articulation, joint: JointModel) -> Tuple[Tuple[CollisionPiece, ...], str]:
    """The part's handle pieces (geometric and named) and which way they were found."""
    geometric = handle_pieces(art, joint)
    named = tuple(pc for pc in art.pieces_of(joint.moving) if pc.named_handle)
    keys = {(pc.link, pc.name) for pc in geometric}
    both = geometric + tuple(pc for pc in named if (pc.link, pc.name) not in keys)
    if geometric and named:
        found = "from the geometry and named in the file"
    elif geometric:
        found = "from the geometry (the file names none)"
    elif named:
        found = "named in the file (no protrusion on the front)"
    else:
        found = "none"
    return both, found


def articulated_grounding(asset: Asset) -> Tuple[List[Anchor], List[AffordanceRegion]]:
    """Movable-part anchors and their regions (module docstring); empty for an asset without joints."""
    if not asset.joints:
        return [], []
    from aa_core.skills.articulation.generation import joint_anchor_id   # the skills import grounding

    art = articulation_of(asset)
    anchors, regions = [], []
    for joint in art.joints:
        pieces = art.pieces_of(joint.moving)
        handles, found = handle_source(art, joint)
        n = outer_normal(art, joint)
        panel = panel_piece(pieces)
        own = []
        for k, pc in enumerate(handles):
            faces = _faces_in(asset, [pc])
            own.append(AffordanceRegion(
                region_id=f"{joint.name}/handle_{k}", affordance="grasp-for-opening", part_id=-1,
                skills=affordance_skills("grasp-for-opening"), center=tuple(map(float, pc.mesh.vertices.mean(axis=0))),
                normal=tuple(map(float, n)), face_indices=tuple(int(i) for i in faces), area=_area(asset, faces),
                score=1.0 if pc.named_handle and pc in handle_pieces(art, joint) else 0.7))
        faces = _faces_in(asset, [panel])
        front = panel.mesh.vertices[panel.mesh.vertices @ n >= (panel.mesh.vertices @ n).max() - FACE_TOL]
        own.append(AffordanceRegion(
            region_id=f"{joint.name}/panel", affordance="push-to-close", part_id=-1,
            skills=affordance_skills("push-to-close"), center=tuple(map(float, front.mean(axis=0))),
            normal=tuple(map(float, n)), face_indices=tuple(int(i) for i in faces), area=_area(asset, faces)))
        if joint.type == "revolute":
            a, c = np.asarray(joint.axis), np.asarray(joint.pivot)
            lever = np.linalg.norm(np.cross(front - c, a), axis=1)
            edge = front[lever >= lever.max() - EDGE_BAND * np.ptp(lever)]
            own.append(AffordanceRegion(
                region_id=f"{joint.name}/edge", affordance="edge-for-opening", part_id=-1,
                skills=affordance_skills("edge-for-opening"), center=tuple(map(float, edge.mean(axis=0))),
                normal=tuple(map(float, n)), score=0.5))
        regions += own
        centre = np.mean(np.vstack([pc.mesh.vertices for pc in pieces]), axis=0)
        affordance = "grasp-for-opening" if handles else "push-to-close"
        anchors.append(Anchor(
            anchor_id=joint_anchor_id(asset, joint), kind="movable_part", label=joint.child, affordance=affordance,
            skills=affordance_skills(affordance), center=tuple(map(float, centre)), axis=tuple(map(float, joint.axis)),
            face_indices=tuple(int(i) for i in _faces_in(asset, pieces)), score=1.0,
            description=describe_joint(joint, found)))
    return anchors, regions
