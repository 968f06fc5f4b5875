"""The bench's PyBullet bound for ``dex_grasp``: raw steps/s of the hand world holding pybullet_data's Jenga block.

Not the mug the parallel-jaw skills measure with: pybullet_data gives the mug
1 kg, more than the hand's 0.7 N m joints hold in a fingertip grasp, so no
mug grasp lifts and there would be no held scene to time.
"""
from __future__ import annotations

import logging
import pathlib
import statistics
from typing import Optional

import pybullet_data

from aa_core.assets.loading import load_asset
from aa_core.schema import STAGE_IK_FEASIBLE
from aa_core.skills.dex_grasp.candidates import hand_grasp_of, refine_contacts
from aa_core.skills.dex_grasp.validation import DexGraspWorld

_LOG = logging.getLogger(__name__)
CANDIDATES = 24      # proposals tried for one that lifts
OBJECT = "jenga/jenga.urdf"


def held_step_rate(skill, view, seconds: float) -> Optional[float]:
    """Median of three ``seconds / 3`` measurements with the first grasp of :data:`OBJECT` that lifts; None if none does."""
    block = load_asset(str(pathlib.Path(pybullet_data.getDataPath()) / OBJECT))
    anchors = [f"{block.asset_id}/part_{j}" for j in range(len(block.collision_parts))]
    candidates = skill.generate(block, view, CANDIDATES, 0, anchors, _LOG)
    model = skill.optimizer_model(view)
    with DexGraspWorld(view, _LOG) as world:
        world.set_object(block)
        for c in candidates:
            (c,) = skill.optimize([c], block, view, model, _LOG)
            if c.stage < STAGE_IK_FEASIBLE:
                continue
            grasp = refine_contacts(hand_grasp_of(c, view.hand), world.kin, world.sdf)
            if world.sim.validate(grasp, world.sdf).passed:
                return statistics.median(world.sim.steps_per_second(seconds / 3) for _ in range(3))
    _LOG.warning("no %s grasp of %s lifted in %d tries: no step rate", OBJECT, view.name, len(candidates))
    return None
