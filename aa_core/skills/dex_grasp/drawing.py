"""How a hand candidate is drawn in markers and previews: its collision spheres at the grasp, as lines.

Every hand of a candidate becomes

- three great circles (in the asset's xy, yz and zx planes) around each
  contact sphere, the spheres the grasp is meant to touch with;
- one polyline from the wrist (``ee_link``) to the palm link's origin, and one
  per finger from the palm origin through its sphere centres, palm outwards.
"""
from __future__ import annotations

from typing import List

import numpy as np

from aa_core.hand.description import MultiFingerHand
from aa_core.schema import Candidate
from aa_core.skills.dex_grasp.candidates import entries_of, joint_indices, own_name, wrist_matrix
from aa_core.skills.dex_grasp.hand_model import frames, kinematics

CIRCLE_SEGMENTS = 8
_ANGLES = np.linspace(0.0, 2.0 * np.pi, CIRCLE_SEGMENTS + 1)
# unit circles in the three coordinate planes, (3, k, 3)
_CIRCLES = np.stack([
    np.stack([np.cos(_ANGLES), np.sin(_ANGLES), np.zeros_like(_ANGLES)], axis=1),
    np.stack([np.zeros_like(_ANGLES), np.cos(_ANGLES), np.sin(_ANGLES)], axis=1),
    np.stack([np.sin(_ANGLES), np.zeros_like(_ANGLES), np.cos(_ANGLES)], axis=1),
])


def hand_lines(c: Candidate, hand: MultiFingerHand, index: int = 0) -> List[np.ndarray]:
    """Polylines (each (k, 3) float, asset frame) of hand ``index`` of ``c`` (module docstring)."""
    kin = kinematics(hand)
    fixed = frames(hand)
    joints = joint_indices(c, hand, index)
    q = np.array([c.params.joint_positions[i] for i in joints], dtype=float)
    wrist = wrist_matrix(c.params.ee_poses[index])
    centres = kin.sphere_centers(wrist, q)
    palm = (wrist @ fixed.palm_in_wrist)[:3, 3]
    out = [np.array([wrist[:3, 3], palm])]
    for chain in fixed.finger_chains.values():
        if chain:
            out.append(np.vstack([palm[None], centres[list(chain)]]))
    where = {n: i for i, n in enumerate(kin.sphere_names)}
    spheres = c.params.contact_spheres
    for i in entries_of(c, spheres, index, kin.sphere_names):
        k = where.get(own_name(spheres[i], c, index))
        if k is not None:
            out.extend(centres[k] + kin.sphere_radii[k] * _CIRCLES)
    return out


def candidate_lines(c: Candidate, hand: MultiFingerHand) -> List[np.ndarray]:
    """Every hand of ``c`` (all of the same ``hand`` description), as :func:`hand_lines`."""
    return [line for k in range(len(c.params.end_effectors)) for line in hand_lines(c, hand, k)]
