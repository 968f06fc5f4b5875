"""The pairwise stages run in one process, without the graph: for tools, the clearance sweep and tests.

The graph runs the same stages across its nodes (the coordinator first runs
the holding skill, then the pairwise one, :mod:`aa_candidate_node.node`).
"""
from __future__ import annotations

import logging
from typing import List, Optional, Sequence, Tuple

from aa_core.grounding.anchoring import as_anchor_labels
from aa_core.schema import STAGE_IK_FEASIBLE, Asset, Candidate
from aa_core.skills.skill import Pair, Skill

_LOG = logging.getLogger(__name__)


def run_stages(skill: Skill, view, asset: Asset, anchors, budget: int, validate: int, seed: int = 0,
               logger: Optional[logging.Logger] = None):
    """A one-asset skill's generate -> optimize -> validate, the first ``validate`` feasible candidates
    simulated: (generated, optimized, feasible, validated)."""
    log = logger or _LOG
    generated = skill.generate(asset, view, budget, seed, anchors, log)
    optimized = skill.optimize(generated, asset, view, skill.optimizer_model(view), log)
    feasible = [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE][:validate]
    world = skill.world(view, log)
    try:
        world.set_object(asset)
        validated = skill.validate(world, feasible, "inprocess", view)
    finally:
        world.close()
    return generated, optimized, feasible, validated


def retained_grasps(asset: Asset, grasp_view, budget: int = 300, keep: int = 200,
                    logger: Optional[logging.Logger] = None) -> List[Candidate]:
    """The grasp skill's physics-validated candidates on ``asset`` (one anchor per collision piece), best
    first by its rank score, at most ``keep``."""
    from aa_core.skills import REGISTRY

    skill = REGISTRY["grasp"]
    anchors = as_anchor_labels([f"{asset.asset_id}/part_{j}" for j in range(len(asset.collision_parts))])
    validated = run_stages(skill, grasp_view, asset, anchors, budget, budget, 0, logger)[3]
    passed = [c.replace(score=skill.rank_score(c)) for c in validated if c.validation.passed]
    return sorted(passed, key=lambda c: -c.score)[:keep]


def run_pair_stages(skill: Skill, view, active: Asset, partner: Asset, grasps: Sequence[Candidate], budget: int,
                    validate: int, seed: int = 0,
                    logger: Optional[logging.Logger] = None) -> Tuple[List[Candidate], List[Candidate], List[Candidate]]:
    """``skill``'s generate -> optimize -> validate of ``active`` on ``partner``, the first ``validate``
    feasible candidates simulated: (generated, optimized, validated)."""
    log = logger or _LOG
    generated = skill.generate(active, view, budget, seed, None, log, pair=Pair(partner=partner, grasps=tuple(grasps)))
    optimized = skill.optimize(generated, active, view, skill.optimizer_model(view), log, partner=partner)
    feasible = [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE][:validate]
    return generated, optimized, simulate_pairs(skill, view, active, partner, feasible, "inprocess", log)


def simulate_pairs(skill: Skill, view, active: Asset, partner: Asset, candidates: Sequence[Candidate],
                   validator: str, logger: Optional[logging.Logger] = None) -> List[Candidate]:
    """``candidates`` through ``skill``'s trial in a new world holding ``active`` and ``partner``."""
    world = skill.world(view, logger or _LOG)
    try:
        world.set_object(active)
        world.set_partner(partner)
        return skill.validate(world, list(candidates), validator, view)
    finally:
        world.close()
