"""Variations of validated articulation trajectories: the issue's handle point, grasp orientation, pull
direction, waypoint spacing and joint range, each copy optimized and validated again."""
from __future__ import annotations

from collections import defaultdict
from typing import Callable, List, Sequence

import numpy as np

from aa_core.assets.articulation import articulation_of
from aa_core.schema import Asset, Candidate
from aa_core.se3 import rotation_about
from aa_core.skills.articulation.candidates import contact_pose, make_candidate, value
from aa_core.skills.articulation.config import ArticulationView


def _varied(c: Candidate, joint, view: ArticulationView, rng: np.random.Generator, k: int) -> Candidate:
    a = view.augmentation
    g = view.hand.gripper
    contact = contact_pose(c)
    rot = contact[:3, :3]
    approach = rot @ np.asarray(g.approach_axis, float)
    closing = rot @ np.asarray(g.closing_axis, float)
    # along the handle (across the closing direction) for a grasp; anywhere on the panel for a push
    across = np.cross(approach, closing)
    shift = rng.normal(0.0, a.position_sigma) * across
    if c.sub_skill == "close_by_push":
        shift += rng.normal(0.0, a.position_sigma) * closing
    pose = contact.copy()
    pose[:3, :3] = rotation_about(approach, rng.normal(0.0, a.rotation_sigma)) @ rot
    pose[:3, 3] = contact[:3, 3] + shift
    # the pull tilts about a direction across the approach
    tilt_axis = rotation_about(approach, rng.uniform(0, 2 * np.pi)) @ across
    tilt = rng.normal(0.0, a.pull_sigma) * tilt_axis
    start, target = c.params.joint_positions
    factor = rng.uniform(a.range_scale, 2.0 - a.range_scale)
    if c.sub_skill == "close_by_push":
        # a push varies how far open the part starts
        start = float(np.clip(joint.q_closed + factor * (start - joint.q_closed), joint.lower, joint.upper))
    else:
        target = float(np.clip(start + factor * (target - start), joint.lower, joint.upper))
    spacing = float(np.exp(rng.normal(0.0, 0.3)))
    contacts = [np.asarray(p) + shift for p in c.params.contacts]
    return make_candidate(f"{c.candidate_id}-aug{k}", c.object_id, c.anchor_id, joint, c.sub_skill, pose,
                          c.params.widths[0], contacts, start, target, pose[:3, :3] @ np.asarray(g.approach_axis),
                          value(c, "approach_distance"), g.ee_link, value(c, "proposal_score"), spacing=spacing,
                          tilt=tilt, source="augmented", parent_id=c.candidate_id)


def augment_articulation(asset: Asset, validated: Sequence[Candidate], view: ArticulationView, seed: int,
                         rank: Callable[[Candidate], float]) -> List[Candidate]:
    """``per_parent`` variations of each of the ``max_parents`` best passed candidates of every movable part."""
    a = view.augmentation
    if a.max_parents <= 0 or a.per_parent <= 0:
        return []
    art = articulation_of(asset)
    by_anchor = defaultdict(list)
    for c in validated:
        if c.validation.passed:
            by_anchor[c.anchor_id].append(c)
    rng = np.random.default_rng([seed, 7])
    out = []
    for anchor in sorted(by_anchor):
        best = sorted(by_anchor[anchor], key=rank, reverse=True)[:a.max_parents]
        for c in best:
            joint = art.joint(c.params.joint_names[0])
            out += [_varied(c, joint, view, rng, k) for k in range(a.per_parent)]
    return out
