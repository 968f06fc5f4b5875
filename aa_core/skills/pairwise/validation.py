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


def held_step_rate(skill, view: PairView, seconds: float) -> float:
    """Median raw steps/s of the world holding the skill's reference pair as a passing candidate leaves it:
    a round peg in its 3 mm clearance hole (insertion), a ring on a hook (hanging), held by a grasp of its
    bank at the path's end."""
    import statistics
    import tempfile

    from aa_core.assets.loading import load_asset
    from aa_core.assets.pairwise_kinds import hook, peg_hole, ring
    from aa_core.embodiment import CONFIG_DIR, load_embodiment
    from aa_core.skills import REGISTRY
    from aa_core.skills.pairwise.candidates import final_pose
    from aa_core.skills.pairwise.inprocess import retained_grasps, run_pair_stages

    log = logging.getLogger(__name__)
    with tempfile.TemporaryDirectory(prefix="aa-rate-") as tmp:
        if skill.name == "insertion":
            truth = peg_hole("round", 0.003, tmp)
            active, passive = load_asset(str(truth.peg_urdf)), load_asset(str(truth.hole_urdf))
        else:
            active, passive = load_asset(str(ring(tmp).urdf)), load_asset(str(hook(tmp, seed=1).urdf))
    grasps = retained_grasps(active, REGISTRY["grasp"].configure(load_embodiment(view.name, CONFIG_DIR)), 200, 40,
                             log)
    _, _, validated = run_pair_stages(skill, view, active, passive, grasps, 24, 24, 0, log)
    passed = [c for c in validated if c.validation.passed]
    if not passed:
        raise RuntimeError(f"no {skill.name} candidate passed on the reference pair: cannot measure the held scene")
    world = PairSkillWorld(view, log)
    try:
        world.set_object(active)
        world.set_partner(passive)
        c = passed[0]
        return statistics.median(world.world.held_step_rate(final_pose(c), grasp_in_object(c), seconds / 3)
                                 for _ in range(3))
    finally:
        world.close()
