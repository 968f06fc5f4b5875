"""Figures the CLI prints: per-skill funnel, pass rate, retained annotations per minute."""
from __future__ import annotations

from typing import Dict, List

FUNNEL_KEYS = ("generated", "geometry_feasible", "ik_feasible", "physics_validated", "retained")


def skill_figures(banks) -> Dict[str, dict]:
    """Per skill: funnel sums over the asset's banks, pass rate and Ann./min."""
    out: Dict[str, dict] = {}
    for b in banks:
        s = out.setdefault(b.skill, {k: 0 for k in FUNNEL_KEYS} | {"wall_time": 0.0, "banks": 0})
        for k in FUNNEL_KEYS:
            s[k] += getattr(b.funnel, k)
        # Every bank of one request carries the request's wall time.
        s["wall_time"] = max(s["wall_time"], b.wall_time)
        s["banks"] += 1
    for s in out.values():
        s["pass_rate"] = s["physics_validated"] / s["geometry_feasible"] if s["geometry_feasible"] else 0.0
        s["retained_per_min"] = 60.0 * s["retained"] / s["wall_time"] if s["wall_time"] > 0 else 0.0
    return out


def grasp_records(banks) -> List[dict]:
    out = []
    for b in banks:
        for c in b.candidates:
            pose = c.params.ee_poses[0]
            metrics = {m.name: m.value for m in c.validation.metrics}
            out.append({
                "candidate_id": c.candidate_id, "bank_id": b.bank_id, "anchor_id": c.anchor_id,
                "affordance": c.affordance, "frame": b.header.frame_id, "link": b.ee_link,
                "position": [pose.position.x, pose.position.y, pose.position.z],
                "quat_xyzw": [pose.orientation.x, pose.orientation.y, pose.orientation.z,
                              pose.orientation.w],
                "width": c.params.widths[0] if len(c.params.widths) else None,
                "score": c.score, "validated": c.validation.passed,
                "lift": metrics.get("lift"), "slip": metrics.get("slip"),
            })
    return out


def format_table(asset: str, figures: Dict[str, dict]) -> str:
    head = (f"{'skill':<10} {'generated':>9} {'geom-feas':>9} {'validated':>9} {'retained':>8} "
            f"{'pass %':>7} {'ret/min':>8} {'time s':>7}")
    lines = [asset, head]
    for skill, s in figures.items():
        lines.append(f"{skill:<10} {s['generated']:>9} {s['geometry_feasible']:>9} "
                     f"{s['physics_validated']:>9} {s['retained']:>8} {100 * s['pass_rate']:>7.1f} "
                     f"{s['retained_per_min']:>8.0f} {s['wall_time']:>7.1f}")
    return "\n".join(lines)
