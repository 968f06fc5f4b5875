"""Insertion candidates: a held peg's tip to a hole's entry, along the hole's axis.

The paper's construction: for an active frame ``(p_act, u_act, r_act, ℓ_act,
type_act)`` (the peg's tip, the axis it leads with) and a passive one
``(p_pas, u_pas, r_pas, ℓ_pas, type_pas)`` (the entry centre, the inward axis)
of the same type, the object turns so that ``R u_act = u_pas`` with its
cross-section matching the hole's (each turn of a polygon's symmetry, or
``rolls`` turns of a round pair), its tip starts at
``p_pre = p_pas − δ_pre u_pas`` and goes to ``p_pas + d u_pas``, ``d`` being
``depth_fraction`` of ``min(ℓ_pas, ℓ_act)``. Each such pose is held by up to
``grasps`` of the object's retained grasps (from its grasp bank) whose hand
stays off the hole block along the path, those the arm can take the object by
from a table and whose fingers stay behind the inserted length first
(:func:`~aa_core.skills.pairwise.candidates.holding_grasps`).
"""
from __future__ import annotations

import logging
from typing import List

import numpy as np

from aa_core.errors import AnnotateError
from aa_core.schema import Asset, Candidate, Diversity, Params, Target
from aa_core.skills.pairwise.candidates import (GRASP_PREFIX, aligned_rotation, grasp_centre, holding_grasps,
                                                 interleaved, matrix_of, pair_anchor, path_trajectory, pose_of,
                                                 reversed_roles, table_takeable)
from aa_core.skills.pairwise.config import PairView
from aa_core.skills.pairwise.frames import InsertionFrame, insertion_frames
from aa_core.skills.pairwise.optimization import PairOptimizerModel
from aa_core.skills.skill import Pair

SUB_SKILL = "peg-in-hole"
# m: a finger pad's half-width along the peg, kept out of the hole
FINGER_KEEP_OUT = 0.015
AFFORDANCE = "insert-into"


def frame_pairs(active: List[InsertionFrame], passive: List[InsertionFrame], asset: Asset, partner: Asset):
    """(active, passive) frames of the same type; AnnotateError naming what is missing or reversed."""
    if not passive:
        raise AnnotateError(reversed_roles("insertion", asset, partner, bool(insertion_frames(asset, "passive")),
                                           bool(insertion_frames(partner, "active")), "opening to insert into"))
    if not active:
        raise AnnotateError(f"insertion: {asset.name} has no peg, plug or other protrusion to insert")
    pairs = [(a, b) for a in active for b in passive if a.kind == b.kind]
    if not pairs:
        raise AnnotateError(f"insertion: no type matches between {asset.name}'s "
                            f"{sorted({a.kind for a in active})} and {partner.name}'s openings "
                            f"{sorted({b.kind for b in passive})}")
    return pairs


def turns(a: InsertionFrame, b: InsertionFrame, rolls: int) -> np.ndarray:
    """Turns (rad) about the hole's axis that fit the peg's cross-section into the hole's."""
    n = b.sides if b.sides > 0 else rolls
    return 2.0 * np.pi * np.arange(n) / n


def generate_insertion(asset: Asset, view: PairView, budget: int, seed: int, pair: Pair,
                       logger: logging.Logger) -> List[Candidate]:
    gen, partner = view.generation, pair.partner
    pairs = frame_pairs(insertion_frames(asset, "active"), insertion_frames(partner, "passive"), asset, partner)
    if not pair.grasps:
        raise AnnotateError(f"insertion: no retained grasp of {asset.name} to hold it by")
    tcp = view.gripper.tcp_offset
    takeable = table_takeable(asset, view)
    hands = PairOptimizerModel(view)
    # every (pair, turn) gets its grasps in turn, so a small budget still covers every pair
    poses = []
    for a, b in pairs:
        depth = gen.depth_fraction * min(b.depth, a.depth)
        # the fingers must stay out of the hole: grasps whose centre is farther behind the tip than the depth
        # (plus a finger's half-width) come first
        behind = FINGER_KEEP_OUT + depth

        def clear(g, a=a, behind=behind):
            return float(np.dot(np.asarray(a.point) - grasp_centre(g, tcp), a.axis)) >= behind

        for turn in turns(a, b, gen.rolls):
            rot = aligned_rotation(a.axis, a.roll, b.axis, b.roll, float(turn))
            final = np.eye(4)
            final[:3, :3] = rot
            final[:3, 3] = np.asarray(b.point) + depth * np.asarray(b.axis) - rot @ np.asarray(a.point)
            path = _path(b, depth, final, gen.pre_distance)

            def free(g, path=path):
                return hands.hand_clear(partner, matrix_of(g.params.ee_poses[0]), g.params.widths[0], path,
                                        gen.collision_checks)

            grasps = holding_grasps(pair.grasps, gen.grasps, clear, takeable, free)
            poses.append([(a, b, float(turn), depth, final, g) for g in grasps])
    out = [_candidate(asset, partner, view, *args, k) for k, args in enumerate(interleaved(poses, budget, seed))]
    logger.info("insertion: %d candidates on %d (peg, hole) pairs", len(out), len(pairs))
    return out


def _path(b: InsertionFrame, depth: float, final: np.ndarray, pre_distance: float) -> List[np.ndarray]:
    """The object's poses: ``pre_distance`` before the entry, at the entry, ``depth`` in."""
    u = np.asarray(b.axis, float)
    pre = final.copy()
    pre[:3, 3] -= (depth + pre_distance) * u
    entry = final.copy()
    entry[:3, 3] -= depth * u
    return [pre, entry, final]


def _candidate(asset, partner, view, a, b, turn, depth, final, grasp, k, source="original", parent=""):
    gen, trial = view.generation, view.trial
    u = np.asarray(b.axis, float)
    # the approach to the entry gets a third of the steps, the insertion the rest
    steps = (trial.motion_steps // 3, trial.motion_steps - trial.motion_steps // 3)
    g = matrix_of(grasp.params.ee_poses[0])
    width = grasp.params.widths[0]
    anchor = pair_anchor(a.anchor, b.anchor)
    values = (("depth", depth), ("pre_distance", gen.pre_distance), ("clearance", b.radius - a.radius),
              ("turn", turn), ("r_active", a.radius), ("r_passive", b.radius), ("hole_depth", b.depth),
              ("peg_length", a.depth), ("grasp_score", grasp.score),
              *((f"steps_{j}", float(n)) for j, n in enumerate(steps)))
    return Candidate(
        candidate_id=f"{asset.asset_id[:8]}-insertion-{partner.asset_id[:8]}-{source[0]}{k:05d}",
        skill="insertion", object_id=asset.asset_id, anchor_id=anchor, affordance=AFFORDANCE,
        target=Target(kind=f"{a.kind}-{b.kind}", points=(tuple(b.point), tuple(a.point)),
                      normals=(tuple(b.axis), tuple(a.axis)), frame=pose_of(final)),
        params=Params(end_effectors=(view.gripper.ee_link,), ee_poses=(pose_of(final @ g),), widths=(width,),
                      directions=(tuple(u),), values=values),
        trajectory_family="straight-insertion",
        trajectory=path_trajectory(_path(b, depth, final, gen.pre_distance), steps, g, width, 2 * trial.finger_open,
                                   trial.retreat_distance, view.gripper.approach_axis, trial.time_step),
        diversity=Diversity(approach_direction=tuple(u), contact_mode=GRASP_PREFIX + grasp.candidate_id,
                            trajectory_family="straight-insertion", source=source, parent_id=parent),
        sub_skill=SUB_SKILL)
