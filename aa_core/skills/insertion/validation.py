"""Whether a peg went in and stayed: the insertion skill's verdict on a pairwise trial.

The tip's depth is measured along the hole's axis from its entry centre. A
candidate passes when, at the path's end, the depth reached the target
within ``depth_tolerance`` (else ``not_inserted``: it jammed or the grip
slipped) and the peg sank no deeper than ``penetration_tolerance`` into the
hole's walls (``penetration``); and when, released, settled and pushed, it is
still at least ``depth − depth_tolerance − drop_tolerance`` deep
(``came_out``), has not gone through and out (``fell_through``) and its axis
is within ``angle_tolerance`` of the hole's (``misaligned_after_release``).
"""
from __future__ import annotations

import numpy as np

from aa_core.physics.pair_world import CarryOutcome
from aa_core.schema import Candidate
from aa_core.skills.pairwise.candidates import value
from aa_core.skills.pairwise.config import PairView
from aa_core.skills.pairwise.validation import Verdict, axis_angle


def tip_depth(pose: np.ndarray, c: Candidate) -> float:
    """m of the peg's tip past the hole's entry, along the hole's axis, with the peg at ``pose``."""
    tip = pose[:3, :3] @ np.asarray(c.target.points[1], float) + pose[:3, 3]
    return float(np.dot(tip - np.asarray(c.target.points[0], float), np.asarray(c.target.normals[0], float)))


def judge_insertion(c: Candidate, out: CarryOutcome, view: PairView) -> Verdict:
    pr = view.trial
    target = value(c, "depth")
    reached, final = tip_depth(out.at_path_end, c), tip_depth(out.final, c)
    align = axis_angle(out.final[:3, :3], c.target.normals[1], c.target.normals[0])
    stability = float(np.linalg.norm(out.final[:3, 3] - out.settled[:3, 3]))
    reason = ""
    if reached < target - pr.depth_tolerance:
        reason = "not_inserted"
    elif -out.penetration > pr.penetration_tolerance:
        reason = "penetration"
    elif final > value(c, "hole_depth") + value(c, "peg_length") + pr.depth_tolerance:
        reason = "fell_through"
    elif final < target - pr.depth_tolerance - pr.drop_tolerance:
        reason = "came_out"
    elif align > pr.angle_tolerance:
        reason = "misaligned_after_release"
    metrics = (("depth", reached), ("depth_after_release", final), ("depth_target", target),
               ("align_err", align), ("clearance", value(c, "clearance")), ("stability", stability),
               ("release_success", float(reason not in ("came_out", "fell_through", "misaligned_after_release")
                                         and not out.failure)))
    return not reason, reason, metrics
