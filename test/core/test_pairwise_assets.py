"""Pairwise assets: seeded peg-hole pairs, hanging supports and loops, the real shape sorter as convex pieces."""
import math
import pathlib

import numpy as np
import pytest
import shapely
import trimesh
from shapely.geometry import Point, Polygon

from aa_core.assets import pairwise_kinds as pk
from aa_core.assets import prismatic as pr
from aa_core.assets.loading import _convex_pieces, load_asset
from aa_core.errors import AssetError, ConfigError
from aa_testing import DATA, MUG_URDF

RAY_MARGIN = 2e-4   # m: rays this far inside a hole's edge must pass, this far outside must hit


def _files(folder: pathlib.Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _hulls(path) -> list:
    """The collision pieces of ``path`` as PyBullet sees them: each one's convex hull."""
    asset = load_asset(str(path))
    return [trimesh.Trimesh(p.vertices, p.faces).convex_hull for p in asset.collision_parts]


def _union(meshes) -> trimesh.Trimesh:
    return trimesh.util.concatenate(meshes)


def _first_hits(mesh: trimesh.Trimesh, origins: np.ndarray, direction) -> np.ndarray:
    """Distance to the first hit of each ray (inf: none)."""
    dirs = np.tile(np.asarray(direction, float), (len(origins), 1))
    locations, rays, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    out = np.full(len(origins), np.inf)
    for loc, ray in zip(locations, rays):
        out[ray] = min(out[ray], float(np.dot(loc - origins[ray], dirs[ray])))
    return out


def _section(meshes, origin, normal, drop: int) -> shapely.Geometry:
    """Union of the meshes' cross-sections by a plane, in the two coordinates other than ``drop``."""
    keep = [k for k in range(3) if k != drop]
    polys = []
    for m in meshes:
        cut = m.section(plane_origin=origin, plane_normal=normal)
        if cut is not None:
            polys += [Polygon(loop[:, keep]).buffer(0) for loop in cut.discrete]
    # pieces touch along shared faces: a tiny buffer closes float seams between them
    grown = shapely.union_all([p.buffer(1e-9, join_style="mitre") for p in polys])
    shrunk = shapely.simplify(grown.buffer(-1e-9, join_style="mitre"), 1e-8)
    parts = [g for g in getattr(shrunk, "geoms", [shrunk]) if g.area > 1e-10]   # mitre slivers at corners
    return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)


def _ring_points(poly: Polygon, offset: float, n: int = 200) -> np.ndarray:
    """(n, 2) points on the boundary of ``poly`` grown by ``offset`` m (negative: shrunk)."""
    ring = poly.buffer(offset, join_style="mitre").exterior
    return np.array([ring.interpolate(t, normalized=True).coords[0] for t in np.linspace(0, 1, n, endpoint=False)])


def _inside_points(poly: Polygon, shrink: float, rng: np.random.Generator, n: int = 300) -> np.ndarray:
    inner = poly.buffer(-shrink, join_style="mitre")
    lo, hi = np.asarray(inner.bounds[:2]), np.asarray(inner.bounds[2:])
    pts = rng.uniform(lo, hi, size=(4 * n, 2))
    pts = pts[shapely.contains_xy(inner, pts[:, 0], pts[:, 1])][:n]
    return np.concatenate([pts, _ring_points(poly, -shrink)])


# --------------------------------------------------------------------------- determinism and loading

def _write_all(folder):
    return [pk.peg_hole("triangle", 0.002, folder, seed=3), pk.peg_hole("round", 0.0005, folder, seed=3, through=True),
            pk.hook(folder, seed=3), pk.mug_tree(folder, seed=3), pk.wall_peg(folder, seed=3), pk.rod(folder, seed=3),
            pk.ring(folder, seed=3)]


def test_same_seed_writes_identical_files_and_another_seed_does_not(tmp_path):
    _write_all(tmp_path / "a")
    _write_all(tmp_path / "b")
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a and a == b
    other = tmp_path / "c"
    pk.peg_hole("triangle", 0.002, other, seed=4)
    pk.hook(other, seed=4)
    c = _files(other)
    assert c["peg_hole_triangle_c2000um_s4/peg.urdf"] != a["peg_hole_triangle_c2000um_s3/peg.urdf"]
    assert c["hook_s4/hook.urdf"] != a["hook_s3/hook.urdf"]
    # files name their meshes relative to themselves: the folder can move
    assert all(b"/tmp" not in data and str(tmp_path).encode() not in data for data in a.values())


def test_clearance_does_not_change_the_drawn_sizes(tmp_path):
    one, two = (pk.peg_hole("square", c, tmp_path, seed=5) for c in (0.001, 0.004))
    assert (one.peg_apothem, one.depth, one.peg_length) == (two.peg_apothem, two.depth, two.peg_length)
    assert one.hole_urdf.parent != two.hole_urdf.parent


def test_every_generated_urdf_loads_with_closed_convex_pieces(tmp_path):
    truths = _write_all(tmp_path)
    urdfs = [u for t in truths for u in ((t.peg_urdf, t.hole_urdf) if hasattr(t, "peg_urdf") else (t.urdf,))]
    for urdf in urdfs:
        asset = load_asset(str(urdf))
        assert asset.warnings == (), urdf
        assert len(asset.collision_parts) == urdf.read_text().count("<collision")
        for part in asset.collision_parts:
            mesh = trimesh.Trimesh(part.vertices, part.faces)
            assert mesh.is_watertight and mesh.is_convex and mesh.volume > 0, urdf
    peg, ring = truths[0], truths[-1]
    for urdf, mass in ((peg.peg_urdf, peg.peg_mass), (ring.urdf, ring.mass)):
        loaded = load_asset(str(urdf)).mass
        assert loaded == pytest.approx(mass) and 0.03 <= loaded <= 0.3


def test_bad_parameters_raise_config_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown shape 'hexagon'"):
        pk.peg_hole("hexagon", 0.001, tmp_path)
    with pytest.raises(ConfigError, match="peg_hole clearance"):
        pk.peg_hole("square", -0.02, tmp_path, size=0.01)
    with pytest.raises(ConfigError, match="mug_tree branches"):
        pk.mug_tree(tmp_path, branches=7)
    with pytest.raises(ConfigError, match="seed"):
        pk.ring(tmp_path, seed=-1)


# --------------------------------------------------------------------------- peg and hole

def _hole_polygon(pair: pk.PegHolePair) -> Polygon:
    """The hole's cross-section half-way down, measured from the block's pieces."""
    pieces = _hulls(pair.hole_urdf)
    section = _section(pieces, (0, 0, -pair.depth / 2), (0, 0, 1), drop=2)
    holes = [Polygon(r) for g in getattr(section, "geoms", [section]) for r in g.interiors]
    assert len(holes) == 1, "the block's pieces must leave exactly one hole"
    return holes[0]


def _peg_polygon(pair: pk.PegHolePair) -> Polygon:
    """The peg's cross-section in the block frame with the peg at its inserted pose."""
    pose = pair.inserted_pose(pair.depth / 2)
    pieces = [p.copy().apply_transform(pose) for p in _hulls(pair.peg_urdf)]
    return _section(pieces, (0, 0, -pair.depth / 4), (0, 0, 1), drop=2)


def _corners(poly: Polygon) -> int:
    """Vertices of ``poly`` that turn (straight angles left out)."""
    ring = np.asarray(poly.exterior.coords)[:-1]
    before, after = ring - np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0) - ring
    turn = before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]
    return int(np.count_nonzero(np.abs(turn) > 1e-12))


def _apothem(poly: Polygon) -> float:
    return float(Point(0.0, 0.0).distance(poly.exterior))


@pytest.mark.parametrize("shape", list(pk.PEG_SHAPES))
@pytest.mark.parametrize("clearance,through", [(0.0005, False), (0.002, True), (0.010, False)])
def test_hole_is_open_and_clearance_is_as_asked(tmp_path, shape, clearance, through):
    pair = pk.peg_hole(shape, clearance, tmp_path, seed=1, through=through)
    hole, peg = _hole_polygon(pair), _peg_polygon(pair)
    assert pair.block_half_width >= pair.hole_apothem + 0.015
    # the hole is the convex polygon asked for (a triangulated side face adds straight-angle vertices)
    assert _corners(hole) == pair.sides
    assert hole.area == pytest.approx(hole.convex_hull.area, rel=1e-6)

    # the pieces fill the square block around the hole without overlapping
    pieces = _hulls(pair.hole_urdf)
    side = 2 * pair.block_half_width
    plate = 0.0 if through else side ** 2 * pk.BOTTOM_PLATE
    assert sum(p.volume for p in pieces) == pytest.approx((side ** 2 - hole.area) * pair.depth + plate, rel=1e-6)
    block = _union(pieces)
    rng = np.random.default_rng(0)
    top = 0.01
    inside = _inside_points(hole, RAY_MARGIN, rng)
    hits = _first_hits(block, np.c_[inside, np.full(len(inside), top)], (0, 0, -1))
    if through:
        assert np.isinf(hits).all()
    else:   # down to the bottom plate, nothing in the way
        assert np.allclose(hits, top + pair.depth, atol=1e-6)
    outside = _ring_points(hole, RAY_MARGIN)
    hits = _first_hits(block, np.c_[outside, np.full(len(outside), top)], (0, 0, -1))
    assert np.allclose(hits, top, atol=1e-6), "just outside the hole the ray must hit the top face"

    measured = _apothem(hole) - _apothem(peg)
    assert measured == pytest.approx(clearance, abs=1e-4)
    assert hole.contains(peg)
    assert peg.exterior.distance(hole.exterior) == pytest.approx(clearance, abs=1e-4)


def test_negative_clearance_makes_a_peg_that_does_not_fit(tmp_path):
    pair = pk.peg_hole("square", -0.001, tmp_path, seed=2)
    hole, peg = _hole_polygon(pair), _peg_polygon(pair)
    assert _apothem(hole) - _apothem(peg) == pytest.approx(-0.001, abs=1e-4)
    assert not hole.contains(peg) and peg.difference(hole).area > 0


def test_peg_falls_into_a_wide_hole_and_stays_on_a_narrow_one(tmp_path):
    """In PyBullet: 4 mm per side goes to the bottom; a peg 1 mm wider than its hole rests on top."""
    import pybullet as p

    from aa_core.se3 import matrix_to_quat

    for clearance, goes_in in ((0.004, True), (-0.001, False)):
        pair = pk.peg_hole("round", clearance, tmp_path, seed=0)
        cid = p.connect(p.DIRECT)
        try:
            p.setGravity(0, 0, -9.81, physicsClientId=cid)
            block = p.loadURDF(str(pair.hole_urdf), useFixedBase=True, physicsClientId=cid)
            assert len(p.getCollisionShapeData(block, -1, physicsClientId=cid)) == pair.sides + 1
            pose = pair.inserted_pose(-0.005)
            peg = p.loadURDF(str(pair.peg_urdf), pose[:3, 3].tolist(), matrix_to_quat(pose[:3, :3]).tolist(),
                             physicsClientId=cid)
            for _ in range(480):
                p.stepSimulation(physicsClientId=cid)
            tip = p.getBasePositionAndOrientation(peg, physicsClientId=cid)[0][2] - pair.peg_length / 2
        finally:
            p.disconnect(cid)
        if goes_in:
            assert tip < -pair.depth + 0.004
        else:
            assert tip > -0.001


def test_insertion_suite_size(tmp_path):
    cases = pk.insertion_suite([0, 1], tmp_path)
    assert len(cases) == 2 * (3 * 3 + 1)
    assert {(t.shape, t.clearance) for _, _, t in cases} == {
        (s, c) for s in pk.PEG_SHAPES for c in (0.001, 0.002, 0.004)}
    assert sum(hole.name == "box_hole.urdf" for _, hole, _ in cases) == 2
    assert all(peg.is_file() and hole.is_file() for peg, hole, _ in cases)


# --------------------------------------------------------------------------- hanging

def _contains(pieces, points) -> np.ndarray:
    return np.any([m.contains(points) for m in pieces], axis=0)


def _perpendicular(d) -> np.ndarray:
    d = np.asarray(d)
    other = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(d, other)
    return u / np.linalg.norm(u)


@pytest.mark.parametrize("make", [pk.hook, pk.wall_peg, pk.mug_tree, pk.rod])
def test_supports_are_where_the_truth_says(tmp_path, make):
    for seed in range(3):
        truth = make(tmp_path, seed=seed)
        pieces = _hulls(truth.urdf)
        for s in truth.supports:
            assert s.kind in pk.SUPPORT_KINDS
            d = np.asarray(s.direction)
            assert np.linalg.norm(d) == pytest.approx(1.0)
            assert math.degrees(math.asin(d[2])) == pytest.approx(s.tilt_deg)
            along = np.asarray(s.root) + np.outer(np.linspace(0.05, 0.95, 10) * s.length, d)
            assert _contains(pieces, along).all(), "the rod's axis must lie inside its pieces"
            # the rod has the stated radius: 0.5 mm outside its surface, half-way along, is free
            u = _perpendicular(d)
            mid = np.asarray(s.root) + 0.5 * s.length * d
            ring = [mid + (s.radius + 5e-4) * (math.cos(a) * u + math.sin(a) * np.cross(d, u))
                    for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
            assert not _contains(pieces, np.array(ring)).any()
            beyond = s.tip + (s.radius + 0.003) * d
            assert not _contains(pieces, beyond[None])[0] or s.kind == "rail"


def test_hook_tips_are_above_04_m(tmp_path):
    for seed in range(5):
        for truth in (pk.hook(tmp_path, seed=seed), pk.wall_peg(tmp_path, seed=seed)):
            s = truth.supports[0]
            assert s.tip[2] > 0.4 and s.root[2] > 0.4
            assert load_asset(str(truth.urdf)).bounds[0, 2] >= 0.4
            assert (s.tip_stub > 0) == (truth.kind == "hook")
    flat = pk.hook(tmp_path, seed=0, tip=False)
    assert flat.urdf != pk.hook(tmp_path, seed=0).urdf and flat.supports[0].tip_stub == 0


def test_mug_tree_branches_differ_in_height_and_azimuth(tmp_path):
    for seed in range(4):
        truth = pk.mug_tree(tmp_path, seed=seed)
        assert 2 <= len(truth.supports) <= 4
        heights = [s.root[2] for s in truth.supports]
        assert heights == sorted(heights) and min(np.diff(heights)) > 0.012
        azimuths = [math.atan2(s.direction[1], s.direction[0]) for s in truth.supports]
        gaps = [abs((a - b + math.pi) % (2 * math.pi) - math.pi) for a, b in zip(azimuths, azimuths[1:])]
        assert min(gaps) > 0.5
        assert all(0.06 <= s.length <= 0.09 and 20 <= s.tilt_deg <= 40 for s in truth.supports)


def _loop_is_free(loop: pk.LoopTruth, pieces) -> None:
    """No piece within the inner radius (less 0.2 mm) of the loop's centre; some piece 0.5 mm beyond it."""
    axis = np.asarray(loop.axis)
    u = _perpendicular(axis)
    w = np.cross(axis, u)
    angles = np.linspace(0, 2 * math.pi, 180, endpoint=False)

    def circle(r):
        return np.asarray(loop.center) + r * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * w)

    assert not _contains(pieces, circle(loop.inner_radius - RAY_MARGIN)).any()
    assert _contains(pieces, circle(loop.inner_radius + 5e-4)).any()


def test_ring_is_a_closed_loop_of_the_stated_inner_radius(tmp_path):
    for seed in range(3):
        loop = pk.ring(tmp_path, seed=seed)
        pieces = _hulls(loop.urdf)
        assert 12 + 1 <= len(pieces) <= 16 + 1
        _loop_is_free(loop, pieces)
        # the section through the loop's plane is one solid around one hole: the loop is closed
        section = _section(pieces, loop.center, loop.axis, drop=1)
        assert section.geom_type == "Polygon" and len(section.interiors) == 1
        assert 0.03 <= loop.mass <= 0.3
        assert _contains(pieces, np.asarray(loop.grip_center)[None])[0]


def test_mug_loads_and_its_handle_is_a_loop(mug):
    assert len(mug.collision_parts) == 6
    loop = pk.mug_loop()
    assert loop.urdf == MUG_URDF and loop.mass == pytest.approx(1.0)
    assert loop.center[1] > 0.041 and 0.012 < loop.inner_radius < 0.02
    _loop_is_free(loop, [trimesh.Trimesh(p.vertices, p.faces) for p in mug.collision_parts])


def _hang(loop: pk.LoopTruth, support: pk.SupportTruth) -> float:
    """Hang ``loop`` on the support's rod in PyBullet for 3 s; then the loop centre's distance (m) to the rod axis."""
    import pybullet as p

    from aa_core.se3 import matrix_to_quat, quat_to_matrix

    s = support.supports[0]
    d = np.asarray(s.direction)
    up = np.array([0.0, 0.0, 1.0]) - d * d[2]
    up /= np.linalg.norm(up)
    # the loop's axis along the rod, its +z (ring: away from the handle; mug: up) towards world up
    axis, e = np.asarray(loop.axis), np.array([0.0, 0.0, 1.0])
    rotation = np.c_[d, up, np.cross(d, up)] @ np.c_[axis, e, np.cross(axis, e)].T
    on_rod = np.asarray(s.root) + 0.6 * s.length * d
    centre = on_rod - up * (loop.inner_radius - s.radius - 0.001)
    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.loadURDF(str(support.urdf), useFixedBase=True, physicsClientId=cid)
        body = p.loadURDF(str(loop.urdf), (centre - rotation @ np.asarray(loop.center)).tolist(),
                          matrix_to_quat(rotation).tolist(), physicsClientId=cid)
        for _ in range(720):
            p.stepSimulation(physicsClientId=cid)
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        # PyBullet reports the base's inertial frame; the URDF frame is offset by the <inertial> origin
        com = np.asarray(p.getDynamicsInfo(body, -1, physicsClientId=cid)[3])
    finally:
        p.disconnect(cid)
    turned = quat_to_matrix(quat)
    now = np.asarray(pos) - turned @ com + turned @ np.asarray(loop.center)
    rel = now - np.asarray(s.root)
    return float(np.linalg.norm(rel - np.dot(rel, d) * d))


def test_ring_and_mug_stay_on_a_hook_and_a_wall_peg(tmp_path):
    ring = pk.ring(tmp_path, seed=0)
    for loop, support in ((ring, pk.hook(tmp_path, seed=0)), (pk.mug_loop(), pk.wall_peg(tmp_path, seed=0))):
        # still hanging: the loop's centre stays near the rod (a loop that slips off falls metres in 3 s;
        # a tilted loop, or the mug's non-circular opening, may leave it beyond one inner radius)
        assert _hang(loop, support) < 2 * loop.inner_radius, (loop.kind, support.kind)


def test_hanging_suite_size_and_fit(tmp_path):
    cases = pk.hanging_suite([0, 1], tmp_path)
    assert len(cases) == 2 * 3 * 3
    for active, passive, case in cases:
        assert active.is_file() and passive.is_file()
        # every loop threads every support of its case with room to spare
        assert all(case.loop.inner_radius > s.radius + 0.004 for s in case.support.supports)
    assert {c.support.kind for _, _, c in cases} == {"hook", "mug_tree", "wall_peg"}


# --------------------------------------------------------------------------- prismatic pieces and the sorter

def test_prismatic_pieces_of_an_extruded_plate_with_a_hole():
    plate = Polygon([(0, 0), (0.1, 0), (0.1, 0.08), (0, 0.08)], [[(0.03, 0.02), (0.06, 0.02), (0.045, 0.05)]])
    mesh = trimesh.creation.extrude_polygon(plate, 0.02)
    pieces = pr.prismatic_pieces(mesh)
    assert all(p.is_watertight and p.is_convex for p in pieces)
    assert sum(p.volume for p in pieces) == pytest.approx(mesh.volume, rel=1e-6)
    # Hertel-Mehlhorn: far fewer pieces than the triangulation's 7 triangles
    assert 3 <= len(pieces) <= 5
    hits = _first_hits(_union(pieces), np.array([[0.045, 0.03, 0.05]]), (0, 0, -1))
    assert np.isinf(hits).all()


def test_prismatic_pieces_refuses_a_mesh_that_is_no_prism():
    with pytest.raises(AssetError, match="not prismatic"):
        pr.prismatic_pieces(trimesh.creation.icosphere(radius=0.05), where="sphere")
    with pytest.raises(ConfigError, match="axis"):
        pr.prismatic_pieces(trimesh.creation.box(extents=(0.1, 0.1, 0.1)), axis="w")


@pytest.fixture(scope="module")
def sorter(tmp_path_factory):
    return pr.shape_sorter(tmp_path_factory.mktemp("sorter"))


def test_sorter_pieces_keep_the_volume(sorter):
    mesh = trimesh.load(str(DATA / "toys" / "shape_sorter.obj"), force="mesh", process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    pieces = _hulls(sorter)
    assert sum(p.volume for p in pieces) == pytest.approx(mesh.volume, rel=0.02)
    assert len(pieces) > 3
    # loaded as it ships, the sorter is one hull: the holes are closed
    assert len(load_asset(str(DATA / "toys" / "shape_sorter.obj")).collision_parts) == 1


def test_sorter_holes_stay_open(sorter):
    pieces = _hulls(sorter)
    whole = _union(pieces)
    section = _section(pieces, (0, 0, 0.39), (0, 0, 1), drop=2)
    holes = [Polygon(r) for r in section.interiors]
    assert len(holes) == 3
    rng = np.random.default_rng(1)
    for truth in pr.sorter_holes():
        hole = next(h for h in holes if h.contains(Point(truth.entry_center[:2])))
        inside = _inside_points(hole, 5e-4, rng, n=100)
        hits = _first_hits(whole, np.c_[inside, np.full(len(inside), 0.45)], (0, 0, -1))
        # through the top wall and the empty box, onto the bottom wall's top (z = 0.02)
        assert np.allclose(hits, 0.45 - 0.0201, atol=2e-4), truth.shape
        outside = _ring_points(hole, 5e-4)
        hits = _first_hits(whole, np.c_[outside, np.full(len(outside), 0.45)], (0, 0, -1))
        assert np.allclose(hits, 0.05, atol=1e-6), truth.shape


def test_sorter_pegs_fit_their_holes_with_the_measured_clearance(sorter):
    pieces = _hulls(sorter)
    section = _section(pieces, (0, 0, 0.39), (0, 0, 1), drop=2)
    holes = [Polygon(r) for r in section.interiors]
    for truth in pr.sorter_holes():
        assert 0.001 < truth.clearance < 0.007
        hole = next(h for h in holes if h.contains(Point(truth.entry_center[:2])))
        peg = [m.copy() for m in _hulls(sorter.parent / f"{truth.peg}.urdf")]
        for m in peg:
            m.apply_translation((truth.entry_center[0], truth.entry_center[1], 0.39))
        peg_section = _section(peg, (0, 0, 0.39), (0, 0, 1), drop=2)
        assert hole.contains(peg_section)
        assert peg_section.exterior.distance(hole.exterior) == pytest.approx(truth.clearance, abs=1e-4)


@pytest.mark.parametrize("name", ["cube", "prism", "cylinder"])
def test_sorter_pegs_load(sorter, name):
    for path in (DATA / "toys" / f"{name}.obj", sorter.parent / f"{name}.urdf"):
        asset = load_asset(str(path))
        assert len(asset.collision_parts) == 1
        part = trimesh.Trimesh(asset.collision_parts[0].vertices, asset.collision_parts[0].faces)
        assert part.is_watertight and 2e-4 < part.volume < 6e-4
        assert 0.03 <= asset.mass <= 0.3


def test_face_soup_is_welded_only_when_no_piece_comes_out():
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    soup = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)
    warnings = []
    pieces = _convex_pieces(soup, "soup.obj", warnings)
    assert len(pieces) == 1 and pieces[0].volume == pytest.approx(box.volume)
    assert any("welded" in w for w in warnings)
    # two separate boxes split into two pieces, as before, with no welding
    two = trimesh.util.concatenate([box, box.copy().apply_translation((0.1, 0, 0))])
    warnings = []
    assert len(_convex_pieces(two, "two.obj", warnings)) == 2 and warnings == []


# --------------------------------------------------------------------------- scene-synthesizer's assets

@pytest.mark.parametrize("seed", [0, 1, 4])
def test_a_scene_synthesizer_mug_keeps_its_handle_open_and_is_found_as_a_loop(tmp_path, seed):
    from aa_core.skills.pairwise.frames import loop_frames

    truth = pk.synth_mug(tmp_path, seed)
    mug = load_asset(str(truth.urdf))
    assert len(mug.collision_parts) > 2 and abs(mug.mass - truth.mass) < 1e-9
    assert min(np.asarray(p.vertices)[:, 2].min() for p in mug.collision_parts) == pytest.approx(0.0, abs=1e-9)
    assert 0.008 < truth.inner_radius < 0.03 and truth.center[0] > 0.03
    loop = max(loop_frames(mug), key=lambda f: f.score)
    assert abs(abs(loop.axis[1]) - 1.0) < 1e-3
    # the loop found is a circle in the opening of the handle's mid-plane, not much smaller than its largest one
    section = _section(_hulls(truth.urdf), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), drop=1)
    opening = max((Polygon(r) for g in getattr(section, "geoms", [section]) for r in g.interiors),
                  key=lambda h: h.area)
    assert opening.contains(Point(loop.point[0], loop.point[2]).buffer(loop.radius - 0.001))
    assert 0.6 * truth.inner_radius < loop.radius < truth.inner_radius + 1e-4
    assert _files(truth.urdf.parent) == _files(pk.synth_mug(tmp_path / "again", seed).urdf.parent)


def test_a_scene_synthesizer_box_takes_a_square_peg_and_refuses_other_shapes(tmp_path):
    from aa_core.skills.pairwise.frames import insertion_frames

    peg = pk.peg_hole("square", 0.002, tmp_path, seed=1)
    pair = pk.synth_box_hole(peg, tmp_path, seed=1)
    block = load_asset(str(pair.hole_urdf))
    entry = next(f for f in insertion_frames(block, "passive") if f.axis[2] < -0.99)
    assert entry.kind == "square" and np.linalg.norm(entry.point) < 1e-4
    assert entry.radius == pytest.approx(peg.hole_apothem, abs=2e-4)
    assert entry.depth == pytest.approx(pair.depth, abs=1e-3)
    with pytest.raises(ConfigError):
        pk.synth_box_hole(pk.peg_hole("round", 0.002, tmp_path, seed=1), tmp_path)


@pytest.mark.parametrize("shape,clearance", [("square", 0.00675), ("round", 0.011176)])
def test_robosuites_nuts_fit_their_pegs_as_in_its_task(tmp_path, shape, clearance):
    from aa_core.skills.pairwise.frames import insertion_frames

    pair = pk.robosuite_nut_peg(shape, tmp_path)
    assert pair.opening - pair.peg_radius == pytest.approx(clearance, abs=1e-5)
    assert pair.nut_thickness == pytest.approx(0.02) and pair.peg_height == pytest.approx(0.15)
    nut, peg = load_asset(str(pair.nut_urdf)), load_asset(str(pair.peg_urdf))
    holes = insertion_frames(nut, "passive")
    assert len(holes) == 2 and all(h.through and h.kind == shape for h in holes)
    assert all(h.radius == pytest.approx(pair.opening, abs=3e-4) for h in holes)
    tip = max(insertion_frames(peg, "active"), key=lambda f: f.point[2])
    assert tip.kind == shape and tip.point[2] == pytest.approx(pair.peg_height, abs=1e-3)
    assert tip.radius == pytest.approx(pair.peg_radius, abs=3e-4)
    with pytest.raises(ConfigError):
        pk.robosuite_nut_peg("hexagon", tmp_path)
