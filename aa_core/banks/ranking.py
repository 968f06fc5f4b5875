"""Ranking, de-duplication and the per-anchor banks with their funnel counts."""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

from aa_core.schema import (Bank, Candidate, Funnel, Pose, STAGE_IK_FEASIBLE, STAGE_PHYSICS_VALIDATED,
                     STAGE_RETAINED)
from aa_core.se3 import quat_to_matrix
from aa_core.skills.skill import Skill

DUPLICATE_DISTANCE = 0.005                 # m between ee_link origins
DUPLICATE_ANGLE = np.radians(5.0)          # between ee_link orientations


def retain(candidates: Sequence[Candidate], skill: Skill) -> List[Candidate]:
    """Validated candidates, best first by ``skill.rank_score``, without near-duplicates.

    Two candidates are duplicates when every pose of ``skill.dedup_poses`` is
    within :data:`DUPLICATE_DISTANCE` and :data:`DUPLICATE_ANGLE` of the other's.
    """
    validated = [c for c in candidates if c.validation.passed and c.stage >= STAGE_PHYSICS_VALIDATED]
    scores = {c.candidate_id: skill.rank_score(c) for c in validated}
    validated.sort(key=lambda c: (-scores[c.candidate_id], c.candidate_id))
    kept: List[Candidate] = []
    poses = {c.candidate_id: skill.dedup_poses(c) for c in validated}
    hands = max((len(v) for v in poses.values()), default=1)
    pos = np.empty((0, hands, 3))
    rot = np.empty((0, hands, 3, 3))
    for c in validated:
        if len(poses[c.candidate_id]) != hands:
            continue
        p = np.array([e.position for e in poses[c.candidate_id]])
        r = np.array([quat_to_matrix(e.quat) for e in poses[c.candidate_id]])
        if len(kept):
            close = (np.linalg.norm(pos - p, axis=2) < DUPLICATE_DISTANCE).all(axis=1)
            if close.any():
                # Relative rotation angle of each hand from the trace of R_k^T R.
                cos = (np.einsum("khij,hij->kh", rot[close], r) - 1.0) / 2.0
                if (np.arccos(np.clip(cos, -1.0, 1.0)) < DUPLICATE_ANGLE).all(axis=1).any():
                    continue
        kept.append(c.replace(stage=STAGE_RETAINED, score=scores[c.candidate_id]))
        pos = np.concatenate([pos, p[None]])
        rot = np.concatenate([rot, r[None]])
    return kept


def ranked_candidates(banks: Sequence[Bank], skill: str) -> List[Candidate]:
    """All candidates of ``skill`` in ``banks``, best rank score first (ties by id)."""
    cands = [c for b in banks if b.skill == skill for c in b.candidates]
    return sorted(cands, key=lambda c: (-c.score, c.candidate_id))


def funnel(candidates: Sequence[Candidate], retained: Sequence[Candidate]) -> Funnel:
    feasible = sum(c.stage >= STAGE_IK_FEASIBLE for c in candidates)
    return Funnel(generated=len(candidates), geometry_feasible=feasible, ik_feasible=feasible,
                  physics_validated=sum(c.validation.passed for c in candidates),
                  retained=len(retained))


def build_banks(candidates: Sequence[Candidate], anchor_ids: Sequence[str], asset_id: str,
                asset_uri: str, frame_id: str, skill: Skill, emb: Any, seed: int,
                timing: Tuple[Tuple[str, float], ...], wall_time: float,
                notes: Tuple[str, ...] = ()) -> List[Bank]:
    """One bank per anchor (in ``anchor_ids`` order), each with its own funnel."""
    by_anchor: Dict[str, List[Candidate]] = {a: [] for a in anchor_ids}
    for c in candidates:
        by_anchor.setdefault(c.anchor_id, []).append(c)
    ee_link, tcp_offset, _ = skill.ee_frame(emb)
    banks = []
    for anchor, group in by_anchor.items():
        kept = retain(group, skill)
        simulated = sum(c.validation.simulated for c in group)
        passed = sum(c.validation.passed for c in group)
        banks.append(Bank(
            bank_id=f"{asset_id[:8]}/{skill.name}/{anchor.split('/')[-1]}/{emb.name}/{seed}",
            asset_id=asset_id, asset_uri=asset_uri, anchor_id=anchor, skill=skill.name,
            embodiment=emb.name, ee_link=ee_link, frame_id=frame_id,
            tcp_offset=Pose(tuple(tcp_offset), (0.0, 0.0, 0.0, 1.0)), seed=seed,
            funnel=funnel(group, kept), timing=timing, wall_time=wall_time,
            candidates=tuple(kept), notes=notes,
            metrics=(("simulated", float(simulated)),
                     ("pass_rate", passed / simulated if simulated else 0.0),
                     ("physics_steps", float(sum(c.validation.metric("steps", 0.0)
                                                 for c in group if c.validation.simulated))))))
    return banks


def total_funnel(banks: Sequence[Bank]) -> Funnel:
    f = [b.funnel for b in banks]
    return Funnel(*(sum(getattr(x, k) for x in f) for k in Funnel.__dataclass_fields__))


def cluster_banks(banks: Sequence[Bank], approach_axis: Sequence[float],
                  augmented: Sequence[Candidate], symmetric_hand: bool = True) -> List[Bank]:
    """Cluster the retained candidates of one asset and skill across its banks.

    Sets every retained candidate's ``diversity.cluster_id`` (clusters at
    2 cm / 10 deg over the whole asset, see :mod:`aa_core.banks.diversity`;
    ``symmetric_hand`` as :attr:`aa_core.skills.skill.Skill.symmetric_hand`) and adds
    to each bank's metrics its own cluster count, the asset's, the asset's
    inter-cluster separation, and the augmented part of its funnel.
    """
    from aa_core.banks.diversity import assign_cluster_ids, diversity_report

    retained = [c for b in banks for c in b.candidates]
    axis = tuple(approach_axis)
    clustered = {c.candidate_id: c for c in assign_cluster_ids(retained, approach_axis=axis,
                                                               symmetric_hand=symmetric_hand)}
    report = diversity_report(retained, approach_axis=axis, symmetric_hand=symmetric_hand)
    aug_ids = {c.candidate_id for c in augmented}
    out = []
    for b in banks:
        cands = tuple(clustered[c.candidate_id] for c in b.candidates)
        mine = [c for c in augmented if c.anchor_id == b.anchor_id]
        extra = (
            ("clusters", float(len({c.diversity.cluster_id for c in cands}))),
            ("asset_clusters", float(report.clusters)),
            ("asset_separation_m", _finite(report.mean_inter_cluster_separation_m)),
            ("asset_separation_deg", _finite(report.mean_inter_cluster_separation_deg)),
            ("asset_approach_coverage", float(report.approach_coverage)),
            ("augmented_generated", float(len(mine))),
            ("augmented_feasible", float(sum(c.stage >= STAGE_IK_FEASIBLE for c in mine))),
            ("augmented_validated", float(sum(c.validation.passed for c in mine))),
            ("augmented_retained", float(sum(c.candidate_id in aug_ids for c in cands))),
        )
        out.append(dataclasses.replace(b, candidates=cands, metrics=b.metrics + extra))
    return out


def _finite(x: float) -> float:
    return float(x) if np.isfinite(x) else 0.0
