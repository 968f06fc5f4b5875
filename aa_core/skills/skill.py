"""The one interface every skill family implements.

A skill family (``grasp``, ``bi_grasp``, ...) is a folder under
``aa_core/skills/`` whose package exports one :class:`Skill`; the registry
(:data:`aa_core.skills.REGISTRY`) lists them. The coordinator, optimizer,
validator and rollout nodes, the markers, previews, CLI and bench know skills
only through this interface, so a new family is a new folder plus one line in
the registry.

Every stage takes the skill's own view of the embodiment (what :meth:`Skill.configure`
reads from the embodiment file: its end effector and its own parameter block) and
returns new :class:`~aa_core.schema.Candidate` objects; candidates keep their
``candidate_id`` and order through every stage.
"""
from __future__ import annotations

import abc
import logging
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Protocol, Sequence, Tuple

import numpy as np

from aa_core.embodiment import EmbodimentFile
from aa_core.grounding.anchoring import AnchorLabels
from aa_core.grounding.symmetry import SymmetryAxis
from aa_core.schema import Asset, Candidate, Pose


@dataclass(frozen=True)
class PaperFigures:
    """The paper's audited-suite figures for a skill family (the paper's appendix on action-annotation evaluation).

    ``pass_rate`` is physics-valid over generated candidates, in percent;
    ``ready_rate`` pairs with a retained candidate over attempted pairs, in
    percent; ``ann_per_min`` retained per wall-clock minute;
    ``accept_per_ready`` retained per ready pair; ``exec_rate`` full-robot
    execution success of ranked stored candidates, in percent;
    ``clusters`` the median distinct candidates per asset (None: not given).
    """

    pass_rate: float
    ready_rate: float
    ann_per_min: float
    accept_per_ready: float
    exec_rate: float
    clusters: Optional[float] = None


@dataclass(frozen=True)
class Pair:
    """What a pairwise skill (insertion, hanging) works on beyond the active asset.

    Attributes
    ----------
    partner : Asset
        The passive object (the hole, socket, hook or rack), fixed at the
        origin of its own frame; a pairwise bank's poses are in that frame.
    grasps : tuple of Candidate
        Retained candidates of the skill's :attr:`Skill.holding_skill` on the
        active asset, best first: a pairwise candidate holds the active object
        by one of them and names it.
    partner_anchors : AnchorLabels, optional
        The partner's anchors of the skill from its grounding (the parts it
        gives the skill's affordances); they may choose among its frames.
    """

    partner: Asset
    grasps: Tuple[Candidate, ...] = ()
    partner_anchors: Optional[AnchorLabels] = None


@dataclass(frozen=True)
class RolloutRobot:
    """What the rollout node needs of the robot a skill's executor runs, for the collection and its playback.

    ``urdf``: path or uri of the URDF the workers load (the bag's /robot_description); ``root``: world
    pose of its root link during episodes (/tf_static); ``drop_after``: executions without a success after
    which a candidate is dropped from the bank.
    """

    urdf: str
    root: Pose
    drop_after: int


def finite_metric(c: Candidate, name: str) -> float:
    """A validation metric of ``c``, 0 when it is missing or not finite (for rank scores)."""
    x = c.validation.metric(name, 0.0)
    return float(x) if np.isfinite(x) else 0.0


class SkillWorld(Protocol):
    """A validation world (one PyBullet client) that a validator keeps between requests."""

    def set_object(self, asset: Asset) -> None:
        """Build ``asset``'s body in the world, replacing the current one."""

    # a pairwise skill's world also has ``set_partner(partner: Asset)``: the passive body, fixed

    def close(self) -> None:
        """Release the physics client."""


class Skill(abc.ABC):
    """One skill family: everything the graph needs to know about it.

    Attributes
    ----------
    name : str
        The skill's name in the interfaces (``Candidate.skill``, banks, requests).
    end_effectors : int
        End effectors a candidate uses (poses in ``params.ee_poses``).
    affordances : tuple of str
        Affordance labels of grounded regions this skill acts on; grounding
        routes each region to the skills that name its affordance.
    paper : PaperFigures
        The paper's figures for the family, printed next to ours.
    executor : str or None
        ``"module:Class"`` of its full-robot executor for rollouts (a class
        with the :class:`aa_core.skills.grasp.executor.EpisodeRunner`
        contract), or None when the family has none yet.
    symmetric_hand : bool
        The hand is the same turned 180 deg about its approach axis (a
        parallel jaw: the fingers swap), so diversity clustering counts the two
        orientations as one grasp; False for hands without that symmetry.
    optimize_batch : int
        Candidates per optimizer request at most: a skill whose optimization
        takes long per candidate asks for smaller requests, which keeps each
        within the coordinator's service timeout and lets a cancel land
        between them.
    pairwise : bool
        The skill acts with an active asset on a passive partner (a request
        must name one). Its stages get the partner (``pair`` / ``partner``
        arguments below), its world :meth:`set_partner`, its candidates'
        ``anchor_id`` names the (active, passive) anchor pair and their poses
        are in the partner's frame.
    holding_skill : str
        For a pairwise skill, the skill whose retained candidates on the
        active asset hold it (:attr:`Pair.grasps`); the coordinator runs it
        first when the request does not ask for it.
    on_scenes : bool
        The skill acts on room-scale scenes (its targets are a scene's
        objects): the bench runs it on its scene suite, not on objects.
    """

    name: str = ""
    end_effectors: int = 1
    affordances: Tuple[str, ...] = ()
    paper: PaperFigures
    executor: Optional[str] = None
    symmetric_hand: bool = True
    optimize_batch: int = 1000
    pairwise: bool = False
    holding_skill: str = ""
    on_scenes: bool = False

    # -- configuration ------------------------------------------------------

    @abc.abstractmethod
    def configure(self, emb: EmbodimentFile) -> Any:
        """The skill's view of an embodiment file (its end effector and parameter block).

        Raises
        ------
        ConfigError
            The embodiment does not serve this skill, or its block is malformed.
        """

    # -- pipeline stages ----------------------------------------------------

    @abc.abstractmethod
    def generate(self, asset: Asset, emb: Any, budget: int, seed: int,
                 anchors: Optional[AnchorLabels], logger: logging.Logger,
                 pair: Optional[Pair] = None) -> List[Candidate]:
        """At most ``budget`` candidates on the anchors, deterministic in ``seed``.

        A pairwise skill gets ``pair`` (and may get ``anchors=None``: it finds
        its frames in the geometry); it raises :class:`~aa_core.errors.AnnotateError`
        naming what is missing when no (active, passive) pair is compatible.
        """

    @abc.abstractmethod
    def optimizer_model(self, emb: Any) -> Any:
        """What :meth:`optimize` needs per embodiment, built once and cached by the optimizer node."""

    @abc.abstractmethod
    def optimize(self, candidates: Sequence[Candidate], asset: Asset, emb: Any, model: Any,
                 logger: logging.Logger, partner: Optional[Asset] = None) -> List[Candidate]:
        """Template/trajectory and geometry check of each candidate (same order, same ids).

        A feasible candidate leaves at ``STAGE_IK_FEASIBLE`` or later, an
        infeasible one below it with its reason in ``validation.failure_reason``.
        """

    @abc.abstractmethod
    def world(self, emb: Any, logger: logging.Logger) -> SkillWorld:
        """A new validation world for this skill and embodiment."""

    @abc.abstractmethod
    def validate(self, world: SkillWorld, candidates: Sequence[Candidate], validator: str,
                 emb: Any) -> List[Candidate]:
        """Simulate each candidate in ``world`` (its object already set); same order, same ids."""

    def augment(self, asset: Asset, validated: Sequence[Candidate], emb: Any, seed: int,
                symmetry: Optional[SymmetryAxis], partner: Optional[Asset] = None) -> List[Candidate]:
        """New candidates derived from validated ones (they are optimized and validated again)."""
        return []

    def rollout_robot(self, emb: Any) -> RolloutRobot:
        """The robot the executor runs for ``emb``: by default the embodiment's arm on its fixed base.

        Raises
        ------
        ConfigError
            The embodiment cannot run this skill's rollouts.
        """
        from aa_core.arm.composition import robot_urdf
        from aa_core.errors import ConfigError

        if emb.arm is None or emb.execution is None:
            raise ConfigError(f"embodiment {emb.name!r} has no arm: block ({emb.source}); it cannot run rollouts")
        return RolloutRobot(urdf=robot_urdf(emb.arm), root=Pose(tuple(emb.arm.base_position),
                                                                tuple(emb.arm.base_quat)),
                            drop_after=emb.execution.drop_after)

    # -- ranking --------------------------------------------------------------

    @abc.abstractmethod
    def rank_score(self, c: Candidate) -> float:
        """Higher is better; banks keep candidates in this order."""

    def ee_frame(self, emb: Any) -> Tuple[str, Tuple[float, ...], Tuple[float, ...]]:
        """(ee_link, tcp_offset, approach_axis) of the end effector whose poses the candidates give."""
        g = emb.gripper
        return g.ee_link, tuple(g.tcp_offset), tuple(g.approach_axis)

    def dedup_poses(self, c: Candidate) -> Tuple[Pose, ...]:
        """The poses two candidates are compared by when de-duplicating (5 mm / 5 deg each)."""
        return tuple(c.params.ee_poses)

    # -- figures and drawing ----------------------------------------------------

    def step_rate(self, emb: Any, seconds: float) -> Optional[float]:
        """Median raw ``stepSimulation`` rate (steps/s, one core) of this skill's world holding
        a reference object (pybullet_data's mug, unless the skill says otherwise) as a passing
        candidate leaves it, for the bench's bound; None if the skill cannot measure one."""
        return None

    def published(self, asset: Asset, emb: Any, banks: Sequence) -> List[Tuple[str, Any]]:
        """What the coordinator publishes (latched) and records with the skill's ``banks`` beyond them:
        ``(topic, item)`` pairs, topics relative like ``aa_ros.qos``'s, items in the asset's frame
        (:func:`aa_ros.conversions.published_msg`: a navigation skill's occupancy grids, poses and paths)."""
        return []

    def pictures(self, asset: Asset, emb: Any, banks: Sequence, folder) -> List[Any]:
        """Pictures of the skill's own beyond the candidates' sketches (a scene's maps), written into ``folder``
        next to the bag; their paths."""
        return []

    @abc.abstractmethod
    def record(self, c: Candidate) -> Dict[str, Any]:
        """The skill's own fields of a retained candidate in the CLI's JSON (beyond id, poses, score)."""

    @abc.abstractmethod
    def sketch(self, c: Candidate, emb: Any) -> List[np.ndarray]:
        """How a candidate is drawn: polylines (each (k, 3) float, asset frame) for markers and previews."""
