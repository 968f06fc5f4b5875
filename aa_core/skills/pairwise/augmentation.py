"""Varied copies of the best validated pairwise candidates (validated again).

A copy keeps its parent's grasp and moves the whole path: the end pose slid
across the passive axis by ``position_sigma``, tilted by ``axis_sigma`` about
a random direction across it, the depth (insertion) or the rest point
(hanging) scaled by a factor in [``depth_scale``, 1] towards the start, and
the release moved along the axis by ``release_sigma`` (last segment only).
"""
from __future__ import annotations

from collections import defaultdict
from typing import Callable, List, Sequence

import numpy as np

from aa_core.schema import STAGE_GENERATED, Candidate, Diversity, Params, Target, Validation
from aa_core.se3 import rotation_about
from aa_core.skills.pairwise.candidates import (final_pose, grasp_in_object, object_path, path_trajectory,
                                                 pose_of, segment_steps, value)
from aa_core.skills.pairwise.config import PairView


def _across(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    v -= np.dot(v, u) * u
    return v / max(np.linalg.norm(v), 1e-12)


def augment_pairs(validated: Sequence[Candidate], view: PairView, seed: int,
                  rank: Callable[[Candidate], float], depth_key: str) -> List[Candidate]:
    """``per_parent`` copies of each of the ``max_parents`` best passing candidates per anchor pair.

    ``depth_key`` names the value the depth scale applies to (``depth`` for
    insertion: how far the tip goes past the entry; ``rest`` for hanging: how far
    the loop goes along the support).
    """
    aug, trial = view.augmentation, view.trial
    if aug.max_parents == 0 or aug.per_parent == 0:
        return []
    rng = np.random.default_rng(seed)
    by_anchor = defaultdict(list)
    for c in validated:
        if c.validation.passed:
            by_anchor[c.anchor_id].append(c)
    out = []
    for anchor in sorted(by_anchor):
        parents = sorted(by_anchor[anchor], key=rank, reverse=True)[:aug.max_parents]
        for parent in parents:
            u = np.asarray(parent.target.normals[0], float)
            path = object_path(parent)
            grasp = grasp_in_object(parent)
            for k in range(aug.per_parent):
                shift = aug.position_sigma * rng.normal() * _across(u, rng)
                tilt = rotation_about(_across(u, rng), aug.axis_sigma * rng.normal())
                scale = rng.uniform(aug.depth_scale, 1.0)
                # the last pose gives ground back along the axis: the depth (or the way onto the support) shrinks
                back = (1.0 - scale) * value(parent, depth_key)
                release = aug.release_sigma * rng.normal()
                end = final_pose(parent)
                pivot = end[:3, 3]
                moved = []
                for j, t in enumerate(path):
                    n = t.copy()
                    n[:3, :3] = tilt @ t[:3, :3]
                    n[:3, 3] = tilt @ (t[:3, 3] - pivot) + pivot + shift
                    if j == len(path) - 1:
                        n[:3, 3] += (-back + release) * u
                    moved.append(n)
                width = parent.params.widths[0]
                values = tuple((name, (x * scale if name == depth_key else x)) for name, x in parent.params.values)
                cid = f"{parent.candidate_id}-a{k}"
                out.append(parent.replace(
                    candidate_id=cid, target=Target(kind=parent.target.kind, points=parent.target.points,
                                                    normals=parent.target.normals, frame=pose_of(moved[-1])),
                    params=Params(end_effectors=parent.params.end_effectors, ee_poses=(pose_of(moved[-1] @ grasp),),
                                  widths=(width,), directions=parent.params.directions, values=values),
                    trajectory=path_trajectory(moved, segment_steps(parent), grasp, width, 2 * trial.finger_open,
                                               trial.retreat_distance, view.gripper.approach_axis,
                                               trial.time_step),
                    diversity=Diversity(approach_direction=parent.diversity.approach_direction,
                                        contact_mode=parent.diversity.contact_mode,
                                        trajectory_family=parent.diversity.trajectory_family,
                                        source="perturbation", parent_id=parent.candidate_id),
                    validation=Validation(), stage=STAGE_GENERATED, score=0.0))
    return out
