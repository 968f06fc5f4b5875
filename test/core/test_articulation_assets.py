"""Articulated URDFs: scene-synthesizer's seeded assets, their joints against PyBullet's reading of the
same file, the rigid maps of moving parts, and the refusals with their reasons."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest

from aa_core.assets.articulation import handle_pieces, load_articulation, outer_normal
from aa_core.assets.procedural import KINDS, export
from aa_core.errors import AssetError
from aa_core.se3 import quat_to_matrix

SEEDS = (0, 1)


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    folder = tmp_path_factory.mktemp("articulated")
    return {(kind, seed): export(kind, seed, folder) for kind in KINDS for seed in SEEDS}


def _pybullet_joints(path):
    """name -> (type, lower, upper, parent link, child link, joint index); the body; the client."""
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=cid)
    base = p.getBodyInfo(body, physicsClientId=cid)[0].decode()
    out = {}
    for i in range(p.getNumJoints(body, physicsClientId=cid)):
        info = p.getJointInfo(body, i, physicsClientId=cid)
        parent = base if info[16] < 0 else p.getJointInfo(body, info[16], physicsClientId=cid)[12].decode()
        out[info[1].decode()] = (info[2], info[8], info[9], parent, info[12].decode(), i, np.array(info[13]))
    return out, body, cid


def _link_frame(body, i, cid):
    s = p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = quat_to_matrix(s[5]), s[4]
    return t


def test_the_suite_is_seeded_and_every_kind_has_movable_parts(suite, tmp_path):
    assert len(suite) == len(KINDS) * len(SEEDS)
    again = export("cabinet", 0, tmp_path)
    assert again.read_bytes() == suite[("cabinet", 0)].read_bytes()
    assert suite[("cabinet", 0)].read_bytes() != suite[("cabinet", 1)].read_bytes()
    for (kind, seed), path in suite.items():
        art = load_articulation(str(path))
        assert art.joints, (kind, seed)
        for j in art.joints:
            assert j.type in ("revolute", "prismatic") and j.lower < j.upper
            assert j.lower <= j.q0 <= j.upper and j.open_direction in (1.0, -1.0)
            # 70 % of the way from the initial state to the open limit
            assert j.target() == pytest.approx(j.q0 + 0.7 * (j.q_open - j.q0))
            assert abs(np.linalg.norm(j.axis) - 1.0) < 1e-9 and j.child in j.moving
            assert art.pieces_of(j.moving), (kind, j.name)
        # scene-synthesizer names its handles: every drawer and door of a cabinet has one
        if kind in ("cabinet", "base_cabinet", "wall_cabinet", "microwave", "refrigerator", "range", "sink_cabinet"):
            for j in art.joints:
                assert any(piece.named_handle for piece in art.pieces_of(j.moving)), (kind, j.name)


def test_joints_match_pybullets_reading_of_the_same_file(suite):
    for (kind, seed), path in suite.items():
        art = load_articulation(str(path))
        joints, body, cid = _pybullet_joints(path)
        try:
            for j in art.joints:
                kind_pb, lo, hi, parent, child, index, local_axis = joints[j.name]
                assert kind_pb == {"revolute": p.JOINT_REVOLUTE, "prismatic": p.JOINT_PRISMATIC}[j.type]
                assert (lo, hi, parent, child) == pytest.approx((j.lower, j.upper, j.parent, j.child))
                frame = _link_frame(body, index, cid)   # the child's URDF frame: the joint frame at q = 0
                np.testing.assert_allclose(frame[:3, 3], j.pivot, atol=1e-6)
                np.testing.assert_allclose(frame[:3, :3] @ local_axis / np.linalg.norm(local_axis), j.axis,
                                           atol=1e-6)
        finally:
            p.disconnect(cid)


def test_a_moving_parts_rigid_map_follows_the_joint_in_pybullet(suite):
    """The waypoint maps: a revolute part turns about its pivot, a prismatic one slides along its axis."""
    for (kind, seed), path in suite.items():
        art = load_articulation(str(path))
        joints, body, cid = _pybullet_joints(path)
        try:
            for j in art.joints:
                index = joints[j.name][5]
                q = j.target()
                p.resetJointState(body, index, j.q0, physicsClientId=cid)
                initial = _link_frame(body, index, cid)
                p.resetJointState(body, index, q, physicsClientId=cid)
                moved = _link_frame(body, index, cid)
                p.resetJointState(body, index, j.q0, physicsClientId=cid)
                np.testing.assert_allclose(j.motion(q) @ initial, moved, atol=1e-6)
                if j.type == "revolute":
                    # the pivot stays, a point off the axis turns by q - q0
                    np.testing.assert_allclose(j.motion(q)[:3, 3] + j.motion(q)[:3, :3] @ j.pivot, j.pivot,
                                               atol=1e-9)
                    turn = math.acos(np.clip((np.trace(j.motion(q)[:3, :3]) - 1) / 2, -1, 1))
                    assert turn == pytest.approx(abs(q - j.q0), abs=1e-9)
                else:
                    assert np.linalg.norm(j.motion(q)[:3, 3]) == pytest.approx(abs(q - j.q0), abs=1e-9)
        finally:
            p.disconnect(cid)


def test_handles_are_found_from_the_geometry_where_the_file_names_them(suite, tmp_path):
    for (kind, seed), path in suite.items():
        art = load_articulation(str(path))
        for j in art.joints:
            n = outer_normal(art, j)
            # the part's front goes out along the normal as it opens
            moved = j.motion(j.q0 + 0.1 * (j.q_open - j.q0))
            centre = np.mean([pc.mesh.vertices.mean(axis=0) for pc in art.pieces_of(j.moving)], axis=0)
            assert (moved[:3, :3] @ centre + moved[:3, 3] - centre) @ n > 0, (kind, j.name)
            if j.type == "revolute":
                assert abs(n @ np.asarray(j.axis)) < 1e-6
            found = {(pc.link, pc.name) for pc in handle_pieces(art, j)}
            named = {(pc.link, pc.name) for pc in art.pieces_of(j.moving) if pc.named_handle}
            # a dishwasher basket has no handle by name; its front wires stand out as one
            assert found == named if kind != "dishwasher" else named <= found, (kind, seed, j.name)
    # the same cabinet with its handles taken off: nothing stands out of the fronts
    text = suite[("cabinet", 0)].read_text()
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for tag in ("collision", "visual"):
            for elem in [e for e in link.findall(tag) if "handle" in (e.get("name") or "")]:
                link.remove(elem)
    bare = tmp_path / "bare.urdf"
    bare.write_text(ET.tostring(root, encoding="unicode"))
    art = load_articulation(str(bare))
    assert all(handle_pieces(art, j) == () for j in art.joints)


URDF = """<robot name="box">
  <link name="body"><collision><geometry><box size="0.4 0.4 0.4"/></geometry></collision></link>
  <link name="lid">{lid}</link>
  <joint name="hinge" type="{kind}">
    <parent link="body"/><child link="lid"/><origin xyz="0 0.2 0.2"/><axis xyz="1 0 0"/>{limit}
  </joint>
</robot>"""
LID = '<collision><geometry><box size="0.4 0.4 0.01"/></geometry></collision>'


@pytest.mark.parametrize("kind, lid, limit, message", [
    ("revolute", "", '<limit lower="0" upper="1.5"/>', "link 'lid', which has no collision geometry"),
    ("revolute", LID, '<limit lower="0" upper="0"/>', r"zero range \[0.0, 0.0\]"),
    ("revolute", LID, '<limit lower="1" upper="-1"/>', "inverted limits: lower 1.0 > upper -1.0"),
    ("prismatic", LID, "", "joint without <limit>"),
    ("continuous", LID, "", r"no revolute or prismatic joint with limits: nothing to open or close \(hinge: "
                            "continuous joint"),
    ("revolute", '<collision><geometry><mesh filename="lost.obj"/></geometry></collision>',
     '<limit lower="0" upper="1.5"/>', "referenced mesh not found: lost.obj"),
])
def test_a_joint_that_cannot_move_a_part_is_refused_with_its_reason(tmp_path, kind, lid, limit, message):
    path = tmp_path / "box.urdf"
    path.write_text(URDF.format(kind=kind, lid=lid, limit=limit))
    with pytest.raises(AssetError, match=message):
        load_articulation(str(path))


def test_a_lid_hinged_at_a_closed_limit_opens_towards_the_other(tmp_path):
    path = tmp_path / "box.urdf"
    path.write_text(URDF.format(kind="revolute", lid=LID, limit='<limit lower="-2.0" upper="0"/>'))
    (j,) = load_articulation(str(path)).joints
    assert (j.q0, j.q_open, j.q_closed, j.open_direction) == (0.0, -2.0, 0.0, -1.0)
    assert j.pivot == pytest.approx((0.0, 0.2, 0.2)) and j.axis == pytest.approx((1.0, 0.0, 0.0))
    assert j.target() == pytest.approx(-1.4)


def test_a_joint_that_cannot_move_a_part_is_skipped_beside_one_that_can(tmp_path):
    path = tmp_path / "box.urdf"
    good = URDF.format(kind="revolute", lid=LID, limit='<limit lower="0" upper="1.5"/>')
    extra = ('<link name="flap">' + LID + '</link><joint name="stuck" type="revolute"><parent link="body"/>'
             '<child link="flap"/><axis xyz="0 1 0"/><limit lower="0.5" upper="0.5"/></joint></robot>')
    path.write_text(good.replace("</robot>", extra))
    art = load_articulation(str(path))
    assert [j.name for j in art.joints] == ["hinge"]
    assert len(art.skipped) == 1 and art.skipped[0].startswith("stuck: zero range")
