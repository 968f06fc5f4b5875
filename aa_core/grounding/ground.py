"""Object-level grounding: views -> fused cloud -> parts, keypoints, affordances, symmetry, language -> anchors.

The steps are the paper's first pipeline with geometry in place of the
human interaction priors it injects: eight RGB-D views fused into a cloud
checked for coverage (:mod:`aa_core.grounding.fused_cloud`), native 3D part proposals
(:mod:`aa_core.grounding.parts`), keypoints and affordance regions
(:mod:`aa_core.grounding.affordances`), language from a VLM backend or the offline
default (:mod:`aa_core.grounding.language`), whose names for parts add affordances
(a part a VLM calls a peg or a hook), and finally the anchors candidates are
generated on. Every part becomes an anchor carrying its functional
affordance, so a mug's handle yields grasp-for-use candidates and its body
grasp-for-stability ones.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from aa_core.grounding.articulated import articulated_grounding
from aa_core.grounding.affordances import affordance_regions, affordance_skills, keypoints, named_regions
from aa_core.grounding.scene import scene_anchors, scene_geometry
from aa_core.grounding.scene_language import scene_language
from aa_core.grounding.anchoring import AnchorLabels
from aa_core.errors import ConfigError
from aa_core.grounding.fused_cloud import CloudConfig, FusedCloud, build_cloud, farthest_point_indices
from aa_core.grounding.language import DescribeRequest, OfflineBackend
from aa_core.grounding.parts import detect_symmetries, propagate_labels, segment_parts
from aa_core.schema import (AffordanceRegion, Anchor, Asset, Keypoint, LanguageAnnotation, Part, SceneLanguage,
                            Symmetry)
from aa_core.grounding.views import View

_LOG = logging.getLogger(__name__)

# The part's own affordance, in this order of preference, is what its candidates are for.
PART_AFFORDANCE_ORDER = ("grasp-for-use", "grasp-for-stability", "hook-able loop", "opening", "support")
HIGHLIGHT = np.array([230, 60, 40], dtype=np.float64)


@dataclass(frozen=True)
class GroundingConfig:
    """Parameters of :func:`ground`.

    Attributes
    ----------
    cloud : CloudConfig
    segment_points : int
        Parts are proposed on a farthest-point subsample of this many cloud
        points; the labels then go to every cloud point by nearest neighbour.
    keypoints : int
        Keypoints kept per asset.
    seed : int
    """

    cloud: CloudConfig = field(default_factory=CloudConfig)
    segment_points: int = 8000
    keypoints: int = 32
    seed: int = 0

    def __post_init__(self):
        if self.segment_points < 100 or self.keypoints < 1:
            raise ConfigError("grounding: segment_points must be >= 100 and keypoints >= 1")


@dataclass(frozen=True, eq=False)
class Grounding:
    """Everything :func:`ground` found out about one asset (asset frame)."""

    cloud: FusedCloud
    labels: np.ndarray                  # (n,) part id of every cloud point
    parts: Tuple[Part, ...]
    keypoints: Tuple[Keypoint, ...]
    regions: Tuple[AffordanceRegion, ...]
    symmetries: Tuple[Symmetry, ...]
    language: LanguageAnnotation
    anchors: Tuple[Anchor, ...]
    scene: SceneLanguage = SceneLanguage()   # a room-scale scene's (scene_language.py)


def ground(asset: Asset, cfg: GroundingConfig = GroundingConfig(), backend=None,
           logger: Optional[logging.Logger] = None) -> Grounding:
    """Ground ``asset``: the annotations and anchors of the module docstring.

    Parameters
    ----------
    asset : Asset
    cfg : GroundingConfig
    backend : language backend, optional
        Anything with ``describe(DescribeRequest) -> LanguageAnnotation``;
        default :class:`~aa_core.grounding.language.OfflineBackend`.
    logger : logging.Logger, optional

    Raises
    ------
    AssetError
        Geometry the steps cannot work with.
    """
    log = logger or _LOG
    backend = backend or OfflineBackend()
    cloud = build_cloud(asset, cfg.cloud, logger=log)
    log.info("%s: cloud of %d points from %d views (%d extra), coverage %.3f, voxel IoU %.3f",
             asset.name, len(cloud.points), len(cloud.views), cloud.extra_views, cloud.coverage,
             cloud.voxel_iou)
    sub = farthest_point_indices(cloud.points, min(cfg.segment_points, len(cloud.points)))
    pts, nrm = cloud.points[sub], cloud.normals[sub]
    sub_labels, parts = segment_parts(asset, pts, nrm, seed=cfg.seed)
    labels = propagate_labels(pts, sub_labels, cloud.points)
    symmetries = detect_symmetries(asset, pts, sub_labels, parts)
    regions = affordance_regions(asset, pts, nrm, sub_labels, parts)
    kps = keypoints(asset, pts, nrm, sub_labels, parts, count=cfg.keypoints, seed=cfg.seed)
    log.info("%s: parts %s; regions %s", asset.name, [p.label for p in parts],
             [f"{r.affordance}@{r.part_id}" for r in regions])
    request = DescribeRequest(
        asset_name=asset.name, asset_uri=asset.uri, metadata=_metadata(asset), parts=tuple(parts),
        views=tuple(v.rgb for v in cloud.views[:cfg.cloud.views]),
        part_views=tuple(tuple(highlight(v, p) for v in cloud.views[:cfg.cloud.views]) for p in parts))
    language = backend.describe(request)
    named = named_regions(asset, pts, nrm, sub_labels, parts, language.part_descriptions, regions)
    if named:
        log.info("%s: the language names %s", asset.name, [f"{r.affordance}@{r.part_id}" for r in named])
    anchors = make_anchors(asset, parts, regions, kps, language, named)
    moving, moving_regions = articulated_grounding(asset)
    geometry = scene_geometry(asset)
    anchors += moving + scene_anchors(asset, geometry)
    regions = list(regions) + named + moving_regions
    scene = scene_language(asset, backend, geometry)
    if scene.room_type:
        log.info("%s: a %s scene, zones %s (%s)", asset.name, scene.room_type, [z for z, _ in scene.zones],
                 scene.backend)
    return Grounding(cloud=cloud, labels=labels, parts=tuple(parts), keypoints=tuple(kps),
                     regions=tuple(regions), symmetries=tuple(symmetries), language=language,
                     anchors=tuple(anchors), scene=scene)


def _metadata(asset: Asset) -> Tuple[Tuple[str, str], ...]:
    ext = asset.bounds[1] - asset.bounds[0]
    return (("source_format", asset.source_format), ("mass", f"{asset.mass:.4g}"),
            ("dimensions", " ".join(f"{x:.4f}" for x in ext)))


def highlight(view: View, part: Part) -> np.ndarray:
    """``view``'s RGB with ``part`` tinted and everything else faded, for the part-aware prompt."""
    rgb = view.rgb.astype(np.float64)
    on = np.isin(view.face_ids, np.asarray(part.face_indices, dtype=np.int64)) & view.mask
    out = 0.35 * rgb + 0.65 * 255.0
    out[on] = 0.45 * rgb[on] + 0.55 * HIGHLIGHT
    return np.clip(out, 0, 255).astype(np.uint8)


def part_affordance(part: Part, regions: Sequence[AffordanceRegion]) -> str:
    """The affordance a part's candidates are for (grasp-for-stability when it has none)."""
    own = {r.affordance for r in regions if r.part_id == part.part_id}
    return next((a for a in PART_AFFORDANCE_ORDER if a in own), "grasp-for-stability")


def make_anchors(asset: Asset, parts: Sequence[Part], regions: Sequence[AffordanceRegion],
                 kps: Sequence[Keypoint], language: LanguageAnnotation,
                 named: Sequence[AffordanceRegion] = ()) -> List[Anchor]:
    """Part anchors (first, in part order), then affordance-region and keypoint anchors.

    A part's skills are those of its regions, grasping when geometry gives it
    none; the language's ``named`` regions add their skills to that.
    """
    described = dict(language.part_descriptions)
    prefix = asset.asset_id[:8]
    out = []
    for p in parts:
        affordance = part_affordance(p, regions)
        skills = tuple(dict.fromkeys(s for r in regions if r.part_id == p.part_id
                                     for s in r.skills)) or affordance_skills("grasp-for-stability")
        skills = tuple(dict.fromkeys(skills + tuple(s for r in named if r.part_id == p.part_id for s in r.skills)))
        out.append(Anchor(anchor_id=f"{prefix}/part/{p.label}", kind="part", label=p.label,
                          affordance=affordance, skills=skills, center=p.center, axis=p.axis,
                          face_indices=p.face_indices, area=p.area, score=1.0,
                          description=described.get(p.part_id, "")))
    labels = {p.part_id: p.label for p in parts}
    for r in list(regions) + list(named):
        out.append(Anchor(anchor_id=f"{prefix}/region/{r.region_id}", kind="affordance_region",
                          label=f"{labels.get(r.part_id, 'object')} {r.affordance}", affordance=r.affordance,
                          skills=tuple(r.skills), center=r.center, axis=r.normal,
                          face_indices=r.face_indices, area=r.area, score=r.score))
    for k in kps:
        out.append(Anchor(anchor_id=f"{prefix}/keypoint/{k.keypoint_id}", kind="keypoint", label=k.name,
                          affordance="", skills=(), center=k.position, axis=k.normal))
    return out


def anchor_labels(anchors: Sequence[Anchor], parts: Sequence[Part], points: np.ndarray,
                  labels: np.ndarray, skill: str) -> Optional[AnchorLabels]:
    """Where the part anchors compatible with ``skill`` lie on the cloud; None if there are none.

    Cloud points of parts whose anchor does not take ``skill`` are labelled -1,
    so contacts there fall to the nearest compatible part.
    """
    for kind in ("movable_part", "scene_object"):
        whole = [a for a in anchors if a.kind == kind and skill in a.skills]
        if whole:
            # a skill on movable parts or scene objects acts on whole links; its generator knows their pieces
            return AnchorLabels(tuple(a.anchor_id for a in whole), tuple(a.affordance for a in whole),
                                piece_labels=np.zeros(0, dtype=np.int64))
    by_label = {a.label: a for a in anchors if a.kind == "part" and skill in a.skills}
    usable = [(p.part_id, by_label[p.label]) for p in parts if p.label in by_label]
    if not usable:
        return None
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    lut = np.full(max(int(labels.max(initial=0)), max(pid for pid, _ in usable)) + 1, -1, dtype=np.int64)
    for k, (pid, _) in enumerate(usable):
        lut[pid] = k
    mapped = lut[labels]
    if not np.any(mapped >= 0):
        return None
    return AnchorLabels(tuple(a.anchor_id for _, a in usable), tuple(a.affordance for _, a in usable),
                        points=np.asarray(points), labels=mapped)
