"""Optimization of two-hand candidates: each hand against the object's field, then the pairing rules.

Each hand is optimized on its own from its proposal
(:class:`~aa_core.hand.optimizer.HandOptimizer`, the block's stages); a side
hold keeps its flat start as the joint prior, where the relaxed hand would pull
the tucked thumb back into the object. Hands shared by several candidates (one
proposal paired with several partners) are optimized once. A pair is
IK-feasible (a floating hand needs no inverse kinematics) when each hand's
deepest sphere stays within the validation's ``penetration_tol`` and the
optimized pair passes :func:`aa_core.hand.bimanual.pair_rejection`; otherwise
it keeps its stage and names the reason in ``validation.failure_reason``:
``optimizer_penetration_<side>``, ``optimizer_bad_targets_<side>: ...`` or a
pairing reason (:data:`aa_core.hand.bimanual.REASONS`).

``params.values`` then hold, besides ``category`` and ``proposal_score``, the
optimized pair's measures (:class:`~aa_core.hand.bimanual.PairMeasures`, with
``combined_penetration`` the two hands' deepest spheres added) and each hand's optimizer
values (``J_<term>``, ``max_penetration``, ``optimizer_converged``,
``optimizer_time``) prefixed ``"<end effector>/"``.
"""
from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Dict, List, Sequence, Tuple

import numpy as np

from aa_core.errors import ConfigError
from aa_core.hand.bimanual import SIDE_HOLD, SIDES, PairMeasures, hand_axes, pair_measures, pair_rejection
from aa_core.hand.optimizer import HandGrasp, HandOptimizer, HandProposal
from aa_core.schema import Asset, Candidate, STAGE_IK_FEASIBLE, Validation
from aa_core.skills.bi_dex_grasp.config import BiDexGraspView
from aa_core.skills.dex_grasp.candidates import (FAMILY, category_of, hand_params, hand_trajectory, optimizer_values,
                                                 proposal_of)
from aa_core.skills.dex_grasp.hand_model import SdfCache, kinematics

_LOG = logging.getLogger(__name__)
PENETRATION = "optimizer_penetration"
BAD_TARGETS = "optimizer_bad_targets"
# what generation wrote that an optimization replaces
_REPLACED = {f.name for f in dataclasses.fields(PairMeasures)}


class BiDexOptimizerModel:
    """What optimizing needs per embodiment: each hand's :class:`HandOptimizer` per thread, the objects' fields."""

    def __init__(self, view: BiDexGraspView):
        self.view = view
        self.sdfs = SdfCache(view.sdf)
        self._local = threading.local()

    def optimizers(self) -> Tuple[HandOptimizer, HandOptimizer]:
        """This thread's (left, right) optimizers (they hold kinematics that are not thread-safe)."""
        opts = getattr(self._local, "optimizers", None)
        if opts is None:
            opts = self._local.optimizers = tuple(HandOptimizer(kinematics(h), self.view.optimization)
                                                  for h in self.view.hands)
        return opts


def _key(p: HandProposal) -> bytes:
    targets = np.array([t.point + t.normal for t in p.targets], dtype=float)
    return b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (p.wrist, p.q, targets)) + \
        "|".join(t.sphere for t in p.targets).encode()


def optimize_bi_dex(candidates: Sequence[Candidate], asset: Asset, view: BiDexGraspView, model: BiDexOptimizerModel,
                    logger: logging.Logger = _LOG) -> List[Candidate]:
    """Both hands of each candidate optimized, then paired by the rules (same order, same ids).

    The object's field is built (or found in ``model``) only when there is a
    candidate; an asset without collision geometry raises ``AssetError``.
    """
    from aa_core.hand.validation import squeeze_targets  # its module holds the PyBullet world

    started = time.perf_counter()
    sdf = model.sdfs.get(asset) if candidates else None
    opts = model.optimizers()
    ees, tol = view.end_effectors, view.validation.penetration_tol
    done: Dict[Tuple[int, bytes], HandGrasp] = {}
    reasons: Dict[str, int] = {}
    out = []
    for c in candidates:
        category = category_of(c)
        grasps, reason = [], ""
        for k, (side, hand, opt) in enumerate(zip(SIDES, view.hands, opts)):
            try:
                start = proposal_of(c, hand, k)
            except ConfigError as exc:
                reason = f"{BAD_TARGETS}_{side}: {exc}"
                break
            key = (k, _key(start))
            if key not in done:
                try:
                    done[key] = opt.optimize(sdf, start, q_prior=start.q if category == SIDE_HOLD else None)
                except ConfigError as exc:
                    reason = f"{BAD_TARGETS}_{side}: {exc}"
                    break
            grasps.append(done[key])
        if reason:
            reasons[reason.split(":")[0]] = reasons.get(reason.split(":")[0], 0) + 1
            out.append(c.replace(validation=Validation(failure_reason=reason, embodiment=view.name)))
            continue
        m = pair_measures(*(hand_axes(opt.kin, g.wrist, g.q) for opt, g in zip(opts, grasps)),
                          penetration=sum(g.max_penetration for g in grasps))
        deep = [s for s, g in zip(SIDES, grasps) if not (np.isfinite(g.max_penetration) and g.max_penetration <= tol)]
        reason = f"{PENETRATION}_{deep[0]}" if deep else pair_rejection(m, view.pairing, category)
        values = tuple(v for v in c.params.values if v[0] not in _REPLACED) + m.values() + tuple(
            (f"{ee}/{name}", value) for ee, g in zip(ees, grasps) for name, value in optimizer_values(g))
        params = hand_params([(ee, g, h) for ee, g, h in zip(ees, grasps, view.hands)], prefix=True, values=values)
        trajectory = hand_trajectory([(g, squeeze_targets(opt.kin, g)) for g, opt in zip(grasps, opts)],
                                     view.validation)
        if reason:
            reasons[reason] = reasons.get(reason, 0) + 1
        out.append(c.replace(
            params=params, trajectory=trajectory, trajectory_family=FAMILY,
            stage=c.stage if reason else max(c.stage, STAGE_IK_FEASIBLE),
            validation=Validation(failure_reason=reason, embodiment=view.name) if reason else Validation(),
            diversity=dataclasses.replace(c.diversity, approach_direction=params.directions[0])))
    ok = sum(c.stage >= STAGE_IK_FEASIBLE for c in out)
    logger.info("%s: %d of %d hand pairs feasible after optimizing %d hands (%.1f s); rejected %s", asset.name, ok,
                len(out), len(done), time.perf_counter() - started, reasons)
    return out
