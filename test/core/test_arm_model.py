"""Panda arm model: FK against PyBullet, IK, goal-set IK, roll variants, coal collision shapes, spec checks."""
import dataclasses
import math
import pathlib
import sys

import coal
import numpy as np
import pybullet as p
import pytest

# the repository is not installed into the venv; make aa_core importable when
# pytest is run directly (it only puts this test folder on sys.path)
_REPO = pathlib.Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from aa_core.arm.model import ArmModel, ArmSpec, IkResult, LinkGeometry, roll_variants
from aa_core.embodiment import resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.se3 import angle_between, axis_angle_quat, quat_mul, quat_to_matrix

# an arm base that is neither at the origin nor axis-aligned, so base handling is exercised
BASE_POS = (0.3, -0.2, 0.15)
BASE_QUAT = tuple(axis_angle_quat(np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0]), 0.7))
ARM_LINKS = [f"panda_link{i}" for i in range(8)] + ["panda_hand", "panda_leftfinger", "panda_rightfinger"]


@pytest.fixture(scope="module")
def arm():
    return ArmModel(ArmSpec(base_position=BASE_POS, base_quat=BASE_QUAT))


@pytest.fixture(scope="module")
def bullet():
    """The same URDF in PyBullet at the same base pose.

    Yields (client, body, joint index by name, link index by name).
    """
    cid = p.connect(p.DIRECT)
    urdf = resolve_data_uri("pybullet_data://franka_panda/panda.urdf")
    body = p.loadURDF(str(urdf), basePosition=BASE_POS, baseOrientation=BASE_QUAT, useFixedBase=True,
                      physicsClientId=cid)
    assert body >= 0
    joints, links = {}, {}
    for j in range(p.getNumJoints(body, physicsClientId=cid)):
        info = p.getJointInfo(body, j, physicsClientId=cid)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    yield cid, body, joints, links
    p.disconnect(cid)


def _bullet_link_pose(bullet, q, link):
    cid, body, joints, links = bullet
    for name, v in zip(ArmSpec().arm_joints, q):
        p.resetJointState(body, joints[name], float(v), physicsClientId=cid)
    for name in ArmSpec().finger_joints:
        p.resetJointState(body, joints[name], 0.04, physicsClientId=cid)
    st = p.getLinkState(body, links[link], computeForwardKinematics=True, physicsClientId=cid)
    # indices 4, 5: the URDF link frame (0, 1 are the inertial frame)
    return np.array(st[4]), np.array(st[5])


def _random_q(arm, rng):
    return rng.uniform(arm.lower, arm.upper)


# ----------------------------------------------------------------------------
# Forward kinematics


def test_limits_come_from_the_urdf_with_margin(arm):
    m = arm.spec.joint_margin
    assert m > 0
    urdf_lower = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
    urdf_upper = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
    np.testing.assert_allclose(arm.lower, urdf_lower + m)
    np.testing.assert_allclose(arm.upper, urdf_upper - m)
    np.testing.assert_allclose(arm.velocity_limits, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_allclose(arm.effort_limits, [87.0] * 4 + [12.0] * 3)
    assert arm.within_limits(arm.home)


def test_fk_matches_pybullet(arm, bullet):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = _random_q(arm, rng)
        pos, quat = arm.fk(q)
        bpos, bquat = _bullet_link_pose(bullet, q, "panda_hand")
        assert np.linalg.norm(pos - bpos) < 1e-6
        assert angle_between(quat, bquat) < 1e-6
        # the TCP is pybullet_data's panda_grasptarget link
        tpos, tquat = arm.tcp(q)
        gpos, gquat = _bullet_link_pose(bullet, q, "panda_grasptarget")
        assert np.linalg.norm(tpos - gpos) < 1e-6
        assert angle_between(tquat, gquat) < 1e-6


def test_collision_placements_follow_the_links(arm, bullet):
    """Every link's geometry sits at its PyBullet link frame (the right finger's turned by pi about z)."""
    rng = np.random.default_rng(4)
    for _ in range(2):
        q = _random_q(arm, rng)
        placements = dict(arm.link_placements(q))
        links = {g.name: g.link for g in arm.collision_objects()}
        assert set(placements) == set(links)
        for name, pose in placements.items():
            bpos, bquat = _bullet_link_pose(bullet, q, links[name]) if links[name] != "panda_link0" else \
                (np.array(BASE_POS), np.array(BASE_QUAT))
            rot = quat_to_matrix(bquat)
            if links[name] == "panda_rightfinger":
                rot = rot @ quat_to_matrix(axis_angle_quat((0.0, 0.0, 1.0), math.pi))
            assert np.linalg.norm(pose[:3, 3] - bpos) < 1e-6, name
            assert np.abs(pose[:3, :3] - rot).max() < 1e-6, name


def test_jacobian_matches_finite_differences(arm):
    rng = np.random.default_rng(5)
    q = _random_q(arm, rng)
    jac = arm.jacobian(q)
    assert jac.shape == (6, 7)
    p0, q0 = arm.fk(q)
    r0 = quat_to_matrix(q0)
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        p1, q1 = arm.fk(q + dq)
        np.testing.assert_allclose(jac[:3, i], (p1 - p0) / eps, atol=1e-5)
        dr = quat_to_matrix(q1) @ r0.T  # world-frame rotation increment
        w = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]]) / (2 * eps)
        np.testing.assert_allclose(jac[3:, i], w, atol=1e-5)


# ----------------------------------------------------------------------------
# Inverse kinematics


def test_ik_reaches_a_reachable_pose(arm):
    rng = np.random.default_rng(11)
    for _ in range(5):
        q_target = _random_q(arm, rng)
        pos, quat = arm.fk(q_target)
        r = arm.ik(pos, quat)
        assert isinstance(r, IkResult)
        assert r.success
        assert r.position_error <= 1e-4 and r.rotation_error <= 1e-3
        assert arm.within_limits(r.q)
        # the reported errors are the real ones
        got_pos, got_quat = arm.fk(r.q)
        assert np.linalg.norm(got_pos - pos) == pytest.approx(r.position_error, abs=1e-12)
        assert np.linalg.norm(got_pos - pos) <= 1e-4
        assert angle_between(got_quat, quat) <= 1e-3 + 1e-9
        assert r.cost == pytest.approx(np.linalg.norm(r.q - arm.home))


def test_ik_from_a_near_seed_converges_in_few_iterations(arm):
    rng = np.random.default_rng(12)
    q_target = np.clip(arm.home + rng.normal(0.0, 0.3, 7), arm.lower, arm.upper)
    pos, quat = arm.fk(q_target)
    seed = np.clip(q_target + rng.normal(0.0, 0.05, 7), arm.lower, arm.upper)
    r = arm.ik(pos, quat, q0=seed)
    assert r.success and r.attempts == 1
    assert r.iterations <= 15
    assert r.cost == pytest.approx(np.linalg.norm(r.q - seed))


def test_ik_honours_each_tolerance(arm):
    rng = np.random.default_rng(13)
    pos, quat = arm.fk(np.clip(arm.home + rng.normal(0.0, 0.4, 7), arm.lower, arm.upper))
    # a loose position tolerance must not end the solve before the rotation is in
    r = arm.ik(pos, quat, tol_pos=0.05, tol_rot=1e-8)
    assert r.success and r.rotation_error <= 1e-8
    r = arm.ik(pos, quat, tol_pos=1e-8, tol_rot=0.3)
    assert r.success and r.position_error <= 1e-8
    # position within a huge tolerance but the orientation a radian off after one step: a failure
    hp, hq = arm.fk(arm.home)
    turned = quat_mul(hq, axis_angle_quat((0.0, 0.0, 1.0), 1.0))
    r = arm.ik(hp, turned, max_iters=1, restarts=0, tol_pos=1.0, tol_rot=1e-3)
    assert r.position_error <= 1.0 and r.rotation_error > 1e-3
    assert not r.success and r.attempts == 1 and r.iterations == 1


def test_ik_solves_poses_with_joints_on_their_limits(arm):
    """Targets whose configuration has two joints on a limit: where clamping alone stalls."""
    rng = np.random.default_rng(31)
    failed = []
    for k in range(40):
        q = _random_q(arm, rng)
        for i in rng.choice(7, 2, replace=False):
            q[i] = arm.lower[i] if rng.random() < 0.5 else arm.upper[i]
        r = arm.ik(*arm.fk(q))
        if not r.success:
            failed.append((k, r.position_error, r.rotation_error))
        assert arm.within_limits(r.q)
    assert not failed


def test_ik_fails_on_an_unreachable_pose(arm):
    pos, quat = arm.fk(arm.home)
    r = arm.ik(pos + np.array([2.0, 0.0, 0.0]), quat)
    assert not r.success
    assert r.position_error > 1.0
    assert arm.within_limits(r.q)


def test_ik_rejects_malformed_input(arm):
    pos, quat = arm.fk(arm.home)
    with pytest.raises(ConfigError):
        arm.ik(pos, (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ConfigError):
        arm.ik(pos[:2], quat)
    with pytest.raises(ConfigError):
        arm.ik(pos, quat, q0=np.zeros(6))
    with pytest.raises(ConfigError):
        arm.ik(pos, quat, tol_pos=0.0)


def test_goal_set_ik_picks_the_cheaper_goal(arm):
    rng = np.random.default_rng(21)
    q_target = np.clip(arm.home + rng.normal(0.0, 0.4, 7), arm.lower, arm.upper)
    pos, quat = arm.fk(q_target)
    goals = arm.roll_variants(pos, quat, axis=(0.0, 0.0, 1.0), angles=(0.0, math.pi))
    singles = [arm.ik(gp, gq) for gp, gq in goals]
    assert all(r.success for r in singles)
    costs = [r.cost for r in singles]
    assert abs(costs[0] - costs[1]) > 1e-3  # the two are genuinely different solutions
    i, r = arm.goal_set_ik(goals)
    assert i == int(np.argmin(costs))
    assert r.success
    assert r.cost == pytest.approx(min(costs))
    got_pos, got_quat = arm.fk(r.q)
    assert np.linalg.norm(got_pos - goals[i][0]) <= 1e-4
    assert angle_between(got_quat, goals[i][1]) <= 1e-3 + 1e-9
    # order does not matter
    j, r2 = arm.goal_set_ik(goals[::-1])
    assert j == 1 - i and r2.cost == pytest.approx(r.cost)


def test_goal_set_ik_returns_minus_one_when_nothing_is_reachable(arm):
    pos, quat = arm.fk(arm.home)
    far = [(gp + np.array([0.0, 2.0, 0.0]), gq) for gp, gq in arm.roll_variants(pos, quat)]
    i, r = arm.goal_set_ik(far)
    assert i == -1
    assert not r.success and r.position_error > 1.0
    with pytest.raises(ConfigError):
        arm.goal_set_ik([])


def test_roll_variants_keep_the_tcp_and_turn_about_the_approach_axis(arm):
    pos, quat = arm.fk(arm.home)
    tcp = np.asarray(arm.spec.tcp_offset)
    variants = arm.roll_variants(pos, quat, axis=(0.0, 0.0, 1.0), angles=(0.0, 0.5 * math.pi, math.pi))
    assert len(variants) == 3
    r0 = quat_to_matrix(quat)
    for (vp, vq), ang in zip(variants, (0.0, 0.5 * math.pi, math.pi)):
        rv = quat_to_matrix(vq)
        np.testing.assert_allclose(vp + rv @ tcp, pos + r0 @ tcp, atol=1e-12)
        np.testing.assert_allclose(rv[:, 2], r0[:, 2], atol=1e-12)  # same approach direction
        assert angle_between(vq, quat) == pytest.approx(ang, abs=1e-9)
    # closing axis reversed by the half turn
    np.testing.assert_allclose(quat_to_matrix(variants[2][1])[:, 1], -r0[:, 1], atol=1e-12)
    # an axis off the TCP line moves the hand origin but keeps the pivot
    vp, vq = roll_variants(pos, quat, (1.0, 0.0, 0.0), [math.pi], pivot=tcp)[0]
    np.testing.assert_allclose(vp + quat_to_matrix(vq) @ tcp, pos + r0 @ tcp, atol=1e-12)
    assert np.linalg.norm(vp - pos) == pytest.approx(2 * np.linalg.norm(tcp), abs=1e-9)
    with pytest.raises(ConfigError):
        roll_variants(pos, quat, (0.0, 0.0, 0.0), [1.0])


# ----------------------------------------------------------------------------
# Collision geometry


def _coal_tf(pose):
    return coal.Transform3s(pose[:3, :3].copy(), pose[:3, 3].copy())


def test_every_arm_link_has_a_convex_collision_shape(arm):
    objects = arm.collision_objects()
    assert all(isinstance(o, LinkGeometry) for o in objects)
    assert sorted({o.link for o in objects}) == sorted(ARM_LINKS)
    for o in objects:
        assert isinstance(o.geometry, coal.Convex)
        assert o.geometry.num_points >= 4
        assert o.geometry.computeVolume() > 1e-6, o.name
    assert [n for n, _ in arm.link_placements(arm.home)] == [o.name for o in objects]


def test_coal_distance_and_collision_against_a_box(arm):
    objects = {o.link: o for o in arm.collision_objects()}
    hand = objects["panda_hand"]
    pose = dict(arm.link_placements(arm.home))[hand.name]
    world_pts = np.asarray(hand.geometry.points()) @ pose[:3, :3].T + pose[:3, 3]
    origin = pose[:3, 3]
    reach_x = float(world_pts[:, 0].max() - origin[0])  # the hand's extent towards the box
    assert 0.01 < reach_x < 0.15
    # thin in x, wide in y and z: its near face covers the hand's whole outline,
    # so the gap is exactly face to farthest hand point
    half = np.array([0.005, 0.5, 0.5])
    box = coal.Box(*(2 * half))
    box_pose = np.eye(4)
    box_pose[:3, 3] = origin + np.array([0.5 + half[0], 0.0, 0.0])

    req, res = coal.DistanceRequest(), coal.DistanceResult()
    d = coal.distance(hand.geometry, _coal_tf(pose), box, _coal_tf(box_pose), req, res)
    assert d > 0.3
    assert d == pytest.approx(0.5 - reach_x, abs=1e-5)

    creq, cres = coal.CollisionRequest(), coal.CollisionResult()
    assert coal.collide(hand.geometry, _coal_tf(pose), box, _coal_tf(box_pose), creq, cres) == 0
    box_pose[:3, 3] = origin
    cres = coal.CollisionResult()
    assert coal.collide(hand.geometry, _coal_tf(pose), box, _coal_tf(box_pose), creq, cres) > 0
    assert cres.isCollision()


# ----------------------------------------------------------------------------
# Spec validation


@pytest.mark.parametrize("change", [
    {"urdf": ""},
    {"base_position": (0.0, 0.0)},
    {"base_position": (0.0, float("nan"), 0.0)},
    {"base_quat": (0.0, 0.0, 0.0, 0.0)},
    {"ee_link": ""},
    {"tcp_offset": (0.0, 0.0)},
    {"arm_joints": ()},
    {"arm_joints": "panda_joint1"},
    {"arm_joints": ("panda_joint1",) * 7},
    {"finger_joints": ("panda_joint7", "panda_finger_joint1")},
    {"home": (0.0,) * 6},
    {"joint_margin": -0.01},
    {"joint_margin": float("inf")},
    {"finger_open": float("nan")},
    {"joint_weights": (1.0,) * 6},
    {"joint_weights": (1.0,) * 6 + (0.0,)},
])
def test_bad_spec_values_raise(change):
    with pytest.raises(ConfigError):
        ArmSpec(**change)


@pytest.mark.parametrize("change", [
    {"urdf": "/nonexistent/panda.urdf"},
    {"ee_link": "panda_palm"},
    {"arm_joints": ArmSpec().arm_joints[:6] + ("panda_joint9",)},
    {"finger_joints": ("panda_finger_joint1",)},   # joint2 left movable but unlisted
    {"home": (0.0,) * 7},                           # joint4 upper limit is 0, minus the margin
    {"finger_open": 0.05},
    {"joint_margin": 1.9},                          # more than half of joint2's 3.67 rad range
])
def test_bad_spec_against_the_urdf_raises(change):
    with pytest.raises(ConfigError):
        ArmModel(ArmSpec(**change))


def test_spec_is_normalised_and_frozen():
    spec = ArmSpec(base_quat=(0.0, 0.0, 0.0, 2.0), home=list(ArmSpec().home))
    assert spec.base_quat == (0.0, 0.0, 0.0, 1.0)
    assert isinstance(spec.home, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.ee_link = "panda_link7"


def test_fingers_measured_a_hair_past_their_limit_are_clipped_and_a_wrong_value_is_refused(arm):
    """PyBullet's finger joints pass their limit by micrometres; a millimetre past it is a wrong value."""
    held = arm.with_fingers([0.0400036, 0.0400036])
    assert np.allclose(held.finger_positions, 0.04)
    with pytest.raises(ConfigError):
        arm.with_fingers([0.041, 0.041])
