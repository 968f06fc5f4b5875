"""The articulation skill end to end without ROS: grounding of movable parts, open-by-handle and
close-by-push candidates, the analytic waypoints, the optimizer's collision checks, the floating-gripper
trial, augmentation, and the embodiment block's refusals."""
import logging
import random

import numpy as np
import pytest

from aa_core.assets.loading import load_asset
from aa_core.assets.procedural import export
from aa_core.embodiment import load_embodiment
from aa_core.errors import AssetError, ConfigError
from aa_core.schema import STAGE_IK_FEASIBLE, STAGE_PHYSICS_VALIDATED
from aa_core.skills import get
from aa_core.skills.articulation.candidates import contact_pose, motion_poses, value
from aa_core.skills.articulation.generation import closing_target, joint_anchor_id

LOG = logging.getLogger("test_articulation_skill")
BUDGET = 60


@pytest.fixture(scope="module")
def skill():
    return get("articulation")


@pytest.fixture(scope="module")
def view(skill):
    return skill.configure(load_embodiment("franka_panda"))


@pytest.fixture(scope="module")
def cabinet(tmp_path_factory):
    """A drawer above a door."""
    return load_asset(str(export("cabinet", 0, tmp_path_factory.mktemp("cabinet"))))


@pytest.fixture(scope="module")
def run(skill, view, cabinet):
    """(generated, optimized, validated) on the cabinet, with the world that validated them."""
    generated = skill.generate(cabinet, view, BUDGET, 0, None, LOG)
    optimized = skill.optimize(generated, cabinet, view, skill.optimizer_model(view), LOG)
    world = skill.world(view, LOG)
    world.set_object(cabinet)
    feasible = [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE]
    validated = skill.validate(world, feasible, "v0", view)
    yield generated, optimized, validated, world
    world.close()


def test_each_movable_part_gets_all_three_primitives_in_the_candidate_format(run, cabinet, view, skill):
    generated, _, _, _ = run
    assert len(generated) == BUDGET
    assert len({c.candidate_id for c in generated}) == BUDGET
    by = {(c.params.joint_names[0], c.sub_skill) for c in generated}
    assert by == {(j.name, p) for j in cabinet.joints for p in ("open_by_handle", "open_on_edge", "close_by_push")}
    joints = {j.name: j for j in cabinet.joints}
    for c in generated:
        j = joints[c.params.joint_names[0]]
        assert c.skill == "articulation" and c.anchor_id == joint_anchor_id(cabinet, j)
        assert c.target.kind == j.type and c.target.points == (j.pivot,) and c.target.normals == (j.axis,)
        assert c.params.joint_range == (j.lower, j.upper)
        start, target = c.params.joint_positions
        if c.sub_skill == "open_by_handle":
            # q* = clip(q0 + 0.7 (q_open - q0))
            assert c.affordance == "grasp-for-opening" and len(c.params.contacts) == 2
            assert (start, target) == pytest.approx((j.q0, j.q0 + 0.7 * (j.q_open - j.q0)))
            assert 0 < c.params.widths[0] <= view.gripper.max_width
        elif c.sub_skill == "open_on_edge":
            # from ajar to q*, the fingers across the panel's board
            assert c.affordance == "edge-for-opening" and len(c.params.contacts) == 2
            ajar = j.q0 + view.primitives.edge_ajar * (j.target(0.7) - j.q0)
            assert (start, target) == pytest.approx((ajar, j.target(0.7)))
            assert 0 < c.params.widths[0] <= 0.03
        else:
            # a push starts where an opening ends and aims a little past the closed limit
            assert c.affordance == "push-to-close" and c.params.widths == (0.0,)
            assert start == pytest.approx(j.target(0.7))
            assert target == pytest.approx(closing_target(j, 0.05)) and (target - j.q_closed) * j.open_direction < 0
        assert view.primitives.approach_min <= value(c, "approach_distance") <= view.primitives.approach_max
    again = get("articulation").generate(cabinet, view, BUDGET, 0, None, LOG)
    assert [c.params.ee_poses for c in again] == [c.params.ee_poses for c in generated]
    # the generator keeps no contact with the gripper in the body (the optimizer re-checks)
    optimized = skill.optimize(generated, cabinet, view, skill.optimizer_model(view), LOG)
    assert not [c for c in optimized if c.validation.failure_reason == "collision_at_contact"]


def test_the_waypoints_are_the_parts_rigid_motion(run, cabinet):
    """Revolute: p_k = c + G_k (p0 - c), R_k = G_k R0; prismatic: p_k = p0 + alpha_k dd a."""
    _, optimized, _, _ = run
    joints = {j.name: j for j in cabinet.joints}
    seen = set()
    for c in optimized:
        if c.stage < STAGE_IK_FEASIBLE:
            continue
        j = joints[c.params.joint_names[0]]
        start, target = c.params.joint_positions
        p0, r0 = contact_pose(c)[:3, 3], contact_pose(c)[:3, :3]
        poses = motion_poses(c)
        n = len(poses)
        labels = [w.label for w in c.trajectory]
        assert labels[:2] == ["pregrasp", "contact"] and labels[-1] == "release"
        assert ("close" in labels) == (c.sub_skill != "close_by_push")
        for k, t in enumerate(poses, 1):
            d = (k / n) * (target - start)
            if j.type == "revolute":
                a, piv = np.asarray(j.axis), np.asarray(j.pivot)
                kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
                g = np.eye(3) + np.sin(d) * kx + (1 - np.cos(d)) * kx @ kx
                np.testing.assert_allclose(t[:3, 3], piv + g @ (p0 - piv), atol=1e-9)
                np.testing.assert_allclose(t[:3, :3], g @ r0, atol=1e-9)
            else:
                np.testing.assert_allclose(t[:3, 3], p0 + d * np.asarray(j.axis), atol=1e-9)
                np.testing.assert_allclose(t[:3, :3], r0, atol=1e-9)
        # the pregrasp is approach_distance back along the approach
        pre = c.trajectory[0].ee_poses[0].position
        assert np.linalg.norm(np.asarray(pre) - p0) == pytest.approx(value(c, "approach_distance"))
        seen.add(j.type)
    assert seen == {"revolute", "prismatic"}


def test_a_gripper_inside_the_body_is_refused_before_simulation(skill, view, cabinet, run):
    generated, _, _, _ = run
    c = next(c for c in generated if c.sub_skill == "open_by_handle")
    pose = c.params.ee_poses[0]
    # 10 cm further in along the approach: the fingers through the front
    inside = np.asarray(pose.position) + 0.10 * np.asarray(c.params.directions[0])
    moved = c.replace(params=c.params.__class__(**{**c.params.__dict__,
                                                    "ee_poses": (pose.__class__(tuple(inside), pose.quat),)}))
    (out,) = skill.optimize([moved], cabinet, view, skill.optimizer_model(view), LOG)
    assert out.stage < STAGE_IK_FEASIBLE and out.validation.failure_reason == "collision_at_contact"


def test_most_feasible_candidates_open_or_close_their_part(run, cabinet):
    generated, optimized, validated, _ = run
    assert len(validated) >= 0.5 * len(generated)
    passed = [c for c in validated if c.validation.passed]
    assert len(passed) >= 0.8 * len(validated), [c.validation.failure_reason for c in validated]
    for c in passed:
        m = dict(c.validation.metrics)
        assert c.stage == STAGE_PHYSICS_VALIDATED and m["progress"] >= 0.95
        assert m["achieved_dq"] * m["target_dq"] > 0 and abs(m["achieved_dq"]) >= 0.95 * abs(m["target_dq"])
        if c.sub_skill == "open_by_handle":
            assert m["contact_kept"] == 1.0
        assert 0 < m["max_force"]
    assert {(c.params.joint_names[0], c.sub_skill) for c in passed} == \
        {(j.name, p) for j in cabinet.joints for p in ("open_by_handle", "open_on_edge", "close_by_push")}


def test_passed_candidates_pass_again_in_a_fresh_world(skill, view, cabinet, run):
    _, _, validated, _ = run
    passed = [c for c in validated if c.validation.passed]
    sample = random.Random(0).sample(passed, min(8, len(passed)))
    world = skill.world(view, LOG)
    try:
        world.set_object(cabinet)
        again = skill.validate(world, sample, "v1", view)
    finally:
        world.close()
    assert sum(c.validation.passed for c in again) >= len(sample) - 1


def test_augmented_copies_vary_the_best_and_are_validated_again(skill, view, cabinet, run):
    _, _, validated, world = run
    copies = skill.augment(cabinet, validated, view, 0, None)
    parents = {c.candidate_id: c for c in validated}
    a = view.augmentation
    per_part = {}
    for c in copies:
        per_part[c.anchor_id] = per_part.get(c.anchor_id, 0) + 1
        assert c.diversity.source == "augmented" and c.diversity.parent_id in parents
        parent = parents[c.diversity.parent_id]
        assert parent.validation.passed and c.sub_skill == parent.sub_skill
        assert c.params.ee_poses != parent.params.ee_poses
        lo, hi = c.params.joint_range
        assert all(lo - 1e-9 <= q <= hi + 1e-9 for q in c.params.joint_positions[:1])
    assert copies and all(n <= a.max_parents * a.per_parent for n in per_part.values())
    feasible = [c for c in skill.optimize(copies, cabinet, view, skill.optimizer_model(view), LOG)
                if c.stage >= STAGE_IK_FEASIBLE]
    out = skill.validate(world, feasible[:12], "v0", view)
    assert sum(c.validation.passed for c in out) >= 0.5 * len(out)


def test_an_asset_without_a_movable_part_is_refused_with_the_reason(skill, view, tmp_path):
    path = tmp_path / "box.urdf"
    path.write_text('<robot name="box"><link name="a"><collision><geometry><box size="0.2 0.2 0.2"/></geometry>'
                    '</collision></link><link name="b"><collision><geometry><box size="0.2 0.2 0.01"/></geometry>'
                    '</collision></link><joint name="knob" type="continuous"><parent link="a"/><child link="b"/>'
                    '</joint></robot>')
    with pytest.raises(AssetError, match="nothing to open or close.*knob: continuous joint"):
        skill.generate(load_asset(str(path)), view, 10, 0, None, LOG)


def test_the_embodiment_block_is_checked(skill):
    emb = load_embodiment("franka_panda", overrides={"skills.articulation.primitives.open_fraction": 1.5})
    with pytest.raises(ConfigError, match="open_fraction"):
        skill.configure(emb)
    emb = load_embodiment("franka_panda", overrides={"skills.articulation.validation.pass_fraction": 0.0})
    with pytest.raises(ConfigError, match="pass_fraction"):
        skill.configure(emb)


def test_grounding_gives_links_as_parts_and_each_movable_part_its_joint_handles_and_panel(cabinet):
    from aa_core.grounding.ground import anchor_labels, ground

    g = ground(cabinet)
    links = {pc for pc in cabinet.part_links}
    assert {p.label for p in g.parts} <= links and len(g.parts) == len(links)
    moving = [a for a in g.anchors if a.kind == "movable_part"]
    assert [a.anchor_id for a in moving] == [joint_anchor_id(cabinet, j) for j in cabinet.joints]
    for a, j in zip(moving, cabinet.joints):
        assert a.skills == ("articulation",) and a.affordance == "grasp-for-opening" and a.label == j.child
        assert f"{j.type} joint {j.name}" in a.description and "range [" in a.description
        # scene-synthesizer names its handles, and they stand out of the fronts
        assert a.description.endswith("handle: from the geometry and named in the file")
        mine = [r for r in g.regions if r.region_id.startswith(j.name + "/")]
        kinds = sorted({r.affordance for r in mine})
        assert kinds == (["edge-for-opening", "grasp-for-opening", "push-to-close"] if j.type == "revolute"
                         else ["grasp-for-opening", "push-to-close"])
        for r in mine:
            if r.affordance != "edge-for-opening":
                assert r.face_indices and r.area > 0
    labels = anchor_labels(g.anchors, g.parts, g.cloud.points, g.labels, "articulation")
    assert labels.anchor_ids == tuple(a.anchor_id for a in moving)
    # the grasp skill still finds part anchors on the same asset
    assert anchor_labels(g.anchors, g.parts, g.cloud.points, g.labels, "grasp") is not None
