"""Run parallel-jaw candidates through the floating-gripper lift tests."""
from __future__ import annotations

from typing import List, Sequence

from aa_core.bimanual_sim import BimanualGripperSim, BimanualTrial
from aa_core.floating_gripper import FloatingGripperSim, GraspTrial
from aa_core.schema import Candidate, STAGE_PHYSICS_VALIDATED, Validation


def validate_grasps(sim: FloatingGripperSim, candidates: Sequence[Candidate], validator: str,
                    embodiment: str, protocol: str) -> List[Candidate]:
    """Simulate each single-hand candidate; passed ones reach ``STAGE_PHYSICS_VALIDATED``."""
    out = []
    for c in candidates:
        pose = c.params.ee_poses[0]
        r = sim.run(GraspTrial(position=pose.position, quat=pose.quat, width=c.params.widths[0]))
        v = Validation(simulated=True, passed=r.passed, failure_reason=r.failure_reason,
                       validator=validator, embodiment=embodiment, protocol=protocol,
                       metrics=(("lift", r.lift), ("slip", r.slip), ("final_width", r.final_width),
                                ("steps", float(r.steps))))
        out.append(c.replace(validation=v,
                             stage=STAGE_PHYSICS_VALIDATED if r.passed else c.stage))
    return out


def validate_bimanual(sim: BimanualGripperSim, candidates: Sequence[Candidate], validator: str,
                      embodiment: str, protocol: str) -> List[Candidate]:
    """Lift each two-hand candidate with both floating hands."""
    out = []
    for c in candidates:
        r = sim.run(BimanualTrial.from_candidate(c))
        v = Validation(simulated=True, passed=r.passed, failure_reason=r.failure_reason,
                       validator=validator, embodiment=embodiment, protocol=f"bimanual_{protocol}",
                       metrics=(("lift", r.lift), ("slip", r.slip), ("tilt", r.tilt),
                                ("final_width_left", r.final_widths[0]),
                                ("final_width_right", r.final_widths[1]), ("steps", float(r.steps))))
        out.append(c.replace(validation=v,
                             stage=STAGE_PHYSICS_VALIDATED if r.passed else c.stage))
    return out
