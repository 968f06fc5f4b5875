"""The paper's metrics over a batch of annotated assets.

Definitions (per skill, over the (asset, skill) pairs attempted):

- funnel: generated -> geometry-feasible -> IK/trajectory-feasible ->
  physics-validated -> retained, summed over pairs;
- Pass: physics-validated / generated candidates, summed over pairs (the
  paper's definition);
- sim-pass: physics-validated / simulated candidates (the simulated ones are
  the IK/trajectory-feasible ones): how often physics confirms what the
  geometry let through, not comparable with the paper's Pass;
- Ready: pairs with at least one retained candidate / pairs attempted (an
  asset whose annotation failed counts as attempted and not ready);
- Accept#/Ready: retained candidates per ready pair;
- Ann./min: retained candidates per minute of wall clock, from grounding and
  generation through serialization; for a batch, over the batch's wall clock;
- clusters: distinct grasps per ready pair at 2 cm / 10 deg (median over pairs);
- physics_steps: ``stepSimulation`` calls the pair's simulated candidates took.
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Dict, Optional, Sequence

FUNNEL = ("generated", "geometry_feasible", "ik_feasible", "physics_validated", "retained")


@dataclass(frozen=True)
class PairFigures:
    """One (asset, skill) attempt. ``clusters`` is None when not measured."""

    asset: str
    skill: str
    succeeded: bool
    generated: int = 0
    geometry_feasible: int = 0
    ik_feasible: int = 0
    physics_validated: int = 0
    retained: int = 0
    wall_time: float = 0.0
    clusters: Optional[int] = None
    physics_steps: float = 0.0


# the stage a pair's funnel emptied at, named for the bench (generated -> optimized -> validated -> banked)
STOPPED_AT = {"generated": "no proposal", "geometry_feasible": "geometry", "ik_feasible": "optimizer",
              "physics_validated": "validation", "retained": "bank"}


def stopped_at(pair: PairFigures) -> str:
    """Where an (asset, skill) attempt that retained nothing lost its last candidate; "" if it retained some."""
    if not pair.succeeded:
        return "request failed"
    for stage in FUNNEL:
        if getattr(pair, stage) == 0:
            return STOPPED_AT[stage]
    return ""


@dataclass(frozen=True)
class SkillRow:
    skill: str
    pairs: int
    ready_pairs: int
    generated: int
    geometry_feasible: int
    ik_feasible: int
    physics_validated: int
    retained: int
    pass_rate: float
    sim_pass_rate: float
    ready_rate: float
    accept_per_ready: float
    ann_per_min: float
    median_clusters: Optional[float]


def skill_rows(pairs: Sequence[PairFigures], wall_seconds: Optional[float] = None) -> Dict[str, SkillRow]:
    """Per-skill rows; ``wall_seconds`` is the batch wall clock (default: sum of the pairs')."""
    out: Dict[str, SkillRow] = {}
    for skill in dict.fromkeys(p.skill for p in pairs):
        group = [p for p in pairs if p.skill == skill]
        sums = {k: sum(getattr(p, k) for p in group) for k in FUNNEL}
        ready = [p for p in group if p.succeeded and p.retained > 0]
        wall = wall_seconds if wall_seconds is not None else sum(p.wall_time for p in group)
        clusters = [p.clusters for p in ready if p.clusters is not None]
        out[skill] = SkillRow(
            skill=skill, pairs=len(group), ready_pairs=len(ready), **sums,
            pass_rate=sums["physics_validated"] / sums["generated"] if sums["generated"] else 0.0,
            sim_pass_rate=sums["physics_validated"] / sums["ik_feasible"] if sums["ik_feasible"] else 0.0,
            ready_rate=len(ready) / len(group) if group else 0.0,
            accept_per_ready=sums["retained"] / len(ready) if ready else 0.0,
            ann_per_min=60.0 * sums["retained"] / wall if wall > 0 else 0.0,
            median_clusters=statistics.median(clusters) if clusters else None)
    return out


def format_rows(rows: Dict[str, SkillRow]) -> str:
    head = (f"{'skill':<9} {'pairs':>5} {'generated':>9} {'geom-feas':>9} {'validated':>9} "
            f"{'retained':>8} {'Pass %':>6} {'sim-pass %':>10} {'Ready %':>7} {'Acc/Ready':>9} {'Ann/min':>8} "
            f"{'clusters':>8}")
    lines = [head]
    for r in rows.values():
        clusters = f"{r.median_clusters:>8.0f}" if r.median_clusters is not None else f"{'-':>8}"
        lines.append(f"{r.skill:<9} {r.pairs:>5} {r.generated:>9} {r.geometry_feasible:>9} "
                     f"{r.physics_validated:>9} {r.retained:>8} {100 * r.pass_rate:>6.1f} "
                     f"{100 * r.sim_pass_rate:>10.1f} "
                     f"{100 * r.ready_rate:>7.1f} {r.accept_per_ready:>9.0f} {r.ann_per_min:>8.0f} "
                     f"{clusters}")
    return "\n".join(lines)
