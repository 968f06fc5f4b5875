"""Dexterous grasps on the full robot: the Panda with the Allegro hand on its flange, executed in PyBullet."""
import dataclasses
import itertools
import logging
import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest

from aa_core import skills
from aa_core.arm.composition import MASSLESS_LINK_MASS, compose_urdf, robot_urdf
from aa_core.embodiment import load_embodiment, resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.hand.description import multi_finger_hand
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import HandOptimizer, OptimizerParams
from aa_core.hand.sdf import SdfParams, sdf_from_parts
from aa_core.hand.validation import HandValidationParams, HandValidationWorld, squeeze_targets
from aa_core.schema import Candidate, Pose
from aa_core.se3 import matrix_to_quat, pose_matrix, quat_to_matrix, rpy_to_matrix, transform
from aa_core.skills.dex_grasp.candidates import hand_params, hand_trajectory
from aa_core.skills.dex_grasp.executor import EpisodeRunner
from test_hand_optimizer import _proposal
from test_hand_validation import _cube

LOG = logging.getLogger("test_dex_rollout")
ARM = tuple(f"panda_joint{i}" for i in range(1, 8))


@pytest.fixture(scope="module")
def allegro():
    return load_embodiment("allegro_right")


@pytest.fixture(scope="module")
def runner(allegro):
    # the skill's view of the file, as the rollout workers build the runner
    r = EpisodeRunner(skills.get("dex_grasp").configure(allegro), LOG)
    yield r
    r.close()


def _cube_rotations():
    """The 24 rotations that map a cube onto itself."""
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = np.zeros((3, 3))
            r[range(3), perm] = signs
            if np.linalg.det(r) > 0:
                yield r


@pytest.fixture(scope="module")
def cube_grasps(allegro):
    """A 6 cm, 50 g cube and validated dex_grasp candidates on it, palm down (the others would hit the table).

    One optimized grasp, turned by the cube's rotations: each copy is the same
    grasp on the same cube, lifted again by the floating hand before it is kept.
    """
    block = allegro.skill_blocks["dex_grasp"]
    hand = multi_finger_hand(allegro, "dex_grasp")
    kin = HandKinematics(hand)
    cube = _cube("cube6cm")
    sdf = sdf_from_parts(cube.collision_parts, SdfParams.from_block(block["sdf"]))
    grasp = HandOptimizer(kin, OptimizerParams.from_block(block["optimization"])).optimize(sdf, _proposal(kin))
    validation = HandValidationParams.from_block(block["validation"])
    squeeze = squeeze_targets(kin, grasp)
    world = HandValidationWorld(kin, validation, LOG)
    world.set_object(cube)
    cands = []
    try:
        for i, r in enumerate(_cube_rotations()):
            if (r @ grasp.wrist[:3, :3] @ [1.0, 0.0, 0.0])[2] > -0.9:     # palm normal (+x) not down
                continue
            t = transform(r)
            turned = dataclasses.replace(
                grasp, wrist=t @ grasp.wrist, pregrasp_wrist=t @ grasp.pregrasp_wrist,
                contacts=tuple(dataclasses.replace(c, point=tuple(r @ c.point), normal=tuple(r @ c.normal))
                               for c in grasp.contacts))
            if world.validate(turned, sdf).passed:
                cands.append(Candidate(candidate_id=f"cube-{i}", skill="dex_grasp", object_id=cube.asset_id,
                                       anchor_id="body", affordance="grasp-for-stability",
                                       params=hand_params([(hand.name, turned, hand)], prefix=False),
                                       trajectory=hand_trajectory([(turned, squeeze)], validation)))
    finally:
        world.close()
    assert len(cands) >= 2
    return cube, cands


def _moved(c: Candidate, offset, cid: str) -> Candidate:
    """``c`` with every wrist pose shifted by ``offset`` (asset frame)."""
    def shift(pose):
        return Pose(tuple(np.add(pose.position, offset)), pose.quat)

    params = dataclasses.replace(c.params, ee_poses=tuple(map(shift, c.params.ee_poses)))
    return c.replace(candidate_id=cid, params=params,
                     trajectory=tuple(dataclasses.replace(w, ee_poses=tuple(map(shift, w.ee_poses)))
                                      for w in c.trajectory))


def _link_poses(body, cid):
    out = {}
    for j in range(p.getNumJoints(body, physicsClientId=cid)):
        st = p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=cid)
        out[p.getJointInfo(body, j, physicsClientId=cid)[12].decode()] = pose_matrix(st[4], st[5])
    return out


# -- the composed robot --------------------------------------------------------------------------


def test_the_embodiment_mounts_the_hand_on_the_panda_flange(allegro):
    mount = allegro.arm.hand_mount
    assert (mount.effector, mount.parent, mount.link) == ("allegro_right", "panda_link8", "wrist")
    assert mount.urdf == allegro.end_effectors["allegro_right"]["urdf"]
    assert allegro.arm.urdf == "pybullet_data://franka_panda/panda.urdf"
    # the Panda file still runs its own URDF, hand included
    panda = load_embodiment("franka_panda").arm
    assert panda.hand_mount is None and robot_urdf(panda) == "pybullet_data://franka_panda/panda.urdf"
    with pytest.raises(ConfigError, match="hand_mount.effector"):
        load_embodiment("allegro_right", overrides={"arm.hand_mount.effector": "shadow_hand"})


def test_the_composed_urdf_is_the_arm_with_the_hand_at_the_mount(allegro):
    mount = allegro.arm.hand_mount
    path = robot_urdf(allegro.arm)
    assert robot_urdf(allegro.arm) == path                     # composed once per content
    robot = ET.parse(path).getroot()
    links = {el.get("name") for el in robot.findall("link")}
    assert {f"panda_link{i}" for i in range(9)} <= links and "panda_hand" not in links and "wrist" in links
    meshes = [m.get("filename") for m in robot.iter("mesh")]
    assert meshes and all(pathlib.Path(f).is_absolute() and pathlib.Path(f).is_file() for f in meshes)
    t_mount = transform(rpy_to_matrix(mount.rpy), mount.xyz)
    hand = multi_finger_hand(allegro, "dex_grasp")
    rng = np.random.default_rng(0)

    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(path, useFixedBase=True, physicsClientId=cid)
        infos = [p.getJointInfo(body, j, physicsClientId=cid) for j in range(p.getNumJoints(body, physicsClientId=cid))]
        movable = [i[1].decode() for i in infos if i[2] != p.JOINT_FIXED]
        assert sorted(movable) == sorted(ARM + hand.joints)
        index = {i[1].decode(): i[0] for i in infos}
        link_index = {i[12].decode(): i[0] for i in infos}
        # the URDF's inertia-less palm and wrist frames weigh 1 g, not PyBullet's default 1 kg
        assert p.getDynamicsInfo(body, link_index["wrist"], physicsClientId=cid)[0] == pytest.approx(MASSLESS_LINK_MASS)
        model = pin.buildModelFromUrdf(path)
        data = model.createData()
        assert model.nq == 23 and sorted(model.names[1:]) == sorted(movable)
        for _ in range(3):
            q = {n: rng.uniform(info[8], info[9]) for n, info in zip(index, infos) if n in movable}
            for n, v in q.items():
                p.resetJointState(body, index[n], v, physicsClientId=cid)
            poses = _link_poses(body, cid)
            # the wrist sits at the mount transform on the flange whatever the joints
            assert np.allclose(np.linalg.inv(poses["panda_link8"]) @ poses["wrist"], t_mount, atol=1e-6)
            qm = pin.neutral(model)
            for n, v in q.items():
                qm[model.joints[model.getJointId(n)].idx_q] = v
            pin.framesForwardKinematics(model, data, qm)
            for link in ("wrist", "link_15.0_tip", "panda_link8"):
                assert np.allclose(data.oMf[model.getFrameId(link)].homogeneous, poses[link], atol=1e-6), link
    finally:
        p.disconnect(cid)


def test_a_mount_must_name_a_flange_link_and_a_rigid_hand_link(allegro):
    arm_urdf = resolve_data_uri(allegro.arm.urdf)
    mount = allegro.arm.hand_mount
    with pytest.raises(ConfigError, match="no link 'panda_link9'"):
        compose_urdf(arm_urdf, dataclasses.replace(mount, parent="panda_link9"))
    with pytest.raises(ConfigError, match="moves with joint 'joint_15.0'"):
        compose_urdf(arm_urdf, dataclasses.replace(mount, link="link_15.0_tip"))
    lifted = dataclasses.replace(mount, xyz=(0.0, 0.0, 0.01))
    assert robot_urdf(dataclasses.replace(allegro.arm, hand_mount=lifted)) != robot_urdf(allegro.arm)


def test_ik_puts_the_wrist_where_a_grasp_asks(runner):
    # palm facing down, fingers pointing away from the robot, over the middle of the table
    goal = transform(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), [0.55, 0.05, 0.15])
    r = runner.model.ik(goal[:3, 3], matrix_to_quat(goal[:3, :3]), seed=0)
    assert r.success, r
    pos, quat = runner.model.fk(r.q)
    assert np.linalg.norm(pos - goal[:3, 3]) < 1e-3 and runner.model.within_limits(r.q)
    assert np.allclose(quat_to_matrix(quat), goal[:3, :3], atol=1e-3)
    # the hand joints are not arm joints: locking them elsewhere moves the fingers, not the wrist
    curled = runner.model.with_fingers(runner.kin.upper)
    assert np.allclose(curled.fk(r.q)[0], pos)
    moved = [np.abs(a[1] - b[1]).max() for a, b in zip(runner.model.link_placements(r.q), curled.link_placements(r.q))]
    names = [o.name for o in runner.model.collision_objects()]
    assert max(m for m, n in zip(moved, names) if n.startswith("link_15.0")) > 0.01
    assert max(m for m, n in zip(moved, names) if n.startswith("panda_")) < 1e-9


# -- episodes ------------------------------------------------------------------------------------


def test_a_validated_grasp_lifts_the_cube_on_the_full_robot(runner, cube_grasps):
    cube, cands = cube_grasps
    r = runner.run(cube, cands, "bank", episode=0, seed=0)
    assert r.success, r.message
    assert r.attempts == 1 and r.first_attempt_succeeded and r.candidate_id in {c.candidate_id for c in cands}
    # the world is the one the verdict came from: the cube is up in the hand, held by fingertips
    w = runner.world
    assert w.object_pose()[0][2] - r.object_pose.position[2] >= runner.ex.success_height
    touching = w.touching_links()
    assert "link_15.0_tip" in touching and len(touching) >= 2
    # the wrist went where the candidate, moved by the settled cube, put it
    done = next(c for c in cands if c.candidate_id == r.candidate_id)
    target = runner.target_of(done, (r.object_pose.position, r.object_pose.quat))
    assert np.allclose(r.grasp_pose.position, target.grasp[:3, 3], atol=1e-9)
    assert np.linalg.norm(runner.model.fk(np.array(r.ik_solution))[0] - target.grasp[:3, 3]) < 1e-3
    # the record: 7 arm and 16 hand columns, the hand commanded to the squeeze targets at the end
    assert r.joint_names == ARM + runner.hand.joints
    q, q_cmd = np.array(r.joint_positions), np.array(r.joint_commands)
    assert q.shape == q_cmd.shape == (len(r.times), 23) and np.all(np.isfinite(q_cmd))
    assert np.allclose(q_cmd[-1, 7:], target.squeeze_q)
    # the fingers stop on the cube short of the targets they are driven past
    assert np.abs(q[-1, 7:] - target.squeeze_q).max() > 0.02
    z = np.array([pose.position[2] for pose in r.object_poses])
    assert z[-1] - z[0] >= runner.ex.success_height and r.approach_side == "top"


def test_fallback_skips_an_unreachable_first_candidate(runner, cube_grasps):
    cube, cands = cube_grasps
    far = _moved(cands[0], (3.0, 0.0, 0.0), "far")
    r = runner.run(cube, [far] + cands, "bank", episode=0, seed=0)
    first = r.attempt_log[0]
    assert (first.candidate_id, first.outcome, first.executed) == ("far", "ik_infeasible", False)
    assert r.success and r.attempts == 1 and r.considered >= 2


def test_fallback_after_a_grasp_that_closes_on_air(runner, cube_grasps):
    cube, cands = cube_grasps
    # 10 cm higher: reachable and free, the fingers close above the cube
    air = _moved(cands[0], (0.0, 0.0, 0.10), "air")
    r = runner.run(cube, [air] + cands, "bank", episode=0, seed=0)
    first = r.attempt_log[0]
    assert first.candidate_id == "air" and first.executed and first.outcome == "failed"
    assert first.detail == "no_contact_after_squeeze"
    assert r.success and r.attempts == 2 and not r.first_attempt_succeeded


def test_retrieval_cuts_hands_that_would_be_in_the_table(runner, cube_grasps):
    cube, cands = cube_grasps
    c = cands[0]
    pose = (np.array([0.55, 0.0, 0.03]), np.array([0.0, 0.0, 0.0, 1.0]))
    kept, cut = runner._targets([c, _moved(c, (0.0, 0.0, -0.05), "sunk")], pose, False)
    assert [k.candidate_id for k, _ in kept] == [c.candidate_id] and cut == 1
    assert runner.lowest_point(kept[0][1]) >= 0.0


def test_the_baseline_samples_palm_down_grasps_over_the_object(runner, cube_grasps):
    cube, _ = cube_grasps
    pose = (np.array([0.5, 0.1, 0.03]), np.array([0.0, 0.0, 0.0, 1.0]))
    cands = runner.baseline_candidates(cube, pose, np.random.default_rng(0), 20)
    for c in cands:
        t = runner.target_of(c, pose, world_frame=True)
        assert t.approach[2] < -0.999                              # palm normal down
        assert t.pregrasp[2, 3] > t.grasp[2, 3] and np.all(t.squeeze_q >= t.grasp_q - 1e-12)
    r = runner.run(cube, [], "baseline", episode=0, seed=0)
    assert r.policy == "baseline" and r.considered >= 1
    assert all(a.candidate_id.startswith("baseline-0-") for a in r.attempt_log)
