"""Floating-gripper lift test on a cube and on pybullet_data's mug."""
import dataclasses
import os
import pathlib
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pybullet_data
import pytest
import trimesh

# the repository is not installed into the venv; make aa_core importable when
# pytest is run directly (it only puts this test folder on sys.path)
_REPO = pathlib.Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

from aa_core.embodiment import load_embodiment, resolve_data_uri
from aa_core.errors import ConfigError, SimulationError
from aa_core.floating_gripper import (FAILURE_REASONS, FloatingGripperSim, GraspTrial, TrialResult,
                                      convex_inertia, extract_urdf_subtree)
from aa_core.schema import Asset, MeshData
from aa_core.se3 import matrix_to_quat, quat_to_matrix

CUBE = 0.05
# panda_hand: approach +z, fingers close along y; this turns +z to world -z
TOP_DOWN = (1.0, 0.0, 0.0, 0.0)
TCP = 0.105


def _mesh_data(mesh: trimesh.Trimesh) -> MeshData:
    return MeshData(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64))


def _quat_from_axes(hand_x, hand_y, hand_z):
    r = np.column_stack([hand_x, hand_y, hand_z]).astype(float)
    assert np.isclose(np.linalg.det(r), 1.0)
    return tuple(matrix_to_quat(r))


@pytest.fixture(scope="module")
def emb():
    return load_embodiment("franka_panda")


@pytest.fixture(scope="module")
def cube():
    box = _mesh_data(trimesh.creation.box((CUBE, CUBE, CUBE)))
    return Asset(asset_id="cube5cm", uri="mem://cube5cm", name="cube", source_format="obj",
                 frame_id="cube", scale=1.0, mass=0.2, center_of_mass=(0.0, 0.0, 0.0),
                 surface=box, collision_parts=(box,))


@pytest.fixture(scope="module")
def mug():
    root = pathlib.Path(pybullet_data.getDataPath()) / "objects"
    col = trimesh.load(os.fspath(root / "mug_col.obj"), force="mesh", process=False)
    parts = col.split(only_watertight=False)
    surface = trimesh.load(os.fspath(root / "mug.obj"), force="mesh")
    # mass and centre of mass as stated by mug.urdf's <inertial>
    return Asset(asset_id="pybullet_mug", uri="pybullet_data://objects/mug.urdf", name="mug",
                 source_format="urdf", frame_id="base_link", scale=1.0, mass=1.0,
                 center_of_mass=(0.0, 0.0, 0.0), surface=_mesh_data(surface),
                 collision_parts=tuple(_mesh_data(p) for p in parts))


@pytest.fixture(scope="module")
def sim(emb):
    s = FloatingGripperSim(emb)
    yield s
    s.close()


def _centred_top_down():
    return GraspTrial(position=(0.0, 0.0, TCP), quat=TOP_DOWN, width=CUBE)


def test_top_down_quaternion_points_down():
    r = quat_to_matrix(TOP_DOWN)
    assert np.allclose(r @ [0, 0, 1], [0, 0, -1])


def test_hand_subtree_has_hand_fingers_and_absolute_meshes(emb):
    text = extract_urdf_subtree(resolve_data_uri(emb.gripper.urdf), emb.gripper.ee_link)
    robot = ET.fromstring(text)
    links = {el.get("name") for el in robot.findall("link")}
    joints = {el.get("name") for el in robot.findall("joint")}
    assert links == {"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_grasptarget"}
    assert {"panda_finger_joint1", "panda_finger_joint2"} <= joints
    meshes = [m.get("filename") for m in robot.iter("mesh")]
    assert meshes and all(os.path.isabs(f) and os.path.isfile(f) for f in meshes)


def test_unknown_root_link_is_a_config_error(emb):
    with pytest.raises(ConfigError):
        extract_urdf_subtree(resolve_data_uri(emb.gripper.urdf), "no_such_link")


def test_cube_inertia_matches_solid_box(cube):
    hull = trimesh.convex.convex_hull(cube.collision_parts[0].vertices)
    moments, axes = convex_inertia([hull], cube.mass, cube.center_of_mass)
    assert np.allclose(moments, cube.mass * 2 * CUBE ** 2 / 12.0)
    assert np.isclose(np.linalg.det(axes), 1.0)


def test_run_without_object_raises(emb):
    with FloatingGripperSim(emb) as fresh:
        with pytest.raises(SimulationError):
            fresh.run(_centred_top_down())


def test_centred_top_down_grasp_lifts_cube(sim, cube, emb):
    sim.set_object(cube)
    res = sim.run(_centred_top_down())
    assert isinstance(res, TrialResult)
    assert res.passed, res
    assert res.failure_reason == ""
    assert res.lift >= emb.validation.pass_lift
    assert res.slip < 0.005
    # fingers stop on the cube's sides, not at the open or closed limit
    assert CUBE - 0.004 < res.final_width < CUBE + 0.004
    v = emb.validation
    assert res.steps == v.approach_steps + v.close_steps + v.hold_steps + v.lift_steps


def test_fingers_closing_on_air_beside_cube(sim, cube):
    sim.set_object(cube)
    res = sim.run(GraspTrial(position=(0.10, 0.0, TCP), quat=TOP_DOWN, width=CUBE))
    assert not res.passed
    assert res.failure_reason == "no_contact_after_close"
    assert res.final_width < 0.01


def test_hand_inside_cube_is_penetration(sim, cube):
    sim.set_object(cube)
    res = sim.run(GraspTrial(position=(0.0, 0.0, 0.0), quat=TOP_DOWN, width=CUBE))
    assert not res.passed
    assert res.failure_reason == "penetration_at_start"
    assert res.steps == 0


def test_same_trial_twice_is_deterministic(sim, cube, emb):
    sim.set_object(cube)
    first = sim.run(_centred_top_down())
    second = sim.run(_centred_top_down())
    assert first == second
    # nothing of a different trial leaks into the next one, and a new world agrees
    sim.run(GraspTrial(position=(0.02, 0.0, TCP + 0.02), quat=TOP_DOWN, width=CUBE))
    assert sim.run(_centred_top_down()) == first
    with FloatingGripperSim(emb) as fresh:
        fresh.set_object(cube)
        assert fresh.run(_centred_top_down()) == first


def test_heavy_cube_is_dropped(sim, cube):
    # 100 kg needs ~1 kN of friction; two 70 N fingers at mu 2 give 280 N
    heavy = dataclasses.replace(cube, asset_id="cube5cm_100kg", mass=100.0)
    sim.set_object(heavy)
    res = sim.run(_centred_top_down())
    assert not res.passed
    assert res.failure_reason in ("dropped", "slipped")
    assert res.lift < 0.5
    assert res.failure_reason in FAILURE_REASONS


def test_contact_friction_is_the_protocols(sim, cube):
    # Two 70 N fingers at mu = 2 hold 280 N. With the lift's peak acceleration
    # (about 8.3 m/s^2) 10 kg needs about 180 N and 20 kg about 360 N: the
    # first must hold, the second must slip out. Had Bullet's friction product
    # doubled mu (2 x 2 = 4, 560 N), both would hold.
    for mass, should_pass in ((10.0, True), (20.0, False)):
        sim.set_object(dataclasses.replace(cube, asset_id=f"cube5cm_{mass:g}kg", mass=mass))
        assert sim.run(_centred_top_down()).passed is should_pass, mass


def test_mug_handle_grasp_passes_and_repeats(sim, mug, emb):
    sim.set_object(mug)
    # top-down on the upper handle pieces, fingers closing across its 1 cm thickness (world x)
    quat = _quat_from_axes((0, 1, 0), (1, 0, 0), (0, 0, -1))
    trial = GraspTrial(position=(0.0, 0.065, 0.075 + TCP), quat=quat, width=0.012)
    res = sim.run(trial)
    assert res.passed, res
    assert res.lift >= emb.validation.pass_lift
    assert 0.008 < res.final_width < 0.03
    assert sim.run(trial) == res
    assert sim.steps_per_second(0.05) > 0


def test_mug_body_is_too_wide(sim, mug):
    sim.set_object(mug)
    # the mug body (8.2 cm across) does not fit between the open fingers (8 cm):
    # the open hand around it already overlaps it
    quat = _quat_from_axes((1, 0, 0), (0, -1, 0), (0, 0, -1))
    res = sim.run(GraspTrial(position=(0.0, 0.0, 0.06 + TCP), quat=quat, width=0.082))
    assert not res.passed
    assert res.failure_reason in ("penetration_at_start", "object_moved_on_approach")
