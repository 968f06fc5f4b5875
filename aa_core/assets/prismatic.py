"""Convex decomposition of prismatic meshes, and pybullet_data's shape sorter as convex pieces.

PyBullet (and :func:`aa_core.assets.loading.load_asset`) takes each collision
body as its convex hull, so pybullet_data's ``toys/shape_sorter.obj`` -- one
closed body, a hollow box with three holes -- collides as a solid 0.4 m cube
and no peg can go in. :func:`prismatic_pieces` cuts a mesh that is a stack
of prisms along one axis into convex prisms that keep its holes open, and
:func:`shape_sorter` writes the sorter and its three pegs as URDFs.

What the sorter mesh is (measured here, in its own frame): a 0.4 m box,
walls 0.02 m (the -y wall 0.015 m), open on +y, with three holes through
its x = -0.2 wall only: a rectangle (93 x 70 mm), an isosceles trapezoid
(the "triangular" hole: 76 mm high, 140 and 79 mm wide) and an ellipse
(120 x 60 mm, a 64-gon). Its pegs fit them: ``cube.obj`` is a box of 87.3 x
87.3 x 65.5 mm (two coincident copies of it, see ``_convex_pieces``),
``prism.obj`` a trapezoidal prism and ``cylinder.obj`` an elliptic cylinder
(115.5 x 57.8 mm, 77 mm long), all with their prism axis along x. The cube
and the prism are modelled inside their holes, the cylinder beside its hole.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np
import trimesh

from aa_core.assets.pairwise_kinds import UrdfPart, convex_hull, mesh_part, write_obj, write_urdf
from aa_core.errors import AssetError, ConfigError
from aa_core.se3 import transform

_AXES = {"x": 0, "y": 1, "z": 2}
LEVEL_TOLERANCE = 1e-6   # of the mesh's diagonal: vertex coordinates closer than this are one level
SORTER_MASS = 1.0        # kg; the sorter is fixed in simulation
PEG_DENSITY = 500.0      # kg/m^3, wood: 0.20-0.25 kg per peg
SORTER_MESH = "toys/shape_sorter.obj"   # in pybullet_data
# peg mesh -> hole it fits, as the sorter mesh models it
SORTER_PEGS = {"cube": "rectangle", "prism": "trapezoid", "cylinder": "ellipse"}


def _axis_index(mesh: trimesh.Trimesh, axis, tol: float) -> int:
    if axis is None:
        counts = [len(_levels(mesh.vertices[:, k], tol)) for k in range(3)]
        return int(np.argmin(counts))
    if axis in _AXES:
        return _AXES[axis]
    if axis in (0, 1, 2):
        return int(axis)
    raise ConfigError(f"prismatic_pieces: axis must be None, 0-2 or 'x'/'y'/'z', got {axis!r}")


def _levels(values: np.ndarray, tol: float) -> np.ndarray:
    """Sorted distinct values of ``values``, those within ``tol`` of the previous one merged."""
    v = np.sort(np.asarray(values, dtype=float))
    keep = np.concatenate([[True], np.diff(v) > tol])
    return v[keep]


def _to_plane(k: int, level: float) -> np.ndarray:
    """(4, 4): world -> (u, v, w) with (u, v) the two other axes in cyclic order and w = coordinate k - level.

    A cyclic permutation of the axes is a proper rotation, so polygons keep their orientation.
    """
    m = np.zeros((4, 4))
    m[0, (k + 1) % 3] = m[1, (k + 2) % 3] = m[2, k] = m[3, 3] = 1.0
    m[2, 3] = -level
    return m


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _convex(points: np.ndarray, cycle: List[int], eps: float) -> bool:
    """Whether the CCW vertex cycle is a convex polygon (straight angles allowed, no vertex twice)."""
    if len(set(cycle)) != len(cycle):
        return False
    n = len(cycle)
    return all(_cross(points[cycle[i - 1]], points[cycle[i]], points[cycle[(i + 1) % n]]) >= -eps
               for i in range(n))


def convex_polygons(points: np.ndarray, triangles: np.ndarray, eps: float) -> List[List[int]]:
    """Merge a triangulation into convex polygons (Hertel-Mehlhorn).

    Every interior edge (diagonal) is removed, longest first, when the two
    polygons it separates form a convex polygon; the result has at most four
    times the fewest convex pieces possible.

    Parameters
    ----------
    points : (n, 2) float
        Vertices, m.
    triangles : (m, 3) int
        CCW triangles over ``points`` sharing vertex indices.
    eps : float
        m^2, cross products above ``-eps`` count as convex turns.

    Returns
    -------
    polygons : list of list of int
        CCW vertex cycles.
    """
    polys = {i: [int(v) for v in t] for i, t in enumerate(triangles)}
    owner = {}
    for pid, cycle in polys.items():
        for a, b in zip(cycle, cycle[1:] + cycle[:1]):
            owner[(a, b)] = pid
    diagonals = sorted({(min(a, b), max(a, b)) for a, b in owner if (b, a) in owner},
                       key=lambda e: (-float(np.linalg.norm(points[e[0]] - points[e[1]])), e))
    for a, b in diagonals:
        p, q = owner.get((a, b)), owner.get((b, a))
        if p is None or q is None or p == q:
            continue
        left, right = polys[p], polys[q]
        i, j = left.index(a), right.index(b)
        from_b = left[i + 1:] + left[:i + 1]     # b ... a around p
        from_a = right[j + 1:] + right[:j + 1]   # a ... b around q
        merged = from_b + from_a[1:-1]
        if not _convex(points, merged, eps):
            continue
        del owner[(a, b)], owner[(b, a)]
        polys[p] = merged
        del polys[q]
        for u, w in zip(merged, merged[1:] + merged[:1]):
            owner[(u, w)] = p
    return [polys[k] for k in sorted(polys)]


def _section_polygons(mesh: trimesh.Trimesh, k: int, level: float, simplify: float) -> list:
    """Shapely polygons (with holes) of the mesh's cross-section at coordinate k = ``level``, in (u, v)."""
    import shapely
    from shapely.geometry.polygon import orient

    normal = np.zeros(3)
    normal[k] = 1.0
    cut = mesh.section(plane_origin=normal * level, plane_normal=normal)
    if cut is None:
        return []
    planar, _ = cut.to_2D(to_2D=_to_plane(k, level))
    out = []
    for poly in planar.polygons_full:
        poly = orient(shapely.simplify(poly, simplify), 1.0)
        if not poly.is_empty and poly.area > 0:
            out.extend(getattr(poly, "geoms", [poly]))
    return out


def _triangulate(poly, eps: float) -> Tuple[np.ndarray, np.ndarray]:
    """Welded vertices (n, 2) and CCW triangles (m, 3) of a shapely polygon with holes, no zero-area triangle."""
    verts, faces = trimesh.creation.triangulate_polygon(poly, engine="earcut")
    # earcut repeats each ring's closing point: weld by position so neighbours share indices
    verts, inverse = np.unique(np.round(verts, 12), axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    area = np.array([_cross(verts[a], verts[b], verts[c]) for a, b, c in faces])
    faces = np.where((area < 0)[:, None], faces[:, ::-1], faces)
    return verts, faces[np.abs(area) > eps]


def prismatic_pieces(mesh: trimesh.Trimesh, axis=None, where: str = "mesh",
                     tolerance: float = 0.02) -> List[trimesh.Trimesh]:
    """Closed convex pieces of a mesh that is a stack of prisms along ``axis``.

    Between consecutive distinct vertex levels along the axis the mesh's
    cross-section at the slab's mid-level (polygons with holes) is
    triangulated and merged into convex polygons (:func:`convex_polygons`),
    and each is extruded over the slab. Holes through the mesh stay open,
    since no piece covers them; the decomposition is exact when every slab is
    a prism (every face either lies in a level plane or runs along the axis).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed (watertight) surface, m.
    axis : None, int or str
        0/1/2 or ``"x"``/``"y"``/``"z"``; None picks the axis along which the
        vertices take the fewest distinct levels.
    where : str
        Names the mesh in error messages.
    tolerance : float
        Largest relative difference between the pieces' total volume and the mesh's.

    Returns
    -------
    pieces : list of trimesh.Trimesh
        Closed convex prisms in the mesh's frame, slab by slab from the lowest level.

    Raises
    ------
    ConfigError
        Bad ``axis``.
    AssetError
        The mesh is not closed, or it is not prismatic along the axis: a
        slab's cross-section area 1 % from its ends differs from the mid-level's,
        or the pieces' volume from the mesh's, by more than ``tolerance``.
    """
    if not mesh.is_watertight:
        raise AssetError(f"{where}: a prismatic decomposition needs a closed (watertight) mesh")
    diag = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    tol = LEVEL_TOLERANCE * diag
    k = _axis_index(mesh, axis, tol)
    levels = _levels(mesh.vertices[:, k], tol)
    eps = (1e-9 * diag) ** 2
    pieces = []
    for lo, hi in zip(levels[:-1], levels[1:]):
        mid = (lo + hi) / 2
        back = np.linalg.inv(_to_plane(k, mid))
        polys = _section_polygons(mesh, k, mid, 1e-9 * diag)
        area = sum(p.area for p in polys)
        for near in (lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo)):
            # a prism has one cross-section all along the slab; a taper or a dome does not
            other = sum(p.area for p in _section_polygons(mesh, k, near, 1e-9 * diag))
            if abs(other - area) > tolerance * max(area, other):
                raise AssetError(f"{where}: the cross-section along axis {k} changes from {other:.6g} to "
                                 f"{area:.6g} m^2 within the slab [{lo:.6g}, {hi:.6g}]: the mesh is not "
                                 "prismatic along that axis")
        for poly in polys:
            verts, faces = _triangulate(poly, eps)
            for cycle in convex_polygons(verts, faces, eps):
                uv = verts[cycle]
                prism = np.concatenate([np.c_[uv, np.full(len(uv), w)] for w in (lo - mid, hi - mid)])
                points = trimesh.transform_points(prism, back)
                pieces.append(convex_hull(points, f"{where}: slab [{lo:.6g}, {hi:.6g}] along axis {k}"))
    total, volume = sum(p.volume for p in pieces), abs(float(mesh.volume))
    if abs(total - volume) > tolerance * volume:
        raise AssetError(f"{where}: convex prisms along axis {k} hold {total:.6g} m^3 but the mesh {volume:.6g} "
                         f"m^3 (more than {tolerance:.0%} apart): the mesh is not prismatic along that axis")
    return pieces


# --------------------------------------------------------------------------- the shape sorter

# mesh frame -> sorter frame: turned by pi/2 about y so the holed wall (mesh x = -0.2) is the top and
# pegs go in under gravity, lifted so the box stands on z = 0: z = 0.2 - x_mesh, x = z_mesh, y = y_mesh
SORTER_FROM_MESH = transform(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), (0.0, 0.0, 0.2))


@dataclass(frozen=True)
class SorterHole:
    """One hole of the shape sorter and the peg that fits it, measured from pybullet_data's meshes.

    Attributes
    ----------
    shape : str
        ``rectangle``, ``trapezoid`` (the "triangular" hole) or ``ellipse``.
    peg : str
        Stem of the peg's mesh and URDF: ``cube``, ``prism`` or ``cylinder``.
    entry_center : (3,) float
        m, sorter frame: on the top face (z = 0.4), where the peg's frame
        origin's axis line must pass for the widest fit (the fit below).
    axis : (3,) float
        Inward unit axis in the sorter frame, (0, 0, -1).
    depth : float
        m, wall thickness the peg passes through.
    clearance : float
        m, the largest gap the peg's cross-section keeps to the hole's on
        every side when moved (not turned) to its best fit: the worst side's
        gap, per side.
    width_clearance : (2,) float
        m, hole width minus peg width along the sorter's x and y (total, both sides).
    peg_origin : (3,) float
        m, the peg frame's origin in the sorter frame as the mesh models it
        (centre of its cross-section, half-way along its length).
    """

    shape: str
    peg: str
    entry_center: Tuple[float, float, float]
    axis: Tuple[float, float, float]
    depth: float
    clearance: float
    width_clearance: Tuple[float, float]
    peg_origin: Tuple[float, float, float]


def _data(rel: str) -> pathlib.Path:
    import pybullet_data

    return pathlib.Path(pybullet_data.getDataPath()) / rel


def _read(path: pathlib.Path) -> trimesh.Trimesh:
    """The mesh at ``path`` welded by position, duplicate faces dropped."""
    if not path.is_file():
        raise AssetError(f"shape sorter mesh not found: {path}")
    mesh = trimesh.load(str(path), force="mesh", process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    return mesh


def _halfplanes(ring: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (n, 2) and offsets (n,) of a convex CCW ring (n, 2): inside is ``n . x <= d``."""
    edges = np.roll(ring, -1, axis=0) - ring
    keep = np.linalg.norm(edges, axis=1) > 1e-12
    ring, edges = ring[keep], edges[keep]
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return normals, np.einsum("ij,ij->i", normals, ring)


def best_fit(hole: np.ndarray, peg: np.ndarray) -> Tuple[float, np.ndarray]:
    """The largest uniform gap (m) a convex peg section keeps inside a convex hole section, and the shift.

    A linear program over the shift ``t`` (2,) and gap ``g``: maximise ``g``
    with ``n_i . (p_j + t) + g <= d_i`` for every hole edge i and peg vertex j.

    Parameters
    ----------
    hole : (n, 2) float
        CCW vertices of the hole's cross-section, m.
    peg : (m, 2) float
        Vertices of the peg's cross-section, m.

    Returns
    -------
    gap : float
        m, negative when the peg cannot fit.
    shift : (2,) float
        m, to add to the peg's vertices.
    """
    from scipy.optimize import linprog

    normals, offsets = _halfplanes(hole)
    each = np.repeat(normals, len(peg), axis=0)            # row i * m + j: hole edge i, peg vertex j
    rows = np.c_[each, np.ones(len(each))]
    bounds = np.repeat(offsets, len(peg)) - np.einsum("ij,ij->i", each, np.tile(peg, (len(normals), 1)))
    res = linprog([0.0, 0.0, -1.0], A_ub=rows, b_ub=bounds, bounds=[(None, None)] * 3, method="highs")
    if not res.success:
        raise AssetError(f"shape sorter: no fit of the peg in the hole could be computed ({res.message})")
    return float(res.x[2]), np.asarray(res.x[:2])


_HOLES: List[SorterHole] = []


def sorter_holes() -> Tuple[SorterHole, ...]:
    """The sorter's three holes with their pegs and clearances, measured from the pybullet_data meshes.

    The holes are the cross-section of the mesh's holed wall half-way through
    it (mesh x = -0.19 m); each peg's cross-section is taken half-way along
    its prism axis (mesh x). Each peg is matched to the hole it fits with
    the widest gap (:func:`best_fit`); each must get a hole of its own.

    Returns
    -------
    holes : tuple of SorterHole
        Rectangle, trapezoid, ellipse (in that order).

    Raises
    ------
    AssetError
        The meshes are missing, or the pegs do not each fit a hole of their own.
    """
    if _HOLES:
        return tuple(_HOLES)
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient

    sorter = _read(_data(SORTER_MESH))
    lo = float(sorter.bounds[0, 0])
    diag = float(np.linalg.norm(np.ptp(sorter.vertices, axis=0)))
    levels = _levels(sorter.vertices[:, 0], LEVEL_TOLERANCE * diag)
    wall = float(levels[1] - levels[0])
    sections = _section_polygons(sorter, 0, (levels[0] + levels[1]) / 2, 1e-10)
    rings = [np.asarray(Polygon(r).exterior.coords)[:-1] for poly in sections for r in poly.interiors]
    found = []
    for peg in SORTER_PEGS:
        mesh = _read(_data(f"toys/{peg}.obj"))
        x_mid = float(mesh.bounds[:, 0].mean())
        section = _section_polygons(mesh, 0, x_mid, 1e-10)[0]
        peg_uv = np.asarray(section.exterior.coords)[:-1]
        centre = np.asarray(section.centroid.coords[0])
        fits = []
        for ring in rings:
            hole_uv = np.asarray(orient(Polygon(ring), 1.0).exterior.coords)[:-1]
            gap, shift = best_fit(hole_uv, peg_uv)
            fits.append((gap, shift, hole_uv))
        gap, shift, hole_uv = max(fits, key=lambda f: f[0])
        shape = SORTER_PEGS[peg]
        widths = np.ptp(hole_uv, axis=0) - np.ptp(peg_uv, axis=0)
        # (u, v) = mesh (y, z); the sorter frame has x = z_mesh, y = y_mesh, z = 0.2 - x_mesh
        fit = centre + shift
        entry = SORTER_FROM_MESH @ np.array([lo, fit[0], fit[1], 1.0])
        origin = SORTER_FROM_MESH @ np.array([x_mid, centre[0], centre[1], 1.0])
        found.append(SorterHole(shape=shape, peg=peg, entry_center=tuple(float(c) for c in entry[:3]),
                                axis=(0.0, 0.0, -1.0), depth=wall, clearance=gap,
                                width_clearance=(float(widths[1]), float(widths[0])),
                                peg_origin=tuple(float(c) for c in origin[:3])))
    if len({h.entry_center for h in found}) != len(found) or min(h.clearance for h in found) <= 0:
        raise AssetError(f"{_data(SORTER_MESH)}: the pegs do not each fit a hole of their own: {found}")
    _HOLES.extend(found)
    return tuple(_HOLES)


def shape_sorter(folder) -> pathlib.Path:
    """Write pybullet_data's shape sorter and its three pegs as URDFs of convex pieces; the sorter's path.

    Files go to ``<folder>/shape_sorter/``: ``shape_sorter.urdf`` with
    ``sorter_NN.obj`` (the :func:`prismatic_pieces` of the mesh along its x
    axis: the holed wall, the open box's U-shaped middle, the far wall), and
    ``cube.urdf``, ``prism.urdf``, ``cylinder.urdf`` with ``<peg>_hull.obj``
    (each peg is convex: its closed hull). Mass: the sorter
    :data:`SORTER_MASS` kg (it is fixed in simulation), each peg
    :data:`PEG_DENSITY` times its volume (0.20-0.25 kg).

    Frames. The sorter frame is the mesh's turned by :data:`SORTER_FROM_MESH`:
    the box stands on z = 0, spans x, y in [-0.2, 0.2] m and z in [0, 0.4]
    m, its holed wall is the top (z in [0.38, 0.4]), its open side faces +y;
    pegs go in along -z. Each peg's frame has the sorter's axes and its
    origin at the centre of the peg's cross-section half-way along its
    length (:attr:`SorterHole.peg_origin` gives where the mesh models it).

    Clearances measured (:func:`sorter_holes`), best fit, worst side / total
    width along the sorter's x, y:

    * rectangle, cube: 2.1 mm / 4.2, 5.6 mm;
    * trapezoid, prism: 6.0 mm / 22.0, 12.0 mm;
    * ellipse, cylinder: 1.1 mm / 2.2, 4.5 mm.

    PyBullet's margin of about 1 mm per body eats 2 mm of every per-side
    gap (measured here: dropped on its hole from 60 mm above, the prism
    falls in, the cube and the cylinder stay on top).

    Raises
    ------
    AssetError
        pybullet_data's meshes are missing or changed so that the holes no longer decompose.
    """
    out = pathlib.Path(folder) / "shape_sorter"
    out.mkdir(parents=True, exist_ok=True)
    sorter = _read(_data(SORTER_MESH))
    pieces = prismatic_pieces(sorter, axis=0, where=str(_data(SORTER_MESH)))
    parts = [mesh_part(f"sorter_{k:02d}", trimesh.transform_points(p.vertices, SORTER_FROM_MESH), out,
                       "shape_sorter") for k, p in enumerate(pieces)]
    path = write_urdf(out / "shape_sorter.urdf", "shape_sorter", parts, SORTER_MASS, (0.2, 0.4, 0.8, 1.0))
    origins = {h.peg: np.asarray(h.peg_origin) for h in sorter_holes()}
    for peg in SORTER_PEGS:
        mesh = _read(_data(f"toys/{peg}.obj"))
        points = trimesh.transform_points(mesh.vertices, SORTER_FROM_MESH) - origins[peg]
        hull = convex_hull(points, f"shape sorter peg {peg}")
        write_obj(out / f"{peg}_hull.obj", hull, f"shape sorter peg {peg}, convex hull (m)")
        part = UrdfPart(peg, f'<mesh filename="{peg}_hull.obj"/>', np.eye(4), hull)
        write_urdf(out / f"{peg}.urdf", f"shape_sorter_{peg}", [part], PEG_DENSITY * hull.volume,
                   (0.9, 0.3, 0.2, 1.0))
    return path
