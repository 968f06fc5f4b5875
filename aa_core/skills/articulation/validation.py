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
    """One trial per candidate, and the margin re-test of a passing one (the protocol's ``margin_scale``);
    candidates that pass both reach ``STAGE_PHYSICS_VALIDATED``."""
    w, margin = world.world, view.trial.margin_scale
    out = []
    for c in candidates:
        joint = w.art.joint(c.params.joint_names[0])
        start, target = c.params.joint_positions
        goal = min(max(target, joint.lower), joint.upper)

        def trial():
            return w.run(joint, goal, contact_pose(c), motion_poses(c), grasp=c.sub_skill in GRASPING, start=start,
                         approach_distance=value(c, "approach_distance"))

        r = trial()
        reason, steps, heavy = r.failure_reason, r.steps, None
        if r.passed and margin > 1.0:
            w.articulated.set_load(margin)
            try:
                heavy = trial()
            finally:
                w.articulated.set_load(1.0)
            steps += heavy.steps
            reason = f"margin:{heavy.failure_reason}" if not heavy.passed else ""
        passed = not reason
        metrics = (("progress", r.progress), ("q_final", r.q_final), ("achieved_dq", r.q_final - start),
                   ("target_dq", goal - start), ("contact_kept", float(r.contact_kept)), ("max_force", r.max_force),
                   ("steps", float(steps)))
        if heavy is not None:
            metrics += (("margin_progress", heavy.progress), ("margin_max_force", heavy.max_force))
        v = Validation(simulated=True, passed=passed, failure_reason=reason, validator=validator, embodiment=view.name,
                       protocol=view.trial.protocol + ("+margin" if margin > 1.0 else ""), metrics=metrics,
                       perturbations_tried=int(heavy is not None), perturbations_passed=int(bool(heavy and heavy.passed)))
        out.append(c.replace(validation=v, stage=STAGE_PHYSICS_VALIDATED if passed else c.stage))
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


def resimulate(candidates: Sequence[Candidate], asset: Asset, view: ArticulationView, scale: float = 1.0,
               friction: float = 1.0) -> List[Candidate]:
    """The candidates' stored trajectories run again in a fresh world (no margin re-test) whose parts are
    ``scale`` times as dense, with ``scale`` times the joint friction and damping, and ``friction`` times the
    hand's and body's lateral friction: an independent check of the bank."""
    from aa_core.skills.articulation.config import replace_trial

    t = view.trial
    harder = replace_trial(view, density=t.density * scale, joint_friction=t.joint_friction * scale,
                           joint_damping=t.joint_damping * scale, lateral_friction=t.lateral_friction * friction,
                           margin_scale=1.0)
    world = ArticulationSkillWorld(harder, logging.getLogger(__name__))
    try:
        world.set_object(asset)
        return validate_articulation(world, candidates, "resimulation", harder)
    finally:
        world.close()
