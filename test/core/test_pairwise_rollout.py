"""The Franka Panda inserting a peg and hanging a ring along validated pairwise candidates
(aa_core.skills.pairwise.executor): pick by the candidate's holding grasp, carry, follow the path, release, and
the skill's own judge on what the simulation measured."""
import dataclasses
import logging
import math

import numpy as np
import pytest

from aa_core.assets import pairwise_kinds as pk
from aa_core.assets.loading import load_asset
from aa_core.errors import ConfigError
from aa_core.se3 import pose_matrix, rotation_about, transform
from aa_core.skills import get
from aa_core.skills.hanging.validation import loop_on_support
from aa_core.skills.insertion.validation import tip_depth
from aa_core.skills.pairwise.candidates import grasp_in_object, matrix_of, pose_of, table_takeable, value
from aa_core.skills.pairwise.executor import EpisodeRunner
from aa_testing import retained_grasps, run_pair_stages, skill_view

LOG = logging.getLogger("test_pairwise_rollout")
# the insertion judge's reasons (aa_core.skills.insertion.validation) and the trial's own failures
INSERTION_FAILURES = {"not_inserted", "penetration", "fell_through", "came_out", "misaligned_after_release",
                      "dropped_in_transit"}


def _bank(skill, active, partner, grasps):
    """The validated candidates of ``skill`` for the pair, ranked as a bank ranks them."""
    _, _, validated = run_pair_stages(skill, active, partner, grasps, 48, 24, log=LOG)
    passed = [c.replace(score=skill.rank_score(c)) for c in validated if c.validation.passed]
    return sorted(passed, key=lambda c: (-c.score, c.candidate_id))


@pytest.fixture(scope="module")
def peg_hole(tmp_path_factory):
    truth = pk.peg_hole("round", 0.003, tmp_path_factory.mktemp("peg_hole"), seed=0)
    return load_asset(str(truth.peg_urdf)), load_asset(str(truth.hole_urdf))


@pytest.fixture(scope="module")
def ring_hook(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ring_hook")
    return load_asset(str(pk.ring(folder, seed=0).urdf)), load_asset(str(pk.hook(folder, seed=0).urdf))


@pytest.fixture(scope="module")
def inserter():
    r = EpisodeRunner(skill_view("insertion"), LOG)
    yield r
    r.close()


@pytest.fixture(scope="module")
def hanger():
    r = EpisodeRunner(skill_view("hanging"), LOG)
    yield r
    r.close()


@pytest.fixture(scope="module")
def insertion_bank(peg_hole):
    peg, hole = peg_hole
    bank = _bank(get("insertion"), peg, hole, retained_grasps(peg, keep=40))
    assert len(bank) >= 4
    return bank


@pytest.fixture(scope="module")
def hanging_bank(ring_hook):
    ring, hook = ring_hook
    bank = _bank(get("hanging"), ring, hook, retained_grasps(ring, budget=300, keep=200))
    assert bank
    return bank


def test_the_generators_know_which_grasps_the_arm_can_take_from_the_table(hanger, ring_hook, hanging_bank):
    """The ring's grasps from below (by the handle, fingers up) hang it on the floating hand but no resting
    face lets the arm take it so: the generators' test (table_takeable) is the executor's, and the bank holds
    the ring by takeable grasps."""
    ring, _ = ring_hook
    grasps = retained_grasps(ring, budget=300, keep=200)
    takeable = table_takeable(ring, skill_view("hanging"))
    verdicts = [bool(hanger.resting_faces(ring, matrix_of(g.params.ee_poses[0]))) for g in grasps]
    assert [takeable(g) for g in grasps] == verdicts
    assert 0 < sum(verdicts) < len(grasps)
    assert any(hanger.resting_faces(ring, grasp_in_object(c)) for c in hanging_bank)


def test_candidates_no_resting_face_serves_are_cut_before_the_fallback_counts(hanger, ring_hook, hanging_bank):
    ring, hook = ring_hook
    blocked = [c for c in hanging_bank if not hanger.resting_faces(ring, grasp_in_object(c))]
    takeable = [c for c in hanging_bank if hanger.resting_faces(ring, grasp_in_object(c))]
    assert blocked and takeable
    r = hanger.run(ring, blocked + takeable[:1], "bank", 0, 0, partner=hook)
    assert r.considered == 1 and [a.candidate_id for a in r.attempt_log] == [takeable[0].candidate_id]
    r = hanger.run(ring, blocked, "bank", 0, 0, partner=hook)
    assert (r.considered, r.attempts, r.success) == (0, 0, False)
    assert f"{len(blocked)} more hold the object by a grasp no resting face" in r.message


def _in_passive(runner, active, partner, r, pose):
    """(4, 4) a recorded world pose of the active object in the passive frame of ``r``'s scene."""
    scene = runner.draw_pair_scene(active, partner, r.seed)
    assert dict(scene.parameters) == dict(r.randomization)
    return np.linalg.inv(scene.passive) @ pose_matrix(pose.position, pose.quat)


def _tilted(c, degrees):
    """``c`` with its whole path turned by ``degrees`` about a horizontal axis through the hole's entry: the
    peg comes in askew and ends inside the block's wall."""
    pivot = np.asarray(c.target.points[0], float)
    rot = rotation_about([1.0, 0.0, 0.0], math.radians(degrees))
    t = transform(rot, pivot - rot @ pivot)

    def turned(pose):
        return pose_of(t @ matrix_of(pose))

    return c.replace(candidate_id="tilted-" + c.candidate_id,
                     target=dataclasses.replace(c.target, frame=turned(c.target.frame)),
                     params=dataclasses.replace(c.params, ee_poses=tuple(turned(p) for p in c.params.ee_poses)),
                     trajectory=tuple(dataclasses.replace(w, ee_poses=tuple(turned(p) for p in w.ee_poses))
                                      for w in c.trajectory))


def test_the_arm_inserts_the_peg_as_deep_as_the_skill_asks(inserter, peg_hole, insertion_bank):
    peg, hole = peg_hole
    view = skill_view("insertion")
    for seed in (0, 1):
        r = inserter.run(peg, insertion_bank, "bank", seed, seed, partner=hole)
        assert r.success, r.message
        executed = [a for a in r.attempt_log if a.executed]
        assert executed[-1].outcome == "succeeded" and executed[-1].candidate_id == r.candidate_id
        c = next(c for c in insertion_bank if c.candidate_id == r.candidate_id)
        # the recorded motion: the peg rested on the table, then ends in the hole, released
        start, end = (_in_passive(inserter, peg, hole, r, r.object_poses[k]) for k in (0, -1))
        assert float(np.linalg.norm(start[:2, 3])) > 0.1
        assert tip_depth(end, c) >= value(c, "depth") - view.trial.depth_tolerance - view.trial.drop_tolerance
        assert len(r.object_poses) == len(r.times) == len(r.joint_positions) == len(r.joint_commands)
        # the fingers were open at the end: the peg stays in the hole on its own
        assert min(r.joint_commands[-1][-2:]) == pytest.approx(view.trial.finger_open)


def test_the_arm_hangs_the_ring_on_the_hook(hanger, ring_hook, hanging_bank):
    ring, hook = ring_hook
    view = skill_view("hanging")
    for seed in (0, 1):
        r = hanger.run(ring, hanging_bank, "bank", seed, seed, partner=hook)
        assert r.success, r.message
        c = next(c for c in hanging_bank if c.candidate_id == r.candidate_id)
        along, across = loop_on_support(_in_passive(hanger, ring, hook, r, r.object_poses[-1]), c)
        assert along <= value(c, "free_to_tip") and across <= value(c, "r_active") + view.trial.drop_tolerance
        # it hangs in the air, on the hook: nowhere near the table
        assert r.object_poses[-1].position[2] > 0.3


def test_a_path_that_cannot_work_fails_and_the_next_candidate_goes_in(inserter, peg_hole, insertion_bank):
    peg, hole = peg_hole
    good = insertion_bank[0]
    bad = _tilted(good, 20.0)
    r = inserter.run(peg, [bad, good], "bank", 2, 2, partner=hole)
    assert [a.candidate_id for a in r.attempt_log] == [bad.candidate_id, good.candidate_id]
    first, second = r.attempt_log
    assert first.executed and first.outcome == "failed"
    assert first.detail.split(" ", 1)[0] in INSERTION_FAILURES
    assert second.outcome == "succeeded" and r.success and r.attempts == 2 and r.candidate_id == good.candidate_id


def test_the_same_seed_gives_the_same_episode(inserter, peg_hole, insertion_bank):
    peg, hole = peg_hole
    a, b = (inserter.run(peg, insertion_bank, "bank", 0, 3, partner=hole) for _ in range(2))
    assert (a.success, a.candidate_id, a.attempt_log, a.randomization) == (b.success, b.candidate_id, b.attempt_log,
                                                                            b.randomization)
    np.testing.assert_allclose(a.joint_commands, b.joint_commands, atol=1e-9)
    np.testing.assert_allclose([p.position for p in a.object_poses], [p.position for p in b.object_poses], atol=1e-9)


def test_scenes_put_the_block_on_the_table_and_the_hook_above_it(inserter, hanger, peg_hole, ring_hook):
    peg, hole = peg_hole
    ring, hook = ring_hook
    for seed in range(5):
        block = inserter.draw_pair_scene(peg, hole, seed)
        v = np.vstack([np.asarray(p.vertices) for p in hole.collision_parts])
        assert (v @ block.passive[:3, :3].T + block.passive[:3, 3])[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        wall = hanger.draw_pair_scene(ring, hook, seed)
        # a wall hook's floor is its frame's z = 0, as in its validation world; its rod points back at the robot
        assert wall.passive[2, 3] == 0.0
        point, axis = hanger._task_frame(hook)
        rod = wall.passive[:3, :3] @ axis
        where = wall.passive[:3, :3] @ point + wall.passive[:3, 3]
        to_base = -where[:2] / np.linalg.norm(where[:2])
        assert np.dot(rod[:2] / np.linalg.norm(rod[:2]), to_base) > math.cos(math.radians(35.0))
        # the two objects on opposite sides of the robot's centre line
        assert np.sign(dict(block.parameters)["object_y"]) != np.sign(dict(block.parameters)["passive_y"])
    a, b = inserter.draw_pair_scene(peg, hole, 3), inserter.draw_pair_scene(peg, hole, 3)
    assert a.parameters == b.parameters and np.array_equal(a.passive, b.passive)


def test_a_pairwise_rollout_needs_its_partner_and_has_no_baseline(inserter, peg_hole, insertion_bank):
    peg, hole = peg_hole
    with pytest.raises(ConfigError, match="partner"):
        inserter.run(peg, insertion_bank, "bank", 0, 0)
    with pytest.raises(ConfigError, match="baseline"):
        inserter.run(peg, [], "baseline", 0, 0, partner=hole)
    with pytest.raises(ConfigError, match="cannot run"):
        inserter.run(peg, [insertion_bank[0].replace(skill="hanging")], "bank", 0, 0, partner=hole)


def test_the_rollout_node_finds_the_partner_its_banks_name():
    """A pairwise bag holds two annotations (the active asset's first) and banks whose note names the partner
    (aa_candidate_node.node.partner_note writes it; written out here, since this file runs without ROS)."""
    import types

    from aa_rollout_node.collection import annotation_of, partner_of

    note = ("partner (passive object): hole, block, /data/pairs/hole.urdf, asset_id bc1fe5efca4f1e42; "
            "poses are in its frame asset/hole")
    banks = [types.SimpleNamespace(notes=("seed 0", note)), types.SimpleNamespace(notes=(note,))]
    peg = types.SimpleNamespace(asset_id="7c75dfb8f5104b53", asset_uri="/data/pairs/peg.urdf")
    hole = types.SimpleNamespace(asset_id="bc1fe5efca4f1e42", asset_uri="/data/pairs/hole.urdf")
    assert annotation_of([peg, hole], "7c75dfb8f5104b53") is peg
    assert annotation_of([peg, hole], "0000") is None
    ref = partner_of(banks, [peg, hole])
    assert (ref.asset_id, ref.uri, ref.frame_id) == ("bc1fe5efca4f1e42", "/data/pairs/hole.urdf", "asset/hole")
    # without its annotation the URI comes from the note, a comma in the name notwithstanding
    assert partner_of(banks).uri == "/data/pairs/hole.urdf"
    assert partner_of([types.SimpleNamespace(notes=("seed 0",))]) is None
    other = note.replace("bc1fe5efca4f1e42", "0123456789abcdef")
    with pytest.raises(ConfigError, match="2 different partners"):
        partner_of(banks + [types.SimpleNamespace(notes=(other,))])
