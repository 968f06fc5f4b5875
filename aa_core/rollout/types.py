"""What one rollout episode produces: the record every consumer of rollouts reads.

:meth:`aa_core.rollout.episode.ArmEpisodeRunner.run` (every skill's executor) fills a :class:`Rollout`; the rollout node
turns it into an ``aa_interfaces/Rollout`` message, records it and derives
VQA pairs (:func:`aa_core.rollout.metrics.vqa_pairs`) and metrics from it.
Poses are world poses (the robot base frame of the embodiment file's
``arm.base_*`` is placed in this world).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

from aa_core.schema import Pose

POLICIES = ("bank", "baseline")
# RolloutAttempt.outcome
OUTCOMES = ("succeeded", "failed", "ik_infeasible", "plan_failed", "dropped")


@dataclass(frozen=True)
class RolloutAttempt:
    """One candidate considered in an episode.

    ``executed`` is True when the arm moved for it (outcome succeeded or
    failed); infeasible candidates are skipped without moving. ``detail`` says
    why a candidate was skipped or failed (``"object_not_lifted"``,
    ``"no IK solution for 2 goals"``, ...).
    """

    candidate_id: str
    anchor_id: str
    outcome: str
    detail: str = ""
    executed: bool = False


@dataclass(frozen=True)
class Rollout:
    """One episode: a randomised scene, the candidates tried and what happened.

    Attributes
    ----------
    asset_id, asset_uri, asset_name : str
    skill, embodiment : str
    policy : str
        ``"bank"`` (ranked bank candidates) or ``"baseline"`` (grasps sampled
        without the bank).
    episode, seed : int
        Episode index within a collection, and the seed its scene came from.
    success : bool
    attempts : int
        Candidates executed on the arm.
    considered : int
        Candidates looked at (executed or skipped).
    candidate_id, anchor_id, affordance : str
        The last executed candidate (the successful one on success); ``""``
        when none was executed.
    approach_side : str
        Where the gripper came from, in the robot's words: ``"top"``,
        ``"front"``, ``"back"``, ``"left"``, ``"right"`` (from the robot's
        point of view) or ``""``.
    object_pose : Pose
        World pose of the object's asset frame after the scene settled.
    grasp_pose : Pose
        World pose of ``ee_link`` the last executed candidate asked for.
    ik_solution : tuple of float
        Arm joint values at the grasp (``joint_names`` order).
    joint_names : tuple of str
        Arm joints then finger joints: the columns of ``joint_positions``.
    times : tuple of float
        (k,) seconds from the episode start of each joint sample.
    joint_positions : tuple of tuple of float
        (k, len(joint_names)) measured joint positions, all executed attempts
        back to back.
    joint_commands : tuple of tuple of float
        (k, len(joint_names)) at the same samples, the position targets last
        sent to the controllers (the arm's trajectory point, the one finger
        target in every finger column): the episode's actions. Empty when
        not recorded (rollouts from before they were).
    object_poses : tuple of Pose
        (k,) at the same samples, the world pose of the object's asset frame.
        Empty when not recorded; ``object_pose`` is then all that is known.
    part_joint : str
        Articulation rollouts: the joint of the part the robot moves ("" otherwise).
    part_positions : tuple of float
        (k,) at the same samples, that joint's position (rad or m); empty otherwise.
    randomization : tuple of (str, float)
        Scene parameters drawn for the episode (object_x, object_y,
        object_yaw, mass_scale, distractors, ...).
    distractor_poses : tuple of Pose
    attempt_log : tuple of RolloutAttempt
    wall_time : float
        Seconds the episode took.
    physics_steps : int
    message : str
        Human-readable summary (why it failed).
    """

    asset_id: str
    asset_uri: str
    asset_name: str
    skill: str
    embodiment: str
    policy: str
    episode: int
    seed: int
    success: bool
    attempts: int
    considered: int
    candidate_id: str = ""
    anchor_id: str = ""
    affordance: str = ""
    approach_side: str = ""
    object_pose: Pose = Pose()
    grasp_pose: Pose = Pose()
    ik_solution: Tuple[float, ...] = ()
    joint_names: Tuple[str, ...] = ()
    times: Tuple[float, ...] = ()
    joint_positions: Tuple[Tuple[float, ...], ...] = ()
    joint_commands: Tuple[Tuple[float, ...], ...] = ()
    object_poses: Tuple[Pose, ...] = ()
    part_joint: str = ""
    part_positions: Tuple[float, ...] = ()
    randomization: Tuple[Tuple[str, float], ...] = ()
    distractor_poses: Tuple[Pose, ...] = ()
    attempt_log: Tuple[RolloutAttempt, ...] = ()
    wall_time: float = 0.0
    physics_steps: int = 0
    message: str = ""

    @property
    def first_attempt_succeeded(self) -> bool:
        """The first executed candidate was the one that succeeded."""
        return self.success and self.attempts == 1
