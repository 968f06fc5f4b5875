"""Two floating Allegro hands (left and right): side-hold proposals, the pairing rules, the two-hand
lift in PyBullet and the ``bi_dex_grasp`` skill's stages, on a 30 x 20 x 15 cm box."""
import dataclasses
import logging

import numpy as np
import pybullet as p
import pytest
import trimesh

from aa_core.embodiment import load_embodiment
from aa_core.errors import ConfigError
from aa_core.hand.bimanual import (CONVEX_HOLD, MIN_LATERAL, PAIR_RULES, REASONS, SIDE_HOLD, HandAxes, PairingParams,
                                   hand_axes, handedness, held_pairs, pair_measures, pair_rejection, side_holds)
from aa_core.hand.bimanual_validation import FAILURES, BimanualHandWorld
from aa_core.hand.optimizer import HandOptimizer
from aa_core.hand.proposals import CATEGORIES, propose, sample_surface
from aa_core.hand.sdf import object_sdf
from aa_core.schema import STAGE_GENERATED, STAGE_IK_FEASIBLE, STAGE_PHYSICS_VALIDATED, Asset, MeshData
from aa_core.skills.bi_dex_grasp.generation import PAIR_RESERVE
from aa_core.skills.bi_dex_grasp.skill import SKILL
from aa_core.skills.dex_grasp.candidates import wrist_matrix
from aa_core.skills.dex_grasp.hand_model import kinematics

LOG = logging.getLogger("test_bi_dex_grasp")
EXTENT = (0.30, 0.20, 0.15)
EES = ("allegro_left", "allegro_right")


def make_box(extent=EXTENT, mass: float = 0.5, name: str = "box30x20x15") -> Asset:
    """A box standing on z = 0, centred on the z axis: large enough for two hands, light enough for them."""
    box = trimesh.creation.box(extent)
    box.apply_translation([0.0, 0.0, extent[2] / 2])
    mesh = MeshData(np.asarray(box.vertices, float), np.asarray(box.faces, np.int64))
    return Asset(asset_id=name, uri=f"mem://{name}", name=name, source_format="obj", frame_id=name, scale=1.0,
                 mass=mass, center_of_mass=(0.0, 0.0, extent[2] / 2), surface=mesh, collision_parts=(mesh,))


def _inside_box(points, margin=0.0) -> np.ndarray:
    half = np.array(EXTENT) / 2
    rel = np.asarray(points) - [0.0, 0.0, half[2]]
    return np.all(np.abs(rel) < half + margin, axis=-1)


@pytest.fixture(scope="module")
def view():
    v = SKILL.configure(load_embodiment("allegro_right"))
    # fewer tried points than the file's: the box needs no more, and the tests stay quick
    return dataclasses.replace(v, proposals=dataclasses.replace(v.proposals, candidates=200))


@pytest.fixture(scope="module")
def kins(view):
    return tuple(kinematics(h) for h in view.hands)


@pytest.fixture(scope="module")
def box():
    return make_box()


@pytest.fixture(scope="module")
def pairs(view, kins, box):
    points, normals = sample_surface(box.surface, 4000, np.random.default_rng(0))
    return side_holds(*kins, points, normals, box.center_of_mass, 0, view.proposals, view.pairing)


@pytest.fixture(scope="module")
def sdf(view, box):
    return object_sdf(box, view.sdf)


@pytest.fixture(scope="module")
def optimized(view, kins, pairs, sdf):
    """The first four side holds, each hand optimized from its flat start."""
    out = []
    for pair in pairs[:4]:
        out.append(tuple(HandOptimizer(kin, view.optimization).optimize(sdf, prop, q_prior=prop.q)
                         for kin, prop in zip(kins, (pair.left, pair.right))))
    return out


@pytest.fixture(scope="module")
def world(view, kins, box):
    w = BimanualHandWorld(*kins, view.validation, LOG)
    w.set_object(box)
    yield w
    w.close()


# --------------------------------------------------------------------------- configuration

def test_either_hand_names_the_pair_left_first_and_reads_the_pairing_block():
    for name in EES:
        v = SKILL.configure(load_embodiment(name))
        assert (v.name, v.skill, v.end_effectors) == (name, "bi_dex_grasp", EES)
        assert v.partner == next(e for e in EES if e != name)
        assert [handedness(kinematics(h)) for h in v.hands] == ["left", "right"]
        assert v.pairing.min_wrist_separation == 0.10 and v.validation.lift_height == 0.3
        assert (v.robustness.gravity_directions, v.robustness.gravity_scale) == (8, 1.5)
    with pytest.raises(ConfigError, match="no end effector for skill 'bi_dex_grasp'"):
        SKILL.configure(load_embodiment("franka_panda"))
    with pytest.raises(ConfigError, match="pairing.partner: names this embodiment"):
        SKILL.configure(load_embodiment("allegro_right", overrides={
            "skills.bi_dex_grasp.pairing.partner": "allegro_right"}))
    with pytest.raises(ConfigError, match="unknown embodiment 'allegro_middle'"):
        SKILL.configure(load_embodiment("allegro_right", overrides={
            "skills.bi_dex_grasp.pairing.partner": "allegro_middle"}))
    block = load_embodiment("allegro_right").skill_blocks["bi_dex_grasp"]["pairing"]
    for key, value, match in (("min_span", 1.0, r"min_span: must be in \(0, max_span\)"),
                              ("palm_facing_cos", 0.0, "palm_facing_cos"), ("finger_tilts", [2.0], "finger_tilts"),
                              ("max_pairs", 0, "max_pairs")):
        with pytest.raises(ConfigError, match=match):
            PairingParams.from_block({**block, key: value})


# --------------------------------------------------------------------------- side holds

def test_side_holds_put_the_palms_on_opposite_sides_at_similar_heights(view, kins, pairs):
    assert 0 < len(pairs) <= view.pairing.max_pairs
    for pair in pairs:
        assert pair.category == SIDE_HOLD and pair.name == "bimanual_side_hold"
        sides = []
        for kin, prop in zip(kins, (pair.left, pair.right)):
            names = [t.sphere for t in prop.targets]
            # palm and fingertips on one side, nothing on the thumb
            assert any(n.startswith("palm") for n in names) and any(n.endswith("_tip") for n in names)
            assert not any(n.startswith("thumb") for n in names)
            normals = np.array([t.normal for t in prop.targets])
            assert np.all(normals @ normals[0] > 0.99), "one hand's targets lie on one side"
            assert abs(normals[0, 2]) < view.proposals.horizontal_tol
            # the wrist stays outside the box, the spheres clear of it
            assert not _inside_box(prop.wrist[:3, 3])
            assert not _inside_box(kin.sphere_centers(prop.wrist, prop.q), margin=-0.003).any()
            sides.append((normals[0], np.mean([t.point for t in prop.targets], axis=0)))
        (n_l, c_l), (n_r, c_r) = sides
        assert n_l @ n_r < -0.99, "the two sides are opposite"
        assert abs(c_l[2] - c_r[2]) <= view.pairing.height_tol + 0.02
        m = dict(pair.measures)
        assert m["height_gap"] <= view.pairing.height_tol
        # straight across the box, between its 20 cm or its 30 cm sides
        assert min(abs(abs((c_r - c_l) @ n_l) - w) for w in (0.20, 0.30)) < 1e-6
        assert m["palm_dot"] < -0.99 and m["facing"] > 0.85 and m["lateral"] >= MIN_LATERAL
        assert m["wrist_separation"] >= view.pairing.min_wrist_separation
        # the left hand is on the left of someone facing the way the fingers point
        axes = [hand_axes(kin, prop.wrist, prop.q) for kin, prop in zip(kins, (pair.left, pair.right))]
        front = (axes[0].fingers + axes[1].fingers) * [1.0, 1.0, 0.0]
        assert np.cross([0.0, 0.0, 1.0], front) @ (axes[0].palm - axes[1].palm) > 0
    # both finger directions along the sides are used
    fronts = {tuple(np.round(hand_axes(kins[0], p.left.wrist, p.left.q).fingers[:2], 1)) for p in pairs}
    assert len(fronts) >= 2


def test_side_holds_are_seeded_and_need_an_object_wide_enough_for_two_hands(view, kins, box, pairs):
    points, normals = sample_surface(box.surface, 4000, np.random.default_rng(0))
    again = side_holds(*kins, points, normals, box.center_of_mass, 0, view.proposals, view.pairing)
    assert [(a.left.wrist.tolist(), a.right.targets) for a in again] == \
        [(a.left.wrist.tolist(), a.right.targets) for a in pairs]
    small = make_box((0.05, 0.05, 0.15), name="post5cm")
    points, normals = sample_surface(small.surface, 2000, np.random.default_rng(0))
    assert side_holds(*kins, points, normals, small.center_of_mass, 0, view.proposals, view.pairing) == ()


# --------------------------------------------------------------------------- pairing rules

def _axes(x, palm_normal, fingers=(0.0, 1.0, 0.0), half=0.04) -> HandAxes:
    centre = np.array([x, 0.0, 0.1])
    return HandAxes(lo=centre - half, hi=centre + half, wrist=centre - [0.0, 0.08, 0.0], palm=centre,
                    palm_normal=np.asarray(palm_normal, float), fingers=np.asarray(fingers, float))


def test_each_pairing_rule_rejects_with_its_own_reason(view):
    rules = view.pairing
    # fingers along +y: the left hand (palm facing +x) sits at -x
    good = (_axes(-0.15, (1, 0, 0)), _axes(0.15, (-1, 0, 0)))
    assert pair_rejection(pair_measures(*good), rules, SIDE_HOLD) == ""
    cases = {
        "hands_overlap": (_axes(-0.03, (1, 0, 0)), _axes(0.03, (-1, 0, 0))),
        "wrists_too_close": (_axes(-0.045, (1, 0, 0), half=0.04), _axes(0.045, (-1, 0, 0), half=0.04)),
        "inconsistent_side_directions": (_axes(-0.15, (1, 0, 0)), _axes(0.15, (1, 0, 0))),
        "hands_crossed": (_axes(-0.15, (1, 0, 0), (0, -1, 0)), _axes(0.15, (-1, 0, 0), (0, -1, 0))),
    }
    for reason, (left, right) in cases.items():
        assert pair_rejection(pair_measures(left, right), rules, SIDE_HOLD) == reason, reason
    # palms turned the same way are no side hold, but an edge pair may hold so
    assert pair_rejection(pair_measures(*cases["inconsistent_side_directions"]), rules, 1) == ""
    # hands pointing opposite ways have no front
    opposed = (_axes(-0.15, (1, 0, 0), (0, 1, 0)), _axes(0.15, (-1, 0, 0), (0, -1, 0)))
    assert pair_rejection(pair_measures(*opposed), rules, 1) == "hands_crossed"
    tol = rules.max_combined_penetration
    assert pair_rejection(pair_measures(*good, penetration=0.9 * tol), rules, SIDE_HOLD) == ""
    assert pair_rejection(pair_measures(*good, penetration=1.1 * tol), rules, SIDE_HOLD) == "combined_penetration"
    assert set(cases) | {"combined_penetration"} == set(REASONS)


def test_the_rules_see_the_real_hands(view, kins, pairs):
    pair = pairs[0]
    left, right = (hand_axes(kin, prop.wrist, prop.q) for kin, prop in zip(kins, (pair.left, pair.right)))
    assert pair_rejection(pair_measures(left, right), view.pairing, SIDE_HOLD) == ""
    # the right hand moved onto the left one: its spheres' box overlaps the left hand's
    moved = pair.left.wrist.copy()
    moved[:3, 3] += [0.0, 0.0, 0.03]
    onto = hand_axes(kins[1], moved, pair.right.q)
    assert pair_rejection(pair_measures(left, onto), view.pairing, SIDE_HOLD) == "hands_overlap"


# --------------------------------------------------------------------------- the two-hand world

def test_an_optimized_side_hold_lifts_the_box_with_both_hands(view, optimized, world, sdf):
    verdicts = [world.validate(*grasps, sdf=sdf) for grasps in optimized]
    assert all(v.failure_reason in FAILURES + ("",) for v in verdicts)
    k = next((i for i, v in enumerate(verdicts) if v.passed), None)
    assert k is not None, verdicts
    v = world.validate(*optimized[k], sdf=sdf)
    assert v == verdicts[k], "the same pair, the same trial"
    z = p.getBasePositionAndOrientation(world.obj, physicsClientId=world.cid)[0][2]
    assert z > view.validation.lift_height - view.validation.max_drop
    assert v.drop <= view.validation.max_drop and min(v.contacts_held) >= 1
    assert {s.split("/")[0] for s in v.contact_links} == {"left", "right"}
    assert max(v.penetration) <= view.validation.penetration_tol and v.hands_overlap <= 0.001
    robust = world.robustness(view.robustness, seed=3)
    assert len(robust.directions) == 8 and robust.passed, robust


def test_the_two_hand_world_refuses_before_simulating(optimized, world, sdf):
    left, right = optimized[0]
    # the right hand pushed 3 cm into the box
    deep = np.array(right.wrist)
    deep[:3, 3] += 0.03 * right.wrist[:3, :3] @ np.array([1.0, 0.0, 0.0])
    v = world.validate(left, dataclasses.replace(right, wrist=deep), sdf=sdf)
    assert (v.failure_reason, v.hand, v.steps) == ("penetration_at_start", "right", 0) and v.penetration[1] > 0.005
    # the right hand where the left one is
    onto = dataclasses.replace(right, wrist=left.wrist, pregrasp_wrist=left.pregrasp_wrist)
    v = world.validate(left, onto, sdf=sdf)
    assert v.failure_reason == "hands_overlap" and v.hands_overlap > 0.001 and v.steps == 0
    q = np.array(left.q)
    q[0] = 3.0
    assert world.validate(dataclasses.replace(left, q=q), right).failure_reason == "joint_limits"


def test_a_pair_with_one_hand_away_from_the_box_is_one_handed(optimized, world):
    left, right = optimized[0]
    away = np.array(right.wrist)
    away[:3, 3] += [0.0, 0.0, 0.5]
    pre = np.array(right.pregrasp_wrist)
    pre[:3, 3] += [0.0, 0.0, 0.5]
    v = world.validate(left, dataclasses.replace(right, wrist=away, pregrasp_wrist=pre))
    assert (v.failure_reason, v.hand) == ("one_hand_off_object", "right") and v.steps > 0


# --------------------------------------------------------------------------- convex holds, paired

# a board standing on its long edge: 3 cm thick, too thin for palms on its broad faces to be two hands
SLAB = (0.30, 0.03, 0.10)


@pytest.fixture(scope="module")
def slab_pairs(view, kins):
    slab = make_box(SLAB, mass=0.3, name="slab30x3x10")
    points, normals = sample_surface(slab.surface, 4000, np.random.default_rng(1))
    wide = dataclasses.replace(view.proposals, max_per_category=PAIR_RESERVE * view.pairing.max_pairs)
    left, right = (propose(kin, points, normals, 2, wide, categories=(CONVEX_HOLD,)) for kin in kins)
    return slab, left, right, held_pairs(left, right, *kins, slab.center_of_mass, view.pairing,
                                         view.proposals.nms_radius)


def test_convex_holds_pair_at_the_two_ends_of_a_long_object(view, kins, slab_pairs):
    slab, left, right, pairs = slab_pairs
    assert left and right and 0 < len(pairs) <= view.pairing.max_pairs
    com = np.array(slab.center_of_mass)
    for pair in pairs:
        values = dict(pair.measures)
        assert pair.category == CONVEX_HOLD and pair.name == "convex_hold"
        sites = [np.mean([t.point for t in prop.targets], axis=0) for prop in (pair.left, pair.right)]
        # the centre of mass between the hands, and the left hand on the left of the right one
        assert 0.0 <= values["com_share"] <= 1.0 and (sites[0][0] - com[0]) * (sites[1][0] - com[0]) < 0
        assert values["lateral"] >= MIN_LATERAL and values["wrist_separation"] >= view.pairing.min_wrist_separation
        m = pair_measures(*(hand_axes(kin, prop.wrist, prop.q) for kin, prop in zip(kins, (pair.left, pair.right))))
        assert pair_rejection(m, view.pairing, CONVEX_HOLD) == "" and m.box_overlap <= 0.0
    # the same two holds with the centre of mass beyond one of them do not pair
    pair = pairs[0]
    beyond = np.mean([t.point for t in pair.right.targets], axis=0) * [2.0, 1.0, 1.0]
    assert PAIR_RULES[CONVEX_HOLD](pair.left, pair.right, com, view.pairing) is not None
    assert PAIR_RULES[CONVEX_HOLD](pair.left, pair.right, beyond, view.pairing) is None


def test_a_paired_convex_hold_lifts_the_slab_with_both_hands(view, kins, slab_pairs):
    slab, _, _, pairs = slab_pairs
    sdf = object_sdf(slab, view.sdf)
    w = BimanualHandWorld(*kins, view.validation, LOG)
    try:
        w.set_object(slab)
        verdicts = []
        for pair in pairs[:6]:
            grasps = [HandOptimizer(kin, view.optimization).optimize(sdf, prop)
                      for kin, prop in zip(kins, (pair.left, pair.right))]
            verdicts.append(w.validate(*grasps, sdf=sdf))
            if verdicts[-1].passed:
                break
    finally:
        w.close()
    v = verdicts[-1]
    assert v.passed, [x.failure_reason for x in verdicts]
    assert v.drop <= view.validation.max_drop and {s.split("/")[0] for s in v.contact_links} == {"left", "right"}


# --------------------------------------------------------------------------- the skill

@pytest.fixture(scope="module")
def stages(view, box):
    anchors = [f"{box.asset_id}/part_0"]
    generated = SKILL.generate(box, view, 6, 0, anchors, LOG)
    optimized = SKILL.optimize(generated, box, view, SKILL.optimizer_model(view), LOG)
    world = SKILL.world(view, LOG)
    try:
        world.set_object(box)
        validated = SKILL.validate(world, [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE], "test", view)
    finally:
        world.close()
    return generated, optimized, validated


def test_the_skill_writes_two_hand_candidates(view, box, stages):
    generated, optimized, validated = stages
    assert len(generated) == 6 and [c.candidate_id for c in optimized] == [c.candidate_id for c in generated]
    assert generated[0].candidate_id == f"{box.asset_id[:8]}-bi_dex_grasp-00000"
    for c in generated + optimized:
        params = c.params
        values = dict(params.values)
        assert c.skill == "bi_dex_grasp" and c.sub_skill == c.diversity.contact_mode == CATEGORIES[values["category"]]
        assert c.target.kind == "hand_contacts" and c.anchor_id == f"{box.asset_id}/part_0"
        assert params.end_effectors == EES and len(params.ee_poses) == 2 and len(params.directions) == 2
        assert len(params.joint_positions) == len(params.joint_names) == 32
        assert [n.split("/")[0] for n in params.joint_names] == [EES[0]] * 16 + [EES[1]] * 16
        assert len(params.contacts) == len(params.contact_spheres) == len(params.contact_links) == \
            len(c.target.points) == len(c.target.normals)
        assert all(s.split("/")[0] in EES for s in params.contact_spheres + params.contact_links)
        assert values["wrist_separation"] >= view.pairing.min_wrist_separation
        assert np.linalg.norm(np.subtract(params.ee_poses[0].position, params.ee_poses[1].position)) == \
            pytest.approx(values["wrist_separation"])
    assert all(c.stage == STAGE_GENERATED and not c.trajectory for c in generated)
    feasible = [c for c in optimized if c.stage >= STAGE_IK_FEASIBLE]
    assert feasible
    for c in feasible:
        values = dict(c.params.values)
        for ee in EES:
            assert f"{ee}/J_contact" in values and values[f"{ee}/max_penetration"] <= view.validation.penetration_tol
        assert values["combined_penetration"] == pytest.approx(values[f"{EES[0]}/max_penetration"]
                                                      + values[f"{EES[1]}/max_penetration"])
        assert [w.label for w in c.trajectory] == ["pregrasp", "grasp", "squeeze", "lift"]
        assert all(len(w.ee_poses) == 2 and len(w.joint_positions) == 32 for w in c.trajectory)
        lift = [np.array(w.ee_poses[k].position) - c.params.ee_poses[k].position for k in range(2)
                for w in c.trajectory if w.label == "lift"]
        np.testing.assert_allclose(lift, [[0.0, 0.0, 0.3]] * 2, atol=1e-9)


def test_the_skill_validates_by_lifting_with_both_hands(view, stages):
    _, _, validated = stages
    assert validated and all(c.validation.simulated and c.validation.embodiment == "allegro_right"
                             for c in validated)
    passed = [c for c in validated if c.validation.passed]
    assert passed, [c.validation.failure_reason for c in validated]
    for c in passed:
        m = dict(c.validation.metrics)
        assert c.stage == STAGE_PHYSICS_VALIDATED and m["drop"] <= view.validation.max_drop
        assert m["contacts_held_left"] >= 1 and m["contacts_held_right"] >= 1
        assert m["gravity_tests_passed"] == m["gravity_tests_tried"] == 8 == c.validation.perturbations_passed
        assert np.isfinite(SKILL.rank_score(c)) and SKILL.record(c)["end_effectors"] == list(EES)
        lines = SKILL.sketch(c, view)
        assert len(lines) == 2 * 5 and all(np.asarray(x).ndim == 2 and np.asarray(x).shape[1] == 3 for x in lines)
        # drawn where the hands are: each hand's palm outline next to its wrist
        for k in range(2):
            wrist = wrist_matrix(c.params.ee_poses[k])[:3, 3]
            assert np.linalg.norm(lines[5 * k] - wrist, axis=1).max() < 0.12
    for c in validated:
        reason = c.validation.failure_reason
        for side in ("_left", "_right"):
            reason = reason[:-len(side)] if reason.endswith(side) else reason
        assert c.validation.passed or reason in FAILURES + ("robustness:gravity",), reason


def test_augmented_pairs_jitter_both_hands_of_a_validated_pair(view, box, stages):
    _, _, validated = stages
    passed = [c for c in validated if c.validation.passed]
    copies = SKILL.augment(box, validated, view, 5, None)
    a = view.augmentation
    assert len(copies) == min(len(passed), a.max_parents) * a.per_parent
    assert copies == SKILL.augment(box, validated, view, 5, None)
    parents = {c.candidate_id: c for c in passed}
    for c in copies:
        parent = parents[c.diversity.parent_id]
        assert c.diversity.source == "augmented" and c.stage == STAGE_GENERATED and not c.trajectory
        assert c.candidate_id.startswith(parent.candidate_id + "-a") and c.params.end_effectors == EES
        assert len(c.params.joint_positions) == 32 and len(c.target.points) == len(c.params.contact_spheres)
        # both wrists moved, each a few millimetres to centimetres
        for k in range(2):
            moved = np.linalg.norm(np.subtract(c.params.ee_poses[k].position, parent.params.ee_poses[k].position))
            assert 0.0 < moved < 0.1
    # and the graph's next stage takes them: the optimizer pairs them again
    again = SKILL.optimize(copies[:2], box, view, SKILL.optimizer_model(view), LOG)
    assert [c.candidate_id for c in again] == [c.candidate_id for c in copies[:2]]
    assert all(c.stage >= STAGE_IK_FEASIBLE or c.validation.failure_reason for c in again)
