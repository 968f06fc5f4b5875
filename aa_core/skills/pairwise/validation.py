"""Running pairwise candidates in a :class:`~aa_core.physics.pair_world.PairWorld`; the skills judge the outcome."""
from __future__ import annotations

import logging
from typing import Callable, List, Sequence, Tuple

import numpy as np

from aa_core.physics.pair_world import CarryOutcome, PairWorld
from aa_core.schema import STAGE_PHYSICS_VALIDATED, Asset, Candidate, Validation
from aa_core.skills.pairwise.candidates import grasp_in_object, object_path, segment_steps
from aa_core.skills.pairwise.config import PairView

# (passed, failure reason, metrics) of a candidate and its trial
Verdict = Tuple[bool, str, Tuple[Tuple[str, float], ...]]


class PairSkillWorld:
    """The validator's world of a pairwise skill: ``set_object`` the active asset, ``set_partner`` the passive."""

    def __init__(self, view: PairView, logger: logging.Logger):
        self.view = view
        self.world = PairWorld(view.hand, view.trial, logger)

    def set_object(self, asset: Asset) -> None:
        self.world.set_object(asset)

    def set_partner(self, asset: Asset) -> None:
        self.world.set_partner(asset)

    def close(self) -> None:
        self.world.close()


def run(world: PairWorld, c: Candidate) -> CarryOutcome:
    """``c``'s trial: its path from its start, held by its grasp."""
    path = object_path(c)
    return world.carry(path[0], grasp_in_object(c), path[1:], segment_steps(c))


def validate_pairs(world: PairSkillWorld, candidates: Sequence[Candidate], validator: str, view: PairView,
                   judge: Callable[[Candidate, CarryOutcome, PairView], Verdict]) -> List[Candidate]:
    out = []
    for c in candidates:
        outcome = run(world.world, c)
        passed, reason, metrics = judge(c, outcome, view)
        if outcome.failure:
            passed, reason = False, outcome.failure
        metrics = metrics + (("collision", max(0.0, -outcome.penetration)), ("max_force", outcome.max_force),
                             ("steps", float(outcome.steps)))
        v = Validation(simulated=True, passed=passed, failure_reason="" if passed else reason, validator=validator,
                       embodiment=view.name, protocol=view.trial.protocol, metrics=metrics,
                       perturbations_tried=4 if view.trial.perturb_speed > 0 else 0,
                       perturbations_passed=4 if passed and view.trial.perturb_speed > 0 else 0)
        out.append(c.replace(validation=v, stage=STAGE_PHYSICS_VALIDATED if passed else c.stage))
    return out


def axis_angle(rot: np.ndarray, u_act, u_pas) -> float:
    """rad between ``rot @ u_act`` and ``u_pas``."""
    a = rot @ np.asarray(u_act, float)
    b = np.asarray(u_pas, float)
    return float(np.arccos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))
