"""Open-by-handle, open-on-edge and close-by-push candidates for every movable part of an articulated asset.

For each movable joint the grounding made an anchor of (``<prefix>/joint/<name>``):

- **open-by-handle**: the grasp skill's antipodal grasps on the part's handle
  (:func:`.handles.handle_proposals`), from ``q0`` to ``q* = clip(q0 +
  open_fraction (q_open - q0))``;
- **open-on-edge**: antipodal grasps across the panel's outer edge with the
  part ajar (:func:`.edges.edge_proposals`), from there to ``q*``;
- **close-by-push**: the closed gripper's fingertips on the outer panel of
  the part opened to ``q*`` (:func:`.pushes.push_poses`), towards the closed
  limit, aiming ``close_overshoot`` of the range past it (the gripper keeps
  pressing; the joint target is the limit itself).

The budget is shared out evenly over (joint, primitive) groups, each group
taking its turn in rotation with its proposals in a random order
(:func:`~aa_core.grounding.anchoring.rotation_order`), so a part whose
handle offers hundreds of grasps and whose panel a dozen pushes gets both.
As the contact generators of the issue filter for collision, a proposal is
taken only if the gripper at the contact (open for a grasp, closed for a
push) is clear of the whole body with the part where the candidate starts;
the approach and the path are the optimizer's checks. Each candidate
starts its approach at a distance drawn in [``approach_min``,
``approach_max``].
"""
from __future__ import annotations

import logging
from typing import Dict, List, Optional

import numpy as np

from aa_core.assets.articulation import articulation_of
from aa_core.grounding.anchoring import AnchorLabels, rotation_order
from aa_core.physics.gripper_collision import GripperCollisionChecker, GripperModel
from aa_core.schema import Asset, Candidate, JointModel
from aa_core.skills.articulation.candidates import GRASPING, make_candidate
from aa_core.skills.articulation.config import ArticulationView
from aa_core.skills.articulation.edges import edge_proposals
from aa_core.skills.articulation.handles import handle_proposals
from aa_core.skills.articulation.pushes import moved_pieces, push_poses

_LOG = logging.getLogger(__name__)
JOINT_ANCHOR = "/joint/"


def joint_anchor_id(asset: Asset, joint: JointModel) -> str:
    """The anchor id grounding gives ``joint``'s movable part."""
    return f"{asset.asset_id[:8]}{JOINT_ANCHOR}{joint.name}"


def closing_target(joint: JointModel, overshoot: float) -> float:
    """Where a push aims: ``overshoot`` of the range past the closed limit (the joint stops at the limit)."""
    return joint.q_closed - joint.open_direction * overshoot * (joint.upper - joint.lower)


def generate_articulation(asset: Asset, view: ArticulationView, model: GripperModel, budget: int, seed: int,
                          anchors: Optional[AnchorLabels], logger: logging.Logger = _LOG) -> List[Candidate]:
    """At most ``budget`` candidates on the movable parts ``anchors`` name (all of them when None).

    Raises
    ------
    AssetError
        The asset has no movable part (:func:`~aa_core.assets.articulation.articulation_of`).
    """
    art = articulation_of(asset)
    ids = {joint_anchor_id(asset, j): j for j in art.joints}
    chosen = ([(a, ids[a]) for a in anchors.anchor_ids if a in ids] if anchors is not None
              else list(ids.items()))
    pr, hand = view.primitives, view.hand
    a_ee = np.asarray(hand.gripper.approach_axis, float)
    items = []   # (group, anchor id, joint, primitive, pose, width, contacts, start, target, score)
    for k, (anchor_id, joint) in enumerate(chosen):
        rng = np.random.default_rng([seed, k])
        opened = joint.target(pr.open_fraction)
        for g in handle_proposals(art, joint, hand, rng, pr.approach_cone):
            items.append((3 * k, anchor_id, joint, "open_by_handle", g.pose, g.width, tuple(g.contacts),
                          joint.q0, opened, g.score))
        ajar = joint.q0 + pr.edge_ajar * (opened - joint.q0)
        for g in edge_proposals(art, joint, hand, rng, ajar, pr.edge_band, pr.approach_cone):
            items.append((3 * k + 1, anchor_id, joint, "open_on_edge", g.pose, g.width, tuple(g.contacts),
                          ajar, opened, g.score))
        closed = closing_target(joint, pr.close_overshoot)
        for pose, point in push_poses(art, joint, hand, model, opened, pr.push_inset, pr.push_grid):
            items.append((3 * k + 2, anchor_id, joint, "close_by_push", pose, 0.0, (point,), opened, closed, 1.0))
        logger.info("%s: joint %s (%s): %d handle grasps, %d edge grasps, %d pushes", asset.name, joint.name,
                    joint.type, *(sum(it[0] == 3 * k + m for it in items) for m in range(3)))
    if not items:
        return []
    rng = np.random.default_rng(seed)
    checkers: Dict[tuple, GripperCollisionChecker] = {}
    out, refused = [], 0
    for i in rotation_order(np.array([it[0] for it in items]), rng):
        if len(out) >= budget:
            break
        _, anchor_id, joint, primitive, pose, width, contacts, start, target, score = items[i]
        fingers = view.trial.finger_open if primitive in GRASPING else 0.0
        key = (joint.name, start, fingers)
        if key not in checkers:
            checkers[key] = GripperCollisionChecker(model, moved_pieces(art, joint, start), fingers)
        if checkers[key].in_collision(pose):
            refused += 1
            continue
        out.append(make_candidate(
            f"{asset.asset_id[:8]}-articulation-{len(out):05d}", asset.asset_id, anchor_id, joint, primitive, pose,
            width, contacts, start, target, pose[:3, :3] @ a_ee, float(rng.uniform(pr.approach_min, pr.approach_max)),
            hand.gripper.ee_link, score))
    logger.info("%s: %d candidates; %d proposals refused with the gripper in the body", asset.name, len(out), refused)
    return out

