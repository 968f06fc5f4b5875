"""The floating Panda gripper on scene-synthesizer furniture in PyBullet: a door pulled by its handle
opens, the same trajectory pushed on the hinge side does not, a locked joint does not, and a drawer
pulled at an angle jams."""
import logging

import numpy as np
import pytest
import trimesh

from aa_core.assets.articulation import load_articulation
from aa_core.assets.procedural import export
from aa_core.embodiment import load_embodiment
from aa_core.physics.articulation_world import FAILURES, ArticulationWorld
from aa_core.skills import get
from aa_core.skills.articulation.candidates import joint_path

LOG = logging.getLogger("test_articulation_world")
WAYPOINTS = 20


@pytest.fixture(scope="module")
def view():
    return get("articulation").configure(load_embodiment("franka_panda"))


@pytest.fixture(scope="module")
def emb(view):
    return view.hand


@pytest.fixture(scope="module")
def cabinet(tmp_path_factory):
    """A drawer above a door (seed 0 draws a door below the drawer)."""
    art = load_articulation(str(export("cabinet", 0, tmp_path_factory.mktemp("cabinet"))))
    assert sorted(j.type for j in art.joints) == ["prismatic", "revolute"]
    return art


@pytest.fixture(scope="module")
def world(view, cabinet):
    w = ArticulationWorld(view.hand, view.trial, LOG)
    w.set_articulation(cabinet)
    yield w
    w.close()


def handle_grasp(art, joint, emb) -> np.ndarray:
    """The ee_link pose that closes the fingers across the middle of the part's named handle bar, from the front.

    The bar is the handle piece with the longest box; the front is the side of its two short axes
    away from the other handle pieces (the standoffs).
    """
    meshes = [trimesh.Trimesh(pc.mesh.vertices, pc.mesh.faces) for pc in art.pieces_of(joint.moving)
              if pc.named_handle]
    bar = max(meshes, key=lambda m: m.bounding_box_oriented.primitive.extents.max())
    box = bar.bounding_box_oriented.primitive
    axes, order = box.transform[:3, :3], np.argsort(box.extents)[::-1]
    centre = box.transform[:3, 3]
    away = centre - np.mean([m.centroid for m in meshes if m is not bar], axis=0)
    out = max((axes[:, order[1]], axes[:, order[2]]), key=lambda a: abs(a @ away))
    out = out if out @ away > 0 else -out
    close = np.cross(out, axes[:, order[0]])
    t = np.eye(4)
    t[:3, :3] = np.stack([np.cross(close, -out), close, -out], axis=1)   # x, closing y, approach z
    t[:3, 3] = centre - t[:3, :3] @ np.asarray(emb.gripper.tcp_offset)
    return t


def opening_waypoints(joint, contact, target):
    """The paper's analytic waypoints: the contact carried by the part's rigid motion to ``target``."""
    return joint_path(joint, contact, joint.q0, target, WAYPOINTS)


def _joint(art, kind):
    return next(j for j in art.joints if j.type == kind)


def test_a_door_and_a_drawer_pulled_by_their_handles_open(world, cabinet, emb):
    for kind in ("revolute", "prismatic"):
        j = _joint(cabinet, kind)
        contact, target = handle_grasp(cabinet, j, emb), j.target()
        v = world.run(j, target, contact, opening_waypoints(j, contact, target))
        assert v.passed and v.contact_kept, (kind, v)
        assert v.progress >= 0.95 and (v.q_final - j.q0) * j.open_direction > 0
        # each trial starts from the closed part: the same trial, the same verdict
        again = world.run(j, target, contact, opening_waypoints(j, contact, target))
        assert again.passed and again.q_final == pytest.approx(v.q_final, abs=1e-4)


def test_the_same_trajectory_pushed_on_the_hinge_side_fails(world, cabinet, emb):
    door = _joint(cabinet, "revolute")
    handle = handle_grasp(cabinet, door, emb)
    # the gripper, fingers closed, on the door's face next to the hinge instead of at its handle
    hinge_side = handle.copy()
    to_hinge = np.asarray(door.pivot) - handle[:3, 3]
    to_hinge -= (to_hinge @ np.asarray(door.axis)) * np.asarray(door.axis)
    to_hinge -= (to_hinge @ handle[:3, 2]) * handle[:3, 2]
    hinge_side[:3, 3] += to_hinge * (1.0 - 0.03 / np.linalg.norm(to_hinge))
    target = door.target()
    v = world.run(door, target, hinge_side, opening_waypoints(door, hinge_side, target), grasp=False)
    assert not v.passed and v.failure_reason == "not_reached" and v.progress < 0.2, v


def test_a_locked_joint_fails(world, cabinet, emb):
    door = _joint(cabinet, "revolute")
    contact, target = handle_grasp(cabinet, door, emb), door.target()
    v = world.run(door, target, contact, opening_waypoints(door, contact, target), locked=[door.name])
    assert not v.passed and v.failure_reason in FAILURES and abs(v.q_final - door.q0) < 0.01, v


def test_a_drawer_pulled_at_an_angle_jams(world, cabinet, emb):
    drawer = _joint(cabinet, "prismatic")
    contact, target = handle_grasp(cabinet, drawer, emb), drawer.target()
    axis = np.asarray(drawer.axis)
    sideways = np.cross(axis, [0.0, 0.0, 1.0])
    # 50 degrees off the drawer's axis, the full stroke's length
    pull = np.cos(np.radians(50)) * axis + np.sin(np.radians(50)) * sideways / np.linalg.norm(sideways)
    stroke = (target - drawer.q0)
    waypoints = []
    for k in range(1, WAYPOINTS + 1):
        t = contact.copy()
        t[:3, 3] += pull * stroke * k / WAYPOINTS
        waypoints.append(t)
    v = world.run(drawer, target, contact, waypoints)
    assert not v.passed and v.progress < 0.95, v
    straight = world.run(drawer, target, contact, opening_waypoints(drawer, contact, target))
    assert straight.passed, straight
