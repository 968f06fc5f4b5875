"""Dexterous grasp candidates: the hand's category-conditioned proposals on each anchor.

The outer surface of the collision pieces (what the validator simulates: a
visual mesh's inside faces, such as a mug's inner wall that its convex pieces
fill, are no surface a finger can touch) is sampled by area, each sample takes
the anchor of the labels (:meth:`AnchorLabels.of`), and at most
``proposals.samples`` samples per anchor feed
:func:`aa_core.hand.proposals.propose` for every built category; the
proposals of all anchors are then shared out (:func:`share_budget`) up to the
budget.
"""
from __future__ import annotations

import logging
from typing import List, Tuple

import numpy as np

from aa_core.grounding.anchoring import AnchorsLike, as_anchor_labels, share_budget
from aa_core.hand.kinematics import HandKinematics
from aa_core.assets.convex_solid import ConvexSolid
from aa_core.assets.sampling import sample_solid_surface
from aa_core.hand.proposals import BUILT, CategoryProposal, propose
from aa_core.schema import Asset, Candidate, Diversity, STAGE_GENERATED
from aa_core.skills.dex_grasp.candidates import FAMILY, category_values, hand_params, hand_target
from aa_core.skills.dex_grasp.config import DexGraspView
from aa_core.skills.dex_grasp.hand_model import kinematics

_LOG = logging.getLogger(__name__)
SKILL = "dex_grasp"


def propose_on_anchors(asset: Asset, view: DexGraspView, anchors: AnchorsLike, rng: np.random.Generator,
                       kin: HandKinematics, logger: logging.Logger = _LOG) -> List[Tuple[int, CategoryProposal]]:
    """(anchor index, proposal) of every built category on every anchor, anchor by anchor."""
    labels = as_anchor_labels(anchors)
    n = view.proposals.samples
    points, normals, piece = sample_solid_surface(ConvexSolid(asset.collision_parts), n * len(labels.anchor_ids), rng)
    owner = labels.of(points, piece)
    found = []
    for a in range(len(labels.anchor_ids)):
        mine = np.flatnonzero(owner == a)[:n]
        if len(mine) < 2:
            logger.info("%s: anchor %s has no surface for a hand", asset.name, labels.anchor_ids[a])
            continue
        for cp in propose(kin, points[mine], normals[mine], int(rng.integers(2 ** 31)), view.proposals,
                          categories=BUILT):
            found.append((a, cp))
    return found


def generate_dex_candidates(asset: Asset, view: DexGraspView, budget: int, seed: int, anchors: AnchorsLike,
                            logger: logging.Logger = _LOG) -> List[Candidate]:
    """At most ``budget`` hand candidates on ``anchors`` (see :mod:`.candidates`), deterministic in ``seed``.

    ``anchors`` is an :class:`~aa_core.grounding.anchoring.AnchorLabels` or
    one anchor id per collision piece; a candidate takes the anchor it was
    proposed on and that anchor's affordance.
    """
    labels = as_anchor_labels(anchors)
    rng = np.random.default_rng(seed)
    hand = view.hand
    found = propose_on_anchors(asset, view, labels, rng, kinematics(hand), logger)
    logger.info("%s: %d hand proposals on %d anchors", asset.name, len(found), len(labels.anchor_ids))
    if not found or budget <= 0:
        return []
    order = share_budget(np.array([a for a, _ in found]), budget, rng)
    out = []
    for k, i in enumerate(order):
        a, cp = found[i]
        params = hand_params([(hand.name, cp.proposal, hand)], prefix=False,
                             values=category_values(cp.category, cp.score))
        out.append(Candidate(
            candidate_id=f"{asset.asset_id[:8]}-{SKILL}-{k:05d}", skill=SKILL, sub_skill=cp.name,
            object_id=asset.asset_id, anchor_id=labels.anchor_ids[a], affordance=labels.affordances[a],
            target=hand_target([cp.proposal]), params=params,
            diversity=Diversity(approach_direction=params.directions[0], contact_mode=cp.name,
                                trajectory_family=FAMILY, source="original"),
            score=float(cp.score), stage=STAGE_GENERATED))
    return out
