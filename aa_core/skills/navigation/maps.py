"""The scene-level visual annotation of a room-scale asset: its object instances and its maps.

* :func:`scene_objects`: the scene's object instances, the subtrees of the
  URDF's root (scene-synthesizer's exports hang every object from ``world``),
  each with its links, collision pieces, bounds, movable joints and a kind
  (``floor``, ``wall``, ``support``, ``furniture``) read from its geometry.
* :func:`occupancy`: a 2D occupancy grid of the geometry within a height
  band, by vertical rays: ``subsamples x subsamples`` rays per cell, each
  meeting each convex collision piece in an exact z-interval (the piece's
  half-spaces, from its hull faces); a cell is occupied when one of its
  rays' intervals overlaps the band. Free cells outside the building
  (connected to the grid's border, walls with their doorways closed
  blocking the way) are unknown, when the scene has walls.
* :func:`scene_maps`: the base, arm and head bands (:data:`DEFAULT_BANDS`),
  the ``layout`` (the instance occupying each cell), the ``floor_plan``
  (the walls only, furniture removed) and the ``walls``;
  :func:`wall_segments` the walls' centre lines; :func:`map_pictures` PNGs
  of them all.

Everything is in the asset's frame, which is the map frame (REP 103: z up,
m); the floor's top is z = 0, so the floor slab occupies no band above it.
Pure numpy, scipy and OpenCV: no ROS, no PyBullet.
"""
from __future__ import annotations

import colorsys
import math
import pathlib
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
from scipy import ndimage

from aa_core.schema import Asset
from aa_core.skills.navigation.types import FREE, OCCUPIED, UNKNOWN, GridMap

DEFAULT_BANDS = {"base": (0.05, 0.45), "arm": (0.45, 1.30), "head": (1.30, 2.00)}
STRUCTURE_BAND = (0.05, 2.00)   # m: the layout's and the floor plan's heights (what stands on the floor)
GRID_MARGIN = 0.5               # m of grid around the scene's bounds: the outside of its walls
# kinds from the geometry (m, m^2)
FLOOR_MAX_THICKNESS = 0.3       # a floor is a slab at z <= 0 at least FLOOR_MIN_COVER of the scene's footprint
FLOOR_MIN_COVER = 0.5
WALL_MIN_HEIGHT = 1.8
WALL_MAX_THICKNESS = 0.3
WALL_MIN_LENGTH = 1.0
SUPPORT_HEIGHTS = (0.4, 1.2)    # a support's top surface: upward, horizontal, this high, this large
SUPPORT_MIN_AREA = 0.1
SUPPORT_CLEARANCE = 0.3         # m free above it: a fridge's shelves are no counter
SUPPORT_STEP = 0.025            # m between the rays that find top surfaces
MAX_DOORWAY = 1.5               # m: gaps in the walls up to this wide are doorways, not the way outside
PIXELS_PER_METRE = 100          # pictures: a 6 m room is 600 px across
MIN_LABEL_AREA = 0.04           # m^2 an instance shows in the layout picture to get its name written
_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object instance of a scene: a subtree of the URDF's root.

    Attributes
    ----------
    name : str
        The instance's root link (a child of the URDF's root; for scene-synthesizer scenes the object id).
    kind : str
        ``"floor"``: a slab at z <= 0 under most of the scene; ``"wall"``:
        at least :data:`WALL_MIN_HEIGHT` tall, at most
        :data:`WALL_MAX_THICKNESS` thick, at least :data:`WALL_MIN_LENGTH`
        long; ``"support"``: an upward, horizontal top surface within
        :data:`SUPPORT_HEIGHTS` of at least :data:`SUPPORT_MIN_AREA` with
        :data:`SUPPORT_CLEARANCE` free above it (counters, tables,
        islands); else ``"furniture"``.
    links : tuple of str
        The instance's links, in the order the asset lists them.
    pieces : tuple of int
        Indices into ``asset.collision_parts``.
    bounds : (2, 3) float
        Axis-aligned bounds of its pieces (map frame).
    movable_joints : tuple of str
        Names of the asset's movable joints (``asset.joints``) inside it.
    top_height : float
        Supports: z of the top surface; NaN otherwise.
    support_polygon : (n, 2) float
        Supports: the convex hull (xy, counter-clockwise) of the rays that
        meet the top surface (:data:`SUPPORT_STEP` apart); empty otherwise.
    """

    name: str
    kind: str
    links: Tuple[str, ...]
    pieces: Tuple[int, ...]
    bounds: np.ndarray
    movable_joints: Tuple[str, ...] = ()
    top_height: float = float("nan")
    support_polygon: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


# --------------------------------------------------------------------------- instances and kinds

def _instances(asset: Asset) -> List[Tuple[str, List[str], List[int]]]:
    """(name, links, pieces) of each instance with pieces, ordered by its first piece."""
    links_of = list(asset.part_links)
    if not links_of:
        return [(asset.name, [], list(range(len(asset.collision_parts))))]
    if asset.link_parents:
        parent = dict(asset.link_parents)
        top: Dict[str, str] = {}

        def instance(link: str) -> str:
            if link not in top:
                up = link
                # a root's own geometry is an instance of its own; otherwise climb to the root's child
                while up in parent and parent[up] in parent:
                    up = parent[up]
                top[link] = up
            return top[link]
        every = list(dict.fromkeys(links_of + [link for pair in asset.link_parents for link in pair]))
    else:
        every = list(dict.fromkeys(links_of))

        def instance(link: str) -> str:
            return link
    out: Dict[str, Tuple[List[str], List[int]]] = {}
    for k, link in enumerate(links_of):
        out.setdefault(instance(link), ([], []))[1].append(k)
    for link in every:
        if instance(link) in out:
            out[instance(link)][0].append(link)
    return [(name, links, pieces) for name, (links, pieces) in out.items()]


def _vertices(asset: Asset, pieces: Sequence[int]) -> np.ndarray:
    return np.vstack([np.asarray(asset.collision_parts[k].vertices, float) for k in pieces])


def _footprint_rect(points: np.ndarray):
    """cv2's minimum-area rectangle of xy ``points``: ((cx, cy), (w, h), angle in degrees)."""
    return cv2.minAreaRect(np.ascontiguousarray(points[:, :2], dtype=np.float32))


def _shape_kind(v: np.ndarray, scene_lo: np.ndarray, scene_hi: np.ndarray) -> Optional[str]:
    """"floor", "wall" or None (decided elsewhere) for an instance of vertices ``v`` in a scene of those bounds."""
    lo, hi = v.min(axis=0), v.max(axis=0)
    size = hi - lo
    scene_area = float(np.prod(np.maximum(scene_hi - scene_lo, _TOL)[:2]))
    if size[2] <= FLOOR_MAX_THICKNESS and hi[2] <= 0.01 and size[0] * size[1] >= FLOOR_MIN_COVER * scene_area:
        return "floor"
    if size[2] >= WALL_MIN_HEIGHT:
        _, (w, h), _ = _footprint_rect(v)
        if min(w, h) <= WALL_MAX_THICKNESS and max(w, h) >= WALL_MIN_LENGTH:
            return "wall"
    return None


def _shapes(asset: Asset):
    """Per instance: (name, links, pieces, bounds, floor/wall/None)."""
    found = _instances(asset)
    every = _vertices(asset, range(len(asset.collision_parts)))
    s_lo, s_hi = every.min(axis=0), every.max(axis=0)
    out = []
    for name, links, pieces in found:
        v = _vertices(asset, pieces)
        out.append((name, links, pieces, np.stack([v.min(axis=0), v.max(axis=0)]), _shape_kind(v, s_lo, s_hi)))
    return out


def scene_objects(asset: Asset) -> Tuple[SceneObject, ...]:
    """The object instances of ``asset`` (:class:`SceneObject`), ordered by their first collision piece.

    An instance is a subtree of a root link of the URDF's link tree
    (``asset.link_parents``): a link belongs to the instance of its ancestor
    that is a child of a root (a root's own pieces make an instance of
    their own). An asset without a link tree has one instance per link, a
    mesh one instance (the asset's name). Instances without collision
    pieces are left out. Supports are found by rays :data:`SUPPORT_STEP`
    apart over the scene.
    """
    shapes = _shapes(asset)
    rays = _Rays(asset, SUPPORT_STEP, 1, _grid_bounds(asset))
    owner = np.full(len(asset.collision_parts), -1)
    for i, (_, _, pieces, _, _) in enumerate(shapes):
        owner[pieces] = i
    tops = rays.exposed_tops(owner, SUPPORT_HEIGHTS, SUPPORT_CLEARANCE)
    instance_of = {link: i for i, (_, links, _, _, _) in enumerate(shapes) for link in links}
    out = []
    for i, (name, links, pieces, bounds, kind) in enumerate(shapes):
        extra = {}
        if kind is None:
            top = tops.get(i)
            if top is not None and top[1] >= SUPPORT_MIN_AREA:
                kind, extra = "support", {"top_height": top[0], "support_polygon": top[2]}
            else:
                kind = "furniture"
        movable = tuple(j.name for j in asset.joints if instance_of.get(j.child) == i)
        out.append(SceneObject(name, kind, tuple(links), tuple(pieces), bounds, movable, **extra))
    return tuple(out)


# --------------------------------------------------------------------------- rays

def _halfspaces(vertices: np.ndarray, faces: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (k, 3) and offsets (k,) of a convex piece's distinct face planes: inside is n.x <= d."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    e, f = b - a, c - a
    n = np.stack([e[:, 1] * f[:, 2] - e[:, 2] * f[:, 1], e[:, 2] * f[:, 0] - e[:, 0] * f[:, 2],
                  e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]], axis=1)
    length = np.sqrt(np.einsum("ij,ij->i", n, n))
    keep = length > 1e-12
    n, a = n[keep] / length[keep, None], a[keep]
    d = np.einsum("ij,ij->i", n, a)
    # a hull's centroid is inside: orient every plane away from it whatever the faces' winding
    flip = n @ vertices.mean(axis=0) - d > 0
    n[flip], d[flip] = -n[flip], -d[flip]
    # a box's 12 triangles lie in 6 planes
    key = np.round(np.column_stack([n, d]), 9)
    order = np.lexsort(key.T)
    first = np.sort(order[np.r_[True, np.any(key[order[1:]] != key[order[:-1]], axis=1)]])
    return n[first], d[first]


def _grid_bounds(asset: Asset) -> np.ndarray:
    v = _vertices(asset, range(len(asset.collision_parts)))
    return np.stack([v.min(axis=0)[:2] - GRID_MARGIN, v.max(axis=0)[:2] + GRID_MARGIN])


class _Rays:
    """Vertical rays ``step = resolution / subsamples`` apart over ``bounds`` and their z-intervals in each piece.

    The grid's origin is snapped to a multiple of ``resolution`` so that
    maps of one scene line up. Every (ray, piece) pair that meets is kept as
    flat arrays: ``ray`` (index into the fine grid, row-major), ``piece``,
    ``lo``, ``hi`` (m).
    """

    def __init__(self, asset: Asset, resolution: float, subsamples: int, bounds):
        bounds = np.asarray(bounds, float)[:, :2]
        self.resolution, self.subsamples = float(resolution), int(subsamples)
        self.step = self.resolution / self.subsamples
        self.origin = np.floor(bounds[0] / self.resolution) * self.resolution
        self.cols, self.rows = (int(n) for n in np.maximum(1, np.ceil((bounds[1] - self.origin) / self.resolution
                                                                      - 1e-9)))
        fine_rows, fine_cols = self.rows * self.subsamples, self.cols * self.subsamples
        rays, pieces, los, his = [], [], [], []
        for k, part in enumerate(asset.collision_parts):
            v = np.asarray(part.vertices, float)
            low, high = v.min(axis=0)[:2], v.max(axis=0)[:2]
            # the fine cells (step wide, ray at the centre) that the piece's footprint box overlaps
            first = np.maximum(np.floor((low - self.origin) / self.step), 0).astype(int)
            last = np.minimum(np.ceil((high - self.origin) / self.step) - 1, [fine_cols - 1, fine_rows - 1]).astype(int)
            if np.any(last < first):
                continue
            n, d = _halfspaces(v, np.asarray(part.faces))
            up, down = n[:, 2] > _TOL, n[:, 2] < -_TOL
            if not (up.any() and down.any()):
                continue   # open in z: not a closed piece
            u = np.arange(first[0], last[0] + 1)
            w = np.arange(first[1], last[1] + 1)
            # a ray outside the footprint box samples the box's nearest point: a 2 cm cabinet door between two
            # rays 2.5 cm apart still occupies the fine cells it passes through
            x = np.clip(self.origin[0] + (u + 0.5) * self.step, low[0], high[0])
            y = np.clip(self.origin[1] + (w + 0.5) * self.step, low[1], high[1])
            # n.(x, y, z) <= d  <=>  n_z z <= r with r = d - n_x x - n_y y, per ray and plane
            r = d - (x[None, :, None] * n[:, 0] + y[:, None, None] * n[:, 1])
            hi = np.min(r[..., up] / n[up, 2], axis=-1)
            lo = np.max(r[..., down] / n[down, 2], axis=-1)
            inside = hi > lo
            side = ~(up | down)
            if side.any():
                inside &= np.all(r[..., side] >= -_TOL, axis=-1)
            rr, cc = np.nonzero(inside)
            rays.append((w[rr] * fine_cols + u[cc]).astype(np.int64))
            pieces.append(np.full(len(rr), k, dtype=np.int64))
            los.append(lo[rr, cc])
            his.append(hi[rr, cc])
        self.ray, self.piece, self.lo, self.hi = (np.concatenate(xs).astype(t) if xs else np.zeros(0, t) for xs, t in (
            (rays, np.int64), (pieces, np.int64), (los, float), (his, float)))
        self.fine_shape = (fine_rows, fine_cols)

    def cells(self, mask: np.ndarray) -> np.ndarray:
        """(rows, cols) bool: the cells one of whose rays is among the pairs ``mask`` selects."""
        fine = np.zeros(self.fine_shape[0] * self.fine_shape[1], bool)
        fine[self.ray[mask]] = True
        s = self.subsamples
        return fine.reshape(self.rows, s, self.cols, s).any(axis=(1, 3))

    def meets(self, band, pieces: Optional[np.ndarray] = None) -> np.ndarray:
        """Pairs whose interval overlaps ``band`` (z_low, z_high), of ``pieces`` (a bool per piece) if given."""
        mask = (self.lo < band[1]) & (self.hi > band[0])
        return mask if pieces is None else mask & pieces[self.piece]

    def cell_of_ray(self, ray: np.ndarray) -> np.ndarray:
        """Row-major cell index of fine ray indices."""
        fine_cols, s = self.fine_shape[1], self.subsamples
        return (ray // fine_cols // s) * self.cols + (ray % fine_cols) // s

    def xy(self, ray: np.ndarray) -> np.ndarray:
        """(n, 2) map-frame position of fine rays."""
        fine_cols = self.fine_shape[1]
        return self.origin + (np.c_[ray % fine_cols, ray // fine_cols] + 0.5) * self.step

    def exposed_tops(self, owner: np.ndarray, heights, clearance: float) -> Dict[int, tuple]:
        """Per instance (``owner``: the instance of each piece), its largest flat exposed top within ``heights``.

        Along each ray the pieces' intervals merge into solid runs; a run's
        top is exposed when nothing of its instance is above it on that ray
        (a fridge's shelf is inside the fridge) and the next run starts
        ``clearance`` or more above it. Tops of one instance at the same
        height (1 cm) form a surface.

        Returns
        -------
        tops : dict
            Instance -> (z, area m^2, (n, 2) convex hull xy, counter-clockwise) of its largest surface.
        """
        if not len(self.ray):
            return {}
        order = np.lexsort((self.lo, self.ray))
        ray, lo, hi, piece = self.ray[order], self.lo[order], self.hi[order], self.piece[order]
        start = np.r_[True, ray[1:] != ray[:-1]]
        # running max of hi within each ray: lift each ray's values above all of the previous rays'
        lift = np.cumsum(start) * 100.0
        reach = np.maximum.accumulate(np.clip(hi, -40.0, 40.0) + lift) - lift
        run_start = start | np.r_[True, lo[1:] > reach[:-1] + 1e-6]
        first = np.flatnonzero(run_start)
        top = np.maximum.reduceat(hi, first)
        run_ray, bottom = ray[first], lo[first]
        # the piece whose interval ends at the run's top owns the surface
        at_top = np.where(hi >= top[np.cumsum(run_start) - 1] - 1e-9, np.arange(len(hi)), -1)
        inst = owner[piece[np.maximum.reduceat(at_top, first)]]
        # the highest point of each instance on each ray
        n = int(owner.max()) + 1
        keys, where = np.unique(ray * n + owner[piece], return_inverse=True)
        ceiling = np.full(len(keys), -np.inf)
        np.maximum.at(ceiling, where.ravel(), hi)
        own_top = ceiling[np.searchsorted(keys, run_ray * n + inst)]
        above = np.r_[np.where(run_ray[1:] == run_ray[:-1], bottom[1:], np.inf), np.inf]
        keep = ((top >= heights[0]) & (top <= heights[1]) & (above - top >= clearance) & (inst >= 0)
                & (top >= own_top - 1e-9))
        inst, top, run_ray = inst[keep], top[keep], run_ray[keep]
        groups, group_of, counts = np.unique(np.c_[inst, np.round(top / 0.01).astype(np.int64)], axis=0,
                                             return_inverse=True, return_counts=True)
        group_of = group_of.ravel()
        out = {}
        for i in np.unique(inst):
            best = max(np.flatnonzero(groups[:, 0] == i), key=lambda g: counts[g])
            members = group_of == best
            hull = cv2.convexHull(self.xy(run_ray[members]).astype(np.float32)).reshape(-1, 2).astype(float)
            x, y = hull[:, 0], hull[:, 1]
            if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:   # clockwise
                hull = hull[::-1]
            out[int(i)] = (float(top[members].mean()), float(counts[best] * self.step ** 2), hull)
        return out


# --------------------------------------------------------------------------- maps

def _outside(walls: np.ndarray, occupied: np.ndarray, resolution: float) -> np.ndarray:
    """Cells connected to the grid's border through cells that are neither occupied nor (closed) wall."""
    k = int(math.ceil(MAX_DOORWAY / resolution)) + 1
    # padded: OpenCV's erosion takes beyond the border as set, which would close the outside onto the walls
    padded = np.pad(walls.astype(np.uint8), k)
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))[k:-k, k:-k].astype(bool)
    labels, _ = ndimage.label(~(closed | walls | occupied))
    border = np.unique(np.r_[labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    return np.isin(labels, border[border > 0])


def _grid(name, occupied: np.ndarray, outside: Optional[np.ndarray], rays: _Rays, band) -> GridMap:
    data = np.where(occupied, OCCUPIED, FREE).astype(np.int8)
    if outside is not None:
        data[outside & ~occupied] = UNKNOWN
    return GridMap(name, data, rays.resolution, tuple(float(o) for o in rays.origin), tuple(map(float, band)))


def _setup(asset: Asset, resolution: float, subsamples: int, bounds):
    shapes = _shapes(asset)
    rays = _Rays(asset, resolution, subsamples, _grid_bounds(asset) if bounds is None else bounds)
    wall = np.zeros(len(asset.collision_parts), bool)
    for _, _, pieces, _, kind in shapes:
        if kind == "wall":
            wall[pieces] = True
    walls = rays.cells(rays.meets(STRUCTURE_BAND, wall))
    return shapes, rays, wall, (walls if wall.any() else None)


def occupancy(asset: Asset, band=DEFAULT_BANDS["base"], resolution: float = 0.05, subsamples: int = 2,
              bounds=None) -> GridMap:
    """The occupancy grid of ``asset``'s geometry within ``band`` (module docstring).

    Parameters
    ----------
    band : (2,) float
        ``(z_low, z_high)`` m.
    resolution : float
        m per cell side.
    subsamples : int
        Rays per cell side.
    bounds : (2, 2) float, optional
        ``[[xmin, ymin], [xmax, ymax]]`` m the grid covers; by default the
        scene's bounds and :data:`GRID_MARGIN` around them.

    Returns
    -------
    grid : GridMap
        Named ``"occupancy"``: OCCUPIED, FREE, or UNKNOWN outside the walls.
    """
    _, rays, _, walls = _setup(asset, resolution, subsamples, bounds)
    occupied = rays.cells(rays.meets(band))
    return _grid("occupancy", occupied, None if walls is None else _outside(walls, occupied, resolution), rays, band)


def scene_maps(asset: Asset, resolution: float = 0.05, bands: Dict[str, Tuple[float, float]] = DEFAULT_BANDS,
               subsamples: int = 2, bounds=None) -> Dict[str, GridMap]:
    """All maps of ``asset`` on one grid (``resolution``, ``subsamples``, ``bounds`` as for :func:`occupancy`).

    Parameters
    ----------
    bands : dict
        Map name -> ``(z_low, z_high)`` m; :data:`DEFAULT_BANDS` (base, arm, head) by default.

    Returns
    -------
    maps : dict of GridMap
        Each band's occupancy grid; ``layout``: per cell the index (into
        ``labels``, the names of :func:`scene_objects`' instances in its
        order) of the instance whose pieces meet the most of the cell's rays
        within :data:`STRUCTURE_BAND` (of equals, the first listed: a base
        cabinet before the wall cabinet above it), -1 for none; ``floor_plan``: the
        occupancy of the walls alone within :data:`STRUCTURE_BAND` (unknown
        outside them); ``walls``: the wall cells OCCUPIED, every other FREE.
        A scene without walls has no unknown cells.
    """
    shapes, rays, wall, walls = _setup(asset, resolution, subsamples, bounds)
    out = {}
    for name, band in bands.items():
        occupied = rays.cells(rays.meets(band))
        out[name] = _grid(name, occupied, None if walls is None else _outside(walls, occupied, resolution), rays,
                          band)
    out["layout"] = _layout(shapes, rays, len(asset.collision_parts))
    plan = np.zeros((rays.rows, rays.cols), bool) if walls is None else walls
    out["floor_plan"] = _grid("floor_plan", plan, None if walls is None else _outside(walls, plan, resolution),
                              rays, STRUCTURE_BAND)
    out["walls"] = _grid("walls", plan, None, rays, STRUCTURE_BAND)
    return out


def _layout(shapes, rays: _Rays, n_pieces: int) -> GridMap:
    owner = np.full(n_pieces, -1)
    for i, (_, _, pieces, _, _) in enumerate(shapes):
        owner[pieces] = i
    n = len(shapes)
    data = np.full((rays.rows, rays.cols), -1, np.int16)
    mask = rays.meets(STRUCTURE_BAND)
    if mask.any():
        # one vote per (ray, instance), however many of the instance's pieces the ray meets
        pairs = np.unique(rays.ray[mask] * n + owner[rays.piece[mask]])
        cell_inst = rays.cell_of_ray(pairs // n) * n + pairs % n
        keys, votes = np.unique(cell_inst, return_counts=True)
        cell, inst = keys // n, keys % n
        # most votes first, then the lower index; the first row per cell wins
        order = np.lexsort((inst, -votes, cell))
        cell, inst = cell[order], inst[order]
        first = np.r_[True, cell[1:] != cell[:-1]]
        data.ravel()[cell[first]] = inst[first]
    return GridMap("layout", data, rays.resolution, tuple(float(o) for o in rays.origin),
                   labels=tuple(s[0] for s in shapes))


def wall_segments(asset: Asset) -> np.ndarray:
    """(k, 4) ``(x0, y0, x1, y1)`` m: the centre lines of the walls' parts that stand on the floor.

    Each wall's centre line runs along its footprint's minimum-area
    rectangle; a segment covers its pieces that reach into
    :data:`STRUCTURE_BAND` (a doorway splits the line, the lintel above it
    does not join it).
    """
    out = []
    for _, _, pieces, _, kind in _shapes(asset):
        if kind != "wall":
            continue
        (cx, cy), (w, h), angle = _footprint_rect(_vertices(asset, pieces))
        a = math.radians(angle) + (0.0 if w >= h else math.pi / 2)
        axis, centre = np.array([math.cos(a), math.sin(a)]), np.array([cx, cy])
        spans = []
        for k in pieces:
            v = np.asarray(asset.collision_parts[k].vertices, float)
            if v[:, 2].min() < STRUCTURE_BAND[1] and v[:, 2].max() > STRUCTURE_BAND[0]:
                s = (v[:, :2] - centre) @ axis
                spans.append((s.min(), s.max()))
        spans.sort()
        merged: List[List[float]] = []
        for s0, s1 in spans:
            if merged and s0 <= merged[-1][1] + 1e-6:
                merged[-1][1] = max(merged[-1][1], s1)
            else:
                merged.append([s0, s1])
        out += [np.r_[centre + s0 * axis, centre + s1 * axis] for s0, s1 in merged]
    return np.array(out, float).reshape(-1, 4)


# --------------------------------------------------------------------------- pictures

_BAR = 40   # px of the strip under a picture holding its name and the 1 m scale bar


def _colours(n: int) -> np.ndarray:
    """(n, 3) uint8 BGR colours, hues spread by the golden ratio so neighbours in the list differ."""
    rgb = [colorsys.hsv_to_rgb((0.13 + 0.618034 * i) % 1.0, 0.55, 0.92) for i in range(n)]
    return (np.array(rgb).reshape(-1, 3)[:, ::-1] * 255).astype(np.uint8)


def map_image(name: str, grid: GridMap, objects: Sequence[SceneObject]) -> np.ndarray:
    """The picture :func:`map_pictures` writes for ``grid`` (BGR): ``rows * px + 40`` by ``cols * px``."""
    kinds = {o.name: o.kind for o in objects}
    px = max(1, int(math.ceil(PIXELS_PER_METRE * grid.resolution - 1e-9)))
    data = np.asarray(grid.data)
    if grid.labels:
        palette = _colours(len(grid.labels))
        for i, label in enumerate(grid.labels):
            if kinds.get(label) == "wall":
                palette[i] = (70, 70, 70)
        image = np.where((data >= 0)[..., None], palette[np.maximum(data, 0)], np.uint8(255)).astype(np.uint8)
    else:
        image = _occupancy_image(data)
    big = cv2.resize(np.ascontiguousarray(image[::-1]), None, fx=px, fy=px, interpolation=cv2.INTER_NEAREST)
    if grid.labels:
        taken: List[Tuple[int, int, int, int]] = []
        for i, label in enumerate(grid.labels):
            rc = np.argwhere(data == i)
            if len(rc) * grid.resolution ** 2 >= MIN_LABEL_AREA and kinds.get(label) != "wall":
                r, c = rc.mean(axis=0)
                _name(big, label, (int((c + 0.5) * px), int((data.shape[0] - r - 0.5) * px)), taken)
    return np.vstack([big, _strip(big.shape[1], px, grid.resolution, f"{name}  ({grid.resolution:g} m/cell, +y up)")])


def map_pictures(maps: Dict[str, GridMap], objects: Sequence[SceneObject], folder) -> List[pathlib.Path]:
    """Write each map as ``<folder>/map_<name>.png`` (:func:`map_image`); the paths.

    Occupancy maps: free white, occupied black, unknown grey. The layout: a
    colour per instance (walls dark grey), each instance's name at the
    centroid of its cells. Every picture has +y up, ``ceil(PIXELS_PER_METRE
    * resolution)`` px per cell (a 6 m room at least 600 px across) and a
    :data:`_BAR` px strip below the map with its name and a 1 m scale bar.
    """
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, grid in maps.items():
        path = folder / f"map_{name}.png"
        cv2.imwrite(str(path), map_image(name, grid, objects))
        out.append(path)
    return out


_FONT, _SCALE = cv2.FONT_HERSHEY_SIMPLEX, 0.45


def _text(image: np.ndarray, text: str, at: Tuple[int, int]) -> None:
    """``text`` with its baseline's left end at ``at``, black in a white halo (readable on any colour).

    The halo is the thin text shifted by a pixel each way: thicker strokes
    would also space the glyphs wider and run past the text's end.
    """
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            cv2.putText(image, text, (at[0] + dx, at[1] + dy), _FONT, _SCALE, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(image, text, at, _FONT, _SCALE, (0, 0, 0), 1, cv2.LINE_AA)


def _name(image: np.ndarray, text: str, centre: Tuple[int, int], taken: List[Tuple[int, int, int, int]]) -> None:
    """``text`` centred on ``centre``, or moved by lines or half its width off the boxes ``taken`` (then taken too).

    Objects stacked in height (a range under its hood) share a centroid.
    """
    (w, h), _ = cv2.getTextSize(text, _FONT, _SCALE, 1)
    line = h + 6
    for dx, dy in ((0, 0), (0, line), (0, -line), (0, 2 * line), (0, -2 * line), (w // 2, 0), (-w // 2, 0),
                   (0, 3 * line), (0, -3 * line), (w // 2, line), (-w // 2, -line)):
        x0, y0 = centre[0] - w // 2 + dx, centre[1] - h // 2 + dy
        box = (x0 - 2, y0 - 2, x0 + w + 2, y0 + h + 2)
        if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in taken):
            break
    taken.append(box)
    _text(image, text, (x0, y0 + h))


def approach_picture(grid: GridMap, goals: np.ndarray, paths: Sequence[np.ndarray], path) -> pathlib.Path:
    """Write ``grid`` (an occupancy map) with approach poses as arrows and their paths as lines; the path.

    ``goals`` (k, 3) ``(x, y, yaw)``, ``paths`` one (n, 2+) array of map-frame
    points per goal (may be empty). Drawn as :func:`map_pictures` draws
    ``grid``: +y up, the same scale, its strip below naming what is shown.
    """
    px = max(1, int(math.ceil(PIXELS_PER_METRE * grid.resolution - 1e-9)))
    data = np.asarray(grid.data)
    big = cv2.resize(np.ascontiguousarray(_occupancy_image(data)[::-1]), None, fx=px, fy=px,
                     interpolation=cv2.INTER_NEAREST)
    rows = data.shape[0]

    def pixel(xy) -> Tuple[int, int]:
        c, r = (np.asarray(xy[:2], float) - np.asarray(grid.origin, float)) / grid.resolution
        return int(round(c * px)), int(round((rows - r) * px))

    colours = _colours(max(len(goals), 1))
    for k, line in enumerate(paths):
        if len(line) >= 2:
            pts = np.array([pixel(p) for p in line], np.int32)
            cv2.polylines(big, [pts], False, tuple(int(x) for x in colours[k]), 1, cv2.LINE_AA)
    for k, (x, y, yaw) in enumerate(np.asarray(goals, float).reshape(-1, 3)):
        tip = (x + 0.3 * math.cos(yaw), y + 0.3 * math.sin(yaw))
        cv2.arrowedLine(big, pixel((x, y)), pixel(tip), (40, 40, 200), 2, cv2.LINE_AA, tipLength=0.35)
    title = f"{len(goals)} approach poses (arrows: base heading) and their paths on {grid.name}"
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack([big, _strip(big.shape[1], px, grid.resolution, title)]))
    return path


def _occupancy_image(data: np.ndarray) -> np.ndarray:
    """(rows, cols, 3) uint8: free white, occupied black, unknown grey (row 0 first, as the grid)."""
    image = np.full(data.shape + (3,), 255, np.uint8)
    image[data == OCCUPIED] = 0
    image[data == UNKNOWN] = 160
    return image


def _strip(width: int, px: int, resolution: float, title: str) -> np.ndarray:
    """The :data:`_BAR` px strip under a picture: ``title`` and a 1 m scale bar."""
    strip = np.full((_BAR, width, 3), 255, np.uint8)
    metre = int(round(px / resolution))
    cv2.rectangle(strip, (10, _BAR - 14), (10 + metre, _BAR - 8), (0, 0, 0), -1)
    _text(strip, "1 m", (10 + metre + 8, _BAR - 6))
    _text(strip, title, (10, 16))
    return strip
