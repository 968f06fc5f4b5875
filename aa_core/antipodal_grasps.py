"""Parallel-jaw grasp candidates from antipodal contact pairs.

Pipeline: area-weighted surface samples -> for each, the opposite contact
where the inward normal ray leaves the solid -> keep pairs that fit the
gripper and lie inside the friction cone -> score -> NMS -> approach
directions (rolls about the closing axis) and depths -> hand poses.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import List, Sequence

import numpy as np

from .convex_solid import ConvexSolid
from .embodiment import Embodiment
from .schema import (Asset, Candidate, Diversity, Params, Pose, STAGE_GENERATED, Target)
from .se3 import matrix_to_quat
from .surface_sampling import non_maximum_suppression, sample_solid_surface

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class ContactPairs:
    """Antipodal pairs: ``p``, ``q`` (n, 3) contacts, ``n_p``, ``n_q`` (n, 3) outward
    normals, ``width`` (n,), ``alignment`` (n,) cosine to the closing axis,
    ``piece`` (n,) collision piece of ``p``, ``score`` (n,)."""

    p: np.ndarray
    q: np.ndarray
    n_p: np.ndarray
    n_q: np.ndarray
    width: np.ndarray
    alignment: np.ndarray
    piece: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return len(self.p)

    def take(self, idx: np.ndarray) -> "ContactPairs":
        return ContactPairs(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


def find_contact_pairs(solid: ConvexSolid, emb: Embodiment, rng: np.random.Generator) -> ContactPairs:
    """Sample the surface and pair every sample with its opposite contact."""
    gen, grip = emb.generation, emb.gripper
    points, normals, piece = sample_solid_surface(solid, gen.surface_samples, rng)
    max_width = grip.max_width - 2 * gen.width_margin
    # Start a hair inside so the ray begins in the solid even on a flat face.
    t_exit, n_exit = solid.ray_exit(points - 1e-5 * normals, -normals, max_t=max_width)
    width = t_exit + 1e-5
    alignment = np.einsum("ij,ij->i", n_exit, -normals)
    cos_cone = np.cos(np.radians(gen.friction_cone_deg))
    ok = np.isfinite(t_exit) & (width >= gen.min_width) & (width <= max_width) & (alignment >= cos_cone)
    p, n_p, w, a, pc = points[ok], normals[ok], width[ok], alignment[ok], piece[ok]
    q = p - w[:, None] * n_p
    # Alignment dominates (friction margin); narrower pairs leave more
    # clearance to the open fingers.
    score = 0.7 * (a - cos_cone) / (1 - cos_cone + 1e-12) + 0.3 * (1 - w / max_width)
    return ContactPairs(p, q, n_p, n_exit[ok], w, a, pc, score)


def hand_poses(pairs: ContactPairs, emb: Embodiment, rolls: int, depths: Sequence[float],
               rng: np.random.Generator):
    """Hand orientations and positions for every pair x roll x depth.

    The closing axis runs from ``p`` to ``q``; approach directions are spread
    evenly about it with a random phase per pair, so banks of different seeds
    cover different directions.

    Returns
    -------
    pair_index : (m,) int
    rotations : (m, 3, 3) float
        ee_link orientation in the asset frame.
    positions : (m, 3) float
        ee_link origin in the asset frame.
    depth : (m,) float
    """
    grip = emb.gripper
    y = (pairs.q - pairs.p) / pairs.width[:, None]
    centre = 0.5 * (pairs.p + pairs.q)
    # Any unit vector orthogonal to y as the zero-roll approach.
    helper = np.where(np.abs(y[:, [2]]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u0 = np.cross(y, helper)
    u0 /= np.linalg.norm(u0, axis=1, keepdims=True)
    u1 = np.cross(y, u0)
    phase = rng.random(len(pairs)) * 2 * np.pi / rolls
    angles = phase[:, None] + 2 * np.pi * np.arange(rolls)[None, :] / rolls    # (n, rolls)
    z = (np.cos(angles)[..., None] * u0[:, None] + np.sin(angles)[..., None] * u1[:, None])
    y_r = np.broadcast_to(y[:, None], z.shape)
    x = np.cross(y_r, z)
    rot = np.stack([x, y_r, z], axis=-1)                                      # (n, rolls, 3, 3)
    # Hand axes of the embodiment may differ from x/y/z: map closing/approach
    # axes of the ee_link frame onto y/z of the grasp frame.
    a_ee, c_ee = np.asarray(grip.approach_axis), np.asarray(grip.closing_axis)
    ee_basis = np.stack([np.cross(c_ee, a_ee), c_ee, a_ee], axis=-1)
    rot = rot @ ee_basis.T
    tcp = np.asarray(grip.tcp_offset)
    out_pair, out_rot, out_pos, out_depth = [], [], [], []
    for d in depths:
        # The contact centre sits ``d`` closer to the palm than the TCP.
        local = tcp - d * a_ee
        pos = centre[:, None] - np.einsum("nrij,j->nri", rot, local)
        out_pair.append(np.repeat(np.arange(len(pairs)), rolls))
        out_rot.append(rot.reshape(-1, 3, 3))
        out_pos.append(pos.reshape(-1, 3))
        out_depth.append(np.full(len(pairs) * rolls, d))
    return (np.concatenate(out_pair), np.concatenate(out_rot), np.concatenate(out_pos),
            np.concatenate(out_depth))


def generate_grasp_candidates(asset: Asset, emb: Embodiment, budget: int, seed: int,
                              piece_anchor_ids: Sequence[str],
                              logger: logging.Logger = _LOG) -> List[Candidate]:
    """Parallel-jaw candidates for ``asset``, at most ``budget``, deterministic in ``seed``.

    ``piece_anchor_ids[j]`` is the anchor a contact on collision piece ``j``
    belongs to.
    """
    rng = np.random.default_rng(seed)
    solid = ConvexSolid(asset.collision_parts)
    pairs = find_contact_pairs(solid, emb, rng)
    gen = emb.generation
    keep = non_maximum_suppression(pairs.p, pairs.score, gen.nms_radius, gen.max_anchors)
    pairs = pairs.take(keep)
    logger.info("%s: %d antipodal contact pairs after NMS", asset.name, len(pairs))
    if len(pairs) == 0:
        return []
    depths = (0.0, 0.5 * emb.gripper.finger_length)
    pair_idx, rot, pos, depth = hand_poses(pairs, emb, gen.rolls, depths, rng)
    order = rng.permutation(len(pair_idx))[:budget]
    a_ee = np.asarray(emb.gripper.approach_axis)
    out = []
    for k, i in enumerate(sorted(order)):
        j = pair_idx[i]
        approach = rot[i] @ a_ee
        quat = matrix_to_quat(rot[i])
        p, q = pairs.p[j], pairs.q[j]
        out.append(Candidate(
            candidate_id=f"{asset.asset_id[:8]}-grasp-{k:05d}",
            skill="grasp",
            object_id=asset.asset_id,
            anchor_id=piece_anchor_ids[int(pairs.piece[j])],
            affordance="grasp",
            target=Target(kind="contact_pair", points=(_t(p), _t(q)),
                          normals=(_t(pairs.n_p[j]), _t(pairs.n_q[j])),
                          frame=Pose(_t(0.5 * (p + q)), _t(quat))),
            params=Params(end_effectors=(emb.gripper.ee_link,),
                          ee_poses=(Pose(_t(pos[i]), _t(quat)),),
                          widths=(float(pairs.width[j]),),
                          contacts=(_t(p), _t(q)),
                          directions=(_t(approach),),
                          values=(("depth", float(depth[i])),
                                  ("alignment", float(pairs.alignment[j])))),
            diversity=Diversity(approach_direction=_t(approach), contact_mode="antipodal",
                                trajectory_family="approach-close-lift", source="original"),
            score=float(pairs.score[j]),
            stage=STAGE_GENERATED,
        ))
    return out


def _t(v) -> tuple:
    return tuple(float(x) for x in v)
