"""Category-conditioned hand proposals on a cube and on the mug."""
import itertools

import numpy as np
import pytest
import trimesh

from aa_core.embodiment import load_embodiment
from aa_core.hand.description import multi_finger_hand
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import HandOptimizer, OptimizerParams
from aa_core.hand.proposals import THUMB, ProposalParams, propose, sample_surface
from aa_core.hand.sdf import SdfParams, sdf_from_parts
from aa_core.schema import MeshData

SIDE = 0.06
PARAMS = ProposalParams()
# m an active sphere may end off the surface after optimization
CONTACT_TOL = 0.003


@pytest.fixture(scope="module")
def hand():
    emb = load_embodiment("allegro_right")
    return emb.skill_blocks["dex_grasp"], HandKinematics(multi_finger_hand(emb, "dex_grasp"))


@pytest.fixture(scope="module")
def cube():
    box = trimesh.creation.box([SIDE] * 3)
    return MeshData(np.asarray(box.vertices), np.asarray(box.faces))


def _run(kin, mesh, seed):
    points, normals = sample_surface(mesh, PARAMS.samples, np.random.default_rng(seed))
    return propose(kin, points, normals, seed, PARAMS)


@pytest.fixture(scope="module")
def shapes(hand, cube, mug):
    _, kin = hand
    return {"cube": (cube, _run(kin, cube, 3)), "mug": (mug.surface, _run(kin, mug.surface, 3))}


@pytest.mark.parametrize("shape", ["cube", "mug"])
def test_proposals_are_spread_on_the_surface_with_opposing_contacts(hand, shapes, shape):
    _, kin = hand
    mesh, props = shapes[shape]
    assert {1, 4} <= {p.category for p in props}
    surface = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    top = mesh.vertices[:, 2].max()
    for cat in (1, 4):
        mine = [p.proposal for p in props if p.category == cat]
        assert 0 < len(mine) <= PARAMS.max_per_category
        # suppression in pose: two kept proposals differ in thumb target or in wrist orientation
        same_contact_other_side = 0
        for a, b in itertools.combinations(mine, 2):
            apart = np.linalg.norm(np.subtract(a.targets[0].point, b.targets[0].point))
            turned = np.arccos(np.clip((np.trace(a.wrist[:3, :3].T @ b.wrist[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
            assert apart >= PARAMS.nms_radius or turned >= PARAMS.nms_angle - 1e-9, (apart, turned)
            same_contact_other_side += apart < PARAMS.nms_radius
        if cat == 4:
            # a convex pair is taken from several of its accessible directions
            assert same_contact_other_side > 0
        for p in mine:
            assert p.targets[0].sphere == THUMB and len(p.targets) >= 2
            assert all(t.sphere.endswith("_tip") for t in p.targets[1:])
            pts = np.array([t.point for t in p.targets])
            _, dist, _ = trimesh.proximity.closest_point(surface, pts)
            assert dist.max() < 1e-3
            thumb_n = np.array(p.targets[0].normal)
            for t in p.targets[1:]:
                assert np.dot(thumb_n, t.normal) < -0.5, (cat, t)
            # the palm faces the contacts
            pose = kin.link_poses(p.wrist, p.q)[kin.link_names.index(kin.hand.palm_link)]
            palm_n = pose[:3, :3] @ np.asarray(kin.hand.palm_normal)
            assert np.dot(pts.mean(axis=0) - pose[:3, 3], palm_n) > 0
            assert p.q.shape == (kin.n_joints,)
            if cat == 1:
                # rim contacts at the top, the wrist above them and the palm facing down
                assert pts[:, 2].min() >= top - PARAMS.rim_band - 1e-9
                assert p.wrist[2, 3] > pts[:, 2].max() and palm_n[2] < -0.5


def test_proposals_are_deterministic_per_seed(hand, cube, shapes):
    _, kin = hand
    again = _run(kin, cube, 3)
    first = shapes["cube"][1]
    assert len(again) == len(first)
    for a, b in zip(first, again):
        assert a.category == b.category and a.proposal.targets == b.proposal.targets
        assert np.array_equal(a.proposal.wrist, b.proposal.wrist)
    other = _run(kin, cube, 4)
    assert [p.proposal.targets for p in other] != [p.proposal.targets for p in first]


def test_an_anchor_restricts_the_samples(hand, cube):
    top = [i for i, f in enumerate(cube.faces) if np.allclose(cube.vertices[f][:, 2], SIDE / 2)]
    points, normals = sample_surface(cube, 200, np.random.default_rng(0), face_indices=top)
    assert np.allclose(points[:, 2], SIDE / 2) and np.allclose(normals, [0, 0, 1])


def test_the_bimanual_category_is_not_a_single_hand_one(hand, cube):
    _, kin = hand
    points, normals = sample_surface(cube, 100, np.random.default_rng(0))
    with pytest.raises(NotImplementedError, match="bimanual"):
        propose(kin, points, normals, 0, PARAMS, categories=(3,))


def test_lower_edge_proposals_reach_under_the_rim_of_a_plate(hand):
    _, kin = hand
    plate = trimesh.creation.box([0.16, 0.12, 0.015])
    points, normals = sample_surface(MeshData(plate.vertices, plate.faces), PARAMS.samples, np.random.default_rng(1))
    props = propose(kin, points, normals, 1, PARAMS, categories=(2,))
    assert len(props) >= 4 and {p.category for p in props} == {2}
    for cp in props:
        thumb, fingers = cp.proposal.targets[0], cp.proposal.targets[1:]
        # thumb on the top face, fingertips under the bottom, all near the outline
        assert thumb.normal[2] > 0.9 and all(t.normal[2] < -0.9 for t in fingers)
        pts = np.array([t.point for t in cp.proposal.targets])
        inside = np.min(np.array([0.08, 0.06]) - np.abs(pts[:, :2]), axis=1)
        assert inside[1:].max() <= PARAMS.perimeter_band + 1e-9
        # the wrist comes in from outside that edge, palm facing inwards
        wrist = cp.proposal.wrist[:3, 3]
        assert np.any(np.abs(wrist[:2]) > np.array([0.08, 0.06]))


def test_a_cube_proposal_optimizes_into_contact(hand, cube, shapes):
    block, kin = hand
    opt = HandOptimizer(kin, OptimizerParams.from_block(block["optimization"]))
    sdf = sdf_from_parts([cube], SdfParams.from_block(block["sdf"]))
    best = next(p for p in shapes["cube"][1] if p.category == 4 and len(p.proposal.targets) == 3)
    grasp = opt.optimize(sdf, best.proposal)
    assert [c.sphere for c in grasp.contacts] == [t.sphere for t in best.proposal.targets]
    assert max(abs(c.gap) for c in grasp.contacts) < CONTACT_TOL, grasp.contacts
