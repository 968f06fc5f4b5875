"""Two-hand candidates through the floating two-hand lift and the gravity re-tests.

A candidate is validated when the pair passes the lift
(:meth:`~aa_core.hand.bimanual_validation.BimanualHandWorld.validate`) and holds
along every one of the ``robustness`` block's gravity directions; the
robustness seed is the candidate's (:func:`aa_core.skills.grasp.validation.trial_seed`),
so a candidate gets the same loads on every worker. Each hand's contacts are
taken again from the object's field, as the optimizer found them, before the
squeeze pushes along their normals.
"""
from __future__ import annotations

import logging
from typing import List, Sequence

from aa_core.hand.bimanual_validation import SIDES, BimanualHandWorld
from aa_core.schema import Asset, Candidate, STAGE_PHYSICS_VALIDATED, Validation
from aa_core.skills.bi_dex_grasp.config import BiDexGraspView
from aa_core.skills.dex_grasp.candidates import hand_grasp_of, refine_contacts
from aa_core.skills.dex_grasp.hand_model import SdfCache, kinematics
from aa_core.skills.grasp.validation import trial_seed

PROTOCOL = "bimanual_floating_hand_lift+robustness"


class BiDexWorld:
    """The validator's world of ``bi_dex_grasp``: the two-hand PyBullet world and the objects' fields."""

    def __init__(self, view: BiDexGraspView, logger: logging.Logger):
        self.view = view
        self.sim = BimanualHandWorld(*(kinematics(h) for h in view.hands), view.validation, logger)
        self.sdfs = SdfCache(view.sdf)
        self.sdf = None

    def set_object(self, asset: Asset) -> None:
        self.sim.set_object(asset)
        self.sdf = self.sdfs.get(asset)

    def close(self) -> None:
        self.sim.close()


def validate_bi_dex(world: BiDexWorld, candidates: Sequence[Candidate], validator: str,
                    view: BiDexGraspView) -> List[Candidate]:
    """Lift and gravity re-tests of each candidate (same order, same ids)."""
    out = []
    kins = [kinematics(h) for h in view.hands]
    for c in candidates:
        grasps = [refine_contacts(hand_grasp_of(c, h, k), kin, world.sdf)
                  for k, (h, kin) in enumerate(zip(view.hands, kins))]
        v = world.sim.validate(*grasps, sdf=world.sdf)
        reason, tried, held, worst = v.failure_reason, 0, 0, 0.0
        if v.passed:
            r = world.sim.robustness(view.robustness, trial_seed(c.candidate_id))
            tried, held, worst = len(r.held), sum(r.held), max(r.slips)
            reason = "" if r.passed else "robustness:gravity"
        per_hand = tuple((f"{name}_{side}", float(x)) for k, side in enumerate(SIDES)
                         for name, x in (("contacts_held", v.contacts_held[k]), ("penetration", v.penetration[k]),
                                         ("self_penetration", v.self_penetration[k])))
        validation = Validation(
            simulated=True, passed=not reason, failure_reason=reason + (f"_{v.hand}" if v.hand else ""),
            validator=validator, embodiment=view.name, protocol=PROTOCOL,
            metrics=(("drop", v.drop), ("slip", v.slip), ("hands_overlap", v.hands_overlap),
                     ("approach_shift", v.approach_shift),
                     ("steps", float(v.steps + tried * view.robustness.gravity_steps)),
                     ("gravity_tests_passed", float(held)), ("gravity_tests_tried", float(tried)),
                     ("max_gravity_slip", float(worst))) + per_hand,
            perturbations_tried=tried, perturbations_passed=held)
        out.append(c.replace(validation=validation, stage=STAGE_PHYSICS_VALIDATED if not reason else c.stage))
    return out
