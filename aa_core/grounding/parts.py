"""Native 3D part proposals and symmetries of an asset's surface point cloud.

The input is a point cloud of the asset's surface (in production the cloud
fused from multi-view renders; in tests area-weighted samples of
``asset.surface``) with unit normals, in the asset frame. Everything here is
deterministic in its ``seed``.

Segmentation tries two explanations of the shape, in this order:

1. **A revolved body with appendages** (a mug, a pot, a bottle with a handle).
   A point belongs to a body of revolution about an axis when its copies
   rotated by several angles about the axis land on the cloud again. When an
   axis makes at least ``REVOLVED_FRACTION`` of the points invariant, those
   points are the "body" and the rest, split into connected components, are
   appendages. An appendage that meets the rest of the asset at two separate
   places, or that encloses a hole, is a loop: a "handle".
2. **A decomposition into convex pieces** otherwise: the asset's own
   ``collision_parts``, adjacent pieces merged while their union stays nearly
   convex.

Distances scale with the cloud: ``eps`` (see :func:`cloud_tolerance`) is about
1.2 % of the bounding-box diagonal, and never below the distance at which a
sample of this density reliably has a neighbour, so a sparse cloud does not
read as broken symmetry.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree
from scipy.stats import qmc

from aa_core.assets.convex_solid import ConvexSolid
from aa_core.errors import AssetError, ConfigError
from aa_core.schema import Asset, Part, Symmetry
from aa_core.se3 import rotation_about, unit
from aa_core.grounding.symmetry import ChamferTest, canonical_sign, detect_rotational_symmetry

# A point is on the revolved body when its copies rotated by each of these
# angles about the axis land within eps of the cloud. Unrelated to each other
# and to 90/120/180 deg so that a square or hexagonal prism does not pass.
INVARIANCE_TEST_DEG = (30.0, 90.0, 150.0, 210.0)
REVOLVED_FRACTION = 0.6          # of the points, for the revolved explanation to win
# Of a body's own points, for the body to be revolved: a revolved body from
# segment_parts measures ~0.97-0.99 (sharp edges lose a few samples), a thin
# square plate ~0.77 (the disc inscribed in its faces).
BODY_REVOLVED_FRACTION = 0.9
EPS_FRACTION = 0.012             # of the bounding-box diagonal
COMPONENT_RADIUS = 3.0           # x eps: radius graph linking appendage points
FLAT_DEG = 10.0                  # normals this close to the axis are across it
FLAT_FRACTION = 0.8              # of the body across its axis: a plate, not a revolved body
SMALL_COMPONENT = 0.01           # of the points: merged into the nearest part
CONTACT_RADIUS = 2.5             # x eps: appendage points this close to the rest touch it
MERGE_HULL_RATIO = 1.1           # hull volume / union volume of pieces merged into one part
REFLECTION_TOL = 0.005           # reflective-plane residual, fraction of the diagonal
SEARCH_SAMPLES = 4000            # points the axis search scores candidates on
FIT_SAMPLES = 1200               # points each candidate axis is refined on (4 unknowns)
CHAMFER_SAMPLES = 3000           # per cloud half, in the symmetry residuals
MIN_POINTS = 10

_BODY_CACHE: "OrderedDict[bytes, Optional[RevolutionAxis]]" = OrderedDict()

__all__ = [
    "RevolutionAxis", "segment_parts", "propagate_labels", "detect_symmetries",
    "revolution_of_body", "is_loop", "cloud_tolerance", "body_part",
]


@dataclass(frozen=True, eq=False)
class RevolutionAxis:
    """Axis of a (partial) body of revolution in a point cloud.

    Attributes
    ----------
    point : (3,) float
        Point of the axis nearest the invariant points' centroid.
    axis : (3,) float
        Unit direction, sign fixed so that its largest component is positive.
    invariant : (n,) bool
        Points of the cloud searched whose rotated copies land on the cloud.
    fraction : float
        ``invariant.mean()``.
    """

    point: np.ndarray
    axis: np.ndarray
    invariant: np.ndarray
    fraction: float

    def radial(self, points: np.ndarray) -> np.ndarray:
        """(n,) distance of ``points`` (n, 3) from the axis."""
        d = points - self.point
        return np.linalg.norm(d - np.outer(d @ self.axis, self.axis), axis=1)

    def axial(self, points: np.ndarray) -> np.ndarray:
        """(n,) coordinate of ``points`` (n, 3) along the axis, from ``point``."""
        return (points - self.point) @ self.axis


# ---------------------------------------------------------------- public API


def segment_parts(asset: Asset, points: np.ndarray, normals: np.ndarray,
                  seed: int = 0) -> Tuple[np.ndarray, List[Part]]:
    """Part proposals for the surface cloud of ``asset``.

    Parameters
    ----------
    asset : Asset
        Its ``surface`` gives the parts' faces; its ``collision_parts`` the
        convex decomposition when the cloud is not a revolved body.
    points : (n, 3) float
        Surface points, asset frame.
    normals : (n, 3) float
        Unit normals of ``points``.
    seed : int
        Seed of the subsample the axis search works on; the result is
        deterministic in it.

    Returns
    -------
    labels : (n,) int
        Part id of every point.
    parts : list of Part
        ``part_id`` 0..k-1, the body (if any) first.

    Raises
    ------
    ConfigError
        Malformed cloud.
    AssetError
        No revolved body and no usable collision pieces to decompose into.
    """
    points, normals = check_cloud(points, normals)
    if asset.joints and len(asset.part_links) == len(asset.collision_parts):
        # an articulated asset's parts are its links: each moves as one
        labels, names = _link_parts(asset, points)
        return labels, _make_parts(asset, points, labels, names)
    rng = np.random.default_rng(seed)
    eps = cloud_tolerance(points)
    tree = cKDTree(points)
    rev = _find_revolution(points, normals, tree, eps, rng)
    labels = None
    if rev is not None and rev.fraction >= REVOLVED_FRACTION:
        labels, names = _revolved_parts(points, rev.invariant, eps)
        # A flat face is invariant under rotations about its normal within
        # its inscribed disc: a thin square plate would read as a disc with a
        # frame around it. A body almost all across its axis is only taken
        # for revolved when nothing is left over.
        flat = np.mean(np.abs(normals[rev.invariant] @ rev.axis) >= np.cos(np.radians(FLAT_DEG)))
        if flat > FLAT_FRACTION and len(names) > 1:
            labels = None
    if labels is None:
        labels, names = _decomposition_parts(asset, points)
    return labels, _make_parts(asset, points, labels, names)


def propagate_labels(src_points: np.ndarray, labels: np.ndarray,
                     dst_points: np.ndarray) -> np.ndarray:
    """Label ``dst_points`` (m, 3) with the label of their nearest ``src_points`` (n, 3).

    Used to label a dense cloud from the segmentation of a subsample of it.
    """
    src = _as_points(src_points, "src_points")
    dst = _as_points(dst_points, "dst_points")
    labels = np.asarray(labels)
    if labels.shape != (len(src),):
        raise ConfigError(f"labels must have shape ({len(src)},), got {labels.shape}")
    if len(src) == 0:
        raise ConfigError("propagate_labels needs at least one source point")
    return labels[cKDTree(src).query(dst)[1]]


def detect_symmetries(asset: Asset, points: np.ndarray, labels: np.ndarray,
                      parts: Sequence[Part]) -> List[Symmetry]:
    """Symmetries of the asset and of its body.

    Returns, in this order: the rotational symmetry of the whole asset's
    collision solid (``aa_core.grounding.symmetry``, ``part_id`` -1) when it has one;
    the body's axis of revolution (``order`` 0, ``part_id`` of the body) when
    the body is revolved; reflective planes through the cloud centroid whose
    normals are the cloud's principal axes or the asset frame's axes, kept
    when the excess symmetric Chamfer distance of the reflected cloud is below
    ``REFLECTION_TOL`` of the diagonal.
    """
    points = _as_points(points, "points")
    labels = check_part_labels(labels, len(points), parts)
    diag = _diagonal(points)
    found: List[Symmetry] = []
    whole = detect_rotational_symmetry(asset)
    if whole is not None:
        found.append(Symmetry("rotational", vec3_tuple(whole.point), vec3_tuple(whole.axis),
                              int(whole.order), float(whole.residual), -1))
    body = body_part(parts)
    rev = revolution_of_body(points, labels, parts)
    if rev is not None:
        sel = _thin(points[labels == body.part_id])
        test = ChamferTest(sel[0::2], sel[1::2], diag)
        residual = max(test.residual(rev.point, rev.axis, np.radians(t)) for t in INVARIANCE_TEST_DEG)
        found.append(Symmetry("rotational", vec3_tuple(rev.point), vec3_tuple(rev.axis), 0,
                              float(residual), body.part_id))
    # Reflections: the excess over the two halves' own Chamfer distance, as in
    # aa_core.grounding.symmetry, so the sampling density does not enter the residual.
    sel = _thin(points)
    test = ChamferTest(sel[0::2], sel[1::2], diag)
    centre = points.mean(axis=0)
    eigvec = np.linalg.eigh(np.cov((points - centre).T))[1]
    seen: List[np.ndarray] = []
    for normal in list(eigvec.T[::-1]) + list(np.eye(3)):
        normal = canonical_sign(unit(normal))
        if any(abs(normal @ s) > 0.999 for s in seen):
            continue
        seen.append(normal)
        refl = np.eye(4)
        refl[:3, :3] -= 2.0 * np.outer(normal, normal)
        refl[:3, 3] = 2.0 * (centre @ normal) * normal
        residual = max(test._chamfer(refl) - test.baseline, 0.0) / diag
        if residual < REFLECTION_TOL:
            found.append(Symmetry("reflective", vec3_tuple(centre), vec3_tuple(normal), 0,
                                  float(residual), -1))
    return found


def body_part(parts: Sequence[Part]) -> Optional[Part]:
    """The part labelled "body", or ``None``."""
    return next((p for p in parts if p.label == "body"), None)


def revolution_of_body(points: np.ndarray, labels: np.ndarray,
                       parts: Sequence[Part]) -> Optional[RevolutionAxis]:
    """Axis of revolution of the "body" part, or ``None`` when it is not revolved.

    The search of :func:`segment_parts` repeated on the body's points alone
    (with a fixed seed, so deterministic); the body is revolved when at least
    ``BODY_REVOLVED_FRACTION`` of its points are invariant. Cached for the
    last few bodies: symmetries, affordances and keypoints all ask.
    """
    points = _as_points(points, "points")
    labels = np.asarray(labels)
    body = body_part(parts)
    if body is None:
        return None
    sel = points[labels == body.part_id]
    if len(sel) < MIN_POINTS:
        return None
    eps = max(cloud_tolerance(sel), cloud_tolerance(points))
    key = hashlib.blake2b(np.ascontiguousarray(sel).tobytes() + repr(eps).encode(),
                          digest_size=16).digest()
    if key in _BODY_CACHE:
        _BODY_CACHE.move_to_end(key)
        return _BODY_CACHE[key]
    # The fit is point to plane; unoriented PCA normals serve as well as the
    # cloud's, which this signature does not carry.
    normals = _estimate_normals(sel)
    rev = _find_revolution(sel, normals, cKDTree(sel), eps, np.random.default_rng(0))
    if rev is not None and rev.fraction < BODY_REVOLVED_FRACTION:
        rev = None
    _BODY_CACHE[key] = rev
    while len(_BODY_CACHE) > 8:
        _BODY_CACHE.popitem(last=False)
    return rev


def is_loop(points: np.ndarray, labels: np.ndarray, part_id: int) -> bool:
    """Whether part ``part_id`` is a loop: it meets the other parts at two separate
    places, or its own points enclose a hole."""
    points = _as_points(points, "points")
    labels = np.asarray(labels)
    own = labels == part_id
    if not own.any():
        raise ConfigError(f"no point carries part id {part_id}")
    return _is_loop(points[own], points[~own], cloud_tolerance(points))


def cloud_tolerance(points: np.ndarray) -> float:
    """``eps``: 1.2 % of the bounding-box diagonal, or more for a sparse cloud.

    Below the median distance to the 6th neighbour, a rotated or reflected
    sample often finds no sample within ``eps`` although it lies on the
    surface (for uniform samples P(none within r) = exp(-pi r^2 density),
    ~0.5 % at that distance).
    """
    points = _as_points(points, "points")
    eps = EPS_FRACTION * _diagonal(points)
    k = min(7, len(points))
    if k >= 2:
        sub = points[:: max(len(points) // 2000, 1)]
        d = cKDTree(points).query(sub, k=k)[0][:, -1]
        eps = max(eps, float(np.median(d)))
    return float(eps)


# ---------------------------------------------------------------- revolved body


def _find_revolution(points: np.ndarray, normals: np.ndarray, tree: cKDTree, eps: float,
                     rng: np.random.Generator) -> Optional[RevolutionAxis]:
    """Best axis of partial rotational invariance of ``points`` (searched with ``tree``)."""
    n = len(points)
    if n < MIN_POINTS:
        return None
    perm = rng.permutation(n)
    sub = np.sort(perm[:SEARCH_SAMPLES])
    fit = np.sort(perm[:FIT_SAMPLES])       # a prefix of a random order is a random subset
    centre = points.mean(axis=0)
    eigvec = np.linalg.eigh(np.cov((points - centre).T))[1]
    best = None
    for axis in eigvec.T:
        # An appendage drags the centroid off the axis: a second start, the
        # centroid of the half of the points nearest this first guess, is
        # less affected by an appendage far out.
        d = points[sub] - centre
        r = np.linalg.norm(d - np.outer(d @ axis, axis), axis=1)
        near = points[sub][r <= np.median(r)].mean(axis=0)
        for start in (centre, near):
            point, direction = _refine_axis(points[fit], tree, points, normals, start, axis, eps)
            frac = _invariant(points[sub], tree, point, direction, eps).mean()
            if best is None or frac > best[0] + 1e-9:
                best = (frac, point, direction)
    if best is None:
        return None
    _, point, direction = best
    invariant = _invariant(points, tree, point, direction, eps)
    if invariant.any():
        # Report the axis point nearest the body's centroid (stable along the axis).
        c = points[invariant].mean(axis=0)
        point = point + ((c - point) @ direction) * direction
    return RevolutionAxis(point, canonical_sign(direction), invariant, float(invariant.mean()))


def _rotated(points: np.ndarray, point: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    rot = rotation_about(axis, angle)
    return (points - point) @ rot.T + point


def _invariant(points: np.ndarray, tree: cKDTree, point: np.ndarray, axis: np.ndarray,
               eps: float) -> np.ndarray:
    """(n,) bool: every rotated copy of the point lands within ``eps`` of the cloud."""
    ok = np.ones(len(points), dtype=bool)
    for t in INVARIANCE_TEST_DEG:
        d = tree.query(_rotated(points, point, axis, np.radians(t)), distance_upper_bound=eps)[0]
        ok &= np.isfinite(d)
    return ok


def _refine_axis(sample: np.ndarray, tree: cKDTree, cloud: np.ndarray, cloud_normals: np.ndarray,
                 point: np.ndarray, axis: np.ndarray, eps: float,
                 iterations: int = 10) -> Tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the rotation-invariance residual, point to plane.

    Unknowns are a tilt of the axis (2) and a shift of its point across it
    (2). Each iteration matches the rotated samples to their nearest cloud
    points and keeps the matches within a gate that shrinks from 4 eps to
    1.5 eps: a wide gate first to reach the axis from a centroid that an
    appendage pulled aside, a narrow one last so the appendage's own points
    (which match nothing in the right place) do not bias the fit. A principal
    axis that an appendage tilted by 10 deg and a centroid 3 eps off the axis
    (the pybullet mug) are fixed within the wide-gate iterations.
    """
    point, axis = np.asarray(point, dtype=float), unit(axis)
    angles = np.radians(INVARIANCE_TEST_DEG)
    h = 1e-4
    for it in range(iterations):
        gate = eps * max(4.0 - 0.5 * it, 1.5)
        e1 = unit(np.cross(axis, np.eye(3)[np.argmin(np.abs(axis))]))
        e2 = np.cross(axis, e1)
        rows, rhs = [], []
        for t in angles:
            moved = _rotated(sample, point, axis, t)
            d, idx = tree.query(moved, distance_upper_bound=gate)
            ok = np.isfinite(d)
            if ok.sum() < 6:
                continue
            x, y, m = sample[ok], cloud[idx[ok]], cloud_normals[idx[ok]]
            base = np.einsum("ij,ij->i", _rotated(x, point, axis, t) - y, m)
            # Forward differences, correspondences held fixed; shifts in units of eps.
            jac = [np.einsum("ij,ij->i", _rotated(x, point + dp, unit(axis + da), t) - y, m)
                   for da, dp in ((h * e1, 0.0), (h * e2, 0.0), (0.0, h * eps * e1),
                                  (0.0, h * eps * e2))]
            rows.append((np.column_stack(jac) - base[:, None]) / h)
            rhs.append(-base)
        if not rows:
            break
        step = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)[0]
        # Bounded steps: a tilt of at most ~11 deg, a shift of at most 2 eps.
        tilt, shift = step[:2], step[2:] * eps
        tilt *= min(1.0, 0.2 / max(np.linalg.norm(tilt), 1e-300))
        shift *= min(1.0, 2.0 * eps / max(np.linalg.norm(shift), 1e-300))
        axis = unit(axis + tilt[0] * e1 + tilt[1] * e2)
        point = point + shift[0] * e1 + shift[1] * e2
        if np.linalg.norm(tilt) < 1e-4 and np.linalg.norm(shift) < 1e-2 * eps and gate <= 1.5 * eps:
            break
    return point, axis


def _revolved_parts(points: np.ndarray, invariant: np.ndarray,
                    eps: float) -> Tuple[np.ndarray, List[str]]:
    """Labels and names: the invariant points are the body, the rest its appendages."""
    n = len(points)
    comp = np.full(n, -1)
    rest = np.flatnonzero(~invariant)
    groups: List[np.ndarray] = [np.flatnonzero(invariant)]
    if len(rest):
        k, cl = _components(points[rest], COMPONENT_RADIUS * eps)
        sizes = np.bincount(cl, minlength=k)
        small = sizes < SMALL_COMPONENT * n
        for c in np.argsort(-sizes, kind="stable"):
            if not small[c]:
                groups.append(rest[cl == c])
        for j, g in enumerate(groups):
            comp[g] = j
        # Small components (noise, gaps in the invariance test) join the
        # part nearest to them, the body included.
        small_idx = rest[small[cl]]
        if len(small_idx):
            dist = np.stack([cKDTree(points[g]).query(points[small_idx])[0] for g in groups])
            small_cl = cl[small[cl]]
            for c in np.flatnonzero(small):
                sel = small_cl == c
                comp[small_idx[sel]] = int(np.argmin(dist[:, sel].min(axis=1)))
    else:
        comp[:] = 0
    # Body first, then handles, then other appendages, each by size.
    body = comp == 0
    loops, others = [], []
    for j in range(1, len(groups)):
        own = comp == j
        (loops if _is_loop(points[own], points[body], eps) else others).append(j)
    order = [0] + loops + others
    labels = np.empty(n, dtype=np.int64)
    names = []
    for new, old in enumerate(order):
        labels[comp == old] = new
        if new == 0:
            names.append("body")
        elif old in loops:
            names.append("handle" if len(loops) == 1 else f"handle_{new}")
        else:
            names.append(f"appendage_{new}")
    return labels, names


def _components(points: np.ndarray, radius: float) -> Tuple[int, np.ndarray]:
    """Connected components of the radius graph of ``points``."""
    if len(points) == 1:
        return 1, np.zeros(1, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(points), len(points)))
    return connected_components(graph, directed=False)


def _is_loop(own: np.ndarray, other: np.ndarray, eps: float) -> bool:
    """Loop test of an appendage's points ``own`` against the rest of the asset ``other``.

    Two separate contact patches (clusters of ``own`` within ``CONTACT_RADIUS``
    eps of ``other``, each holding at least 10 % of the contact points), or
    a hole enclosed by ``own`` in its principal plane.
    """
    if len(own) < MIN_POINTS:
        return False
    if len(other):
        near = own[cKDTree(other).query(own, distance_upper_bound=CONTACT_RADIUS * eps)[0] < np.inf]
        if len(near) >= 6:
            k, cl = _components(near, COMPONENT_RADIUS * eps)
            sizes = np.bincount(cl, minlength=k)
            if np.sum(sizes >= max(3, 0.1 * len(near))) >= 2:
                return True
    return _encloses_hole(own, eps)


def _encloses_hole(own: np.ndarray, eps: float) -> bool:
    """Occupancy grid of ``own`` in its principal plane: empty cells the border cannot reach."""
    centre = own.mean(axis=0)
    vec = np.linalg.eigh(np.cov((own - centre).T))[1]
    uv = (own - centre) @ vec[:, [2, 1]]
    cell = 1.5 * eps
    ij = np.floor((uv - uv.min(axis=0)) / cell).astype(int) + 2
    shape = tuple(ij.max(axis=0) + 3)
    if shape[0] * shape[1] > 250_000:
        return False
    occ = np.zeros(shape, dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    # One dilation closes the gaps a sparse sample leaves between cells.
    grown = occ.copy()
    grown[1:, :] |= occ[:-1, :]
    grown[:-1, :] |= occ[1:, :]
    grown[:, 1:] |= occ[:, :-1]
    grown[:, :-1] |= occ[:, 1:]
    outside = np.zeros(shape, dtype=bool)
    outside[0, :] = outside[-1, :] = outside[:, 0] = outside[:, -1] = True
    outside &= ~grown
    while True:
        spread = outside.copy()
        spread[1:, :] |= outside[:-1, :]
        spread[:-1, :] |= outside[1:, :]
        spread[:, 1:] |= outside[:, :-1]
        spread[:, :-1] |= outside[:, 1:]
        spread &= ~grown
        if (spread == outside).all():
            break
        outside = spread
    hole = ~grown & ~outside
    # A hole worth the name holds a few cells, not one pinhole between samples.
    return int(hole.sum()) >= 4


# ---------------------------------------------------------------- decomposition


def _decomposition_parts(asset: Asset, points: np.ndarray) -> Tuple[np.ndarray, List[str]]:
    """Labels and names from the asset's convex pieces, nearly convex neighbours merged."""
    pieces = [p for p in asset.collision_parts if len(p.faces) >= 4]
    if not pieces:
        raise AssetError(f"asset {asset.asset_id!r}: no revolved body in the point cloud and no "
                         "collision pieces to decompose it into")
    solid = ConvexSolid(pieces)
    # |max plane violation| is the exact distance to a convex piece's surface
    # from inside and a lower bound from outside; a point on piece j's surface
    # measures ~0 for j however deep it lies in an overlapping piece.
    depth = np.stack([np.abs(solid.signed_depth(points, j)) for j in range(len(pieces))])
    owner = np.argmin(depth, axis=0)
    groups = _merge_pieces(solid, pieces)
    group_of = np.empty(len(pieces), dtype=np.int64)
    for g, members in enumerate(groups):
        group_of[members] = g
    comp = group_of[owner]
    counts = np.bincount(comp, minlength=len(groups))
    # Largest first; pieces no point lies on (hidden inside others) vanish.
    order = [g for g in np.argsort(-counts, kind="stable") if counts[g] > 0]
    labels = np.empty(len(points), dtype=np.int64)
    for new, old in enumerate(order):
        labels[comp == old] = new
    names = ["body"] if len(order) == 1 else [f"piece_{k}" for k in range(len(order))]
    return labels, names


def _link_parts(asset: Asset, points: np.ndarray) -> Tuple[np.ndarray, List[str]]:
    """Labels and names (the link names) of an articulated asset's links, the one with most points first."""
    keep = [k for k, p in enumerate(asset.collision_parts) if len(p.faces) >= 4]
    solid = ConvexSolid([asset.collision_parts[k] for k in keep])
    depth = np.stack([np.abs(solid.signed_depth(points, j)) for j in range(len(keep))])
    link_of = np.array([asset.part_links[k] for k in keep])
    owner = link_of[np.argmin(depth, axis=0)]
    names, counts = np.unique(owner, return_counts=True)
    order = list(names[np.argsort(-counts, kind="stable")])
    index = {name: k for k, name in enumerate(order)}
    return np.array([index[o] for o in owner], dtype=np.int64), [str(n) for n in order]


def _merge_pieces(solid: ConvexSolid, pieces: Sequence) -> List[List[int]]:
    """Greedy merging of touching pieces, most convex union first.

    A merge is accepted while hull volume / union volume of the merged group
    stays within ``MERGE_HULL_RATIO``. The union volume comes from a fixed
    quasi-random point set in the hull (deterministic, and overlaps are
    counted once, which a sum of piece volumes would not).
    """
    k = len(pieces)
    diag = float(np.linalg.norm(np.ptp(np.concatenate([p.vertices for p in pieces]), axis=0)))
    touch = np.zeros((k, k), dtype=bool)
    for i in range(k):
        for j in range(i + 1, k):
            touch[i, j] = touch[j, i] = _pieces_touch(solid, i, j, 1e-3 * diag)
    groups: List[List[int]] = [[i] for i in range(k)]
    cache = {}

    def ratio(a: List[int], b: List[int]) -> float:
        key = (tuple(sorted(a)), tuple(sorted(b)))
        if key not in cache:
            cache[key] = _hull_ratio(solid, pieces, a + b)
        return cache[key]

    while len(groups) > 1:
        best = None
        for x in range(len(groups)):
            for y in range(x + 1, len(groups)):
                if not touch[np.ix_(groups[x], groups[y])].any():
                    continue
                r = ratio(groups[x], groups[y])
                if r <= MERGE_HULL_RATIO and (best is None or r < best[0]):
                    best = (r, x, y)
        if best is None:
            break
        _, x, y = best
        groups[x] = sorted(groups[x] + groups[y])
        del groups[y]
    return groups


def _pieces_touch(solid: ConvexSolid, i: int, j: int, tol: float) -> bool:
    """Whether pieces i and j, each grown by ``tol``, intersect (a feasibility LP)."""
    a = np.concatenate([solid.pieces[i].normals, solid.pieces[j].normals])
    b = np.concatenate([solid.pieces[i].offsets, solid.pieces[j].offsets]) + tol
    res = linprog(np.zeros(3), A_ub=a, b_ub=b, bounds=[(None, None)] * 3, method="highs")
    return bool(res.status == 0)


def _hull_ratio(solid: ConvexSolid, pieces: Sequence, members: List[int],
                samples: int = 4096) -> float:
    verts = np.concatenate([pieces[m].vertices for m in members])
    try:
        hull = ConvexHull(verts)
    except Exception:       # flat or degenerate: nothing to be convex about
        return np.inf
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    q = lo + qmc.Halton(d=3, scramble=False).random(samples) * (hi - lo)
    in_hull = (q @ hull.equations[:, :3].T + hull.equations[:, 3] <= 1e-12).all(axis=1)
    q = q[in_hull]
    if len(q) == 0:
        return np.inf
    inside = np.zeros(len(q), dtype=bool)
    for m in members:
        inside |= solid.signed_depth(q, m) <= 0
    return float(len(q) / max(inside.sum(), 1))


# ---------------------------------------------------------------- parts


def _make_parts(asset: Asset, points: np.ndarray, labels: np.ndarray,
                names: Sequence[str]) -> List[Part]:
    faces_of = _face_labels(asset, points, labels)
    areas = face_areas(asset)
    parts = []
    for pid, name in enumerate(names):
        own = points[labels == pid]
        axis, extent = _principal(own)
        faces = np.flatnonzero(faces_of == pid)
        parts.append(Part(part_id=pid, label=name, center=vec3_tuple(own.mean(axis=0)),
                          axis=vec3_tuple(axis), extent=vec3_tuple(extent), point_count=int(len(own)),
                          face_indices=tuple(int(f) for f in faces),
                          area=float(areas[faces].sum())))
    return parts


def _face_labels(asset: Asset, points: np.ndarray, labels: np.ndarray) -> np.ndarray:
    v, f = asset.surface.vertices, asset.surface.faces
    if len(f) == 0:
        return np.zeros(0, dtype=np.int64)
    return labels[cKDTree(points).query(v[f].mean(axis=1))[1]]


def face_areas(asset: Asset) -> np.ndarray:
    t = asset.surface.vertices[asset.surface.faces]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def _principal(points: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Principal direction (largest spread, canonical sign) and sizes along the three axes."""
    if len(points) < 2:
        return np.array([0.0, 0.0, 1.0]), np.zeros(3)
    centre = points.mean(axis=0)
    vec = np.linalg.eigh(np.cov((points - centre).T))[1][:, ::-1]
    proj = (points - centre) @ vec
    return canonical_sign(vec[:, 0]), np.ptp(proj, axis=0)


def _estimate_normals(points: np.ndarray, k: int = 12) -> np.ndarray:
    """Unoriented PCA normals (the point-to-plane fit does not care about the sign)."""
    k = min(k, len(points))
    idx = cKDTree(points).query(points, k=k)[1]
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    return np.linalg.eigh(cov)[1][:, :, 0]


# ---------------------------------------------------------------- checks


def _as_points(points, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ConfigError(f"{name} must have shape (n, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ConfigError(f"{name} contains NaN or infinite values")
    return p


def check_cloud(points, normals) -> Tuple[np.ndarray, np.ndarray]:
    p = _as_points(points, "points")
    nrm = _as_points(normals, "normals")
    if nrm.shape != p.shape:
        raise ConfigError(f"normals must match points' shape {p.shape}, got {nrm.shape}")
    if len(p) < MIN_POINTS:
        raise ConfigError(f"a part segmentation needs at least {MIN_POINTS} points, got {len(p)}")
    length = np.linalg.norm(nrm, axis=1)
    if (length < 1e-9).any():
        raise ConfigError("normals contains zero vectors")
    if _diagonal(p) <= 0:
        raise ConfigError("points are all identical")
    return p, nrm / length[:, None]


def check_part_labels(labels, n: int, parts: Sequence[Part]) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.shape != (n,):
        raise ConfigError(f"labels must have shape ({n},), got {labels.shape}")
    known = {p.part_id for p in parts}
    unknown = set(np.unique(labels).tolist()) - known
    if unknown:
        raise ConfigError(f"labels name part ids {sorted(unknown)} not among the parts")
    return labels


def _thin(points: np.ndarray, limit: int = 2 * CHAMFER_SAMPLES) -> np.ndarray:
    """Every k-th point, at most ``limit``: deterministic and spread for any point order."""
    return points[:: max(len(points) // limit, 1)]


def _diagonal(points: np.ndarray) -> float:
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def vec3_tuple(v) -> Tuple[float, float, float]:
    return tuple(float(x) for x in np.asarray(v, dtype=float).reshape(3))
