"""The Franka Panda opening scene-synthesizer furniture along bank trajectories (aa_core.skills.articulation.executor)."""
import logging

import numpy as np
import pytest

from aa_core.assets.loading import load_asset
from aa_core.assets.procedural import export
from aa_core.embodiment import load_embodiment
from aa_core.rollout.metrics import vqa_pairs
from aa_core.schema import STAGE_IK_FEASIBLE
from aa_core.skills import get
from aa_core.skills.articulation.executor import EpisodeRunner

LOG = logging.getLogger("test_articulation_rollout")


@pytest.fixture(scope="module")
def view():
    return get("articulation").configure(load_embodiment("franka_panda"))


@pytest.fixture(scope="module")
def cabinet(tmp_path_factory):
    return load_asset(str(export("cabinet", 0, tmp_path_factory.mktemp("cabinet"))))


@pytest.fixture(scope="module")
def bank(view, cabinet):
    """The validated candidates of the cabinet, ranked as a bank ranks them."""
    skill = get("articulation")
    out = skill.optimize(skill.generate(cabinet, view, 120, 0, None, LOG), cabinet, view,
                         skill.optimizer_model(view), LOG)
    world = skill.world(view, LOG)
    try:
        world.set_object(cabinet)
        passed = [c for c in skill.validate(world, [c for c in out if c.stage >= STAGE_IK_FEASIBLE], "v", view)
                  if c.validation.passed]
    finally:
        world.close()
    return sorted((c.replace(score=skill.rank_score(c)) for c in passed), key=lambda c: (-c.score, c.candidate_id))


@pytest.fixture(scope="module")
def runner(view):
    r = EpisodeRunner(view, LOG)
    yield r
    r.close()


def test_the_arm_opens_the_drawer_and_the_door_by_their_handles(runner, cabinet, bank):
    seen = set()
    for seed in range(6):
        r = runner.run(cabinet, bank, "bank", seed, seed)
        joint = next(j for j in cabinet.joints if j.name == r.part_joint)
        if not r.attempts:
            continue   # the drawn placement left no candidate in reach: allowed, not the point here
        seen.add(joint.type)
        assert r.success, r.message
        executed = [a for a in r.attempt_log if a.executed]
        assert executed[-1].outcome == "succeeded" and r.candidate_id == executed[-1].candidate_id
        c = next(c for c in bank if c.candidate_id == r.candidate_id)
        assert c.sub_skill == "open_by_handle" and c.params.joint_names == (joint.name,)
        # the part really moved in the simulation: the recorded joint went 95 % of the way to q*
        start, goal = dict(r.randomization)["q_start"], dict(r.randomization)["q_goal"]
        assert r.part_positions[0] == pytest.approx(start, abs=1e-3)
        assert (r.part_positions[-1] - start) / (goal - start) >= 0.95
        assert len(r.part_positions) == len(r.times) == len(r.joint_positions)
    assert seen == {"prismatic", "revolute"}


def test_the_same_seed_gives_the_same_episode(runner, cabinet, bank):
    a, b = (runner.run(cabinet, bank, "bank", 0, 3) for _ in range(2))
    assert a.randomization == b.randomization and a.candidate_id == b.candidate_id
    np.testing.assert_allclose(a.part_positions, b.part_positions, atol=1e-6)


def test_the_baseline_pulls_straight_and_rarely_opens_a_door(runner, cabinet, bank):
    runs = [runner.run(cabinet, [], "baseline", seed, seed) for seed in range(4)]
    for r in runs:
        assert all(a.candidate_id.startswith("baseline-") for a in r.attempt_log)
    banked = [runner.run(cabinet, bank, "bank", seed, seed) for seed in range(4)]
    # same scenes: the same part at the same place for both policies
    assert [r.randomization for r in runs] == [r.randomization for r in banked]
    assert sum(r.success for r in banked) > sum(r.success for r in runs)


def test_vqa_asks_which_part_moves_how_and_where_it_is_held(runner, cabinet, bank):
    r = runner.run(cabinet, bank, "bank", 0, 1)
    qa = {q["question_type"]: q["answer"] for q in vqa_pairs(r, {}, cabinet.joints)}
    joint = next(j for j in cabinet.joints if j.name == r.part_joint)
    assert qa["part"] == joint.child
    assert qa["motion"].startswith("it turns about a hinge" if joint.type == "revolute" else "it slides along")
    assert qa["success"] == ("yes" if r.success else "no")
    if r.candidate_id:
        assert qa["contact"] == "at its handle"
