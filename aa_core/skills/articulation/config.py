"""What ``articulation`` reads from an embodiment file: its parallel-jaw gripper and its ``skills.articulation`` block.

The block (see ``config/embodiments/franka_panda.yaml``) holds ``validation``
(the trial, :class:`~aa_core.physics.articulation_protocol.ArticulationProtocol`),
``generation`` (the grasp skill's antipodal sampler, run on the handles),
``primitives`` (:class:`Primitives`) and ``augmentation``
(:class:`ArticulationAugmentation`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from aa_core.embodiment import (Embodiment, EmbodimentFile, GraspGeneration, Gripper, build_block, check_bounds,
                                parallel_jaw_block)
from aa_core.errors import ConfigError
from aa_core.physics.articulation_protocol import ArticulationProtocol

BLOCKS = ("validation", "generation", "primitives", "augmentation")


@dataclass(frozen=True)
class Primitives:
    """The ``primitives`` block: how open-by-handle, open-on-edge and close-by-push candidates are made.

    ``open_fraction`` of the way from ``q0`` to the open limit is an opening's
    target ``q*``; a closing starts there and aims ``close_overshoot`` (of the
    joint's range) past the closed limit, clamped to it. ``approach_cone``
    (rad): a handle or edge grasp comes at the part's front within it.
    ``push_inset`` (m) keeps push points off the panel's edges, ``push_grid``
    points per panel side. An edge grasp starts with the part ``edge_ajar``
    of the way to ``q*`` and closes the fingers within ``edge_band`` (m) of
    the panel's outer edge. ``waypoints`` per trajectory; an approach starts
    ``approach_min``..``approach_max`` (m) back from the contact.
    ``collision_checks`` waypoints of each trajectory are checked against
    the parts that do not move with the gripper.
    """

    open_fraction: float
    close_overshoot: float
    approach_cone: float
    push_inset: float
    push_grid: int
    edge_ajar: float
    edge_band: float
    waypoints: int
    approach_min: float
    approach_max: float
    collision_checks: int

    def __post_init__(self):
        check_bounds(self, "primitives", ("open_fraction", "approach_cone", "push_inset", "edge_ajar", "edge_band",
                                          "approach_min"), 0.0, strict=True)
        check_bounds(self, "primitives", ("close_overshoot",), 0.0)
        check_bounds(self, "primitives", ("push_grid", "waypoints", "collision_checks"), 1)
        if self.open_fraction > 1.0:
            raise ConfigError(f"primitives.open_fraction must be in (0, 1], got {self.open_fraction}")
        if self.edge_ajar >= 1.0:
            raise ConfigError(f"primitives.edge_ajar must be in (0, 1), got {self.edge_ajar}")
        if self.approach_max < self.approach_min:
            raise ConfigError("primitives.approach_max must be >= approach_min")


@dataclass(frozen=True)
class ArticulationAugmentation:
    """The ``augmentation`` block: variations of the best validated trajectories, validated again.

    ``max_parents`` per movable part get ``per_parent`` copies each; a copy
    moves its contact by ``position_sigma`` (m, within the handle or panel),
    turns its gripper by ``rotation_sigma`` (rad) about the approach, tilts
    its pull by ``pull_sigma`` (rad), respaces its waypoints (a random easing)
    and aims at ``range_scale`` times its joint change (a factor drawn in
    [range_scale, 1]). 0 parents or copies: off.
    """

    max_parents: int
    per_parent: int
    position_sigma: float
    rotation_sigma: float
    pull_sigma: float
    range_scale: float

    def __post_init__(self):
        check_bounds(self, "augmentation", ("max_parents", "per_parent", "position_sigma", "rotation_sigma",
                                            "pull_sigma"), 0.0)
        if not 0.0 < self.range_scale <= 1.0:
            raise ConfigError(f"augmentation.range_scale must be in (0, 1], got {self.range_scale}")


@dataclass(frozen=True)
class ArticulationView:
    """``articulation``'s view of an embodiment file (what :meth:`Skill.configure` returns).

    ``hand`` is the parallel-jaw view the grasp skill's generator, the
    gripper collision model and the floating hand of the validation world
    read: its ``validation`` is the trial protocol (which has the fields a
    hand world needs: friction, time step, finger opening).
    """

    name: str
    skill: str
    source: str
    hand: Embodiment
    trial: ArticulationProtocol
    primitives: Primitives
    augmentation: ArticulationAugmentation
    arm: Any = None
    execution: Any = None
    scene: Any = None

    @property
    def gripper(self) -> Gripper:
        return self.hand.gripper


def articulation_view(emb: EmbodimentFile, skill: str) -> ArticulationView:
    """The :class:`ArticulationView` of ``emb`` for ``skill``.

    Raises
    ------
    ConfigError
        The effector is not a parallel-jaw gripper, or the block is missing, unknown or out of range.
    """
    gripper, block, here = parallel_jaw_block(emb, skill, BLOCKS)
    trial = build_block(ArticulationProtocol, block["validation"], f"{here}.validation")
    if not 0 < 2 * trial.finger_open <= gripper.max_width + 1e-9:
        raise ConfigError(f"{here}.validation.finger_open must be in (0, max_width / 2]")
    generation = build_block(GraspGeneration, block["generation"], f"{here}.generation")
    hand = Embodiment(name=emb.name, skill=skill, gripper=gripper, validation=trial, generation=generation,
                      source=emb.source, arm=emb.arm, execution=emb.execution, scene=emb.scene)
    return ArticulationView(name=emb.name, skill=skill, source=emb.source, hand=hand, trial=trial,
                            primitives=build_block(Primitives, block["primitives"], f"{here}.primitives"),
                            augmentation=build_block(ArticulationAugmentation, block["augmentation"],
                                                     f"{here}.augmentation"),
                            arm=emb.arm, execution=emb.execution, scene=emb.scene)


def replace_trial(view: ArticulationView, **changes) -> ArticulationView:
    """``view`` with trial fields changed (tests and the bench's probes)."""
    trial = dataclasses.replace(view.trial, **changes)
    return dataclasses.replace(view, trial=trial, hand=dataclasses.replace(view.hand, validation=trial))
