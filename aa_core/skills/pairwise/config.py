"""What a pairwise skill reads from an embodiment file: its parallel-jaw gripper and its own block.

``skills.insertion`` and ``skills.hanging`` (see ``config/embodiments/franka_panda.yaml``)
each hold ``validation`` (the trial, :class:`~aa_core.physics.pair_protocol.PairProtocol`),
``generation`` (:class:`PairGeneration`) and ``augmentation`` (:class:`PairAugmentation`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from aa_core.embodiment import Embodiment, EmbodimentFile, Gripper, build_block, check_bounds, parallel_jaw_block
from aa_core.errors import ConfigError
from aa_core.physics.pair_protocol import PairProtocol

BLOCKS = ("validation", "generation", "augmentation")


@dataclass(frozen=True)
class PairGeneration:
    """The ``generation`` block: which (active, passive) frame pairs, holding grasps and poses become candidates.

    Up to ``grasps`` of the active object's retained grasps hold it, per pose
    (:func:`~aa_core.skills.pairwise.candidates.holding_grasps`).
    Frames pair when their types match and ``r_act + clearance_min <= r_pas``
    (insertion) or ``r_loop >= r_support + clearance_min`` (hanging); the
    axes are aligned exactly, and a candidate whose axes end up more than
    ``angle_max`` (rad) apart is refused. ``rolls`` turns about the axis are
    tried for a round pair (a polygonal one tries its symmetry). The active
    part starts ``pre_distance`` (m) short of the entry or the support's tip
    and goes ``depth_fraction`` of the usable depth in (insertion) or rests
    that fraction of the support's free length from its root (hanging);
    ``lower`` (m) is how far a loop is lowered onto the support before the
    release. ``collision_checks`` poses along each path are checked for the
    hand against the passive object.
    """

    grasps: int
    clearance_min: float
    angle_max: float
    rolls: int
    pre_distance: float
    depth_fraction: float
    lower: float
    collision_checks: int

    def __post_init__(self):
        check_bounds(self, "generation", ("grasps", "rolls", "collision_checks"), 1)
        check_bounds(self, "generation", ("clearance_min", "lower"), 0.0)
        check_bounds(self, "generation", ("angle_max", "pre_distance", "depth_fraction"), 0.0, strict=True)
        if self.depth_fraction > 1.0:
            raise ConfigError(f"generation.depth_fraction must be in (0, 1], got {self.depth_fraction}")


@dataclass(frozen=True)
class PairAugmentation:
    """The ``augmentation`` block: varied copies of the best validated candidates, validated again.

    ``max_parents`` per (active, passive) pair get ``per_parent`` copies each:
    the entry or support point moved by ``position_sigma`` (m) across the
    axis, the axis tilted by ``axis_sigma`` (rad), the depth or rest point
    scaled by a factor in [``depth_scale``, 1], and the release moved by
    ``release_sigma`` (m) along the axis. 0 parents or copies: off.
    """

    max_parents: int
    per_parent: int
    position_sigma: float
    axis_sigma: float
    depth_scale: float
    release_sigma: float

    def __post_init__(self):
        check_bounds(self, "augmentation", ("max_parents", "per_parent", "position_sigma", "axis_sigma",
                                            "release_sigma"), 0.0)
        if not 0.0 < self.depth_scale <= 1.0:
            raise ConfigError(f"augmentation.depth_scale must be in (0, 1], got {self.depth_scale}")


@dataclass(frozen=True)
class PairView:
    """A pairwise skill's view of an embodiment file (what :meth:`Skill.configure` returns).

    ``hand`` is the parallel-jaw view the gripper collision model and the
    floating hand read; its ``validation`` is the trial protocol.
    """

    name: str
    skill: str
    source: str
    hand: Embodiment
    trial: PairProtocol
    generation: PairGeneration
    augmentation: PairAugmentation
    arm: Any = None
    execution: Any = None
    scene: Any = None

    @property
    def gripper(self) -> Gripper:
        return self.hand.gripper


def pair_view(emb: EmbodimentFile, skill: str) -> PairView:
    """The :class:`PairView` of ``emb`` for ``skill``.

    Raises
    ------
    ConfigError
        The effector is not a parallel-jaw gripper, or the block is missing, unknown or out of range.
    """
    gripper, block, here = parallel_jaw_block(emb, skill, BLOCKS)
    trial = build_block(PairProtocol, block["validation"], f"{here}.validation")
    if not 0 < 2 * trial.finger_open <= gripper.max_width + 1e-9:
        raise ConfigError(f"{here}.validation.finger_open must be in (0, max_width / 2]")
    hand = Embodiment(name=emb.name, skill=skill, gripper=gripper, validation=trial, generation=None,
                      source=emb.source, arm=emb.arm, execution=emb.execution, scene=emb.scene)
    return PairView(name=emb.name, skill=skill, source=emb.source, hand=hand, trial=trial,
                    generation=build_block(PairGeneration, block["generation"], f"{here}.generation"),
                    augmentation=build_block(PairAugmentation, block["augmentation"], f"{here}.augmentation"),
                    arm=emb.arm, execution=emb.execution, scene=emb.scene)


def replace_trial(view: PairView, **changes) -> PairView:
    """``view`` with trial fields changed (tests and the bench's probes)."""
    trial = dataclasses.replace(view.trial, **changes)
    return dataclasses.replace(view, trial=trial, hand=dataclasses.replace(view.hand, validation=trial))
