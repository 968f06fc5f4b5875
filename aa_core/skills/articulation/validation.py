"""Run articulation candidates in the floating-gripper world (:mod:`aa_core.physics.articulation_world`)."""
from __future__ import annotations

import logging
from typing import List, Sequence

from aa_core.assets.articulation import articulation_of
from aa_core.physics.articulation_world import ArticulationWorld
from aa_core.schema import STAGE_PHYSICS_VALIDATED, Asset, Candidate, Validation
from aa_core.skills.articulation.candidates import GRASPING, contact_pose, motion_poses, value
from aa_core.skills.articulation.config import ArticulationView


class ArticulationSkillWorld:
    """The validator's world: an :class:`ArticulationWorld` rebuilt only when the asset changes."""

    def __init__(self, view: ArticulationView, logger: logging.Logger):
        self.world = ArticulationWorld(view.hand, view.trial, logger)
        self._asset_id = None

    def set_object(self, asset: Asset) -> None:
        if asset.asset_id != self._asset_id:
            self.world.set_articulation(articulation_of(asset))
            self._asset_id = asset.asset_id

    def close(self) -> None:
        self.world.close()


def validate_articulation(world: ArticulationSkillWorld, candidates: Sequence[Candidate], validator: str,
                          view: ArticulationView) -> List[Candidate]:
    """One trial per candidate; passed ones reach ``STAGE_PHYSICS_VALIDATED``."""
    w = world.world
    out = []
    for c in candidates:
        joint = w.art.joint(c.params.joint_names[0])
        start, target = c.params.joint_positions
        goal = min(max(target, joint.lower), joint.upper)
        r = w.run(joint, goal, contact_pose(c), motion_poses(c), grasp=c.sub_skill in GRASPING, start=start,
                  approach_distance=value(c, "approach_distance"))
        v = Validation(simulated=True, passed=r.passed, failure_reason=r.failure_reason, validator=validator,
                       embodiment=view.name, protocol=view.trial.protocol,
                       metrics=(("progress", r.progress), ("q_final", r.q_final), ("achieved_dq", r.q_final - start),
                                ("target_dq", goal - start), ("contact_kept", float(r.contact_kept)),
                                ("max_force", r.max_force), ("steps", float(r.steps))))
        out.append(c.replace(validation=v, stage=STAGE_PHYSICS_VALIDATED if r.passed else c.stage))
    return out


def held_step_rate(skill, view: ArticulationView, seconds: float) -> float:
    """Median raw steps/s of the world holding a generated cabinet's handle as a passing opening does."""
    import statistics
    import tempfile

    from aa_core.assets.loading import load_asset
    from aa_core.assets.procedural import export
    from aa_core.schema import STAGE_IK_FEASIBLE

    log = logging.getLogger(__name__)
    with tempfile.TemporaryDirectory(prefix="aa-rate-") as tmp:
        asset = load_asset(str(export("cabinet", 0, tmp)))
    grasps = [c for c in skill.optimize(skill.generate(asset, view, 40, 0, None, log), asset, view,
                                        skill.optimizer_model(view), log)
              if c.stage >= STAGE_IK_FEASIBLE and c.sub_skill in GRASPING]
    world = ArticulationSkillWorld(view, log)
    try:
        world.set_object(asset)
        for c in grasps:
            (v,) = validate_articulation(world, [c], "rate", view)
            if v.validation.passed:
                joint = world.world.art.joint(c.params.joint_names[0])
                return statistics.median(world.world.held_step_rate(joint, contact_pose(c), seconds / 3)
                                         for _ in range(3))
        raise RuntimeError("no handle grasp opened the reference cabinet: cannot measure the held scene")
    finally:
        world.close()
