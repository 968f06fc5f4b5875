"""What ``bi_dex_grasp`` reads from embodiment files: a left and a right multi-finger hand and one block.

A request names one embodiment (``allegro_right``); its ``skills.bi_dex_grasp``
block holds ``sdf``, ``proposals``, ``optimization``, ``validation``,
``robustness`` and ``pairing``, and ``pairing.partner`` names the embodiment
file of the other hand, read from the same config folder. Every number comes
from the requested file's block; the partner file gives only its hand. The two
hands must be a left and a right one (:func:`aa_core.hand.bimanual.handedness`),
and a candidate names them left first.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Tuple

from aa_core.embodiment import build_block, EmbodimentFile, load_embodiment
from aa_core.errors import ConfigError
from aa_core.hand.bimanual import PairingParams, handedness
from aa_core.hand.description import MultiFingerHand, multi_finger_hand
from aa_core.hand.optimizer import OptimizerParams
from aa_core.hand.proposals import ProposalParams
from aa_core.hand.protocol import HandValidationParams, RobustnessParams
from aa_core.hand.sdf import SdfParams
from aa_core.skills.dex_grasp.config import HandAugmentation
from aa_core.skills.dex_grasp.hand_model import kinematics


SKILL = "bi_dex_grasp"
BLOCKS = ("sdf", "proposals", "optimization", "validation", "robustness", "augmentation", "pairing")


@dataclass(frozen=True)
class BiDexGraspView:
    """``bi_dex_grasp``'s view of an embodiment file (what :meth:`Skill.configure` returns).

    Attributes
    ----------
    name : str
        The requested embodiment.
    partner : str
        The embodiment file of the other hand.
    hands : (MultiFingerHand, MultiFingerHand)
        Left, right; their effector names are a candidate's ``end_effectors``.
    """

    name: str
    skill: str
    source: str
    partner: str
    hands: Tuple[MultiFingerHand, MultiFingerHand]
    sdf: SdfParams
    proposals: ProposalParams
    optimization: OptimizerParams
    validation: HandValidationParams
    robustness: RobustnessParams
    augmentation: HandAugmentation
    pairing: PairingParams

    @property
    def end_effectors(self) -> Tuple[str, str]:
        return self.hands[0].name, self.hands[1].name


def bi_dex_grasp_view(emb: EmbodimentFile) -> BiDexGraspView:
    """The two hands and the block of ``emb`` (module docstring), checked.

    Raises
    ------
    ConfigError
        No multi-finger end effector serves the skill in ``emb`` or its
        partner; a block is missing or unknown; a value is out of range; the
        partner is unknown, is ``emb`` itself, or has the same handedness.
    """

    hand = multi_finger_hand(emb, SKILL)
    here = f"{emb.source}: skills.{SKILL}"
    block = emb.skill_blocks.get(SKILL)
    given = sorted(block) if isinstance(block, dict) else None
    if given != sorted(BLOCKS):
        raise ConfigError(f"{here}: expected the blocks {sorted(BLOCKS)}, got {given}")
    pairing = PairingParams.from_block(block["pairing"], f"{here}.pairing")
    if pairing.partner == emb.name:
        raise ConfigError(f"{here}.pairing.partner: names this embodiment; it must name the other hand's")
    # the partner file sits beside this one: <config>/embodiments/<name>.yaml
    other = load_embodiment(pairing.partner, pathlib.Path(emb.source).parent.parent)
    partner = multi_finger_hand(other, SKILL)
    sides = {handedness(kinematics(h)): h for h in (hand, partner)}
    if len(sides) != 2:
        raise ConfigError(f"{here}.pairing.partner: {hand.name!r} and {partner.name!r} are both "
                          f"{next(iter(sides))} hands; the skill pairs a left and a right hand")
    return BiDexGraspView(
        name=emb.name, skill=SKILL, source=emb.source, partner=pairing.partner,
        hands=(sides["left"], sides["right"]),
        sdf=SdfParams.from_block(block["sdf"], f"{here}.sdf"),
        proposals=ProposalParams.from_block(block["proposals"], f"{here}.proposals"),
        optimization=OptimizerParams.from_block(block["optimization"], f"{here}.optimization"),
        validation=HandValidationParams.from_block(block["validation"], f"{here}.validation"),
        robustness=RobustnessParams.from_block(block["robustness"], f"{here}.robustness"),
        augmentation=build_block(HandAugmentation, block["augmentation"], f"{here}.augmentation"),
        pairing=pairing)
