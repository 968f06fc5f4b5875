"""Core types of the candidate schema a = (s, o(h), h, phi(h), x, theta, tau, v, d).

These mirror the messages in ``aa_interfaces`` field for field so that the
conversions are mechanical; the messages' comments (``aa_interfaces/msg/ActionCandidate.msg``)
give the meaning of each symbol. Poses are ``(position (3,), quaternion (4,) x, y, z, w)``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Tuple

import numpy as np

from aa_core.se3 import rotation_about

SKILLS = (
    "grasp", "dex_grasp", "bi_grasp", "bi_dex_grasp", "articulation",
    "insertion", "hanging", "deformable", "navigation",
)

STAGE_GENERATED = 0
STAGE_GEOMETRY_FEASIBLE = 1
STAGE_IK_FEASIBLE = 2
STAGE_PHYSICS_VALIDATED = 3
STAGE_RETAINED = 4


@dataclass(frozen=True)
class Pose:
    """Rigid transform: ``position`` (3,) metres, ``quat`` (4,) x, y, z, w."""

    position: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class MeshData:
    """Triangle mesh: ``vertices`` (n, 3) float64, ``faces`` (m, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class JointModel:
    """A revolute or prismatic joint of an articulated asset at its initial state (asset frame).

    The paper's ``J = (joint, type, world axis, pivot, q_min, q_max, parent
    body, child body)`` with the initial state ``q0`` and the opening
    direction (see :mod:`aa_core.assets.articulation`).

    Attributes
    ----------
    name, type : str
        ``type`` is ``"revolute"`` or ``"prismatic"``.
    axis : (3,) float
        Unit joint axis in the asset frame.
    pivot : (3,) float
        The joint frame's origin, a point on the axis.
    lower, upper : float
        Limits (rad or m).
    parent, child : str
        Link names.
    q0 : float
        Initial position.
    open_direction : float
        +1 or -1: the sign of ``q_open - q0``.
    moving : tuple of str
        The child and every link below it.
    """

    name: str
    type: str
    axis: Tuple[float, float, float]
    pivot: Tuple[float, float, float]
    lower: float
    upper: float
    parent: str
    child: str
    q0: float
    open_direction: float
    moving: Tuple[str, ...]

    @property
    def q_open(self) -> float:
        """The limit the part opens towards."""
        return self.upper if self.open_direction > 0 else self.lower

    @property
    def q_closed(self) -> float:
        return self.lower if self.open_direction > 0 else self.upper

    def motion(self, q: float) -> np.ndarray:
        """(4, 4) rigid map of the moving part from ``q0`` to ``q``, in the asset frame.

        Revolute: ``p -> c + G (p - c)``, ``G = Exp((q - q0) [a]x)`` about the pivot ``c``;
        prismatic: ``p -> p + (q - q0) a``.
        """
        a, c = np.asarray(self.axis, float), np.asarray(self.pivot, float)
        t = np.eye(4)
        if self.type == "revolute":
            t[:3, :3] = rotation_about(a, q - self.q0)
            t[:3, 3] = c - t[:3, :3] @ c
        else:
            t[:3, 3] = (q - self.q0) * a
        return t

    def target(self, fraction: float = 0.7) -> float:
        """``clip(q0 + fraction (q_open - q0), lower, upper)``: how far an opening trajectory goes."""
        return float(np.clip(self.q0 + fraction * (self.q_open - self.q0), self.lower, self.upper))


@dataclass(frozen=True)
class Asset:
    asset_id: str
    uri: str
    name: str
    source_format: str
    frame_id: str
    scale: float
    mass: float
    center_of_mass: Tuple[float, float, float]
    surface: MeshData
    collision_parts: Tuple[MeshData, ...]
    warnings: Tuple[str, ...] = ()
    # articulated URDFs: the movable joints, the link and <collision> element each collision part
    # comes from (one entry per part), and the joints that are no movable part, with the reason
    joints: Tuple[JointModel, ...] = ()
    part_links: Tuple[str, ...] = ()
    part_names: Tuple[str, ...] = ()
    skipped_joints: Tuple[str, ...] = ()
    # URDFs: (child, parent) link of every joint, fixed ones included: a scene's objects are the subtrees of its root
    link_parents: Tuple[Tuple[str, str], ...] = ()

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float: axis-aligned bounds of the surface."""
        v = self.surface.vertices
        return np.stack([v.min(axis=0), v.max(axis=0)])


@dataclass(frozen=True)
class Anchor:
    anchor_id: str
    kind: str
    label: str
    affordance: str
    skills: Tuple[str, ...]
    center: Tuple[float, float, float]
    axis: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    face_indices: Tuple[int, ...] = ()
    area: float = 0.0
    score: float = 1.0
    description: str = ""


@dataclass(frozen=True)
class Part:
    """A part segment of the asset's fused point cloud (see ``aa_core.grounding.parts``).

    ``part_id`` is the segment id a VLM answer must name; ``label`` its
    geometric name ("body", "handle", "appendage_1", "piece_3" ...).
    """

    part_id: int
    label: str
    center: Tuple[float, float, float]
    axis: Tuple[float, float, float]           # principal direction of the segment's points
    extent: Tuple[float, float, float]         # size (m) along its three principal directions
    point_count: int
    face_indices: Tuple[int, ...] = ()         # faces of Asset.surface in this part
    area: float = 0.0                          # m^2 of those faces


@dataclass(frozen=True)
class Keypoint:
    keypoint_id: str
    name: str                                  # "handle_center", "top_center", "bottom_center" ...
    position: Tuple[float, float, float]
    normal: Tuple[float, float, float]
    part_id: int


@dataclass(frozen=True)
class AffordanceRegion:
    region_id: str
    affordance: str                            # one of aa_core.grounding.affordances.AFFORDANCES
    part_id: int
    skills: Tuple[str, ...]
    center: Tuple[float, float, float]
    normal: Tuple[float, float, float]         # outward direction an action comes from; zero if none
    face_indices: Tuple[int, ...] = ()
    area: float = 0.0
    score: float = 1.0


@dataclass(frozen=True)
class Symmetry:
    kind: str                                  # "rotational" or "reflective"
    point: Tuple[float, float, float]          # on the axis / plane
    axis: Tuple[float, float, float]           # rotation axis / plane normal
    order: int = 0                             # rotational: n, 0 for continuous; reflective: 0
    residual: float = 0.0                      # fraction of the bounding-box diagonal
    part_id: int = -1                          # -1: the whole asset


@dataclass(frozen=True)
class LanguageAnnotation:
    """What a VLM backend (or the offline default) says about an asset.

    Every attribute a backend cannot determine is the string "unknown" (and
    listed in ``uncertain_attributes``), never a guess.
    """

    phrase: str
    sentence: str
    paragraph: str
    major_parts: Tuple[str, ...]
    part_descriptions: Tuple[Tuple[int, str], ...]   # (part_id, description)
    attributes: Tuple[Tuple[str, str], ...]          # (name, value): category, material, color ...
    uncertain_attributes: Tuple[str, ...]
    backend: str                                     # "offline" or "openai:<model>"
    rejected: int = 0                                # VLM answers refused for this asset
    rejection_reasons: Tuple[str, ...] = ()


@dataclass(frozen=True)
class SceneLanguage:
    """What a backend says about a room-scale scene; the empty default for any other asset.

    ``zones`` are (zone, object names), ``relations`` (subject, relation, object) over object names,
    ``navigation`` how the free floor is laid out, ``interaction_regions`` (object name, where a base stands to
    act on it). Every name is a scene object's (its anchor's label).
    """

    room_type: str = ""
    zones: Tuple[Tuple[str, Tuple[str, ...]], ...] = ()
    relations: Tuple[Tuple[str, str, str], ...] = ()
    navigation: str = ""
    interaction_regions: Tuple[Tuple[str, str], ...] = ()
    backend: str = ""
    rejected: int = 0
    rejection_reasons: Tuple[str, ...] = ()


@dataclass(frozen=True)
class Target:
    kind: str = ""
    points: Tuple[Tuple[float, float, float], ...] = ()
    normals: Tuple[Tuple[float, float, float], ...] = ()
    frame: Pose = Pose()


@dataclass(frozen=True)
class Params:
    end_effectors: Tuple[str, ...] = ()
    ee_poses: Tuple[Pose, ...] = ()
    widths: Tuple[float, ...] = ()
    joint_names: Tuple[str, ...] = ()
    joint_positions: Tuple[float, ...] = ()
    contacts: Tuple[Tuple[float, float, float], ...] = ()
    directions: Tuple[Tuple[float, float, float], ...] = ()
    joint_range: Tuple[float, ...] = ()
    values: Tuple[Tuple[str, float], ...] = ()
    # multi-finger hands: per entry of ``contacts``, the hand link and collision sphere making it
    contact_links: Tuple[str, ...] = ()
    contact_spheres: Tuple[str, ...] = ()


@dataclass(frozen=True)
class Waypoint:
    label: str
    time_from_start: float
    ee_poses: Tuple[Pose, ...]
    gripper_commands: Tuple[float, ...] = ()
    joint_positions: Tuple[float, ...] = ()


@dataclass(frozen=True)
class Validation:
    simulated: bool = False
    passed: bool = False
    failure_reason: str = ""
    validator: str = ""
    embodiment: str = ""
    protocol: str = ""
    metrics: Tuple[Tuple[str, float], ...] = ()
    perturbations_tried: int = 0
    perturbations_passed: int = 0

    def metric(self, name: str, default: float = float("nan")) -> float:
        return dict(self.metrics).get(name, default)


@dataclass(frozen=True)
class Diversity:
    approach_direction: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    contact_mode: str = ""
    trajectory_family: str = ""
    source: str = "original"
    parent_id: str = ""
    cluster_id: int = -1


@dataclass(frozen=True)
class Candidate:
    candidate_id: str
    skill: str
    object_id: str
    anchor_id: str
    affordance: str
    target: Target = Target()
    params: Params = Params()
    trajectory_family: str = ""
    trajectory: Tuple[Waypoint, ...] = ()
    validation: Validation = Validation()
    diversity: Diversity = Diversity()
    sub_skill: str = ""
    score: float = 0.0
    stage: int = STAGE_GENERATED

    def replace(self, **changes) -> "Candidate":
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class Funnel:
    generated: int = 0
    geometry_feasible: int = 0
    ik_feasible: int = 0
    physics_validated: int = 0
    retained: int = 0


@dataclass(frozen=True)
class Bank:
    bank_id: str
    asset_id: str
    asset_uri: str
    anchor_id: str
    skill: str
    embodiment: str
    ee_link: str
    frame_id: str
    tcp_offset: Pose
    seed: int
    funnel: Funnel
    timing: Tuple[Tuple[str, float], ...]
    wall_time: float
    candidates: Tuple[Candidate, ...]
    notes: Tuple[str, ...] = field(default_factory=tuple)
    metrics: Tuple[Tuple[str, float], ...] = ()

    def metric(self, name: str, default: float = float("nan")) -> float:
        return dict(self.metrics).get(name, default)
