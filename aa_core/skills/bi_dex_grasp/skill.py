"""``bi_dex_grasp``: two floating multi-finger hands, a left and a right one, holding and lifting one object."""
from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from aa_core.embodiment import EmbodimentFile
from aa_core.grounding.anchoring import AnchorLabels
from aa_core.grounding.symmetry import SymmetryAxis
from aa_core.schema import Asset, Candidate
from aa_core.skills.bi_dex_grasp.config import SKILL as NAME, BiDexGraspView, bi_dex_grasp_view
from aa_core.skills.bi_dex_grasp.generation import generate_bi_dex_candidates
from aa_core.skills.bi_dex_grasp.optimization import BiDexOptimizerModel, optimize_bi_dex
from aa_core.skills.dex_grasp.augmentation import augment_hands
from aa_core.skills.dex_grasp.candidates import wrist_matrix
from aa_core.skills.dex_grasp.hand_model import frames, kinematics
from aa_core.skills.parallel_jaw import slip_discounted_score
from aa_core.skills.skill import PaperFigures, Skill

if TYPE_CHECKING:
    from aa_core.skills.bi_dex_grasp.validation import BiDexWorld


def _joints_of(c: Candidate, ee: str) -> np.ndarray:
    mine = f"{ee}/"
    return np.array([q for n, q in zip(c.params.joint_names, c.params.joint_positions) if n.startswith(mine)])


class BimanualDexGrasp(Skill):
    name = NAME
    end_effectors = 2
    affordances = ("grasp-for-stability",)
    paper = PaperFigures(pass_rate=27.4, ready_rate=82.4, ann_per_min=95, accept_per_ready=290, exec_rate=88.5)
    executor = None
    symmetric_hand = False
    # two hand optimizations a candidate, about 0.1 s: a batch is a few seconds of one core
    optimize_batch = 32

    def configure(self, emb: EmbodimentFile) -> BiDexGraspView:
        return bi_dex_grasp_view(emb)

    def generate(self, asset: Asset, emb: BiDexGraspView, budget: int, seed: int, anchors: AnchorLabels,
                 logger: logging.Logger) -> List[Candidate]:
        return generate_bi_dex_candidates(asset, emb, budget, seed, anchors, logger)

    def optimizer_model(self, emb: BiDexGraspView) -> BiDexOptimizerModel:
        return BiDexOptimizerModel(emb)

    def optimize(self, candidates: Sequence[Candidate], asset: Asset, emb: BiDexGraspView,
                 model: BiDexOptimizerModel, logger: logging.Logger) -> List[Candidate]:
        return optimize_bi_dex(candidates, asset, emb, model, logger)

    # PyBullet only where something is simulated (see the grasp skill)
    def world(self, emb: BiDexGraspView, logger: logging.Logger) -> BiDexWorld:
        from aa_core.skills.bi_dex_grasp.validation import BiDexWorld

        return BiDexWorld(emb, logger)

    def validate(self, world: BiDexWorld, candidates: Sequence[Candidate], validator: str,
                 emb: BiDexGraspView) -> List[Candidate]:
        from aa_core.skills.bi_dex_grasp.validation import validate_bi_dex

        return validate_bi_dex(world, candidates, validator, emb)

    def augment(self, asset: Asset, validated: Sequence[Candidate], emb: BiDexGraspView, seed: int,
                symmetry: Optional[SymmetryAxis]) -> List[Candidate]:
        # each hand of a validated pair jittered on its own; the pair is optimized, paired and validated again
        return augment_hands(validated, list(zip(emb.end_effectors, emb.hands)), emb.augmentation, seed,
                             self.rank_score, prefix=True)

    def rank_score(self, c: Candidate) -> float:
        return slip_discounted_score(c)

    def ee_frame(self, emb: BiDexGraspView) -> Tuple[str, Tuple[float, ...], Tuple[float, ...]]:
        # both hands give the pose of the same link, the wrist; a hand approaches along its palm normal
        hand = emb.hands[0]
        return hand.ee_link, (0.0, 0.0, 0.0), tuple(float(x) for x in frames(hand).approach)

    def record(self, c: Candidate) -> Dict[str, Any]:
        values, metrics = dict(c.params.values), dict(c.validation.metrics)
        return {"contact_mode": c.diversity.contact_mode, "end_effectors": list(c.params.end_effectors),
                "wrist_separation": values.get("wrist_separation"), "drop": metrics.get("drop"),
                "slip": metrics.get("slip"),
                "contacts_held": [metrics.get("contacts_held_left"), metrics.get("contacts_held_right")]}

    def sketch(self, c: Candidate, emb: BiDexGraspView) -> List[np.ndarray]:
        """Each hand as its fingers (sphere centres palm outwards, from the palm centre) and its palm."""
        out = []
        for ee, hand, pose in zip(c.params.end_effectors, emb.hands, c.params.ee_poses):
            kin = kinematics(hand)
            centers = kin.sphere_centers(wrist_matrix(pose), _joints_of(c, ee))
            palm = centers[[i for i, lab in enumerate(kin.sphere_labels) if lab == "palm_support"]]
            root = palm.mean(axis=0)
            out.append(palm)
            out += [np.vstack([root, centers[list(chain)]]) for chain in frames(hand).finger_chains.values() if chain]
        return out


SKILL = BimanualDexGrasp()
"""The ``bi_dex_grasp`` skill family: two floating multi-finger hands."""
