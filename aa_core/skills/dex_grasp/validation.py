"""Physics validation of hand candidates: the floating-hand lift, then the gravity re-tests.

:class:`DexGraspWorld` is one validator's PyBullet world
(:class:`aa_core.hand.validation.HandValidationWorld`) together with the
object's field, which the world's penetration refusal and the rebuilt
contacts need. A candidate is validated only when the lift passes and every
robustness direction holds.
"""
from __future__ import annotations

import logging
from typing import List, Optional, Sequence

from aa_core.errors import ConfigError
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.sdf import ObjectSdf
from aa_core.hand.validation import HandValidationWorld
from aa_core.schema import Asset, Candidate, STAGE_PHYSICS_VALIDATED, Validation
from aa_core.skills.dex_grasp.candidates import hand_grasp_of, refine_contacts
from aa_core.skills.dex_grasp.config import DexGraspView
from aa_core.skills.dex_grasp.hand_model import SdfCache
from aa_core.skills.grasp.validation import trial_seed

BAD_CANDIDATE = "bad_candidate"


class DexGraspWorld:
    """A hand validation world and the field of its current object.

    Parameters
    ----------
    view : DexGraspView
    logger : logging.Logger
    """

    def __init__(self, view: DexGraspView, logger: logging.Logger):
        self.view = view
        # the world's own kinematics: a validator serves one request at a time
        self.kin = HandKinematics(view.hand)
        self.sim = HandValidationWorld(self.kin, view.validation, logger)
        self._sdfs = SdfCache(view.sdf)
        self.sdf: Optional[ObjectSdf] = None

    def set_object(self, asset: Asset) -> None:
        """Build ``asset``'s body and field (the field first: an asset without one is refused whole)."""
        sdf = self._sdfs.get(asset)
        self.sim.set_object(asset)
        self.sdf = sdf

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> "DexGraspWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def validate_dex(world: DexGraspWorld, candidates: Sequence[Candidate], validator: str,
                 view: DexGraspView) -> List[Candidate]:
    """Lift and robustness tests of each candidate (same order, same ids).

    Metrics: ``drop``, ``slip`` (m, the lift's), ``contacts_held`` (hand links
    touching at the end), ``penetration``, ``self_penetration``,
    ``approach_shift`` (m), ``steps`` (lift and robustness),
    ``gravity_tests_passed`` / ``gravity_tests_tried`` and
    ``max_gravity_slip`` (m, NaN when the lift failed);
    ``perturbations_tried`` / ``perturbations_passed`` count the gravity
    directions (tried up to the first that fails).
    """
    if world.sdf is None:
        raise ConfigError("validate_dex: set the world's object first")
    rob = view.robustness
    protocol = f"{view.validation.protocol}+robustness"
    out = []
    for c in candidates:
        try:
            grasp = refine_contacts(hand_grasp_of(c, view.hand), world.kin, world.sdf)
            verdict = world.sim.validate(grasp, world.sdf)
        except ConfigError as exc:
            out.append(c.replace(validation=Validation(
                simulated=False, passed=False, failure_reason=f"{BAD_CANDIDATE}: {exc}", validator=validator,
                embodiment=view.name, protocol=protocol)))
            continue
        steps, tried, held, worst = verdict.steps, 0, 0, float("nan")
        passed, reason = verdict.passed, verdict.failure_reason
        if verdict.passed:
            result = world.sim.robustness(rob, trial_seed(c.candidate_id))
            steps += len(result.held) * rob.gravity_steps
            tried, held = len(result.held), sum(result.held)
            worst = max(result.slips) if result.slips else 0.0
            passed = result.passed
            reason = "" if passed else "robustness:gravity"
        v = Validation(
            simulated=True, passed=passed, failure_reason=reason, validator=validator, embodiment=view.name,
            protocol=protocol,
            metrics=(("drop", verdict.drop), ("slip", verdict.slip), ("contacts_held", float(verdict.contacts_held)),
                     ("penetration", verdict.penetration), ("self_penetration", verdict.self_penetration),
                     ("approach_shift", verdict.approach_shift), ("steps", float(steps)),
                     ("gravity_tests_passed", float(held)), ("gravity_tests_tried", float(tried)),
                     ("max_gravity_slip", worst)),
            perturbations_tried=tried, perturbations_passed=held)
        out.append(c.replace(validation=v, stage=STAGE_PHYSICS_VALIDATED if passed else c.stage))
    return out
