"""The ``dex_grasp`` skill: its view of the Allegro files, the candidate format and every stage on a ball.

pybullet_data's ``sphere_small.urdf`` (a 6 cm, 0.1 kg ball) is what the hand holds today; the
stages run on it with real proposals, optimizations and PyBullet lifts.
"""
import dataclasses
import logging

import numpy as np
import pytest

from aa_core.embodiment import load_embodiment
from aa_core.errors import ConfigError
from aa_core.grounding.anchoring import AnchorLabels
from aa_core.hand.optimizer import TERMS, Contact, HandGrasp, HandProposal
from aa_core.hand.proposals import CATEGORIES
from aa_core.schema import STAGE_GENERATED, STAGE_IK_FEASIBLE, STAGE_PHYSICS_VALIDATED, Candidate, Pose
from aa_core.se3 import quat_to_matrix
from aa_core.skills import REGISTRY
from aa_core.skills.dex_grasp import candidates as fmt
from aa_core.skills.dex_grasp.hand_model import kinematics
from aa_testing import DATA

LOG = logging.getLogger("test_dex_grasp_skill")
SKILL = REGISTRY["dex_grasp"]
BALL = DATA / "sphere_small.urdf"


@pytest.fixture(scope="module")
def view():
    return SKILL.configure(load_embodiment("allegro_right"))


@pytest.fixture(scope="module")
def ball():
    from aa_core.assets.loading import load_asset

    return load_asset(str(BALL))


def _quick(view):
    """``view`` with fewer surface samples and thumb points: proposals in a fraction of the time."""
    return dataclasses.replace(view, proposals=dataclasses.replace(view.proposals, samples=1000, candidates=150))


def _pieces(asset):
    return [f"{asset.asset_id}/part_{j}" for j in range(len(asset.collision_parts))]


@pytest.fixture(scope="module")
def generated(ball, view):
    return SKILL.generate(ball, view, 100, 0, _pieces(ball), LOG)


@pytest.fixture(scope="module")
def model(view):
    return SKILL.optimizer_model(view)


@pytest.fixture(scope="module")
def picked(generated):
    """Three convex holds (what holds the ball today) and one candidate of another category."""
    convex = [c for c in generated if c.sub_skill == "convex_hold"][:3]
    return convex + [c for c in generated if c.sub_skill != "convex_hold"][:1]


@pytest.fixture(scope="module")
def optimized(picked, ball, view, model):
    return SKILL.optimize(picked, ball, view, model, LOG)


@pytest.fixture(scope="module")
def world(ball, view):
    w = SKILL.world(view, LOG)
    w.set_object(ball)
    yield w
    w.close()


@pytest.fixture(scope="module")
def validated(world, optimized, view):
    return SKILL.validate(world, [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE], "test", view)


# --------------------------------------------------------------------------- configuration

def test_configure_reads_the_hand_and_every_block(view):
    assert (view.name, view.skill) == ("allegro_right", "dex_grasp")
    assert view.hand.name == "allegro_right" and view.hand.ee_link == "wrist" and len(view.hand.joints) == 16
    assert view.validation.protocol == "floating_hand_lift" and view.robustness.gravity_directions == 8
    assert view.sdf.resolution == 0.005 and view.optimization.stages == ("pregrasp", "grasp", "squeeze")
    a = view.augmentation
    assert a.max_parents > 0 and a.per_parent > 0 and min(a.position_sigma, a.rotation_sigma, a.joint_sigma,
                                                           a.contact_sigma) > 0
    left = SKILL.configure(load_embodiment("allegro_left"))
    assert left.hand.name == "allegro_left" and left.augmentation == a


def test_configure_errors_name_the_file_and_the_key():
    with pytest.raises(ConfigError, match="no end effector for skill 'dex_grasp'"):
        SKILL.configure(load_embodiment("franka_panda"))
    emb = load_embodiment("allegro_right")
    block = dict(emb.skill_blocks["dex_grasp"])
    del block["augmentation"]
    block["shake"] = {}
    lacking = dataclasses.replace(emb, skill_blocks={**emb.skill_blocks, "dex_grasp": block})
    with pytest.raises(ConfigError, match=r"allegro_right.yaml: skills.dex_grasp: missing blocks \['augmentation'\], "
                                          r"unknown \['shake'\]"):
        SKILL.configure(lacking)
    for key, value, match in (("augmentation.per_parent", -1, "augmentation.per_parent must be >= 0"),
                              ("augmentation.joint_sigma", "wide", "augmentation.joint_sigma: bad value"),
                              ("sdf.resolution", 0.0, "skills.dex_grasp.sdf.resolution: must be > 0"),
                              ("validation.protocol", "shake", "skills.dex_grasp.validation.protocol"),
                              ("proposals.max_per_category", 0, "skills.dex_grasp.proposals.max_per_category")):
        bad = load_embodiment("allegro_right", overrides={f"skills.dex_grasp.{key}": value})
        with pytest.raises(ConfigError, match=match):
            SKILL.configure(bad)


# --------------------------------------------------------------------------- generation

def test_generation_is_deterministic_and_in_the_hand_format(ball, view, generated):
    assert generated and len(generated) <= 100
    quick = _quick(view)
    once = SKILL.generate(ball, quick, 100, 0, _pieces(ball), LOG)
    assert once == SKILL.generate(ball, quick, 100, 0, _pieces(ball), LOG)
    other = SKILL.generate(ball, quick, 100, 1, _pieces(ball), LOG)
    assert [c.params.ee_poses for c in other] != [c.params.ee_poses for c in once]
    assert [c.candidate_id for c in SKILL.generate(ball, quick, 3, 0, _pieces(ball), LOG)] == \
        [f"{ball.asset_id[:8]}-dex_grasp-{k:05d}" for k in range(3)]
    hand = view.hand
    for c in generated:
        p = c.params
        assert c.skill == "dex_grasp" and c.stage == STAGE_GENERATED and c.object_id == ball.asset_id
        assert c.sub_skill in CATEGORIES.values() and c.diversity.contact_mode == c.sub_skill
        assert c.diversity.trajectory_family == fmt.FAMILY and c.diversity.source == "original"
        assert c.target.kind == "hand_contacts"
        n = len(c.target.points)
        assert n >= 2 and len(c.target.normals) == len(p.contacts) == len(p.contact_links) == \
            len(p.contact_spheres) == n
        np.testing.assert_allclose(np.linalg.norm(c.target.normals, axis=1), 1.0)
        np.testing.assert_allclose(c.target.frame.position, np.mean(c.target.points, axis=0))
        # the contacts lie on the ball
        assert np.abs(np.linalg.norm(c.target.points, axis=1) - 0.03).max() < 2e-3
        assert p.end_effectors == (hand.name,) and len(p.ee_poses) == 1 and p.widths == ()
        assert p.joint_names == hand.joints and len(p.joint_positions) == 16
        link = {s.name: s.link for s in hand.spheres}
        assert p.contact_links == tuple(link[s] for s in p.contact_spheres)
        assert p.contact_spheres[0] == "thumb_tip"
        # the approach is the palm normal (+x of the Allegro's wrist and palm) in the asset frame
        wrist_x = quat_to_matrix(p.ee_poses[0].quat)[:, 0]
        np.testing.assert_allclose(p.directions[0], wrist_x, atol=1e-9)
        np.testing.assert_allclose(c.diversity.approach_direction, wrist_x, atol=1e-9)
        values = dict(p.values)
        assert CATEGORIES[int(values["category"])] == c.sub_skill and values["proposal_score"] == c.score
    assert len({c.candidate_id for c in generated}) == len(generated)


def test_generation_samples_each_anchor_of_a_labelled_cloud(ball, view):
    """Two anchors on a cloud (the ball's halves): each proposes on its own faces only."""
    rng = np.random.default_rng(3)
    cloud = rng.normal(size=(2000, 3))
    cloud = 0.03 * cloud / np.linalg.norm(cloud, axis=1, keepdims=True)
    labels = AnchorLabels(("ball/part/east", "ball/part/west"), ("grasp-for-use", "grasp-for-stability"),
                          points=cloud, labels=(cloud[:, 0] < 0).astype(int))
    out = SKILL.generate(ball, _quick(view), 100, 0, labels, LOG)
    by_anchor = {a: [c for c in out if c.anchor_id == a] for a in labels.anchor_ids}
    assert all(by_anchor.values()), {a: len(v) for a, v in by_anchor.items()}
    for c in out:
        east = c.anchor_id.endswith("east")
        assert c.affordance == ("grasp-for-use" if east else "grasp-for-stability")
        # proposed on that half of the surface (a face straddling x = 0 may lean a millimetre over)
        xs = np.array(c.target.points)[:, 0]
        assert (xs > -3e-3).all() if east else (xs < 3e-3).all()
    # the budget is shared across the anchors
    few = SKILL.generate(ball, _quick(view), 4, 0, labels, LOG)
    assert sorted(c.anchor_id for c in few) == sorted(labels.anchor_ids * 2)


# --------------------------------------------------------------------------- the format's conversions

def _contacts(kin, wrist, q, spheres):
    centres = dict(zip(kin.sphere_names, kin.sphere_centers(wrist, q)))
    label = {s.name: s for s in kin.hand.spheres}
    return tuple(Contact(sphere=s, label=label[s].label, link=label[s].link, point=tuple(centres[s] + [0, 0, 0.001]),
                         normal=(0.0, 0.0, 1.0), gap=0.0) for s in spheres)


def _grasp(kin, shift: float) -> HandGrasp:
    wrist = np.eye(4)
    wrist[:3, 3] = (shift, 0.1, -0.2)
    q = 0.5 * (kin.lower + kin.upper) + shift
    pre = wrist.copy()
    pre[0, 3] -= 0.03
    return HandGrasp(wrist=wrist, q=q, pregrasp_wrist=pre, pregrasp_q=kin.lower.copy(),
                     contacts=_contacts(kin, wrist, q, ("thumb_tip", "index_tip")),
                     terms={t: 0.1 * k for k, t in enumerate(TERMS)}, stages=(), converged=True,
                     max_penetration=0.002, wall_time=0.4)


def _candidate(params, target, trajectory=()) -> Candidate:
    return Candidate(candidate_id="c0", skill="dex_grasp", object_id="o", anchor_id="a", affordance="grasp-for-use",
                     target=target, params=params, trajectory=tuple(trajectory))


def _target_of(grasp: HandGrasp) -> HandProposal:
    from aa_core.hand.optimizer import ContactTarget

    return HandProposal(wrist=grasp.wrist, q=grasp.q, targets=tuple(
        ContactTarget(c.sphere, c.point, c.normal) for c in grasp.contacts))


def _close(a, b) -> bool:
    """Dataclasses equal field by field, floats to 1e-12 (a pose's quaternion goes through a matrix)."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            if not _close(x, y):
                return False
        elif x and isinstance(x, tuple) and dataclasses.is_dataclass(x[0]):
            if len(x) != len(y) or not all(_close(u, v) for u, v in zip(x, y)):
                return False
        elif f.name in ("ee_poses", "directions", "normals", "position", "quat", "points"):
            if np.shape(x) != np.shape(y) or not np.allclose(x, y, rtol=0, atol=1e-12):
                return False
        elif x != y:
            return False
    return True


def test_proposal_and_grasp_round_trip_through_a_candidate(view, generated):
    hand = view.hand
    kin = kinematics(hand)
    # a generated candidate gives back the proposal it was made of
    c = generated[0]
    prop = fmt.proposal_of(c, hand)
    again = fmt.hand_params([(hand.name, prop, hand)], prefix=False, values=c.params.values)
    assert _close(again, c.params) and _close(fmt.hand_target([prop]), c.target)
    # an optimized hand: wrist, joints, pregrasp and contacts come back
    g = _grasp(kin, 0.01)
    squeeze = kin.upper.copy()
    params = fmt.hand_params([(hand.name, g, hand)], prefix=False, values=fmt.optimizer_values(g))
    traj = fmt.hand_trajectory([(g, squeeze)], view.validation)
    back = fmt.hand_grasp_of(_candidate(params, fmt.hand_target([_target_of(g)]), traj), hand)
    for name in ("wrist", "q", "pregrasp_wrist", "pregrasp_q"):
        np.testing.assert_allclose(getattr(back, name), getattr(g, name), atol=1e-12)
    assert back.contacts == g.contacts
    assert back.terms == pytest.approx(g.terms) and back.converged and back.max_penetration == 0.002
    # the waypoints: labels, the validation's phase ends, the lift straight up
    v = view.validation
    assert [w.label for w in traj] == ["pregrasp", "grasp", "squeeze", "lift"]
    ends = np.cumsum([v.pregrasp_steps, v.grasp_steps, v.squeeze_steps,
                      v.settle_steps + v.hold_steps + v.lift_steps]) * v.time_step
    np.testing.assert_allclose([w.time_from_start for w in traj], ends)
    assert traj[2].joint_positions == tuple(squeeze) == traj[3].joint_positions
    assert traj[3].ee_poses[0].position[2] == pytest.approx(g.wrist[2, 3] + v.lift_height)
    assert all(w.gripper_commands == () for w in traj)
    with pytest.raises(ConfigError, match="not optimized"):
        fmt.hand_grasp_of(_candidate(params, fmt.hand_target([_target_of(g)])), hand)


def test_two_hands_of_one_kind_are_prefixed_by_end_effector(view):
    hand = view.hand
    kin = kinematics(hand)
    g0, g1 = _grasp(kin, 0.0), _grasp(kin, 0.02)
    parts = [("left", g0, hand), ("right", g1, hand)]
    with pytest.raises(ConfigError, match="prefix=True"):
        fmt.hand_params(parts, prefix=False)
    params = fmt.hand_params(parts, prefix=True)
    assert params.end_effectors == ("left", "right") and len(params.ee_poses) == 2
    assert params.joint_names == tuple(f"left/{j}" for j in hand.joints) + tuple(f"right/{j}" for j in hand.joints)
    assert params.joint_positions == tuple(g0.q) + tuple(g1.q)
    assert params.contact_spheres == ("left/thumb_tip", "left/index_tip", "right/thumb_tip", "right/index_tip")
    assert params.contact_links[2] == "right/link_15.0_tip"
    traj = fmt.hand_trajectory([(g0, g0.q), (g1, g1.q)], view.validation)
    assert traj[0].joint_positions == tuple(g0.pregrasp_q) + tuple(g1.pregrasp_q) and len(traj[0].ee_poses) == 2
    c = _candidate(params, fmt.hand_target([_target_of(g0), _target_of(g1)]), traj)
    for k, g in enumerate((g0, g1)):
        back = fmt.hand_grasp_of(c, hand, k)
        np.testing.assert_allclose(back.q, g.q)
        np.testing.assert_allclose(back.pregrasp_wrist, g.pregrasp_wrist, atol=1e-12)
        assert back.contacts == g.contacts
        prop = fmt.proposal_of(c, hand, k)
        assert [t.sphere for t in prop.targets] == ["thumb_tip", "index_tip"]
        np.testing.assert_allclose(prop.wrist, g.wrist, atol=1e-12)
    with pytest.raises(ConfigError, match="no end effector 2"):
        fmt.proposal_of(c, hand, 2)


def test_a_candidate_of_another_hand_is_refused(view, generated):
    c = generated[0]
    wrong = c.replace(params=dataclasses.replace(c.params, joint_names=c.params.joint_names[::-1]))
    with pytest.raises(ConfigError, match="names joints"):
        fmt.proposal_of(wrong, view.hand)
    short = c.replace(params=dataclasses.replace(c.params, contact_spheres=c.params.contact_spheres[:1]))
    with pytest.raises(ConfigError, match="contact spheres"):
        fmt.proposal_of(short, view.hand)


def test_messages_and_exports_carry_joints_and_contact_links(generated, view):
    from aa_core.export.grasp_files import GraspSet, grasp_arrays
    from aa_core.schema import Funnel
    from aa_ros.conversions import candidate_from_msg, candidate_msg

    c = generated[0]
    assert candidate_from_msg(candidate_msg(c)) == c
    assert list(candidate_msg(c).params.contact_links) == list(c.params.contact_links)
    gs = GraspSet(asset_id=c.object_id, asset_uri="/x/ball.urdf", skill="dex_grasp", embodiment="allegro_right",
                  ee_link="wrist", frame_id="asset/ball", tcp_offset=Pose(), candidates=tuple(generated[:3]),
                  retained=(True, False, False), funnel=Funnel(), rejected_recorded=True)
    arrays = grasp_arrays(gs)
    assert arrays["joint_names"] == list(view.hand.joints)
    np.testing.assert_allclose(arrays["joint_positions"][1], generated[1].params.joint_positions)
    k = len(generated[2].params.contacts)
    assert list(arrays["contact_links"][2, :k]) == list(generated[2].params.contact_links)
    assert list(arrays["contact_spheres"][0, :len(c.params.contact_spheres)]) == list(c.params.contact_spheres)
    np.testing.assert_allclose(arrays["contact_points"][2, :k], generated[2].params.contacts)


# --------------------------------------------------------------------------- optimization

def test_optimize_keeps_ids_and_writes_the_optimized_hand(picked, optimized, view):
    assert len(picked) == 4 and [c.candidate_id for c in optimized] == [c.candidate_id for c in picked]
    feasible = [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE]
    assert feasible, [c.validation.failure_reason for c in optimized]
    for c, before in zip(optimized, picked):
        values = dict(c.params.values)
        assert [k for k, _ in c.params.values][:2] == ["category", "proposal_score"]
        assert {f"J_{t}" for t in TERMS} | {"max_penetration", "optimizer_converged", "category"} <= set(values)
        assert values["optimizer_converged"] in (0.0, 1.0)
        assert c.target == before.target and c.params.contact_spheres == before.params.contact_spheres
        assert c.params.ee_poses != before.params.ee_poses
        assert c.trajectory_family == fmt.FAMILY and [w.label for w in c.trajectory] == list(fmt.WAYPOINTS)
        assert c.trajectory[1].ee_poses == c.params.ee_poses
        assert c.trajectory[1].joint_positions == c.params.joint_positions
        # the contacts are the optimized spheres' surface points: on the ball
        assert np.abs(np.linalg.norm(c.params.contacts, axis=1) - 0.03).max() < 3e-3
        if c.stage >= STAGE_IK_FEASIBLE:
            assert values["max_penetration"] <= view.validation.penetration_tol and not c.validation.failure_reason


def test_optimize_refuses_deep_hands_and_bad_targets(generated, ball, view, model):
    strict = dataclasses.replace(view, validation=dataclasses.replace(view.validation, penetration_tol=-1.0))
    (deep,) = SKILL.optimize(generated[:1], ball, strict, model, LOG)
    assert deep.stage == STAGE_GENERATED and deep.validation.failure_reason == "optimizer_penetration"
    assert deep.trajectory, "an infeasible hand keeps its optimized pose for a reader to see"
    c = generated[1]
    bad = c.replace(params=dataclasses.replace(c.params, contact_spheres=("thumb_tip", "no_such_sphere")
                                               + c.params.contact_spheres[2:]))
    (refused,) = SKILL.optimize([bad], ball, view, model, LOG)
    assert refused.stage == STAGE_GENERATED and refused.validation.failure_reason.startswith("optimizer_bad_targets")
    assert "no_such_sphere" in refused.validation.failure_reason


# --------------------------------------------------------------------------- validation

def test_validate_lifts_and_retests_with_gravity(validated, view):
    assert validated
    rob = view.robustness
    for c in validated:
        v = c.validation
        m = dict(v.metrics)
        assert v.simulated and v.validator == "test" and v.embodiment == "allegro_right"
        assert v.protocol == "floating_hand_lift+robustness"
        assert {"drop", "slip", "contacts_held", "penetration", "self_penetration", "approach_shift", "steps",
                "gravity_tests_passed", "gravity_tests_tried", "max_gravity_slip"} <= set(m)
        assert (c.stage == STAGE_PHYSICS_VALIDATED) == v.passed
        if v.passed:
            assert not v.failure_reason and m["gravity_tests_tried"] == m["gravity_tests_passed"] == rob.gravity_directions
            assert v.perturbations_tried == v.perturbations_passed == rob.gravity_directions
            assert m["max_gravity_slip"] <= rob.slip_tol and m["contacts_held"] >= 1
            # the lift's steps plus every robustness direction's
            lift = sum(getattr(view.validation, f"{k}_steps") for k in ("pregrasp", "grasp", "squeeze", "settle",
                                                                        "hold", "lift"))
            assert m["steps"] == lift + rob.gravity_directions * rob.gravity_steps
    assert any(c.validation.passed for c in validated), [c.validation.failure_reason for c in validated]


def _moved(c, offset):
    """``c`` with every wrist pose (params and waypoints) moved by ``offset``."""
    def move(p):
        return Pose(tuple(np.add(p.position, offset)), p.quat)

    return c.replace(params=dataclasses.replace(c.params, ee_poses=tuple(move(p) for p in c.params.ee_poses)),
                     trajectory=tuple(dataclasses.replace(w, ee_poses=tuple(move(p) for p in w.ee_poses))
                                      for w in c.trajectory))


def test_a_hand_inside_the_object_is_refused(world, optimized, view):
    c = next(c for c in optimized if c.stage >= STAGE_IK_FEASIBLE)
    kin = kinematics(view.hand)
    wrist = fmt.wrist_matrix(c.params.ee_poses[0])
    palm = kin.sphere_centers(wrist, np.array(c.params.joint_positions))[kin.sphere_names.index("palm_0_2")]
    (inside,) = SKILL.validate(world, [_moved(c, -palm)], "test", view)
    v = inside.validation
    assert not v.passed and v.failure_reason == "penetration_at_start" and inside.stage == c.stage
    assert v.metric("penetration") > view.validation.penetration_tol and v.metric("steps") == 0
    broken = c.replace(params=dataclasses.replace(c.params, joint_positions=c.params.joint_positions[:3]))
    (refused,) = SKILL.validate(world, [broken], "test", view)
    assert not refused.validation.simulated and refused.validation.failure_reason.startswith("bad_candidate")


# --------------------------------------------------------------------------- ranking, drawing, augmentation

def test_rank_record_and_frame(validated, view):
    passed = [c for c in validated if c.validation.passed]
    assert all(np.isfinite(SKILL.rank_score(c)) for c in validated)
    failed = dataclasses.replace(passed[0].validation, passed=False, metrics=())
    assert SKILL.rank_score(passed[0]) > SKILL.rank_score(passed[0].replace(validation=failed))
    rec = SKILL.record(passed[0])
    assert rec["joint_names"] == list(view.hand.joints) and len(rec["joint_positions"]) == 16
    assert rec["category"] == passed[0].sub_skill
    assert [x["link"] for x in rec["contacts"]] == list(passed[0].params.contact_links)
    assert rec["drop"] == passed[0].validation.metric("drop") and rec["slip"] == passed[0].validation.metric("slip")
    assert SKILL.ee_frame(view) == ("wrist", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))


def test_sketch_draws_the_hand_spheres_and_fingers(validated, view):
    c = validated[0]
    lines = SKILL.sketch(c, view)
    assert all(np.asarray(x).ndim == 2 and np.asarray(x).shape[1] == 3 for x in lines)
    contacts = len(c.params.contact_spheres)
    # wrist to palm, one chain per finger, three circles per contact sphere
    assert len(lines) == 1 + len(view.hand.fingers) + 3 * contacts
    kin = kinematics(view.hand)
    centres = dict(zip(kin.sphere_names, kin.sphere_centers(fmt.wrist_matrix(c.params.ee_poses[0]),
                                                            np.array(c.params.joint_positions))))
    radius = dict(zip(kin.sphere_names, kin.sphere_radii))
    for k, sphere in enumerate(c.params.contact_spheres):
        for circle in lines[-3 * contacts + 3 * k:][:3]:
            np.testing.assert_allclose(np.linalg.norm(circle - centres[sphere], axis=1), radius[sphere], atol=1e-9)
    np.testing.assert_allclose(lines[0][0], c.params.ee_poses[0].position, atol=1e-12)
    # each finger's chain ends at its tip sphere
    tips = {centres[f"{f}_tip"].round(9).tobytes() for f in view.hand.fingers}
    assert {line[-1].round(9).tobytes() for line in lines[1:1 + len(view.hand.fingers)]} == tips


def test_augment_jitters_validated_parents_into_new_proposals(ball, validated, view, model):
    out = SKILL.augment(ball, validated, view, 7, None)
    a = view.augmentation
    passed = [c for c in validated if c.validation.passed]
    assert len(out) == min(a.max_parents, len(passed)) * a.per_parent
    assert out == SKILL.augment(ball, validated, view, 7, None)
    assert out != SKILL.augment(ball, validated, view, 8, None)
    by_id = {c.candidate_id: c for c in validated}
    kin = kinematics(view.hand)
    for c in out:
        parent = by_id[c.diversity.parent_id]
        assert c.candidate_id.startswith(parent.candidate_id + "-a") and c.diversity.source == "augmented"
        assert c.stage == STAGE_GENERATED and c.trajectory == () and not c.validation.simulated
        assert c.sub_skill == parent.sub_skill and c.anchor_id == parent.anchor_id and c.diversity.cluster_id == -1
        assert c.params.contact_spheres == parent.params.contact_spheres
        q = np.array(c.params.joint_positions)
        assert np.all(q >= kin.lower) and np.all(q <= kin.upper) and not np.allclose(q, parent.params.joint_positions)
        # targets slid in their tangent planes
        step = np.subtract(c.target.points, parent.target.points)
        assert np.abs(np.einsum("ij,ij->i", step, parent.target.normals)).max() < 1e-12 and np.abs(step).max() > 0
    # the graph optimizes them like any proposal
    again = SKILL.optimize(out[:1], ball, view, model, LOG)
    assert again[0].trajectory and again[0].diversity.source == "augmented"
    assert SKILL.augment(ball, [c.replace(validation=dataclasses.replace(c.validation, passed=False))
                                for c in validated], view, 7, None) == []


def test_a_dex_bank_has_no_moveit_form(validated):
    from aa_interfaces.msg import CandidateBank

    from aa_ros.conversions import candidates_msg
    from aa_ros.moveit import bank_grasps

    bank = CandidateBank(bank_id="b", skill="dex_grasp", embodiment="allegro_right", ee_link="wrist",
                         candidates=candidates_msg(validated))
    with pytest.raises(ValueError, match="skill 'dex_grasp' has no moveit_msgs/Grasp form; only parallel-jaw"):
        bank_grasps(bank, load_embodiment("allegro_right"))


def test_a_hand_turned_about_its_palm_normal_is_another_cluster(validated, view):
    from aa_core.banks.diversity import cluster_grasps
    from aa_core.se3 import matrix_to_quat, rotation_about

    c = validated[0]
    r = quat_to_matrix(c.params.ee_poses[0].quat)
    turned_quat = tuple(matrix_to_quat(r @ rotation_about(SKILL.ee_frame(view)[2], np.pi)))
    turned = c.replace(candidate_id="turned", params=dataclasses.replace(
        c.params, ee_poses=(Pose(c.params.ee_poses[0].position, turned_quat),)))
    axis = SKILL.ee_frame(view)[2]
    assert cluster_grasps([c, turned], approach_axis=axis, symmetric_hand=SKILL.symmetric_hand).tolist() == [0, 1]
    # what a parallel jaw would count as one grasp
    assert cluster_grasps([c, turned], approach_axis=axis, symmetric_hand=True).tolist() == [0, 0]
