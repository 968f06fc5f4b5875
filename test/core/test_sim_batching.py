"""Lock-step driver, and (opt-in, slow) batched vs one-at-a-time validation of mug candidates.

The slow test reproduces the agreement figures quoted in
``FloatingGripperSim.run_many``: ``AA_SLOW_TESTS=1 pytest test/core/test_sim_batching.py``
(about 3 minutes on one core).
"""
import os
import pathlib
import sys

import numpy as np
import pybullet as p
import pytest

_REPO = pathlib.Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from aa_core.errors import SimulationError
from aa_core.sim_batching import StepSettings, WorldSettings, run_lockstep


@pytest.fixture()
def world():
    cid = p.connect(p.DIRECT)
    yield WorldSettings(cid)
    p.disconnect(physicsClientId=cid)


def _job(n, settings, log, name):
    for k in range(n):
        log.append((name, k))
        yield settings
    return f"{name} done after {n}"


def test_jobs_step_together_and_return_in_order(world):
    log, finished = [], []
    s = StepSettings((0.0, 0.0, -9.81))
    jobs = [_job(3, s, log, "a"), _job(0, s, log, "b"), _job(5, s, log, "c")]
    results, rounds = run_lockstep(world, jobs, on_done=finished.append)
    assert results == ["a done after 3", "b done after 0", "c done after 5"]
    assert rounds == 5                      # the longest job, not the sum
    assert finished == [1, 0, 2]            # b before any step, a after round 3
    assert log[:2] == [("a", 0), ("c", 0)]  # every job sets up before each shared step
    gravity = p.getPhysicsEngineParameters(physicsClientId=world.cid)["gravityAccelerationZ"]
    assert gravity == pytest.approx(-9.81)


def test_settings_are_sent_when_they_change(world):
    def job():
        yield StepSettings((0.0, 0.0, 0.0), 1)
        yield StepSettings((0.0, 0.0, -1.0), 3)
        return None

    run_lockstep(world, [job()])
    params = p.getPhysicsEngineParameters(physicsClientId=world.cid)
    assert params["gravityAccelerationZ"] == pytest.approx(-1.0)
    assert params["numNonContactInnerIterations"] == 3
    assert world.value == StepSettings((0.0, 0.0, -1.0), 3)


def test_jobs_that_disagree_are_refused(world):
    jobs = [_job(2, StepSettings((0.0, 0.0, 0.0)), [], "a"), _job(2, StepSettings((0.0, 0.0, -9.81)), [], "b")]
    with pytest.raises(SimulationError):
        run_lockstep(world, jobs)


@pytest.mark.skipif(not os.environ.get("AA_SLOW_TESTS"), reason="slow: set AA_SLOW_TESTS=1")
def test_run_many_agrees_with_run_on_mug_candidates(mug, panda):
    from aa_core.antipodal_grasps import generate_grasp_candidates
    from aa_core.floating_gripper import FloatingGripperSim, GraspTrial
    from aa_core.grasp_template import optimize_grasps
    from aa_core.gripper_collision import GripperCollisionChecker, load_gripper_model
    from aa_core.schema import STAGE_IK_FEASIBLE

    ids = ["a"] * len(mug.collision_parts)
    cands = generate_grasp_candidates(mug, panda, 4000, 0, ids)
    model = load_gripper_model(panda)
    checker = GripperCollisionChecker(model, mug.collision_parts, panda.validation.finger_open)
    feasible = [c for c in optimize_grasps(cands, panda, model, checker) if c.stage >= STAGE_IK_FEASIBLE]
    pick = np.random.default_rng(0).choice(len(feasible), min(200, len(feasible)), replace=False)
    trials = [GraspTrial(feasible[i].params.ee_poses[0].position, feasible[i].params.ee_poses[0].quat,
                         feasible[i].params.widths[0], seed=int(i)) for i in pick]
    with FloatingGripperSim(panda, parallel=8) as sim:
        sim.set_object(mug)
        one = [sim.run(t) for t in trials]
        many = sim.run_many(trials)
    n = len(trials)
    lift = sum((a.passed, a.failure_reason) == (b.passed, b.failure_reason) for a, b in zip(one, many)) / n
    robust = sum(a.robust == b.robust for a, b in zip(one, many)) / n
    assert lift >= 0.98, lift
    # The robust verdict of a mug-handle grasp is chaotic: moving the grasp by
    # 1 um flips ~8% of them, so batching (which changes rounding) cannot do better.
    assert robust >= 0.85, robust
    assert abs(sum(a.robust for a in one) - sum(b.robust for b in many)) <= 0.05 * n
