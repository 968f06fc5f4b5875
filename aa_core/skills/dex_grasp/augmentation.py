"""Augmentation of validated hand grasps: jittered starts near them, optimized and validated again.

A copy starts from its parent's optimized hand: the wrist moved and turned
about the contacts' centroid, the joints offset, and every contact target
slid in its tangent plane (the optimizer's contact term puts the spheres back
on the curved surface). Copies are proposals: ``STAGE_GENERATED``, no
trajectory, a fresh :class:`~aa_core.schema.Validation`, ``diversity.source``
``"augmented"`` and the parent's id.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, List, Sequence, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

from aa_core.hand.description import MultiFingerHand
from aa_core.hand.optimizer import ContactTarget, HandProposal
from aa_core.schema import Asset, Candidate, STAGE_GENERATED, Validation
from aa_core.skills.dex_grasp.candidates import hand_params, hand_target, proposal_of
from aa_core.hand.kinematics import HandKinematics
from aa_core.skills.dex_grasp.config import DexGraspView, HandAugmentation
from aa_core.skills.dex_grasp.hand_model import kinematics

SOURCE = "augmented"


def jitter(parent: HandProposal, rng: np.random.Generator, a: HandAugmentation, kin: HandKinematics) -> HandProposal:
    """One jittered copy of ``parent`` (see :class:`~aa_core.skills.dex_grasp.config.HandAugmentation`)."""
    wrist = np.asarray(parent.wrist, dtype=float)
    centre = np.mean([t.point for t in parent.targets], axis=0) if parent.targets else wrist[:3, 3]
    turn = Rotation.from_rotvec(rng.normal(0.0, a.rotation_sigma, 3)).as_matrix()
    moved = np.eye(4)
    moved[:3, :3] = turn @ wrist[:3, :3]
    moved[:3, 3] = centre + turn @ (wrist[:3, 3] - centre) + rng.normal(0.0, a.position_sigma, 3)
    q = np.clip(np.asarray(parent.q, dtype=float) + rng.normal(0.0, a.joint_sigma, len(parent.q)),
                kin.lower, kin.upper)
    targets = []
    for t in parent.targets:
        n = np.asarray(t.normal, dtype=float)
        step = rng.normal(0.0, a.contact_sigma, 3)
        step -= (step @ n) * n                     # in the tangent plane
        targets.append(ContactTarget(t.sphere, tuple(float(x) for x in np.asarray(t.point) + step), t.normal))
    return HandProposal(wrist=moved, q=q, targets=tuple(targets))


def augment_dex(asset: Asset, validated: Sequence[Candidate], view: DexGraspView, seed: int,
                rank: Callable[[Candidate], float]) -> List[Candidate]:
    """``per_parent`` jittered copies of each of the ``max_parents`` best validated candidates.

    Parents are ranked by ``rank`` (ties by id); copies get ids
    ``<parent id>-a<k>``. Deterministic in ``seed`` and the parents.
    """
    hand = view.hand
    return augment_hands(validated, [(hand.name, hand)], view.augmentation, seed, rank, prefix=False)


def augment_hands(validated: Sequence[Candidate], hands: Sequence[Tuple[str, MultiFingerHand]],
                  a: HandAugmentation, seed: int, rank: Callable[[Candidate], float],
                  prefix: bool) -> List[Candidate]:
    """:func:`augment_dex` for candidates of one or more ``hands`` ((end effector, hand), in candidate order).

    Every hand of a copy is jittered on its own; ``prefix`` as in :func:`hand_params`.
    """
    parents = sorted((c for c in validated if c.validation.passed),
                     key=lambda c: (-rank(c), c.candidate_id))[:a.max_parents]
    if not parents or a.per_parent <= 0:
        return []
    rng = np.random.default_rng(seed)
    digits = max(2, len(str(a.per_parent - 1)))
    out = []
    for parent in parents:
        starts = [proposal_of(parent, hand, i) for i, (_, hand) in enumerate(hands)]
        keep = tuple(v for v in parent.params.values if v[0] in ("category", "proposal_score"))
        for k in range(a.per_parent):
            copies = [jitter(start, rng, a, kinematics(hand)) for start, (_, hand) in zip(starts, hands)]
            params = hand_params([(ee, copy, hand) for copy, (ee, hand) in zip(copies, hands)], prefix=prefix,
                                 values=keep)
            out.append(parent.replace(
                candidate_id=f"{parent.candidate_id}-a{k:0{digits}d}", target=hand_target(copies), params=params,
                trajectory=(), trajectory_family="", validation=Validation(), stage=STAGE_GENERATED,
                diversity=dataclasses.replace(parent.diversity, approach_direction=params.directions[0],
                                              source=SOURCE, parent_id=parent.candidate_id, cluster_id=-1)))
    return out
