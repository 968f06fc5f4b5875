"""Rollouts on the full arm: scene draws, retrieval, fallback, a full execution re-checked by physics."""
import dataclasses
import logging
import math
import pathlib
import sys

import numpy as np
import pybullet as p
import pytest

_REPO = pathlib.Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from aa_core.skills.grasp.generation import generate_grasp_candidates
from aa_core.embodiment import _arm_blocks, read_ros_params
from aa_core.errors import ConfigError
from aa_core.skills.grasp.protocol import FloatingGripperSim, GraspTrial
from aa_core.banks.ranking import ranked_candidates
from aa_core.rollout.episode import approach_side
from aa_core.skills.grasp.executor import EpisodeRunner
from aa_core.rollout.metrics import DropTracker, collection_metrics, vqa_pairs
from aa_core.rollout.types import Rollout, RolloutAttempt
from aa_core.schema import Bank, Funnel, Params, Pose
from aa_core.se3 import quat_to_matrix


@pytest.fixture(scope="module")
def runner(panda):
    r = EpisodeRunner(panda, logging.getLogger("test_rollout"))
    yield r
    r.close()


@pytest.fixture(scope="module")
def mug_grasps(mug, panda):
    """Mug grasps that lift in the floating-gripper validation, best geometric score first."""
    cands = generate_grasp_candidates(mug, panda, 150, 0, ["mug"] * len(mug.collision_parts))
    passed = []
    with FloatingGripperSim(panda) as sim:
        sim.set_object(mug)
        for c in cands:
            ee = c.params.ee_poses[0]
            if sim.run(GraspTrial(ee.position, ee.quat, c.params.widths[0]), robustness=False).passed:
                passed.append(c)
    assert len(passed) >= 10
    return sorted(passed, key=lambda c: -c.score)


def _unreachable(c):
    """The same candidate moved 3 m away: no arm reaches it."""
    ee = c.params.ee_poses[0]
    far = Pose((ee.position[0] + 3.0, ee.position[1], ee.position[2]), ee.quat)
    return c.replace(candidate_id="far-" + c.candidate_id, params=dataclasses.replace(c.params, ee_poses=(far,)))


def test_scene_draw_is_seeded_and_keeps_distractors_clear(runner, mug, panda):
    sc = panda.scene
    a, b = runner.draw_scene(mug, 7), runner.draw_scene(mug, 7)
    assert a == b
    assert runner.draw_scene(mug, 8) != a
    counts = set()
    for seed in range(30):
        s = runner.draw_scene(mug, seed)
        x, y = s.position[:2]
        assert sc.object_x[0] <= x <= sc.object_x[1] and sc.object_y[0] <= y <= sc.object_y[1]
        assert sc.mass_scale[0] <= s.mass_scale <= sc.mass_scale[1]
        counts.add(len(s.boxes))
        for box in s.boxes:
            # a distractor never lands on the object's footprint (mug radius ~6 cm)
            assert np.linalg.norm(np.array(box.position[:2]) - np.array([x, y])) > 0.06 + sc.distractor_clearance
    assert counts == set(range(sc.max_distractors + 1))


def test_full_rollout_succeeds_and_the_object_is_really_held(runner, mug, mug_grasps):
    r = runner.run(mug, mug_grasps, "bank", episode=0, seed=3)
    assert r.success, r.message
    assert r.attempts >= 1 and r.candidate_id in {c.candidate_id for c in mug_grasps}
    # the world is still in the state the verdict came from: the object is up in the hand
    obj_z = runner.world.object_pose()[0][2]
    assert obj_z - r.object_pose.position[2] >= runner.ex.success_height
    assert runner.world.finger_contacts() == 2
    # the recorded IK solution puts ee_link on the grasp asked for
    pos, _ = runner.model.fk(np.array(r.ik_solution))
    goal = np.array(r.grasp_pose.position)
    assert np.linalg.norm(pos - goal) < 1e-3
    # joint samples cover the episode at ~30 Hz, arm + finger columns
    assert len(r.joint_names) == 9 and all(len(q) == 9 for q in r.joint_positions)
    assert len(r.times) == len(r.joint_positions) and r.times[-1] > 1.0
    assert np.all(np.diff(r.times) > 0)
    assert r.approach_side in ("top", "front", "back", "left", "right")
    # commands and object poses at the same samples
    t, q, q_cmd = np.array(r.times), np.array(r.joint_positions), np.array(r.joint_commands)
    assert q_cmd.shape == q.shape and len(r.object_poses) == len(r.times)
    assert np.all(np.isfinite(q_cmd))
    # the arm tracks what it was commanded (position control, effort limited) once the scene has settled
    moving = t > runner.ex.settle_steps * runner.dt
    arm = len(runner.emb.arm.arm_joints)
    assert np.median(np.abs(q[moving, :arm] - q_cmd[moving, :arm])) < 0.005
    # ... while the mug stops the fingers short of the closed target they are commanded
    fingers = q_cmd[:, arm:]
    assert set(np.unique(fingers)) == {0.0, runner.emb.validation.finger_open}
    assert np.all(fingers[-1] == 0.0) and np.all(q[-1, arm:] > 0.002)
    # the object the robot was told about is the recorded one at the end of the settling
    (settled,) = np.flatnonzero(np.isclose(t, runner.ex.settle_steps * runner.dt))
    assert r.object_poses[settled] == r.object_pose
    # over the grasp (fingers commanded closed, to the end) the recorded object rises with the hand
    z = np.array([pose.position[2] for pose in r.object_poses])
    closed = np.all(fingers == 0.0, axis=1)
    first = len(closed) - np.argmin(closed[::-1])     # the closed run that ends the episode starts here
    assert not closed[first - 1] and closed[first:].all()
    assert z[-1] - z[first] >= runner.ex.success_height
    assert abs(z[-1] - obj_z) < 1e-3                  # the last sample is a few steps before the verdict


def test_same_seed_same_rollout(runner, mug, mug_grasps):
    a = runner.run(mug, mug_grasps, "bank", episode=1, seed=11)
    b = runner.run(mug, mug_grasps, "bank", episode=1, seed=11)
    assert a.success == b.success and a.attempt_log == b.attempt_log
    assert np.allclose(np.array(a.joint_positions), np.array(b.joint_positions))
    assert np.allclose(np.array(a.joint_commands), np.array(b.joint_commands))
    assert a.object_poses == b.object_poses


def test_fallback_skips_an_unreachable_first_candidate(runner, mug, mug_grasps):
    cands = [_unreachable(mug_grasps[0])] + mug_grasps
    r = runner.run(mug, cands, "bank", episode=0, seed=3)
    first = r.attempt_log[0]
    assert first.candidate_id.startswith("far-") and first.outcome == "ik_infeasible" and not first.executed
    assert r.success and r.considered >= 2


def test_fallback_after_a_failed_execution(runner, mug, mug_grasps, panda):
    # a grasp 3 cm above the mug executes (reachable, free) but closes on air
    c = mug_grasps[0]
    ee = c.params.ee_poses[0]
    above = dataclasses.replace(c.params, ee_poses=(Pose((ee.position[0], ee.position[1], 0.30), (1.0, 0.0, 0.0, 0.0)),))
    air = c.replace(candidate_id="air", params=above)
    r = runner.run(mug, [air] + mug_grasps, "bank", episode=0, seed=3)
    assert r.attempt_log[0].candidate_id == "air"
    assert r.attempt_log[0].executed and r.attempt_log[0].outcome == "failed"
    assert r.attempt_log[0].detail == "no_contact_after_close"
    assert r.success and r.attempts >= 2 and not r.first_attempt_succeeded


def test_exhausted_bank_is_a_clear_failure(runner, mug, mug_grasps):
    r = runner.run(mug, [_unreachable(c) for c in mug_grasps[:3]], "bank", episode=0, seed=3)
    assert not r.success and r.attempts == 0 and 1 <= r.considered <= 3
    assert "no feasible candidate" in r.message
    assert all(a.outcome == "ik_infeasible" for a in r.attempt_log)
    assert r.candidate_id == "" and r.ik_solution == ()


def test_retrieval_cuts_hands_that_would_be_in_the_table(runner):
    down = np.array([1.0, 0.0, 0.0, 0.0])          # ee_link z (approach) pointing down
    tcp = runner.emb.gripper.tcp_offset[2]
    pos = np.array([[0.5, 0.0, tcp + 0.02],         # fingertips 2 cm above the table
                    [0.5, 0.0, tcp - 0.03],         # fingertips 3 cm into it
                    [0.5, 0.0, 0.30]])
    up = np.array([0.0, 0.0, 0.0, 1.0])             # approach from below: the pre-grasp is under the table
    quats = np.stack([down, down, up])
    pos[2, 2] = 0.05
    assert runner.clear_of_table(pos, quats).tolist() == [True, False, False]


def test_dropped_candidates_are_not_tried(runner, mug, mug_grasps):
    r0 = runner.run(mug, mug_grasps, "bank", episode=0, seed=3)
    r1 = runner.run(mug, mug_grasps, "bank", episode=0, seed=3, dropped={r0.candidate_id})
    assert r0.candidate_id not in {a.candidate_id for a in r1.attempt_log}


def test_baseline_samples_top_down_grasps_over_the_object(runner, mug):
    rng = np.random.default_rng(0)
    pose = (np.array([0.5, 0.1, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    cands = runner.baseline_candidates(mug, pose, rng, 50)
    lo, hi = mug.bounds + pose[0]
    tcp = np.asarray(runner.emb.gripper.tcp_offset)
    for c in cands:
        ee = c.params.ee_poses[0]
        r = quat_to_matrix(ee.quat)
        approach = r @ runner.approach_axis
        assert approach[2] < -math.cos(math.radians(15.0)) - 1e-9
        centre = np.asarray(ee.position) + r @ tcp
        assert np.all(centre[:2] >= lo[:2]) and np.all(centre[:2] <= hi[:2])
        assert hi[2] - 0.03 - 1e-9 <= centre[2] <= hi[2] + 1e-9
    r = runner.run(mug, [], "baseline", episode=0, seed=3)
    assert r.policy == "baseline" and r.considered >= 1
    assert all(a.candidate_id.startswith("baseline-") for a in r.attempt_log)


def test_unknown_policy_raises(runner, mug):
    with pytest.raises(ConfigError, match="policy"):
        runner.run(mug, [], "greedy", 0, 0)


def test_ranked_candidates_merge_banks_best_first(mug_grasps):
    def bank(i, cands, skill="grasp"):
        return Bank(f"b{i}", "a", "u", f"anchor{i}", skill, "franka_panda", "panda_hand", "a", Pose(), 0,
                    Funnel(), (), 0.0, tuple(cands))

    a, b = mug_grasps[:4], mug_grasps[4:8]
    merged = ranked_candidates([bank(0, b), bank(1, a), bank(2, mug_grasps[8:], "bi_grasp")], "grasp")
    assert [c.score for c in merged] == sorted((c.score for c in a + b), reverse=True)
    assert len(merged) == 8


def test_approach_side_words():
    assert approach_side((0.0, 0.0, -1.0)) == "top"
    assert approach_side((1.0, 0.0, 0.0)) == "front"     # hand between robot and object
    assert approach_side((-1.0, 0.0, 0.0)) == "back"
    assert approach_side((0.0, -1.0, 0.0)) == "left"
    assert approach_side((0.0, 1.0, 0.0)) == "right"


def _rollout(success, outcomes, policy="bank", cid="c"):
    log = tuple(RolloutAttempt(f"{cid}{i}", "anchor", o, executed=o in ("succeeded", "failed"))
                for i, o in enumerate(outcomes))
    executed = [a for a in log if a.executed]
    return Rollout("a", "u", "mug", "grasp", "franka_panda", policy, 0, 0, success, len(executed), len(log),
                   candidate_id=executed[-1].candidate_id if executed else "", anchor_id="anchor" if executed else "",
                   approach_side="top" if executed else "", attempt_log=log)


def test_collection_metrics_from_hand_made_rollouts():
    rs = [_rollout(True, ["succeeded"]),
          _rollout(True, ["ik_infeasible", "failed", "succeeded"]),
          _rollout(False, ["failed", "failed"]),
          _rollout(False, ["ik_infeasible"])]
    m = collection_metrics(rs, wall_time=36.0)
    assert m["episodes"] == 4 and m["successes"] == 2 and m["executable_episodes"] == 3
    assert m["exec_first"] == pytest.approx(1 / 3)
    assert m["exec_fallback"] == pytest.approx(2 / 3)
    assert m["data_success"] == pytest.approx(0.5)
    assert m["attempts_per_success"] == pytest.approx((1 + 2 + 2) / 2)
    assert m["traj_per_hour"] == pytest.approx(200.0)
    assert math.isnan(collection_metrics([_rollout(False, ["ik_infeasible"])], 1.0)["attempts_per_success"])


def test_drop_tracker_drops_repeat_failures_only():
    t = DropTracker(2)
    assert t.record(_rollout(False, ["failed", "ik_infeasible"], cid="x")) == []
    assert t.record(_rollout(False, ["failed", "ik_infeasible"], cid="x")) == ["x0"]
    assert t.dropped == {"x0"}          # x1 was only ever infeasible
    t2 = DropTracker(1)
    t2.record(_rollout(True, ["succeeded"], cid="y"))
    assert t2.record(_rollout(False, ["failed"], cid="y")) == []   # it has worked before


def test_vqa_pairs_name_object_part_side_and_outcome():
    qa = vqa_pairs(_rollout(True, ["succeeded"]), {"anchor": "handle"})
    kinds = {q["question_type"]: q["answer"] for q in qa}
    assert kinds == {"object": "mug", "part": "handle", "approach_side": "top", "success": "yes"}
    qa = vqa_pairs(_rollout(False, ["ik_infeasible"]), {})
    assert {q["question_type"] for q in qa} == {"object", "success"}


def test_arm_blocks_come_together(panda):
    params = read_ros_params(pathlib.Path(panda.source))
    assert set(_arm_blocks(params, pathlib.Path(panda.source))) == {"arm", "execution", "scene"}
    partial = {k: v for k, v in params.items() if k != "scene"}
    with pytest.raises(ConfigError, match="come together"):
        _arm_blocks(partial, pathlib.Path("x.yaml"))
    bad = dict(params, arm=dict(params["arm"], home=[0.0] * 6))
    with pytest.raises(ConfigError, match="home"):
        _arm_blocks(bad, pathlib.Path("x.yaml"))
    bad = dict(params, execution=dict(params["execution"], success_height=1.0))
    with pytest.raises(ConfigError, match="success_height"):
        _arm_blocks(bad, pathlib.Path("x.yaml"))
