"""Two-hand dexterous candidates: pairs of left- and right-hand starts on opposite sides of the object.

The whole object is sampled, not each anchor on its own: the two hands of a
pair often sit on different parts (a tray's opposite walls). The samples lie
on the outer surface of the asset's collision solid (what the object's field
and the validator see), about one per ``finger_snap`` squared, so that a
contact target finds a sample within ``finger_snap`` (at least
``proposals.samples`` and at most :data:`MAX_SAMPLE_FACTOR` times that).

Pairs (:mod:`aa_core.hand.bimanual`): side holds (category 3), and each built
single-hand category that pairs (edge holds 1 and 2 across opposite edges,
convex holds 4 at two places with the centre of mass between them) proposed
for each hand, each hand with :data:`PAIR_RESERVE` times ``pairing.max_pairs``
proposals to pair from. A pair takes the anchor (and its affordance) of the point nearest
its left hand's contact targets; the budget is shared out across anchors.

The candidate format is :mod:`aa_core.skills.dex_grasp.candidates`' with two
hands, left then right, names prefixed ``"<end effector>/"``; ``params.values``
hold ``category`` and ``proposal_score`` and the pairing measures
(:class:`~aa_core.hand.bimanual.PairMeasures` and the category's own).
"""
from __future__ import annotations

import dataclasses
import logging
from typing import List, Tuple

import numpy as np
from scipy.spatial import cKDTree

from aa_core.assets.convex_solid import ConvexSolid
from aa_core.assets.sampling import sample_solid_surface
from aa_core.grounding.anchoring import AnchorsLike, as_anchor_labels, share_budget
from aa_core.hand.bimanual import PAIRED_CATEGORIES, HandPair, held_pairs, side_holds
from aa_core.hand.proposals import BUILT, propose
from aa_core.schema import Asset, Candidate, Diversity, STAGE_GENERATED
from aa_core.skills.bi_dex_grasp.config import SKILL, BiDexGraspView
from aa_core.skills.dex_grasp.candidates import FAMILY, category_values, hand_params, hand_target
from aa_core.skills.dex_grasp.hand_model import kinematics

_LOG = logging.getLogger(__name__)
MAX_SAMPLE_FACTOR = 4
# most pairs of two single-hand proposals fail the rules (two hands on a 15 cm object mostly
# overlap), so each hand proposes this many times the pairs kept
PAIR_RESERVE = 6


def surface_samples(asset: Asset, view: BiDexGraspView, rng: np.random.Generator,
                    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (n, 3), outward normals (n, 3) and collision piece (n,) on the asset's outer surface."""
    params = view.proposals
    area = 0.0
    for part in asset.collision_parts:
        tri = np.asarray(part.vertices, float)[np.asarray(part.faces)]
        area += 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    count = int(np.clip(area / params.finger_snap ** 2, params.samples, MAX_SAMPLE_FACTOR * params.samples))
    return sample_solid_surface(ConvexSolid(asset.collision_parts), count, rng)


def propose_pairs(asset: Asset, view: BiDexGraspView, points: np.ndarray, normals: np.ndarray,
                  rng: np.random.Generator) -> List[HandPair]:
    """Side holds and paired single-hand holds of the built categories (module docstring)."""
    kins = tuple(kinematics(h) for h in view.hands)
    com = asset.center_of_mass
    pairs = list(side_holds(*kins, points, normals, com, int(rng.integers(2 ** 31)), view.proposals, view.pairing))
    held = tuple(c for c in PAIRED_CATEGORIES if c in BUILT)
    if held:
        wide = dataclasses.replace(view.proposals, max_per_category=max(
            view.proposals.max_per_category, PAIR_RESERVE * view.pairing.max_pairs))
        seed = int(rng.integers(2 ** 31))
        left, right = (propose(kin, points, normals, seed, wide, categories=held) for kin in kins)
        pairs += held_pairs(left, right, *kins, com, view.pairing, view.proposals.nms_radius)
    return pairs


def generate_bi_dex_candidates(asset: Asset, view: BiDexGraspView, budget: int, seed: int, anchors: AnchorsLike,
                               logger: logging.Logger = _LOG) -> List[Candidate]:
    """At most ``budget`` two-hand candidates (module docstring), deterministic in ``seed``."""
    labels = as_anchor_labels(anchors)
    rng = np.random.default_rng(seed)
    points, normals, piece = surface_samples(asset, view, rng)
    pairs = propose_pairs(asset, view, points, normals, rng)
    counts = {name: sum(p.name == name for p in pairs) for name in dict.fromkeys(p.name for p in pairs)}
    logger.info("%s: %d hand pairs from %d surface samples %s", asset.name, len(pairs), len(points), counts)
    if not pairs or budget <= 0:
        return []
    near = cKDTree(points).query([np.mean([t.point for t in p.left.targets], axis=0) for p in pairs])[1]
    anchor = labels.of(points[near], piece[near])
    order = share_budget(anchor, budget, rng)
    (left, right), ees = view.hands, view.end_effectors
    out = []
    for k, i in enumerate(order):
        pair = pairs[i]
        params = hand_params([(ees[0], pair.left, left), (ees[1], pair.right, right)], prefix=True,
                             values=category_values(pair.category, pair.score) + pair.measures)
        out.append(Candidate(
            candidate_id=f"{asset.asset_id[:8]}-{SKILL}-{k:05d}", skill=SKILL, sub_skill=pair.name,
            object_id=asset.asset_id, anchor_id=labels.anchor_ids[anchor[i]], affordance=labels.affordances[anchor[i]],
            target=hand_target([pair.left, pair.right]), params=params,
            diversity=Diversity(approach_direction=params.directions[0], contact_mode=pair.name,
                                trajectory_family=FAMILY, source="original"),
            score=float(pair.score), stage=STAGE_GENERATED))
    return out
