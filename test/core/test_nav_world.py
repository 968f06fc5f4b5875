"""The navigation skill's robots (embodiment files, fetched URDFs) and its PyBullet validation world."""
import importlib.util
import math
import pathlib
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pybullet as p
import pytest
import trimesh

from aa_core.embodiment import load_embodiment, resolve_data_uri
from aa_core.errors import ConfigError
from aa_core.schema import Asset, MeshData
from aa_core.skills import REGISTRY
from aa_core.skills.navigation.robots import robot_from_block, robot_of
from aa_core.skills.navigation.world import SEARCH_MARGIN, NavWorld

REPO = pathlib.Path(__file__).resolve().parents[2]
DRIVES = {"fetch": "differential", "husky": "differential", "racecar": "ackermann", "mobile_panda": "holonomic"}
# the links each robot stands on: the wheels, or the mobile Panda's body base (its column goes through the floor)
STANDS_ON = {"fetch": ("l_wheel_link", "r_wheel_link"),
             "husky": ("front_left_wheel_link", "front_right_wheel_link", "rear_left_wheel_link",
                       "rear_right_wheel_link"),
             "racecar": ("left_rear_wheel", "right_rear_wheel", "left_front_wheel", "right_front_wheel"),
             "mobile_panda": ("body_base_link",)}
# the scene: walls along y = +-1.5 (their inner faces), a table whose top (z 0.70..0.75) starts at x = 1.4
WALL_Y, TABLE_X0, TABLE_TOP = 1.5, 1.4, 0.75
# Husky's widest part at yaw 0: the outer faces of its wheels (0.2854 + 0.1143 / 2 from the axis)
HUSKY_HALF_WIDTH = 0.2854 + 0.1143 / 2


def _box(lo, hi, yaw=0.0, about=(0.0, 0.0)):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    if yaw:
        m.apply_transform(trimesh.transformations.rotation_matrix(yaw, [0, 0, 1], [*about, 0.0]))
    return m


def _asset(meshes, name):
    meshes = list(meshes)
    surface = trimesh.util.concatenate(meshes)
    return Asset(asset_id=name, uri=name, name=name, source_format="test", frame_id=f"asset/{name}", scale=1.0,
                 mass=1.0, center_of_mass=tuple(surface.centroid),
                 surface=MeshData(np.asarray(surface.vertices, float), np.asarray(surface.faces, np.int64)),
                 collision_parts=tuple(MeshData(np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))
                                       for m in meshes))


def room():
    walls = [_box([-3, WALL_Y, 0], [3, WALL_Y + 0.1, 2.5]), _box([-3, -WALL_Y - 0.1, 0], [3, -WALL_Y, 2.5])]
    x0, x1 = TABLE_X0, TABLE_X0 + 0.8
    table = [_box([x0, -0.4, TABLE_TOP - 0.05], [x1, 0.4, TABLE_TOP])]
    table += [_box([x, y, 0], [x + 0.05, y + 0.05, TABLE_TOP - 0.05]) for x in (x0, x1 - 0.05) for y in (-0.4, 0.35)]
    # the scene's own floor slab, top at z = 0: the floor plane stands for it
    floor = [_box([-3, -2, -0.05], [3, 2, 0.0])]
    return _asset(walls + table + floor, "room")


def ring(radius):
    """72 boxes whose inner faces are tangent to the circle ``radius`` about the origin, 2 m tall."""
    n = 72
    side = 2 * radius * math.tan(math.pi / n) * 1.05
    return _asset([_box([radius, -side / 2, 0.0], [radius + 0.05, side / 2, 2.0], yaw=2 * math.pi * k / n)
                   for k in range(n)], f"ring{radius}")


@pytest.fixture(scope="module")
def fetch():
    world = NavWorld(robot_of("fetch"))
    yield world
    world.close()


@pytest.fixture(scope="module")
def husky():
    world = NavWorld(robot_of("husky"))
    world.set_scene(room())
    yield world
    world.close()


# -- embodiment files and URDFs --

def test_the_four_embodiment_files_give_their_robots():
    robots = {name: robot_of(name) for name in DRIVES}
    assert {name: r.base.drive for name, r in robots.items()} == DRIVES
    for name, r in robots.items():
        assert r.base.radius > 0.2 and r.base.max_speed > 0 and r.base.reverse
        # each serves navigation only, and its skill block configures the same robot
        emb = load_embodiment(name)
        assert emb.skills == ("navigation",)
        assert REGISTRY["navigation"].configure(emb).robot == r
    assert robots["husky"].arm is None and robots["racecar"].arm is None
    assert robots["racecar"].base.wheelbase == pytest.approx(0.325) and robots["racecar"].base.max_steer == 1.0
    fetch, panda = robots["fetch"].arm, robots["mobile_panda"].arm
    assert fetch.ee_link == "gripper_link" and len(fetch.joints) == 8 and fetch.joints[0] == "torso_lift_joint"
    assert panda.ee_link == "right_panda_hand_tcp" and panda.joints[0] == "linear_actuator_height"
    home = dict(robots["fetch"].home)
    assert home["torso_lift_joint"] == 0.0 and home["shoulder_pan_joint"] == 1.32
    # the holonomic base is placed by its root link: its virtual base joints are never moved
    for joint in ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint"):
        assert joint not in dict(robots["mobile_panda"].home) and joint not in panda.joints
    with pytest.raises(ConfigError, match="no end effector for skill 'navigation'"):
        robot_of("franka_panda")


@pytest.mark.parametrize("name", sorted(DRIVES))
def test_each_urdf_loads_with_the_joints_its_file_names(name):
    robot = robot_of(name)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(resolve_data_uri(robot.urdf)), useFixedBase=True, physicsClientId=cid)
        infos = [p.getJointInfo(body, i, physicsClientId=cid) for i in range(p.getNumJoints(body, physicsClientId=cid))]
        movable = {i[1].decode(): i for i in infos if i[2] != p.JOINT_FIXED}
        links = {i[12].decode() for i in infos}
        assert {j for j, _ in robot.home} <= set(movable)
        for joint, q in robot.home:
            lo, hi = movable[joint][8:10]
            assert hi < lo or lo - 1e-9 <= q <= hi + 1e-9, (joint, q, lo, hi)
        assert set(STANDS_ON[name]) <= links
        if robot.arm is not None:
            assert set(robot.arm.joints) <= set(movable) and robot.arm.ee_link in links
            kinds = [movable[j][2] for j in robot.arm.joints]
            assert kinds == [p.JOINT_PRISMATIC] + [p.JOINT_REVOLUTE] * 7   # a torso, then a 7-DoF arm
    finally:
        p.disconnect(cid)


def test_the_fetched_robot_folders_are_complete_and_readable_by_pybullet():
    spec = importlib.util.spec_from_file_location("fetch_assets", REPO / "tools" / "fetch_assets.py")
    fa = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fa)
    share = pathlib.Path(sys.prefix) / "share" / "aa_assets"
    for folder, robot in (("fetch", fa.FETCH), ("mobile_panda", fa.MOBILE_PANDA)):
        assert fa._folder_complete(share / folder, robot.layout), folder
        for urdf in robot.urdfs:
            meshes = {m.get("filename") for m in ET.parse(share / folder / urdf).getroot().iter("mesh")}
            assert meshes and all((share / folder / m).is_file() for m in meshes), folder
            assert all(pathlib.PurePosixPath(m).suffix.lower() in (".obj", ".stl", ".dae") for m in meshes)
    # the Panda's visuals the wheel names as .dae but ships as .glb only
    panda = (share / "mobile_panda" / "mobile_panda_single_arm.urdf").read_text()
    assert "franka_description/meshes/visual/link1.obj" in panda and "visual/link1.dae" not in panda


# -- the robots' measured numbers --

@pytest.mark.parametrize("name", sorted(DRIVES))
def test_radius_holds_the_footprint_at_home_and_base_height_puts_it_on_the_floor(name):
    robot = robot_of(name)
    with NavWorld(robot) as world:
        yaws = np.column_stack([np.zeros(6), np.zeros(6), np.linspace(0, 2 * np.pi, 6, endpoint=False)])
        world.set_scene(ring(robot.base.radius + 0.003))
        assert not world.drive(yaws, 0.0).collided
        # and no looser than 1 cm
        world.set_scene(ring(robot.base.radius - 0.01))
        assert world.drive(yaws, 0.0).collided
        world.place([0.3, -0.2, 0.7])
        for link in STANDS_ON[name]:
            index = world._link[link]
            d = min(pt[8] for pt in p.getClosestPoints(world.body, world.floor, 0.05, linkIndexA=index,
                                                       physicsClientId=world.cid))
            # PyBullet keeps a 1 mm margin round the URDF's meshes and cylinders
            assert abs(d) <= 2e-3, (link, d)


def test_place_puts_the_root_frame_at_the_pose(fetch):
    fetch.place([1.0, -2.0, 0.5])
    pos, orn = p.getBasePositionAndOrientation(fetch.body, physicsClientId=fetch.cid)
    assert pos == pytest.approx((1.0, -2.0, 0.005), abs=1e-6)
    assert p.getEulerFromQuaternion(orn)[2] == pytest.approx(0.5)
    # a URDF whose frame is turned from the driving direction, standing higher
    with NavWorld(replace(robot_of("husky"), base_yaw=np.pi / 2, base_height=0.1)) as world:
        world.place([1.0, 2.0, 0.5])
        pos, orn = p.getBasePositionAndOrientation(world.body, physicsClientId=world.cid)
        assert pos == pytest.approx((1.0, 2.0, 0.1), abs=1e-6)
        assert p.getEulerFromQuaternion(orn)[2] == pytest.approx(0.5 + np.pi / 2)


# -- driving --

def test_a_pose_in_the_open_keeps_its_clearance(fetch):
    fetch.set_scene(room())
    assert len(fetch.scene_bodies) == 7                        # the floor slab is left to the floor plane
    d = fetch.drive(np.array([[0.0, 0.0, 0.3]]), 0.1)
    assert (d.collided, d.first_collision, d.clearance_ok, d.checked) == (False, -1, True, 1)
    # nothing nearer than what drive() looks for
    assert d.min_clearance == pytest.approx(0.1 + SEARCH_MARGIN)


def test_driving_under_the_table_top_collides_at_that_pose(fetch):
    fetch.set_scene(room())
    # at x = 1.3 the base is under the table top and the torso, 1.09 m tall, inside it
    path = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [0.8, 0.0, 0.0], [1.3, 0.0, 0.0], [1.8, 0.0, 0.0]])
    d = fetch.drive(path, 0.05)
    assert (d.collided, d.first_collision, d.checked, d.clearance_ok) == (True, 3, 4, False)
    assert d.min_clearance <= 0.0
    # the last pose is checked whatever the stride
    d = fetch.drive(np.vstack([np.zeros((5, 3)), [[1.3, 0.0, 0.0]]]), 0.05, stride=4)
    assert (d.first_collision, d.checked) == (5, 3)
    assert not fetch.drive(path[:3], 0.05).collided


def test_five_cm_from_a_wall_fails_a_ten_cm_clearance(husky):
    pose = [[0.0, WALL_Y - HUSKY_HALF_WIDTH - 0.05, 0.0]]
    d = husky.drive(pose, 0.1)
    assert not d.collided and not d.clearance_ok
    assert d.min_clearance == pytest.approx(0.05, abs=2e-3)
    assert husky.drive(pose, 0.04).clearance_ok
    # turned a quarter, its 1 m long collision box reaches into the wall
    assert husky.drive([[0.0, WALL_Y - HUSKY_HALF_WIDTH - 0.05, np.pi / 2]], 0.1).collided


def test_set_scene_twice_leaves_only_the_second_scene(fetch):
    fetch.set_scene(room())
    box = _asset([_box([-2.5, -0.2, 0.0], [-2.0, 0.2, 1.0])], "box")
    fetch.set_scene(box)
    assert len(fetch.scene_bodies) == 1
    assert p.getNumBodies(physicsClientId=fetch.cid) == 3      # robot, floor plane, the box
    assert not fetch.drive([[1.3, 0.0, 0.0]], 0.0).collided   # where the table was
    assert fetch.drive([[-2.0, 0.0, 0.0]], 0.0).collided
    bodies = fetch.scene_bodies
    fetch.set_scene(box)                                       # the same pieces again: kept
    assert fetch.scene_bodies == bodies


# -- reaching --

def test_fetch_reaches_a_point_over_the_table_top_in_front_of_it_pointing_down(fetch):
    fetch.set_scene(room())
    base = np.array([TABLE_X0 - 0.5, 0.0, 0.0])
    target = np.array([base[0] + 0.6, 0.0, TABLE_TOP + 0.05])
    down = np.array([[0.0, 0.0, -1.0]])
    r = fetch.reach(base, target[None], approaches=down)
    assert r.reached and r.reason == "" and r.target_index == 0 and r.error <= 0.02
    for name, q in r.joints:
        p.resetJointState(fetch.body, fetch._joint[name], q, physicsClientId=fetch.cid)
    assert fetch._axis_error(down[0]) <= np.radians(15)
    # a point in the table's top: the hand would have to be through it
    inside = np.array([base[0] + 0.6, 0.0, TABLE_TOP - 0.03])
    r_in = fetch.reach(base, inside[None], approaches=down)
    assert not r_in.reached and r_in.reason == "arm_collision"
    r = fetch.reach(base, target[None])
    assert [j for j, _ in r.joints] == list(fetch.robot.arm.joints)
    # the configuration found puts the gripper there
    for name, q in r.joints:
        p.resetJointState(fetch.body, fetch._joint[name], q, physicsClientId=fetch.cid)
    ee = p.getLinkState(fetch.body, fetch._ee, computeForwardKinematics=True, physicsClientId=fetch.cid)[4]
    assert np.linalg.norm(np.asarray(ee) - target) <= 0.02
    # and the robot is back at home afterwards: the tucked arm clears the table
    assert not fetch.drive([base], 0.0).collided
    far = np.array([base[0] + 2.0, 0.0, TABLE_TOP])
    r = fetch.reach(base, far[None])
    assert not r.reached and r.reason == "out_of_reach" and r.target_index == -1 and r.error > 0.5
    # the first target in reach is taken
    r = fetch.reach(base, np.stack([far, target]))
    assert r.reached and r.target_index == 1


def test_a_target_the_arm_can_only_reach_through_the_scene_is_an_arm_collision(fetch):
    # a 3 cm slot between two 30 cm slabs: the gripper (not checked) fits, the wrist behind it cannot
    base, target = np.zeros(3), np.array([0.6, 0.0, 0.8])
    slabs = [_box([0.35, -0.6, target[2] - 0.315], [1.1, 0.6, target[2] - 0.015]),
             _box([0.35, -0.6, target[2] + 0.015], [1.1, 0.6, target[2] + 0.315])]
    fetch.set_scene(_asset(slabs, "slot"))
    assert not fetch.drive([base], 0.0).collided
    r = fetch.reach(base, target[None])
    assert not r.reached and r.reason == "arm_collision" and r.error <= 0.02


def test_the_mobile_panda_reaches_with_its_column_and_arm():
    with NavWorld(robot_of("mobile_panda")) as world:
        # above its tucked shoulder (0.42 m) and forward: the column has to rise
        target = np.array([1.5, 1.9, 1.2])
        r = world.reach([1.0, 2.0, 0.0], target[None])
        assert r.reached and r.error <= 0.02
        assert dict(r.joints)["linear_actuator_height"] > 0.1


def test_a_bare_base_has_no_arm(husky):
    r = husky.reach([0.0, 0.0, 0.0], np.array([[1.0, 0.0, 0.7]]))
    assert (r.reached, r.target_index, r.reason, r.joints) == (False, -1, "no_arm", ())


# -- reading blocks --

def _block(**changes):
    block = dict(load_embodiment("fetch").end_effectors["fetch_base"])
    block.update(changes)
    return {k: v for k, v in block.items() if v is not None}


@pytest.mark.parametrize("changes, message", [
    ({"kind": "parallel_jaw"}, "kind must be 'mobile_base'"),
    ({"radius": None}, r"missing \['radius'\]"),
    ({"wheel_radius": 0.06}, r"unknown \['wheel_radius'\]"),
    ({"radius": True}, "radius: expected a finite number"),
    ({"radius": -0.3}, "radius must be > 0"),
    ({"drive": "legged"}, "drive must be one of"),
    ({"home_positions": [0.0]}, "home_positions has 1 values for 12 home_joints"),
    ({"arm_ee_link": ""}, "arm_joints and arm_ee_link come together"),
    ({"wheelbase": 0.4}, "wheelbase and max_steer are for an ackermann base"),
    ({"drive": "ackermann"}, "an ackermann base needs wheelbase > 0"),
    ({"reverse": "yes"}, "reverse: expected true or false"),
    ({"arm_joints": ["torso_lift_joint", "torso_lift_joint"]}, "named more than once"),
])
def test_a_bad_block_is_refused_by_name(changes, message):
    with pytest.raises(ConfigError, match=message):
        robot_from_block("fetch_base", _block(**changes))
    assert robot_from_block("fetch_base", _block()).name == "fetch_base"
