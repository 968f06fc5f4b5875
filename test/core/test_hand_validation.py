"""The floating multi-finger hand lift in PyBullet: what passes, what is refused and what drops."""
import dataclasses
import logging

import numpy as np
import pybullet as p
import pytest
import trimesh

from aa_core.embodiment import load_embodiment
from aa_core.errors import ConfigError
from aa_core.hand.description import multi_finger_hand
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import HandOptimizer, OptimizerParams
from aa_core.hand.sdf import SdfParams, sdf_from_parts
from aa_core.hand.validation import (HandValidationParams, HandValidationWorld, RobustnessParams,
                                     squeeze_targets)
from aa_core.schema import Asset, MeshData
from test_hand_optimizer import SIDE, _proposal

LOG = logging.getLogger("test_hand_validation")
# kg: a light cube, well within what 0.7 N m fingers hold by friction
MASS = 0.05


def _cube(asset_id: str, offset=(0.0, 0.0, 0.0), mass: float = MASS) -> Asset:
    box = trimesh.creation.box([SIDE] * 3)
    mesh = MeshData(box.vertices + np.asarray(offset), box.faces)
    return Asset(asset_id=asset_id, uri=f"mem://{asset_id}", name="cube", source_format="obj", frame_id="cube",
                 scale=1.0, mass=mass, center_of_mass=tuple(float(x) for x in offset), surface=mesh,
                 collision_parts=(mesh,))


@pytest.fixture(scope="module")
def setup():
    emb = load_embodiment("allegro_right")
    block = emb.skill_blocks["dex_grasp"]
    kin = HandKinematics(multi_finger_hand(emb, "dex_grasp"))
    cube = _cube("cube6cm")
    sdf = sdf_from_parts(cube.collision_parts, SdfParams.from_block(block["sdf"]))
    grasp = HandOptimizer(kin, OptimizerParams.from_block(block["optimization"])).optimize(sdf, _proposal(kin))
    return kin, block, sdf, grasp


@pytest.fixture
def world(setup):
    kin, block, _, _ = setup
    w = HandValidationWorld(kin, HandValidationParams.from_block(block["validation"]), LOG)
    w.set_object(_cube("cube6cm"))
    yield w
    w.close()


def _with_joints(grasp, idx, values):
    """``grasp`` with joints ``idx`` set to ``values`` at the grasp and the pregrasp."""
    q, pre = grasp.q.copy(), grasp.pregrasp_q.copy()
    q[idx], pre[idx] = values, values
    return dataclasses.replace(grasp, q=q, pregrasp_q=pre)


def _finger(kin, *names):
    return [kin.hand.joints.index(j) for n in names for j in kin.hand.fingers[n]]


def test_the_block_is_read_and_checked(setup):
    block = setup[1]
    v = HandValidationParams.from_block(block["validation"])
    assert (v.lift_height, v.max_drop, v.penetration_tol) == (0.3, 0.02, 0.005)
    r = RobustnessParams.from_block(block["robustness"])
    assert (r.gravity_directions, r.gravity_scale) == (8, 1.5)
    with pytest.raises(ConfigError, match="protocol"):
        HandValidationParams.from_block({**block["validation"], "protocol": "shake"})
    with pytest.raises(ConfigError, match="lift_steps"):
        HandValidationParams.from_block({**block["validation"], "lift_steps": 0})


def test_the_squeeze_pushes_the_contacts_into_the_object(setup):
    kin, _, sdf, grasp = setup
    target = squeeze_targets(kin, grasp)
    assert np.all(target >= kin.lower) and np.all(target <= kin.upper)
    idx = [kin.sphere_names.index(c.sphere) for c in grasp.contacts]
    before = sdf.distance(kin.sphere_centers(grasp.wrist, grasp.q)[idx])
    after = sdf.distance(kin.sphere_centers(grasp.wrist, target)[idx])
    assert np.all(after < before - 0.002), (before, after)
    # the ring finger has no contact: nothing to squeeze
    ring = _finger(kin, "ring")
    assert np.array_equal(target[ring], grasp.q[ring])


def test_an_optimized_grasp_lifts_the_cube_the_same_way_twice(setup, world):
    kin, block, sdf, grasp = setup
    first = world.validate(grasp, sdf)
    assert first.passed, first
    lifted_z = p.getBasePositionAndOrientation(world.obj, physicsClientId=world.cid)[0][2]
    second = world.validate(grasp, sdf)
    assert second == first
    # the object really went up with the hand, held by the fingers the optimizer placed
    assert lifted_z > 0.3 - 0.02
    assert first.drop <= 0.02 and first.penetration <= 0.005 and first.self_penetration == 0.0
    assert {"link_15.0_tip", "link_3.0_tip"} <= set(first.contact_links) and first.contacts_held >= 2

    robust = world.robustness(RobustnessParams.from_block(block["robustness"]), seed=3)
    assert robust.passed, robust
    assert len(robust.directions) == 8 and np.allclose(np.linalg.norm(robust.directions, axis=1), 1.0)
    # same seed, same state: same loads and slips
    assert world.robustness(RobustnessParams.from_block(block["robustness"]), seed=3) == robust


def test_a_hand_too_weak_for_a_heavy_cube_drops_it(setup):
    kin, block, sdf, grasp = setup
    weak = HandValidationWorld(kin, HandValidationParams.from_block(block["validation"]), LOG, joint_torque=0.01)
    try:
        weak.set_object(_cube("cube6cm_heavy", mass=1.0))
        verdict = weak.validate(grasp, sdf)
    finally:
        weak.close()
    assert verdict.failure_reason == "dropped" and verdict.drop > 0.02, verdict


def test_a_hand_closed_around_air_finds_no_contact(setup, world):
    _, _, _, grasp = setup
    world.set_object(_cube("cube6cm_away", offset=(0.3, 0.0, 0.0)))
    verdict = world.validate(grasp)
    assert verdict.failure_reason == "no_contact_after_squeeze" and verdict.contacts_held == 0, verdict
    # it got as far as the squeeze: refused by the simulation, not before it
    assert verdict.steps > 0
    world.set_object(None)
    assert world.validate(grasp).failure_reason == "no_contact_after_squeeze"


def test_a_hand_inside_the_object_is_refused_before_simulating(setup, world):
    kin, _, sdf, grasp = setup
    palm = kin.sphere_names.index("palm_0_2")
    shift = -kin.sphere_centers(grasp.wrist, grasp.q)[palm]

    def moved(m):
        m = np.array(m)
        m[:3, 3] += shift
        return m

    inside = dataclasses.replace(grasp, wrist=moved(grasp.wrist), pregrasp_wrist=moved(grasp.pregrasp_wrist))
    for field in (None, sdf):
        verdict = world.validate(inside, field)
        assert verdict.failure_reason == "penetration_at_start" and verdict.steps == 0, verdict
        assert verdict.penetration > 0.02


@pytest.mark.parametrize("touching", ["index_and_middle_on_one_face", "one_index_pad"])
def test_fingers_that_touch_without_constraining_drop_it(setup, world, touching):
    kin, _, sdf, grasp = setup
    if touching == "index_and_middle_on_one_face":
        opened, kept = _finger(kin, "thumb"), ("index_tip", "middle_tip")
    else:
        opened, kept = _finger(kin, "thumb", "middle", "ring"), ("index_tip",)
    # fingers swung open to their lower limits clear the cube
    hand = _with_joints(grasp, opened, kin.lower[opened])
    hand = dataclasses.replace(hand, contacts=tuple(c for c in grasp.contacts if c.sphere in kept))
    verdict = world.validate(hand, sdf)
    assert verdict.failure_reason == "dropped" and verdict.drop > 0.02, verdict
    # it did touch after the squeeze (else the reason would be no contact), then lost the cube, and the
    # lift stopped there: a drop past max_drop decides the verdict
    v = world.params
    squeezed = v.pregrasp_steps + v.grasp_steps + v.squeeze_steps
    whole = squeezed + v.settle_steps + v.hold_steps + v.lift_steps
    assert verdict.contacts_held == 0 and squeezed < verdict.steps < whole


def test_joint_limit_violations_are_refused(setup, world):
    kin, _, sdf, grasp = setup
    over = grasp.q.copy()
    over[1] = kin.upper[1] + 0.05
    assert world.validate(dataclasses.replace(grasp, q=over), sdf).failure_reason == "joint_limits"
    under = grasp.pregrasp_q.copy()
    under[12] = kin.lower[12] - 0.05
    verdict = world.validate(dataclasses.replace(grasp, pregrasp_q=under), sdf)
    assert verdict.failure_reason == "joint_limits" and verdict.steps == 0
    with pytest.raises(ConfigError, match="joints"):
        world.validate(dataclasses.replace(grasp, q=grasp.q[:4]), sdf)


def test_fingers_folded_into_each_other_are_refused(setup, world):
    kin, _, sdf, grasp = setup
    # index and middle spread towards each other and half curled: their phalanges cross (7 mm)
    names = ("joint_0.0", "joint_1.0", "joint_2.0", "joint_3.0", "joint_4.0", "joint_5.0", "joint_6.0", "joint_7.0")
    idx = [kin.hand.joints.index(j) for j in names]
    folded = _with_joints(grasp, idx, [kin.lower[idx[0]], 0.5, 0.5, 0.5, kin.upper[idx[4]], 0.5, 0.5, 0.5])
    verdict = world.validate(folded, sdf)
    assert verdict.failure_reason == "self_collision" and verdict.self_penetration > 0.001, verdict


def test_the_gravity_re_tests_catch_a_grasp_that_only_just_lifts(setup):
    kin, block, sdf, grasp = setup
    w = HandValidationWorld(kin, HandValidationParams.from_block(block["validation"]), LOG)
    try:
        # 0.5 kg: the three fingertips lift it straight up (about 5 mm of drop; 0.6 kg is on the
        # 2 cm limit) but not 1.5 g sideways
        w.set_object(_cube("cube6cm_dense", mass=0.5))
        assert w.validate(grasp, sdf).passed
        robust = w.robustness(RobustnessParams.from_block(block["robustness"]), seed=3)
    finally:
        w.close()
    assert not robust.passed and max(robust.slips) > 0.02, robust
    # the directions stop at the first that fails: it decides the verdict
    assert not robust.held[-1] and all(robust.held[:-1]) and len(robust.directions) == len(robust.held)
