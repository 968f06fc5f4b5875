"""Optimization of hand candidates against the object's field; the geometric feasibility check.

A floating hand needs no inverse kinematics: a grasp that the optimizer
leaves out of the object (its deepest sphere within the validation's
``penetration_tol``) is IK-feasible. One that stays deeper, or whose targets
the optimizer refuses, keeps its stage and says why in
``validation.failure_reason``.
"""
from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import List, Sequence

import numpy as np

from aa_core.errors import ConfigError
from aa_core.hand.optimizer import HandOptimizer
from aa_core.schema import Asset, Candidate, STAGE_IK_FEASIBLE, Validation
from aa_core.skills.dex_grasp.candidates import (FAMILY, hand_params, hand_trajectory, optimizer_values,
                                                 proposal_of)
from aa_core.skills.dex_grasp.config import DexGraspView
from aa_core.skills.dex_grasp.hand_model import SdfCache, kinematics

_LOG = logging.getLogger(__name__)

PENETRATION = "optimizer_penetration"
BAD_TARGETS = "optimizer_bad_targets"


class DexOptimizerModel:
    """What optimizing needs per embodiment: a :class:`HandOptimizer` per thread and the objects' fields."""

    def __init__(self, view: DexGraspView):
        self.view = view
        self.sdfs = SdfCache(view.sdf)
        self._local = threading.local()

    def optimizer(self) -> HandOptimizer:
        """This thread's optimizer (it holds kinematics that are not thread-safe)."""
        opt = getattr(self._local, "optimizer", None)
        if opt is None:
            opt = self._local.optimizer = HandOptimizer(kinematics(self.view.hand), self.view.optimization)
        return opt


def optimize_dex(candidates: Sequence[Candidate], asset: Asset, view: DexGraspView, model: DexOptimizerModel,
                 logger: logging.Logger = _LOG) -> List[Candidate]:
    """Optimize each candidate from its proposal (same order, same ids); see the module docstring.

    Raises
    ------
    AssetError
        No field can be built for ``asset``.
    """
    # squeeze targets live beside the PyBullet world, which only its module imports
    from aa_core.hand.validation import squeeze_targets

    if not candidates:
        return []
    t0 = time.perf_counter()
    sdf = model.sdfs.get(asset)
    opt = model.optimizer()
    hand, tol = view.hand, view.validation.penetration_tol
    out = []
    for c in candidates:
        try:
            grasp = opt.optimize(sdf, proposal_of(c, hand))
        except ConfigError as exc:
            out.append(c.replace(validation=Validation(failure_reason=f"{BAD_TARGETS}: {exc}",
                                                       embodiment=view.name)))
            continue
        values = tuple(v for v in c.params.values if not v[0].startswith("J_")
                       and v[0] not in ("max_penetration", "optimizer_converged", "optimizer_time"))
        params = hand_params([(hand.name, grasp, hand)], prefix=False, values=values + optimizer_values(grasp))
        feasible = bool(np.isfinite(grasp.max_penetration) and grasp.max_penetration <= tol)
        out.append(c.replace(
            params=params, trajectory=hand_trajectory([(grasp, squeeze_targets(opt.kin, grasp))], view.validation),
            trajectory_family=FAMILY, stage=max(c.stage, STAGE_IK_FEASIBLE) if feasible else c.stage,
            validation=Validation() if feasible else Validation(failure_reason=PENETRATION, embodiment=view.name),
            diversity=dataclasses.replace(c.diversity, approach_direction=params.directions[0])))
    ok = sum(c.stage >= STAGE_IK_FEASIBLE for c in out)
    logger.info("%s: %d of %d hand grasps optimized out of the object (%.1f s)", asset.name, ok, len(out),
                time.perf_counter() - t0)
    return out
