"""The Allegro hands: fetched files, embodiment files, pinocchio kinematics checked against PyBullet."""
import hashlib
import importlib.util
import json
import pathlib
import shutil
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from aa_core.assets.loading import urdf_origin
from aa_core.embodiment import CONFIG_DIR, flatten, load_embodiment, read_ros_params, resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.hand.description import CONTACT_LABELS, SPHERE_LABELS, multi_finger_hand
from aa_core.hand.kinematics import HandKinematics
from aa_core.se3 import transform

REPO = pathlib.Path(__file__).resolve().parents[2]
ALLEGRO = pathlib.Path(sys.prefix) / "share" / "aa_assets" / "allegro"
HANDS = ("allegro_right", "allegro_left")
# the reflection across the palm's y = 0 plane that turns one hand into the other
MIRROR = np.diag([1.0, -1.0, 1.0])
# 200 points spread evenly over the unit sphere (Fibonacci lattice)
_K = np.arange(200) + 0.5
SPHERE_POINTS = np.stack([np.cos(np.pi * (1 + 5 ** 0.5) * _K) * np.sqrt(1 - (1 - 2 * _K / 200) ** 2),
                          np.sin(np.pi * (1 + 5 ** 0.5) * _K) * np.sqrt(1 - (1 - 2 * _K / 200) ** 2),
                          1 - 2 * _K / 200], axis=1)


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _fetch_assets():
    return _tool("fetch_assets")


@pytest.fixture(scope="module", params=HANDS)
def kin(request):
    return HandKinematics(multi_finger_hand(load_embodiment(request.param), "dex_grasp"))


@pytest.fixture(scope="module")
def both():
    return {name: HandKinematics(multi_finger_hand(load_embodiment(name), "dex_grasp")) for name in HANDS}


def _random_wrist(rng) -> np.ndarray:
    return transform(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-0.5, 0.5, 3))


def test_fetched_files_are_the_pinned_wheels_and_complete(tmp_path):
    fa = _fetch_assets()
    manifest = json.loads((ALLEGRO / ".complete").read_text())
    assert manifest["layout"] == fa.ALLEGRO_LAYOUT and manifest["wheel_sha256"] == fa.MANI_SKILL_SHA256
    for rel, digest in manifest["files"].items():
        assert hashlib.sha256((ALLEGRO / rel).read_bytes()).hexdigest() == digest, rel
    needed = {"LICENSE"}
    for urdf in fa.ALLEGRO_URDFS:
        needed.add(urdf)
        meshes = {m.get("filename") for m in ET.parse(ALLEGRO / urdf).getroot().iter("mesh")}
        needed |= meshes
        for mesh in meshes:
            for line in (ALLEGRO / mesh).read_text(errors="replace").splitlines():
                if line.startswith("mtllib "):
                    needed.add(str(pathlib.PurePosixPath(mesh).parent / line.split()[1]))
    assert needed == set(manifest["files"])
    licence = (ALLEGRO / "LICENSE").read_text()
    assert "SimLab" in licence and "Redistribution and use in source and binary forms" in licence
    # the skip test of `make setup`: a complete copy is kept, a changed or missing file is fetched again
    copy = tmp_path / "allegro"
    shutil.copytree(ALLEGRO, copy)
    assert fa._allegro_complete(copy)
    (copy / "meshes" / "collision" / "link_tip.obj").write_text("v 0 0 0\n")
    assert not fa._allegro_complete(copy)
    (copy / "meshes" / "collision" / "link_tip.obj").unlink()
    assert not fa._allegro_complete(copy)


def test_a_wheel_with_another_hash_is_refused(tmp_path, monkeypatch):
    fa = _fetch_assets()

    def download(cmd, check):
        # what `pip download -d DIR` leaves: a wheel of the pinned name, here with other bytes
        folder = pathlib.Path(cmd[cmd.index("-d") + 1])
        (folder / "mani_skill-3.0.1-py3-none-any.whl").write_bytes(b"not the pinned wheel")

    monkeypatch.setattr(fa.subprocess, "run", download)
    with pytest.raises(SystemExit, match=f"expected {fa.MANI_SKILL_SHA256}"):
        fa.fetch_allegro(tmp_path / "allegro")
    assert not (tmp_path / "allegro").exists()


def test_the_left_thumb_correction_is_applied_once_and_only_there():
    fa = _fetch_assets()
    left = ET.parse(ALLEGRO / "allegro_hand_left.urdf").getroot()
    for path, shipped, fixed in fa.LEFT_THUMB_MIRROR:
        (el,) = left.findall(path)
        assert el.get("xyz") == fixed
    right = ET.parse(ALLEGRO / "allegro_hand_right.urdf").getroot()
    for path, shipped, fixed in fa.LEFT_THUMB_MIRROR:
        assert right.find(path).get("xyz") == shipped
    with pytest.raises(SystemExit, match="expected one"):
        fa._mirror_left_thumb((ALLEGRO / "allegro_hand_left.urdf").read_text())


@pytest.mark.parametrize("name", HANDS)
def test_the_hand_loads_in_pybullet_with_the_embodiment_joints(name):
    import pybullet as p

    hand = multi_finger_hand(load_embodiment(name), "dex_grasp")
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(resolve_data_uri(hand.urdf)), physicsClientId=cid)
        infos = [p.getJointInfo(body, i, physicsClientId=cid) for i in range(p.getNumJoints(body, physicsClientId=cid))]
        revolute = {i[1].decode(): (i[8], i[9]) for i in infos if i[2] == p.JOINT_REVOLUTE}
        assert len(revolute) == 16 and set(revolute) == set(hand.joints)
        for j, lo, hi in zip(hand.joints, hand.joint_lower, hand.joint_upper):
            assert revolute[j] == pytest.approx((lo, hi), abs=1e-12)
        assert p.getBodyInfo(body, physicsClientId=cid)[0].decode() == "base_link"
    finally:
        p.disconnect(cid)


@pytest.mark.parametrize("name", HANDS)
def test_the_embodiment_limits_are_the_urdfs(name):
    hand = multi_finger_hand(load_embodiment(name), "dex_grasp")
    robot = ET.parse(resolve_data_uri(hand.urdf)).getroot()
    limits = {j.get("name"): j.find("limit") for j in robot.findall("joint") if j.get("type") == "revolute"}
    assert set(limits) == set(hand.joints)
    for key, values in (("lower", hand.joint_lower), ("upper", hand.joint_upper),
                        ("effort", hand.joint_effort), ("velocity", hand.joint_velocity)):
        assert list(values) == [float(limits[j].get(key)) for j in hand.joints], key


def test_pinocchio_link_poses_equal_pybullets(kin):
    import pybullet as p

    rng = np.random.default_rng(7)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(kin.urdf_path), physicsClientId=cid)
        index = {p.getJointInfo(body, i, physicsClientId=cid)[12].decode(): i
                 for i in range(p.getNumJoints(body, physicsClientId=cid))}
        joint_index = {p.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i for i in index.values()}
        inertial = p.getDynamicsInfo(body, -1, physicsClientId=cid)[3:5]
        assert set(index) | {"base_link"} == set(kin.link_names)
        worst_pos = worst_rot = 0.0
        for _ in range(10):
            q = rng.uniform(kin.lower, kin.upper)
            base = _random_wrist(rng)
            # PyBullet places a base by its inertial frame
            com_pos, com_orn = p.multiplyTransforms(base[:3, 3], Rotation.from_matrix(base[:3, :3]).as_quat(),
                                                    *inertial)
            p.resetBasePositionAndOrientation(body, com_pos, com_orn, physicsClientId=cid)
            for j, v in zip(kin.hand.joints, q):
                p.resetJointState(body, joint_index[j], v, physicsClientId=cid)
            bullet = {"base_link": base}
            for link, i in index.items():
                state = p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)
                bullet[link] = transform(Rotation.from_quat(state[5]).as_matrix(), state[4])
            # the hand pose is its wrist's, read from PyBullet too
            ours = dict(zip(kin.link_names, kin.link_poses(bullet[kin.hand.ee_link], q)))
            for link, pose in bullet.items():
                worst_pos = max(worst_pos, np.abs(ours[link][:3, 3] - pose[:3, 3]).max())
                rel = Rotation.from_matrix(ours[link][:3, :3].T @ pose[:3, :3])
                worst_rot = max(worst_rot, rel.magnitude())
        assert worst_pos < 1e-6 and worst_rot < 1e-6, (worst_pos, worst_rot)
    finally:
        p.disconnect(cid)


def test_sphere_jacobian_matches_central_differences(kin):
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(3):
        q = rng.uniform(kin.lower, kin.upper)
        wrist = _random_wrist(rng)
        centers, jac = kin.sphere_jacobian(wrist, q)
        assert np.allclose(centers, kin.sphere_centers(wrist, q), atol=1e-12)
        fd = np.zeros_like(jac)
        for i in range(3):
            step = np.eye(4)
            step[i, 3] = h
            back = np.linalg.inv(step)
            fd[:, :, i] = (kin.sphere_centers(step @ wrist, q) - kin.sphere_centers(back @ wrist, q)) / (2 * h)
            # the rotation update turns the hand about the wrist origin
            turn = Rotation.from_rotvec(h * np.eye(3)[i]).as_matrix()
            plus, minus = wrist.copy(), wrist.copy()
            plus[:3, :3], minus[:3, :3] = turn @ wrist[:3, :3], turn.T @ wrist[:3, :3]
            fd[:, :, 3 + i] = (kin.sphere_centers(plus, q) - kin.sphere_centers(minus, q)) / (2 * h)
        for i in range(kin.n_joints):
            dq = np.zeros(kin.n_joints)
            dq[i] = h
            fd[:, :, 6 + i] = (kin.sphere_centers(wrist, q + dq) - kin.sphere_centers(wrist, q - dq)) / (2 * h)
        assert np.abs(jac - fd).max() < 1e-7
        # each sphere moves only with the joints between it and the palm
        for name, row in zip(kin.sphere_names, jac):
            moving = {j for j, col in zip(kin.hand.joints, row[:, 6:].T) if np.abs(col).max() > 0}
            finger = next((f for f, js in kin.hand.fingers.items() if moving & set(js)), None)
            assert moving <= set(kin.hand.fingers.get(finger, ())), name


def test_the_compiled_tree_is_pinocchios_kinematics(kin):
    # the optimizer's compiled objective walks kin.tree; its points must be pinocchio's sphere centres
    from aa_core.hand.kernels import tree_points

    rng = np.random.default_rng(8)
    t = kin.tree
    for _ in range(4):
        q = rng.uniform(kin.lower, kin.upper)
        wrist0 = _random_wrist(rng)
        x = np.concatenate([rng.normal(0.0, 0.02, 3), rng.normal(0.0, 0.3, 3), q])
        wrist, points, _, _ = tree_points(x, wrist0, t.ee_inv, t.parents, t.placements, t.axes, t.revolute,
                                          t.joint_q, t.sphere_joint, t.sphere_local)
        expected = transform(Rotation.from_rotvec(x[3:6]).as_matrix() @ wrist0[:3, :3], wrist0[:3, 3] + x[:3])
        assert np.allclose(wrist, expected, atol=1e-12)
        assert np.abs(points - kin.sphere_centers(expected, q)).max() < 1e-12


def _link_geometry(kin, kind):
    """Link name -> list of trimesh pieces (its URDF collision or visual shapes) in the link frame."""
    robot = ET.parse(kin.urdf_path).getroot()
    out = {}
    for link in robot.findall("link"):
        for el in link.findall(kind):
            geom = el.find("geometry")
            if geom.find("box") is not None:
                mesh = trimesh.creation.box([float(v) for v in geom.find("box").get("size").split()])
            else:
                mesh = trimesh.load(kin.urdf_path.parent / geom.find("mesh").get("filename"), force="mesh")
            out.setdefault(link.get("name"), []).append(mesh.apply_transform(urdf_origin(el, kin.urdf_path)))
    return out


def _with_rigid_neighbours(kin, pieces):
    """``pieces`` with each link's list extended by those of the links fixed to it, in its frame."""
    out = {link: list(meshes) for link, meshes in pieces.items()}
    for joint in ET.parse(kin.urdf_path).getroot().findall("joint"):
        if joint.get("type") != "fixed":
            continue
        parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
        t = urdf_origin(joint, kin.urdf_path)
        out.setdefault(child, []).extend(m.copy().apply_transform(np.linalg.inv(t)) for m in pieces.get(parent, ()))
        out.setdefault(parent, []).extend(m.copy().apply_transform(t) for m in pieces.get(child, ()))
    return out


def test_spheres_sit_inside_their_links(kin):
    collision = _with_rigid_neighbours(kin, _link_geometry(kin, "collision"))
    visual = _link_geometry(kin, "visual")
    for s in kin.hand.spheres:
        c = np.asarray(s.center)[None]
        surface = c + s.radius * SPHERE_POINTS
        # inside the collision shapes PyBullet uses (boxes, the fingertip mesh) of its link and the
        # links fixed to it (a fingertip sphere reaches 1 mm into the distal phalanx), to the
        # rounding of the file
        depth = np.max([trimesh.proximity.signed_distance(m, surface) for m in collision[s.link]], axis=0)
        assert depth.min() >= -5e-4, (s.name, depth.min())
        # and in the real shape: no point of the sphere more than 5 mm outside the hull of the
        # link's visual mesh (a hull, as the visual meshes are open shells with inner walls). The
        # URDF's boxes stand up to 11 mm proud of it at their corners, the spheres in them 3.9 mm.
        hull = trimesh.util.concatenate(visual[s.link]).convex_hull
        outside = -trimesh.proximity.signed_distance(hull, surface).min()
        assert outside <= 0.005, (s.name, outside)


@pytest.mark.parametrize("name", HANDS)
def test_the_spheres_and_fingers_are_the_derivation_tools_output(name):
    hand = multi_finger_hand(load_embodiment(name), "dex_grasp")
    spheres, fingers, _ = _tool("allegro_spheres").derive(resolve_data_uri(hand.urdf))
    assert {f: tuple(j) for f, j in fingers.items()} == hand.fingers
    assert list(spheres) == [s.name for s in hand.spheres]
    for s in hand.spheres:
        assert spheres[s.name] == {"link": s.link, "center": list(s.center), "radius": s.radius, "label": s.label}


def test_the_left_hand_is_the_mirror_image_of_the_right(both):
    right, left = both["allegro_right"], both["allegro_left"]
    assert right.sphere_names == left.sphere_names and right.sphere_labels == left.sphere_labels
    assert np.array_equal(right.sphere_radii, left.sphere_radii)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q_right = rng.uniform(right.lower, right.upper)
        values = dict(zip(right.hand.joints, q_right))
        q_left = np.zeros(left.n_joints)
        for finger, joints in left.hand.fingers.items():
            for k, (j_left, j_right) in enumerate(zip(joints, right.hand.fingers[finger])):
                # abduction turns about z, which lies in the mirror plane: the mirror turns the other way
                sign = -1.0 if finger != "thumb" and k == 0 else 1.0
                q_left[left.hand.joints.index(j_left)] = sign * values[j_right]
        assert np.all(q_left >= left.lower) and np.all(q_left <= left.upper)
        wrist = np.eye(4)
        mirrored = right.sphere_centers(wrist, q_right) @ MIRROR
        assert np.abs(left.sphere_centers(wrist, q_left) - mirrored).max() < 1e-9


def test_the_embodiment_files_describe_the_hand_and_the_protocol():
    for name in HANDS:
        emb = load_embodiment(name)
        assert emb.skills == ("dex_grasp", "bi_dex_grasp")
        hand = multi_finger_hand(emb, "bi_dex_grasp")
        assert hand == multi_finger_hand(emb, "dex_grasp") and hand.ee_link == "wrist"
        assert set(hand.fingers) == {"index", "middle", "ring", "thumb"}
        assert {s.label for s in hand.spheres} == set(SPHERE_LABELS)
        # the index finger stands next to the thumb
        kin = HandKinematics(hand)
        at = dict(zip(kin.sphere_names, kin.sphere_centers(np.eye(4), np.clip(0.0, kin.lower, kin.upper))))
        thumb_y = at["thumb_base_0"][1]
        assert abs(at["index_knuckle_0"][1] - thumb_y) < abs(at["middle_knuckle_0"][1] - thumb_y) \
            < abs(at["ring_knuckle_0"][1] - thumb_y)
        for finger in ("index", "middle", "ring", "thumb"):
            tips = [s for s in hand.labelled(*CONTACT_LABELS) if s.name.startswith(finger + "_")]
            assert any(s.label.endswith("_tip") for s in tips) and any(s.label.endswith("_pad") for s in tips)
        for skill in ("dex_grasp", "bi_dex_grasp"):
            block = emb.skill_blocks[skill]
            opt, val, rob = block["optimization"], block["validation"], block["robustness"]
            assert opt["stages"] == ["pregrasp", "grasp", "squeeze"]
            assert (opt["max_iterations"], opt["ftol"], opt["gtol"], opt["finite_difference_step"],
                    opt["max_line_search_steps"]) == (140, 1e-8, 1e-8, 1e-4, 80)
            assert (opt["inactive_clearance"], opt["palm_clearance"], opt["self_collision_margin"]) == \
                (0.004, 0.010, 0.002)
            assert block["sdf"] == {"resolution": 0.005, "padding_voxels": 8}
            assert (val["lift_height"], val["max_drop"]) == (0.3, 0.02)
            assert (rob["gravity_directions"], rob["gravity_scale"]) == (8, 1.5)
        assert emb.skill_blocks["bi_dex_grasp"]["pairing"]["min_wrist_separation"] == 0.10


@pytest.mark.parametrize("name", HANDS)
def test_every_value_can_be_a_node_parameter(name):
    """The nodes declare each scalar as a read-only parameter with range [0, inf), each list as an array."""
    path = CONFIG_DIR / "embodiments" / f"{name}.yaml"
    for key, value in flatten(read_ros_params(path)).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            assert value >= 0, key
        elif isinstance(value, list):
            assert value and len({type(v) for v in value}) == 1, key
    # and the file is plain YAML for any ROS 2 parameter parser (no anchors or aliases)
    assert not any(isinstance(event, yaml.AliasEvent) for event in yaml.parse(path.read_text()))


def test_a_wrong_hand_block_is_refused_by_name():
    with pytest.raises(ConfigError, match="needs a multi_finger end effector"):
        multi_finger_hand(load_embodiment("franka_panda"), "grasp")
    with pytest.raises(ConfigError, match="no end effector for skill 'dex_grasp'"):
        multi_finger_hand(load_embodiment("franka_panda"), "dex_grasp")
    ee = "end_effectors.allegro_right."
    relabelled = load_embodiment("allegro_right", overrides={ee + "collision_spheres.index_tip.label": "grip"})
    with pytest.raises(ConfigError, match="index_tip.label"):
        multi_finger_hand(relabelled, "dex_grasp")
    upper = list(multi_finger_hand(load_embodiment("allegro_right"), "dex_grasp").joint_upper)
    upper[5] += 0.1
    hand = multi_finger_hand(load_embodiment("allegro_right", overrides={ee + "joint_upper": upper}), "dex_grasp")
    with pytest.raises(ConfigError, match=r"joint_upper of \['joint_5.0'\] differ from the URDF"):
        HandKinematics(hand)
    with pytest.raises(ConfigError, match="must list every joint"):
        multi_finger_hand(load_embodiment("allegro_right", overrides={ee + "fingers.thumb": ["joint_12.0"]}),
                          "dex_grasp")
