"""Insertion and hanging on generated pairs: the paper's frames, the holding grasps, the optimizer's checks and the
PyBullet trial, each able to tell a good candidate from a bad one."""
import logging

import numpy as np
import pybullet as p
import pytest

from aa_core.assets.loading import load_asset
from aa_core.assets import pairwise_kinds as pk
from aa_core.assets.pairwise_kinds import hook, mug_loop, peg_hole, ring
from aa_core.errors import AnnotateError
from aa_core.schema import STAGE_IK_FEASIBLE, Asset, MeshData, Params, Target
from aa_core.se3 import rotation_about
from aa_core.skills import REGISTRY
from aa_core.skills.pairwise.candidates import (grasp_id, grasp_in_object, holding_grasps, object_path,
                                                 path_trajectory, pose_of, segment_steps, value)
from aa_core.skills.pairwise.inprocess import simulate_pairs
from aa_core.skills.skill import Pair
from aa_testing import retained_grasps, run_pair_stages, skill_view

LOG = logging.getLogger("test_insertion_hanging")
INSERTION, HANGING = REGISTRY["insertion"], REGISTRY["hanging"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("pairs")


@pytest.fixture(scope="module")
def peg3(folder):
    """A round peg with 3 mm of clearance in its blind hole, the peg's validated grasps, and a run of the stages."""
    truth = peg_hole("round", 0.003, folder, seed=0)
    peg, hole = load_asset(str(truth.peg_urdf)), load_asset(str(truth.hole_urdf))
    grasps = retained_grasps(peg)
    return truth, peg, hole, grasps, run_pair_stages(INSERTION, peg, hole, grasps, 96, 24)


@pytest.fixture(scope="module")
def mug_hook(folder):
    mug, rack = load_asset(str(mug_loop().urdf)), load_asset(str(hook(folder, seed=0).urdf))
    grasps = retained_grasps(mug)
    return mug, rack, grasps, run_pair_stages(HANGING, mug, rack, grasps, 72, 24)


def simulate(skill, active, partner, candidates):
    """``candidates`` through ``skill``'s trial in a fresh world, whatever the optimizer said of them."""
    return simulate_pairs(skill, skill_view(skill.name), active, partner, candidates, "test", LOG)


def moved(c, view, turn=np.eye(3), shift=(0.0, 0.0, 0.0)):
    """``c`` with its whole path turned by ``turn`` about the passive point (a hole's entry centre) and shifted by
    ``shift`` (passive frame)."""
    grasp = grasp_in_object(c)
    pivot = np.asarray(c.target.points[0], float)
    path = []
    for t in object_path(c):
        n = t.copy()
        n[:3, :3] = turn @ t[:3, :3]
        n[:3, 3] = turn @ (t[:3, 3] - pivot) + pivot + np.asarray(shift)
        path.append(n)
    tr = view.trial
    return c.replace(
        candidate_id=c.candidate_id + "-moved",
        target=Target(kind=c.target.kind, points=c.target.points, normals=c.target.normals,
                                  frame=pose_of(path[-1])),
        params=Params(end_effectors=c.params.end_effectors, ee_poses=(pose_of(path[-1] @ grasp),),
                                  widths=c.params.widths, directions=c.params.directions, values=c.params.values),
        trajectory=path_trajectory(path, segment_steps(c), grasp, c.params.widths[0], 2 * tr.finger_open,
                                   tr.retreat_distance, view.gripper.approach_axis, tr.time_step))


def test_holding_grasps_are_ranked_by_the_predicates_in_turn_and_only_free_of_the_passive(peg3):
    grasps = peg3[3]
    ids = [g.candidate_id for g in grasps]
    clear, takeable, blocked = set(ids[0::2]), set(ids[0::3]), set(ids[0::5])
    asked = []

    def free(g):
        asked.append(g.candidate_id)
        return g.candidate_id not in blocked

    def is_clear(g):
        return g.candidate_id in clear

    def is_takeable(g):
        return g.candidate_id in takeable

    out = holding_grasps(grasps, 8, (is_clear, is_takeable), free)
    got = [g.candidate_id for g in out]
    assert len(got) == 8 and not blocked & set(got)
    classes = [(i not in clear) * 2 + (i not in takeable) for i in got]
    assert classes == sorted(classes) and classes[0] == 0
    # free is asked lazily: no more grasps than it took to find eight
    assert len(asked) == 8 + len(blocked & set(asked))
    # the first predicate ranks before the second
    turned = [(i not in takeable) * 2 + (i not in clear)
              for i in (g.candidate_id for g in holding_grasps(grasps, 8, (is_takeable, is_clear), free))]
    assert turned == sorted(turned) and turned[0] == 0
    # without predicates: the best grasp of each approach direction before any second one
    plain = holding_grasps(grasps, 3)
    directions = {tuple(np.round(g.diversity.approach_direction, 1)) for g in grasps}
    assert len({tuple(np.round(g.diversity.approach_direction, 1)) for g in plain}) == min(3, len(directions))


def test_a_correct_peg_in_hole_passes_and_passes_again_in_a_fresh_world(peg3):
    truth, peg, hole, grasps, (generated, optimized, validated) = peg3
    passed = [c for c in validated if c.validation.passed]
    assert passed, "no insertion of a 3 mm clearance peg passed"
    names = {g.candidate_id for g in grasps}
    for c in passed:
        # held by a grasp of the peg's own bank, its tip at the target depth, down the hole's axis
        assert grasp_id(c) in names
        m = dict(c.validation.metrics)
        assert m["depth"] >= m["depth_target"] - 0.004 and m["depth_after_release"] <= truth.depth + 0.002
        assert m["align_err"] < 0.26 and m["clearance"] == pytest.approx(0.003, abs=2e-4)
        assert np.allclose(c.target.normals[0], truth.hole_axis, atol=1e-3)
    again = simulate(INSERTION, peg, hole, passed[:6])
    assert [c.validation.passed for c in again] == [True] * len(again)


def test_a_peg_larger_than_its_hole_fails_on_clearance(folder):
    truth = peg_hole("round", -0.002, folder, seed=0)
    peg, hole = load_asset(str(truth.peg_urdf)), load_asset(str(truth.hole_urdf))
    view = skill_view("insertion")
    grasps = retained_grasps(peg, keep=12)
    generated = INSERTION.generate(peg, view, 24, 0, None, LOG, pair=Pair(partner=hole, grasps=tuple(grasps)))
    optimized = INSERTION.optimize(generated, peg, view, INSERTION.optimizer_model(view), LOG, partner=hole)
    assert generated and all(c.stage < STAGE_IK_FEASIBLE for c in optimized)
    assert {c.validation.failure_reason for c in optimized} == {"clearance"}
    # and physics agrees: pushed anyway, the peg stops on the rim
    forced = simulate(INSERTION, peg, hole, generated[:4])
    assert not any(c.validation.passed for c in forced)
    assert all(c.validation.metric("depth", 1.0) < 0.005 for c in forced if c.validation.failure_reason == "not_inserted")


def test_a_tilted_approach_jams(peg3):
    _, peg, hole, _, (_, _, validated) = peg3
    view = skill_view("insertion")
    good = [c for c in validated if c.validation.passed][:3]
    # 25 deg: a 24 mm peg spans 31.9 mm across a 30 mm hole at the target depth
    tilted = [moved(c, view, rotation_about((1.0, 0.0, 0.0), np.deg2rad(25.0))) for c in good]
    checked = INSERTION.optimize(tilted, peg, view, INSERTION.optimizer_model(view), LOG, partner=hole)
    assert all(c.validation.failure_reason == "misaligned" for c in checked)
    jammed = simulate(INSERTION, peg, hole, tilted)
    assert not any(c.validation.passed for c in jammed)


def test_a_mug_on_a_hook_hangs_and_one_that_misses_falls(mug_hook):
    mug, rack, _, (_, _, validated) = mug_hook
    passed = [c for c in validated if c.validation.passed]
    assert passed, "no hanging of the mug passed"
    for c in passed:
        assert not c.validation.metric("across", 1.0) > c.validation.metric("clearance", 0.0) + 0.03
    assert all(c.validation.passed for c in simulate(HANGING, mug, rack, passed[:3]))
    view = skill_view("hanging")
    # the whole path 4 cm to the side of the support: the hook never enters the handle
    u = -np.asarray(passed[0].target.normals[0])
    side = np.cross(u, (0.0, 0.0, 1.0))
    missed = simulate(HANGING, mug, rack, [moved(c, view, shift=0.04 * side / np.linalg.norm(side))
                                             for c in passed[:3]])
    assert not any(c.validation.passed for c in missed)
    # released where the hook is not, the mug ends up off it or on the floor
    assert {c.validation.failure_reason for c in missed} & {"fell_off", "on_ground"}


def test_a_ring_hangs_on_a_hook(folder):
    loop, rack = load_asset(str(ring(folder, seed=0).urdf)), load_asset(str(hook(folder, seed=1).urdf))
    _, optimized, validated = run_pair_stages(HANGING, loop, rack, retained_grasps(loop, keep=60), 48, 12)
    assert any(c.validation.passed for c in validated)


def test_reversed_roles_and_a_missing_partner_are_refused(peg3, mug_hook):
    _, peg, hole, grasps, _ = peg3
    mug, rack, mug_grasps, _ = mug_hook
    with pytest.raises(AnnotateError, match="roles look reversed"):
        INSERTION.generate(hole, skill_view("insertion"), 10, 0, None, LOG, pair=Pair(partner=peg, grasps=()))
    with pytest.raises(AnnotateError, match="no hook, peg or branch"):
        HANGING.generate(rack, skill_view("hanging"), 10, 0, None, LOG, pair=Pair(partner=mug, grasps=()))
    with pytest.raises(AnnotateError, match="pairwise"):
        INSERTION.generate(peg, skill_view("insertion"), 10, 0, None, LOG)
    with pytest.raises(AnnotateError, match="no retained grasp"):
        INSERTION.generate(peg, skill_view("insertion"), 10, 0, None, LOG, pair=Pair(partner=hole, grasps=()))


def test_robosuites_nut_goes_over_its_peg_and_no_entry_starts_under_the_floor(folder):
    """A through opening of the active object (robosuite's square nut) goes over the partner's peg: the
    peg-in-hole trial with the roles of the frames turned; the peg's foot, on the floor, offers no entry."""
    pair = pk.robosuite_nut_peg("square", folder)
    nut, post = load_asset(str(pair.nut_urdf)), load_asset(str(pair.peg_urdf))
    generated, _, validated = run_pair_stages(INSERTION, nut, post, retained_grasps(nut), 48, 16)
    assert generated and all(c.sub_skill == "nut-on-peg" for c in generated)
    for c in generated:
        start = object_path(c)[0]
        assert min(float(np.min(np.asarray(p.vertices) @ start[:3, 2] + start[2, 3])) for p in nut.collision_parts) > 0
        assert value(c, "clearance") == pytest.approx(pair.opening - pair.peg_radius, abs=5e-4)
    passed = [c for c in validated if c.validation.passed]
    assert passed
    again = simulate(INSERTION, nut, post, passed[:3])
    assert all(c.validation.passed for c in again)
    # the nut ends round the peg, its entry below the peg's tip
    assert all(c.validation.metric("depth_after_release") > value(c, "depth") - 0.005 for c in again)


def test_the_same_seed_gives_the_same_candidates(peg3):
    _, peg, hole, grasps, (generated, _, _) = peg3
    again = INSERTION.generate(peg, skill_view("insertion"), 96, 0, None, LOG,
                               pair=Pair(partner=hole, grasps=tuple(grasps)))
    assert [c.candidate_id for c in again] == [c.candidate_id for c in generated]
    assert [c.params.ee_poses for c in again] == [c.params.ee_poses for c in generated]
    other = INSERTION.generate(peg, skill_view("insertion"), 96, 1, None, LOG,
                               pair=Pair(partner=hole, grasps=tuple(grasps)))
    assert [c.params.ee_poses for c in other] != [c.params.ee_poses for c in generated]


def test_augmented_copies_move_the_entry_and_are_validated_again(peg3):
    _, peg, hole, _, (_, _, validated) = peg3
    view = skill_view("insertion")
    extra = INSERTION.augment(peg, validated, view, 0, None, partner=hole)
    parents = {c.candidate_id: c for c in validated if c.validation.passed}
    assert extra and all(c.diversity.source == "perturbation" and c.diversity.parent_id in parents for c in extra)
    assert all(not c.validation.simulated for c in extra)
    # the depth shrinks towards the entry, never past the parent's
    assert all(dict(c.params.values)["depth"] <= dict(parents[c.diversity.parent_id].params.values)["depth"] + 1e-12
               for c in extra)
    checked = INSERTION.optimize(extra[:8], peg, view, INSERTION.optimizer_model(view), LOG, partner=hole)
    feasible = [c for c in checked if c.stage >= STAGE_IK_FEASIBLE]
    assert feasible and any(c.validation.passed for c in simulate(INSERTION, peg, hole, feasible))


def test_a_hand_world_body_has_every_piece_beyond_a_compounds_sixteen():
    """PyBullet's createCollisionShapeArray keeps 16 children: an object of 20 pieces must still have all 20."""
    from aa_core.skills.pairwise.validation import PairSkillWorld

    boxes = []
    for k in range(20):
        v = np.array([[x, y, z] for x in (0, 0.01) for y in (0, 0.01) for z in (0, 0.01)], float) + (0.02 * k, 0, 0)
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        boxes.append(MeshData(vertices=v, faces=faces))
    bar = Asset(asset_id="bar20", uri="bar", name="bar", source_format="mesh", frame_id="asset/bar", scale=1.0,
                mass=0.2, center_of_mass=(0.195, 0.005, 0.005), surface=boxes[0], collision_parts=tuple(boxes))
    world = PairSkillWorld(skill_view("insertion"), LOG)
    try:
        world.set_object(bar)
        assert len(p.getCollisionShapeData(world.world.obj, -1, physicsClientId=world.world.cid)) == 20
        lo, hi = p.getAABB(world.world.obj, -1, physicsClientId=world.world.cid)
        assert hi[0] - lo[0] == pytest.approx(0.39, abs=0.01)   # PyBullet pads an AABB by its margins
    finally:
        world.close()
