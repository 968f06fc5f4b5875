"""Whether a loop stays on its support: the hanging skill's verdict on a pairwise trial.

After the release, the hand's retreat, ``settle_steps`` alone and the
perturbations, a candidate passes when the loop's centre is still around the
support (within the loop's radius plus ``drop_tolerance`` of the support's
axis, and not past its tip: else ``fell_off``), the object touches the
support (``not_supported``) and not the floor (``on_ground``), and the object
sank no deeper than ``penetration_tolerance`` into the support
(``penetration``).
"""
from __future__ import annotations

import numpy as np

from aa_core.physics.pair_world import CarryOutcome
from aa_core.schema import Candidate
from aa_core.skills.pairwise.candidates import value
from aa_core.skills.pairwise.config import PairView
from aa_core.skills.pairwise.validation import Verdict, axis_angle


def loop_on_support(pose: np.ndarray, c: Candidate):
    """(along, across): the loop centre's distance along the support from the rest point towards the tip, and
    from the support's axis, with the object at ``pose``."""
    centre = pose[:3, :3] @ np.asarray(c.target.points[1], float) + pose[:3, 3]
    u_sup = -np.asarray(c.target.normals[0], float)
    d = centre - np.asarray(c.target.points[0], float)
    along = float(np.dot(d, u_sup))
    return along, float(np.linalg.norm(d - along * u_sup))


def judge_hanging(c: Candidate, out: CarryOutcome, view: PairView) -> Verdict:
    pr = view.trial
    along, across = loop_on_support(out.final, c)
    align = axis_angle(out.at_path_end[:3, :3], c.target.normals[1], c.target.normals[0])
    centre = [t[:3, :3] @ np.asarray(c.target.points[1], float) + t[:3, 3] for t in (out.settled, out.final)]
    stability = float(np.linalg.norm(centre[1] - centre[0]))
    reason = ""
    if -out.penetration > pr.penetration_tolerance:
        reason = "penetration"
    elif along > value(c, "free_to_tip") or across > value(c, "r_active") + pr.drop_tolerance:
        reason = "fell_off"
    elif out.on_ground:
        reason = "on_ground"
    elif not out.on_passive:
        reason = "not_supported"
    metrics = (("align_err", align), ("clearance", value(c, "clearance")), ("depth", value(c, "free_to_tip") - along),
               ("across", across), ("stability", stability),
               ("release_success", float(not reason and not out.failure)))
    return not reason, reason, metrics
