"""Figures, candidate dropping and VQA pairs from rollout records.

Metrics of a collection (:func:`collection_metrics`), per policy:

* ``exec_first``: of the episodes in which at least one candidate could be
  executed (IK and planning succeeded), the fraction whose first executed
  candidate succeeded.
* ``exec_fallback``: of the same episodes, the fraction that succeeded with
  any executed candidate (falling back down the ranking).
* ``data_success``: successful episodes over all episodes, including those
  where nothing was executable.
* ``traj_per_hour``: successful trajectories per hour of wall-clock time of
  the collection (all workers together).
* ``attempts_per_success``: executed candidates over successful episodes.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import Dict, List, Sequence

from aa_core.rollout.types import Rollout
from aa_core.schema import JointModel

METRIC_NAMES = ("episodes", "successes", "executable_episodes", "exec_first", "exec_fallback", "data_success",
                "traj_per_hour", "attempts_per_success", "wall_time")


def _first_executed_succeeded(r: Rollout) -> bool:
    for a in r.attempt_log:
        if a.executed:
            return a.outcome == "succeeded"
    return False


def collection_metrics(rollouts: Sequence[Rollout], wall_time: float) -> Dict[str, float]:
    """The module's figures for one policy's rollouts; ratios are NaN without a denominator."""
    n = len(rollouts)
    executable = [r for r in rollouts if r.attempts > 0]
    successes = sum(r.success for r in rollouts)
    attempts = sum(r.attempts for r in rollouts)

    def ratio(a, b):
        return float(a) / b if b else math.nan

    return {
        "episodes": float(n),
        "successes": float(successes),
        "executable_episodes": float(len(executable)),
        "exec_first": ratio(sum(_first_executed_succeeded(r) for r in executable), len(executable)),
        "exec_fallback": ratio(sum(r.success for r in executable), len(executable)),
        "data_success": ratio(successes, n),
        "traj_per_hour": ratio(3600.0 * successes, wall_time) if wall_time > 0 else math.nan,
        "attempts_per_success": ratio(attempts, successes),
        "wall_time": float(wall_time),
    }


# where an articulation primitive takes hold of a part
HOLD = {"grasp-for-opening": "at its handle", "edge-for-opening": "at its outer edge, fingers across the board",
        "push-to-close": "on its outer panel, fingers closed"}


def articulation_vqa(rollout: Rollout, joints: Sequence[JointModel]) -> List[dict]:
    """The questions of an articulation rollout: which part moves, how, where it is held, how far it went."""
    rid = f"{rollout.asset_id}/{rollout.policy}/{rollout.episode}"
    joint = next((j for j in joints if j.name == rollout.part_joint), None)
    part = joint.child if joint is not None else rollout.part_joint
    name = rollout.asset_name

    def qa(kind, question, answer):
        return {"rollout": rid, "question_type": kind, "question": question, "answer": answer}

    out = [qa("part", f"Which part of the {name} does the robot open?", part)]
    if joint is not None:
        axis = ", ".join(f"{x:.2f}" for x in joint.axis)
        how = (f"it turns about a hinge (revolute joint {joint.name}, axis ({axis}) in the asset frame)"
               if joint.type == "revolute" else
               f"it slides along ({axis}) in the asset frame (prismatic joint {joint.name})")
        out.append(qa("motion", f"How does the {part} of the {name} move?", how))
    if rollout.candidate_id:
        out.append(qa("contact", f"Where does the gripper take hold of the {part}?",
                      HOLD.get(rollout.affordance, rollout.affordance or "unknown")))
        out.append(qa("approach_side", f"From which side does the gripper approach the {part}?",
                      rollout.approach_side))
    if len(rollout.part_positions) >= 2:
        moved = rollout.part_positions[-1] - rollout.part_positions[0]
        amount = (f"{abs(math.degrees(moved)):.0f} degrees" if joint is not None and joint.type == "revolute"
                  else f"{abs(moved) * 100:.1f} cm")
        out.append(qa("extent", f"How far did the {part} move during the episode?", amount))
    out.append(qa("success", f"Did the robot open the {part} of the {name}?", "yes" if rollout.success else "no"))
    return out


class DropTracker:
    """Marks candidates that keep failing under randomisation.

    A candidate is dropped once it has failed ``drop_after`` executions
    without ever succeeding. Infeasibility (no IK, no path) is not held
    against a candidate: it depends on where the scene put the object.
    """

    def __init__(self, drop_after: int):
        if drop_after < 1:
            raise ValueError(f"drop_after must be >= 1, got {drop_after}")
        self.drop_after = int(drop_after)
        self.failures: Counter = Counter()
        self.succeeded: set = set()
        self._dropped: List[str] = []

    @property
    def dropped(self) -> frozenset:
        return frozenset(self._dropped)

    def record(self, rollout: Rollout) -> List[str]:
        """Count the rollout's executions; returns the candidate ids dropped because of it."""
        new = []
        for a in rollout.attempt_log:
            if not a.executed:
                continue
            if a.outcome == "succeeded":
                self.succeeded.add(a.candidate_id)
                continue
            self.failures[a.candidate_id] += 1
            if (self.failures[a.candidate_id] >= self.drop_after and a.candidate_id not in self.succeeded
                    and a.candidate_id not in self._dropped):
                self._dropped.append(a.candidate_id)
                new.append(a.candidate_id)
        return new


def vqa_pairs(rollout: Rollout, part_names: Dict[str, str], joints: Sequence[JointModel] = ()) -> List[dict]:
    """Robot-reasoning question/answer pairs about one rollout.

    Parameters
    ----------
    rollout : Rollout
    part_names : dict
        Anchor id -> part name (from the asset's annotation); the anchor id
        itself is used for anchors not in it.
    joints : sequence of JointModel
        The asset's movable joints (articulation rollouts).

    Returns
    -------
    list of dict
        ``{"rollout", "question_type", "question", "answer"}`` for: which
        object, which part (when a candidate was executed), which approach
        side (likewise), and did it succeed; for an articulation rollout
        (:func:`articulation_vqa`) which part moves, how, where the gripper
        takes hold of it, how far it opened and whether it did.
    """
    if rollout.part_joint:
        return articulation_vqa(rollout, joints)
    if rollout.skill == "navigation":
        return navigation_vqa(rollout, part_names)
    rid = f"{rollout.asset_id}/{rollout.policy}/{rollout.episode}"
    out = [{"rollout": rid, "question_type": "object",
            "question": "Which object is the robot asked to pick up?", "answer": rollout.asset_name}]
    if rollout.candidate_id:
        part = part_names.get(rollout.anchor_id, rollout.anchor_id) or "unknown"
        out.append({"rollout": rid, "question_type": "part",
                    "question": f"Which part of the {rollout.asset_name} does the gripper grasp?", "answer": part})
        out.append({"rollout": rid, "question_type": "approach_side",
                    "question": f"From which side does the gripper approach the {rollout.asset_name}?",
                    "answer": rollout.approach_side})
    out.append({"rollout": rid, "question_type": "success",
                "question": f"Did the robot succeed in lifting the {rollout.asset_name}?",
                "answer": "yes" if rollout.success else "no"})
    return out


def navigation_vqa(rollout: Rollout, part_names: Dict[str, str]) -> List[dict]:
    """A navigation rollout's pairs: what the robot drives to, where it stops, which side it faces, did it reach."""
    rid = f"{rollout.asset_id}/{rollout.policy}/{rollout.episode}"
    target = next((a.anchor_id for a in rollout.attempt_log), rollout.anchor_id)
    name = part_names.get(target, target.rsplit("/", 1)[-1]) if target else "unknown"
    out = [{"rollout": rid, "question_type": "object",
            "question": f"Which object of the {rollout.asset_name} does the robot drive to?", "answer": name}]
    if rollout.candidate_id:
        x, y = rollout.grasp_pose.position[:2]
        out.append({"rollout": rid, "question_type": "target_point",
                    "question": f"Where in the map frame does the robot reach for the {name}?",
                    "answer": f"x {x:.2f} m, y {y:.2f} m, {rollout.grasp_pose.position[2]:.2f} m up"})
        out.append({"rollout": rid, "question_type": "approach_side",
                    "question": f"Where is the {name} seen from the robot's base when it stops?",
                    "answer": rollout.approach_side})
    out.append({"rollout": rid, "question_type": "success",
                "question": f"Did the robot drive to the {name} and reach it without touching anything else?",
                "answer": "yes" if rollout.success else "no"})
    return out
