"""Navigation rollouts: the Fetch drives to bank poses in PyBullet with dynamics and reaches their targets.

The scene is :func:`aa_testing.two_rooms_asset` (two rooms through a doorway: a table and a cabinet in the
first, a shelf in the second); the bank is what the skill's own stages retain on it.
"""
import dataclasses
import logging

import numpy as np
import pytest

from aa_core.banks.ranking import retain
from aa_core.embodiment import load_embodiment
from aa_core.errors import ConfigError
from aa_core.grounding.scene import scene_anchors
from aa_core.rollout.metrics import vqa_pairs
from aa_core.schema import STAGE_IK_FEASIBLE
from aa_core.skills import REGISTRY
from aa_core.skills.navigation.executor import VIRTUAL_JOINTS, EpisodeRunner
from aa_core.skills.navigation.generation import goal_of, yaw_pose
from aa_core.skills.navigation.validation import NavSkillWorld
from aa_testing import two_rooms_asset

LOG = logging.getLogger("test_nav_rollout")
NAV = REGISTRY["navigation"]


@pytest.fixture(scope="module")
def view():
    return NAV.configure(load_embodiment("fetch"))


@pytest.fixture(scope="module")
def scene():
    return two_rooms_asset(True)


@pytest.fixture(scope="module")
def bank(scene, view):
    ids = [a.anchor_id for a in scene_anchors(scene) if a.kind == "scene_object"]
    generated = NAV.generate(scene, view, 60, 0, type("Labels", (), {"anchor_ids": ids})(), LOG)
    optimized = [c for c in NAV.optimize(generated, scene, view, None, LOG) if c.stage >= STAGE_IK_FEASIBLE]
    world = NavSkillWorld(view, LOG)
    try:
        world.set_object(scene)
        validated = NAV.validate(world, optimized, "test", view)
    finally:
        world.close()
    kept = retain(validated, NAV)
    assert len({c.anchor_id for c in kept}) == 3, "every object of the scene should have retained poses"
    return kept


@pytest.fixture(scope="module")
def runner(view):
    r = EpisodeRunner(view, LOG)
    yield r
    r.close()


def _base_path(rollout):
    cols = [rollout.joint_names.index(j) for j in VIRTUAL_JOINTS]
    return np.asarray(rollout.joint_positions)[:, cols]


def test_bank_episodes_drive_to_a_pose_and_reach_its_target_without_touching_the_scene(runner, scene, bank):
    by_id = {c.candidate_id: c for c in bank}
    for seed in (0, 1, 2):
        r = runner.run(scene, bank, "bank", seed, seed)
        assert r.success, r.message
        assert r.attempts == 1 and r.attempt_log[-1].outcome == "succeeded"
        c = by_id[r.candidate_id]
        # the recorded base (its virtual joints) went from the drawn start to the pose it was asked for
        path = _base_path(r)
        start = np.array([dict(r.randomization)[k] for k in ("start_x", "start_y")])
        assert np.linalg.norm(path[0, :2] - start) < 1e-6
        assert np.linalg.norm(path[-1, :2] - goal_of(c)[:2]) <= 0.10
        assert np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum() > 1.0   # it drove somewhere
        # and the arm moved to the candidate's target point
        assert np.allclose(r.grasp_pose.position, c.target.points[2])
        assert r.times == tuple(sorted(r.times)) and len(r.joint_commands) == len(r.joint_positions)
    pairs = vqa_pairs(r, {})
    assert {q["question_type"] for q in pairs} == {"object", "target_point", "approach_side", "success"}


def test_the_same_seed_gives_the_same_episode(runner, scene, bank):
    a, b = (runner.run(scene, bank, "bank", 0, 7) for _ in range(2))
    assert (a.success, a.candidate_id, a.randomization) == (b.success, b.candidate_id, b.randomization)
    assert np.allclose(a.joint_positions, b.joint_positions)


def test_a_pose_too_far_from_its_target_fails_on_the_arm_and_the_next_one_is_tried(runner, scene, bank, view):
    from aa_core.skills.navigation.generation import scene_of
    from aa_core.skills.navigation.planning import connected

    # a retained pose moved back from its target along the face's normal, onto free floor the base can drive to
    _, _, cmap = scene_of(scene, view)

    def spots():
        for c in bank:
            gx, gy, gyaw = goal_of(c)
            n = np.asarray(c.target.normals[0], float)[:2]
            for d in np.arange(1.4, 2.6, 0.1):
                xy = np.array([gx, gy]) + d * n
                if cmap.free(xy) and connected(cmap, xy, [gx, gy]):
                    yield c, xy, gyaw

    first, spot, gyaw = next(spots())
    far = first.replace(candidate_id="far", params=dataclasses.replace(first.params,
                                                                       ee_poses=(yaw_pose(*spot, gyaw),)))
    others = [c for c in bank if c.anchor_id == first.anchor_id and c.candidate_id != first.candidate_id]
    r = runner.run(scene, [far] + others, "bank", 0, 3)
    log = {a.candidate_id: a for a in r.attempt_log}
    assert log["far"].outcome == "failed" and "no IK" in log["far"].detail, log["far"]
    assert r.success and r.candidate_id != "far" and r.attempts == 2


def test_the_baseline_gets_the_same_task_and_stands_where_it_finds_free_floor(runner, scene, bank):
    bank_run = runner.run(scene, bank, "bank", 0, 1)
    base = runner.run(scene, bank, "baseline", 0, 1)
    assert base.randomization == bank_run.randomization
    assert all(a.candidate_id.startswith("baseline-") for a in base.attempt_log)
    assert base.attempts >= 1


def test_a_base_without_an_arm_cannot_run_rollouts():
    husky = NAV.configure(load_embodiment("husky"))
    with pytest.raises(ConfigError, match="no arm"):
        EpisodeRunner(husky, LOG)
