"""What ``dex_grasp`` reads from an embodiment file: its multi-finger hand and its ``skills.dex_grasp`` block.

The block (see ``config/embodiments/allegro_right.yaml``) holds ``sdf``,
``proposals``, ``optimization``, ``validation``, ``robustness`` and
``augmentation``; each is checked by the class that uses it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from aa_core.embodiment import EmbodimentFile, build_block
from aa_core.errors import ConfigError
from aa_core.hand.description import MultiFingerHand, multi_finger_hand
from aa_core.hand.optimizer import OptimizerParams
from aa_core.hand.proposals import ProposalParams
from aa_core.hand.protocol import HandValidationParams, RobustnessParams
from aa_core.hand.sdf import SdfParams


BLOCKS = ("sdf", "proposals", "optimization", "validation", "robustness", "augmentation")


@dataclass(frozen=True)
class HandAugmentation:
    """The ``augmentation`` block: jittered copies of the best validated grasps.

    ``max_parents`` validated grasps (best rank first) get ``per_parent``
    copies each; a copy's wrist moves by ``position_sigma`` (m, per axis) and
    turns by ``rotation_sigma`` (rad, per rotation-vector axis, about the
    contacts' centroid), its joints by ``joint_sigma`` (rad, clipped to the
    limits), its contact targets by ``contact_sigma`` (m) in their tangent
    planes. 0 parents or copies: off.
    """

    max_parents: int
    per_parent: int
    position_sigma: float
    rotation_sigma: float
    joint_sigma: float
    contact_sigma: float

    def __post_init__(self):
        for name in ("max_parents", "per_parent", "position_sigma", "rotation_sigma", "joint_sigma",
                     "contact_sigma"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"augmentation.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class DexGraspView:
    """``dex_grasp``'s view of an embodiment file (what :meth:`Skill.configure` returns).

    ``arm``, ``execution`` and ``scene`` are the file's full-robot blocks
    (None for a hand-only embodiment), for a full-robot executor.
    """

    name: str
    skill: str
    source: str
    hand: MultiFingerHand
    sdf: SdfParams
    proposals: ProposalParams
    optimization: OptimizerParams
    validation: HandValidationParams
    robustness: RobustnessParams
    augmentation: HandAugmentation
    arm: Optional[Any] = None
    execution: Optional[Any] = None
    scene: Optional[Any] = None


def dex_grasp_view(emb: EmbodimentFile, skill: str = "dex_grasp") -> DexGraspView:
    """The hand serving ``skill`` in ``emb`` and the skill's block, checked.

    Raises
    ------
    ConfigError
        No end effector serves ``skill`` or it is no multi-finger hand; a
        block is missing or unknown; a value is out of range (the message
        names the file and the key).
    """

    hand = multi_finger_hand(emb, skill)
    here = f"{emb.source}: skills.{skill}"
    block = emb.skill_blocks.get(skill)
    if not isinstance(block, dict):
        raise ConfigError(f"{here}: expected a mapping of the blocks {list(BLOCKS)}")
    missing, unknown = [k for k in BLOCKS if k not in block], sorted(set(block) - set(BLOCKS))
    if missing or unknown:
        raise ConfigError(f"{here}: missing blocks {missing}, unknown {unknown}")
    return DexGraspView(
        name=emb.name, skill=skill, source=emb.source, hand=hand,
        sdf=SdfParams.from_block(block["sdf"], f"{here}.sdf"),
        proposals=ProposalParams.from_block(block["proposals"], f"{here}.proposals"),
        optimization=OptimizerParams.from_block(block["optimization"], f"{here}.optimization"),
        validation=HandValidationParams.from_block(block["validation"], f"{here}.validation"),
        robustness=RobustnessParams.from_block(block["robustness"], f"{here}.robustness"),
        augmentation=build_block(HandAugmentation, block["augmentation"], f"{here}.augmentation"),
        arm=emb.arm, execution=emb.execution, scene=emb.scene)
