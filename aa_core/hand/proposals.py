"""Category-conditioned starts for the hand optimizer from an object's sampled surface.

Categories (the paper's single-hand ones are built here):

1. ``top_rim``: a rim or top edge. Thumb and fingertips straddle it from
   above: both contacts lie in the top band of the part, on roughly
   horizontal, opposing normals (a sharp edge's point takes its neighbours'
   horizontal normal). The wrist is above, palm facing down.
2. ``lower_edge_support``: fingertips under a lower edge, thumb on the face
   above it (a plate, a lid, a book lying flat): the finger contact lies in
   the bottom band of the part on a downward normal, within
   ``perimeter_band`` of the part's outline seen from above; the thumb's is
   the opposing upward point. The wrist comes in horizontally from outside
   that edge.
3. ``bimanual_side_hold``: a pairing of two hands, built in
   :mod:`aa_core.hand.bimanual`.
4. ``convex_hold``: thumb on one side, two or three fingertips on the
   opposite side: antipodal point pairs whose separation fits the hand's
   span. The wrist comes in perpendicular to the pair axis, from the
   ``approaches`` most accessible of a ring of directions, never from below.

In every category the wrist is first placed so that the relaxed
hand's thumb-to-fingers midpoint sits on the contact pair's midpoint (the
optimizer then only has to close the hand), then backed off along the
approach until the palm clears the object by ``standoff``. Proposals of one
category are spread by greedy non-maximum suppression in pose: on the thumb
target (``nms_radius``) and the wrist's orientation (``nms_angle``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

from aa_core.embodiment import build_block, check_bounds
from aa_core.errors import ConfigError
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import ContactTarget, HandProposal, relaxed_joints
from aa_core.schema import MeshData

CATEGORIES = {1: "top_rim", 2: "lower_edge_support", 3: "bimanual_side_hold", 4: "convex_hold"}
BUILT = (1, 2, 4)
THUMB = "thumb_tip"
# approach directions tried around a convex-hold pair's axis
APPROACH_RING = 8


@dataclass(frozen=True)
class ProposalParams:
    """Proposal rules; lengths in metres.

    ``max_width`` 0 takes the relaxed hand's thumb-to-fingertip span less two
    tip radii. ``fingers`` are the finger tips placed opposite the thumb
    (two or three of index, middle, ring).
    """

    samples: int = 3000
    candidates: int = 600           # thumb points tried per category (a seeded subset)
    nms_radius: float = 0.015
    nms_angle: float = 0.35         # rad: within nms_radius, wrists turned less than this are one proposal
    max_per_category: int = 12
    approaches: int = 3             # convex holds: most accessible approach directions kept per pair
    standoff: float = 0.01          # palm clearance from the object along the approach
    footprint: float = 0.04         # radius around the approach line that the palm covers
    min_width: float = 0.003
    max_width: float = 0.0
    antipodal_cos: float = 0.85     # thumb and finger normals at least this opposed (-n_i . n_j)
    axis_cos: float = 0.9           # contact normals this aligned with the pair axis
    rim_band: float = 0.015         # top band of the part holding rim contacts (and bottom band, category 2)
    perimeter_band: float = 0.03    # how far inside the outline a lower-edge finger contact may lie
    horizontal_tol: float = 0.35    # |n_z| below this counts as horizontal
    edge_dot: float = 0.7           # neighbour normals below this mark a sharp edge
    edge_radius: float = 0.005
    finger_spacing: float = 0.04    # between neighbouring fingertips on the far side
    finger_snap: float = 0.008      # a fingertip target moves at most this to a surface sample
    max_backoff: float = 0.04       # more than this and the fingers no longer reach the contacts
    fingers: Tuple[str, ...] = ("index", "middle")

    @classmethod
    def from_block(cls, block: dict, where: str = "proposals") -> "ProposalParams":
        return build_block(cls, block, where).check(where)

    def check(self, where: str = "proposals") -> "ProposalParams":
        check_bounds(self, where, ("samples", "candidates", "max_per_category", "approaches"), 1)
        check_bounds(self, where, ("nms_radius", "nms_angle", "footprint", "edge_radius", "rim_band", "finger_snap",
                                   "perimeter_band"), 0, strict=True)
        if not 1 <= len(self.fingers) <= 3:
            raise ConfigError(f"{where}.fingers: one to three fingers, got {list(self.fingers)}")
        return self


@dataclass(frozen=True)
class CategoryProposal:
    """A :class:`HandProposal` with the category (:data:`CATEGORIES`) and rule score it came from."""

    category: int
    proposal: HandProposal
    score: float

    @property
    def name(self) -> str:
        return CATEGORIES[self.category]


def sample_surface(mesh: MeshData, count: int, rng: np.random.Generator,
                   face_indices: Sequence[int] = ()) -> Tuple[np.ndarray, np.ndarray]:
    """Area-uniform points (count, 3) and face normals on ``mesh``, or on an anchor's ``face_indices``."""
    tris = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces)]
    if len(face_indices):
        tris = tris[np.asarray(face_indices, dtype=np.int64)]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    keep = area2 > 1e-16
    if not np.any(keep):
        raise ConfigError("proposals: the surface has no area")
    tris, n, area2 = tris[keep], n[keep] / area2[keep, None], area2[keep]
    face = rng.choice(len(tris), size=count, p=area2 / area2.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tris[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), n[face]


class _HandShape:
    """What the proposals need of the relaxed hand, in the wrist frame."""

    def __init__(self, kin: HandKinematics, fingers: Sequence[str]):
        self.q = relaxed_joints(kin)
        at = dict(zip(kin.sphere_names, kin.sphere_centers(np.eye(4), self.q)))
        radius = dict(zip(kin.sphere_names, kin.sphere_radii))
        self.tips = tuple(f"{f}_tip" for f in fingers)
        missing = [s for s in (THUMB,) + self.tips if s not in at]
        if missing:
            raise ConfigError(f"proposals: the hand has no spheres {missing}")
        thumb, far = at[THUMB], np.mean([at[s] for s in self.tips], axis=0)
        self.mid = 0.5 * (thumb + far)
        self.span = float(np.linalg.norm(far - thumb)) - radius[THUMB] - max(radius[s] for s in self.tips)
        a = (far - thumb) / np.linalg.norm(far - thumb)
        palm_pose = kin.link_poses(np.eye(4), self.q)[kin.link_names.index(kin.hand.palm_link)]
        n = palm_pose[:3, :3] @ np.asarray(kin.hand.palm_normal, float)
        n = n - a * (n @ a)
        n /= np.linalg.norm(n)
        self.frame = np.stack([a, n, np.cross(a, n)], axis=1)
        # how far in front of the palm the contacts sit: the palm spheres' face along n
        palm = np.array([at[s.name] for s in kin.hand.spheres if s.label == "palm_support"])
        palm_r = np.array([radius[s.name] for s in kin.hand.spheres if s.label == "palm_support"])
        self.depth = float(np.min((self.mid - palm) @ n - palm_r)) if len(palm) else 0.0
        # which side of the finger row each tip takes, so targets keep the hand's finger order
        self.side = np.sign([(at[s] - far) @ self.frame[:, 2] for s in self.tips])
        if len(self.tips) == 3:
            self.side[np.argsort([(at[s] - far) @ self.frame[:, 2] for s in self.tips])] = [-1.0, 0.0, 1.0]


def propose(kin: HandKinematics, points: np.ndarray, normals: np.ndarray, seed: int,
            params: ProposalParams = ProposalParams(), categories: Sequence[int] = BUILT,
            top: Optional[float] = None) -> Tuple[CategoryProposal, ...]:
    """Proposals of ``categories`` from surface ``points`` (n, 3) with outward ``normals`` (n, 3).

    ``top`` is the part's top height (default the highest point): rim
    contacts lie within ``rim_band`` below it. Deterministic for ``seed``.

    Raises
    ------
    NotImplementedError
        For category 3 (two hands: :mod:`aa_core.hand.bimanual`).
    ConfigError
        Unknown category, bad parameters, or a hand without the tip spheres.
    """
    params.check()
    for c in categories:
        if c not in CATEGORIES:
            raise ConfigError(f"proposals: unknown category {c}, expected one of {sorted(CATEGORIES)}")
        if c not in BUILT:
            # 3 pairs two hands across side anchors
            raise NotImplementedError(f"hand proposal category {c} ({CATEGORIES[c]}) is not built yet")
    points = np.asarray(points, float).reshape(-1, 3)
    normals = np.asarray(normals, float).reshape(-1, 3)
    normals = normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-12)[:, None]
    hand = _HandShape(kin, params.fingers)
    max_width = params.max_width or hand.span
    tree = cKDTree(points)
    rng = np.random.default_rng(seed)
    out = []
    for c in categories:
        if c == 1:
            found = _rims(points, normals, tree, hand, params, max_width, rng,
                          float(points[:, 2].max()) if top is None else float(top))
        elif c == 2:
            found = _lower_edges(points, normals, tree, hand, params, max_width, rng)
        else:
            found = _convex_holds(points, normals, tree, hand, params, max_width, rng)
        if not found:
            continue
        keep = _suppress([f[1] for f in found], np.array([f[0] for f in found]), params)
        out.extend(CategoryProposal(c, found[i][1], float(found[i][0])) for i in keep)
    return tuple(out)


def _partner(i, points, normals, tree, params, max_width, allowed=None):
    """Best opposing point for point ``i``: (index, score) or None."""
    near = np.asarray(tree.query_ball_point(points[i], max_width + 1e-9), dtype=np.int64)
    if allowed is not None:
        near = near[allowed[near]]
    d = points[near] - points[i]
    dist = np.linalg.norm(d, axis=1)
    ok = dist >= params.min_width
    near, d, dist = near[ok], d[ok], dist[ok]
    if not len(near):
        return None
    axis = d / dist[:, None]
    opp = normals[near] @ normals[i]
    # the pair squeezes along its axis: both normals point out along it
    along = np.minimum(-(axis @ normals[i]), np.einsum("ij,ij->i", axis, normals[near]))
    ok = (opp <= -params.antipodal_cos) & (along >= params.axis_cos)
    if not np.any(ok):
        return None
    score = -opp[ok] + along[ok]
    j = int(np.argmax(score))
    return int(near[ok][j]), float(score[j])


def _rims(points, normals, tree, hand, params, max_width, rng, top):
    side = normals.copy()
    # a sharp edge's own normal may be vertical; its horizontal neighbours say which way it faces
    for i in np.flatnonzero(points[:, 2] >= top - params.rim_band):
        nb = tree.query_ball_point(points[i], params.edge_radius)
        if len(nb) > 1 and np.min(normals[nb] @ normals[i]) < params.edge_dot:
            h = normals[nb] * [1.0, 1.0, 0.0]
            h = h[np.linalg.norm(h, axis=1) > 1 - params.horizontal_tol]
            if len(h):
                side[i] = h.mean(axis=0)
    side /= np.maximum(np.linalg.norm(side, axis=1), 1e-12)[:, None]
    usable = (points[:, 2] >= top - params.rim_band) & (np.abs(side[:, 2]) < params.horizontal_tol)
    up = np.array([0.0, 0.0, 1.0])
    found = []
    for i in _subset(np.flatnonzero(usable), params.candidates, rng):
        hit = _partner(i, points, side, tree, params, max_width, usable)
        if hit is None:
            continue
        j, s = hit
        axis = (points[j] - points[i]) * [1.0, 1.0, 0.0]
        if np.linalg.norm(axis) < 1e-9:
            continue
        prop = _place(hand, points, side, tree, params, i, j, axis, up)
        if prop is not None:
            height = 1.0 - (top - 0.5 * (points[i, 2] + points[j, 2])) / params.rim_band
            found.append((s + height, prop))
    return found


def _outline_depth(points: np.ndarray) -> np.ndarray:
    """(n,) horizontal distance of each point inside the convex outline of all of them seen from above."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points[:, :2])
    except (QhullError, ValueError):
        return np.zeros(len(points))   # a degenerate outline (a line): every point is on it
    return np.maximum(0.0, np.min(-(points[:, :2] @ hull.equations[:, :2].T + hull.equations[:, 2]), axis=1))


def _lower_edges(points, normals, tree, hand, params, max_width, rng):
    bottom = float(points[:, 2].min())
    down = normals[:, 2] < -(1.0 - params.horizontal_tol)
    usable = down & (points[:, 2] <= bottom + params.rim_band) & (_outline_depth(points) <= params.perimeter_band)
    upward = normals[:, 2] > 1.0 - params.horizontal_tol
    centre = points.mean(axis=0)
    found = []
    for j in _subset(np.flatnonzero(usable), params.candidates, rng):
        hit = _partner(j, points, normals, tree, params, max_width, upward)
        if hit is None:
            continue
        i, s = hit
        out = (0.5 * (points[i] + points[j]) - centre) * [1.0, 1.0, 0.0]
        if np.linalg.norm(out) < 1e-9:
            continue   # under the middle: no edge to come in from
        out /= np.linalg.norm(out)
        prop = _place(hand, points, normals, tree, params, i, j, points[j] - points[i], out)
        if prop is not None:
            # closest to the outline first: the fingers reach under less
            depth = np.linalg.norm((points[j] - centre) * [1.0, 1.0, 0.0])
            found.append((s + depth / max(np.ptp(points[:, :2], axis=0).max(), 1e-9), prop))
    return found


def _convex_holds(points, normals, tree, hand, params, max_width, rng):
    found = []
    for i in _subset(np.arange(len(points)), params.candidates, rng):
        hit = _partner(i, points, normals, tree, params, max_width)
        if hit is None:
            continue
        j, s = hit
        axis = points[j] - points[i]
        axis /= np.linalg.norm(axis)
        u = np.cross(axis, [0.0, 0.0, 1.0])
        if np.linalg.norm(u) < 1e-6:
            u = np.cross(axis, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        th = 2 * math.pi * np.arange(APPROACH_RING) / APPROACH_RING
        ring = np.cos(th)[:, None] * u + np.sin(th)[:, None] * v
        ring = ring[ring[:, 2] >= -0.3]   # the object rests on something below
        if not len(ring):
            continue
        backs = _backoffs(hand, points, 0.5 * (points[i] + points[j]), ring, params)
        # the most accessible directions first (the first of equal ones, as the ring goes round)
        for k in np.argsort(backs, kind="stable")[:params.approaches]:
            if backs[k] > params.max_backoff:
                break
            prop = _place(hand, points, normals, tree, params, i, j, axis, ring[k])
            if prop is not None:
                # accessible, antipodal pairs first; a wide pair is harder for the span
                width = np.linalg.norm(points[j] - points[i]) / max_width
                found.append((s - backs[k] / params.max_backoff - 0.5 * width, prop))
    return found


def _suppress(proposals: Sequence[HandProposal], scores: np.ndarray, params: "ProposalParams") -> np.ndarray:
    """Greedy suppression in pose: indices of the best-scoring proposals, at most ``max_per_category``.

    A proposal is dropped when a better kept one has its thumb target within
    ``nms_radius`` and its wrist turned less than ``nms_angle`` from it: the
    same contact taken from another side or across another axis is another
    grasp (the bank's diversity counts it as one too only within 10 deg).
    """
    thumbs = np.array([p.targets[0].point for p in proposals])
    rots = np.array([np.asarray(p.wrist)[:3, :3] for p in proposals])
    tree = cKDTree(thumbs)
    # angle(Ra, Rb) < a  <=>  trace(Ra^T Rb) > 1 + 2 cos(a)
    min_trace = 1.0 + 2.0 * math.cos(params.nms_angle)
    kept: list = []
    suppressed = np.zeros(len(proposals), dtype=bool)
    for i in np.argsort(-scores, kind="stable"):
        if suppressed[i]:
            continue
        kept.append(i)
        if len(kept) >= params.max_per_category:
            break
        near = np.asarray(tree.query_ball_point(thumbs[i], params.nms_radius), dtype=np.int64)
        suppressed[near[np.einsum("kab,ab->k", rots[near], rots[i]) > min_trace]] = True
    return np.asarray(kept, dtype=np.int64)


def _subset(idx, n, rng):
    return idx if len(idx) <= n else np.sort(rng.choice(idx, size=n, replace=False))


def _backoffs(hand, points, mid, dirs, params) -> np.ndarray:
    """(k,) how far the hand must retreat along each unit ``dirs`` (k, 3) so its palm clears the object
    under it by ``standoff``."""
    rel = points - mid
    along = rel @ dirs.T
    # distance from the approach line, by Pythagoras (clipped: rounding may dip below zero)
    radial2 = np.maximum(np.einsum("ij,ij->i", rel, rel)[:, None] - along * along, 0.0)
    reach = np.where(radial2 <= params.footprint ** 2, along, -np.inf).max(axis=0)
    return np.maximum(0.0, np.where(np.isfinite(reach), reach, 0.0) + params.standoff - hand.depth)


def _place(hand, points, normals, tree, params, i, j, axis, approach) -> Optional[HandProposal]:
    """Thumb on ``i``, fingertips around ``j``; the palm faces the object from ``approach``."""
    a = axis / np.linalg.norm(axis)
    n = -approach - a * (-approach @ a)
    n /= np.linalg.norm(n)
    obj = np.stack([a, n, np.cross(a, n)], axis=1)
    rot = obj @ hand.frame.T
    mid = 0.5 * (points[i] + points[j])
    back = float(_backoffs(hand, points, mid, -n[None, :], params)[0])
    wrist = np.eye(4)
    wrist[:3, :3] = rot
    wrist[:3, 3] = mid - rot @ hand.mid - back * n
    targets = [ContactTarget(THUMB, _t(points[i]), _t(normals[i]))]
    row = obj[:, 2]
    for tip, side in zip(hand.tips, hand.side):
        want = points[j] + side * 0.5 * params.finger_spacing * row * (2.0 if len(hand.tips) == 3 else 1.0)
        near = np.asarray(tree.query_ball_point(want, params.finger_snap), dtype=np.int64)
        near = near[normals[near] @ normals[j] > 0.9]
        if not len(near):
            continue   # no surface under this tip: the others still hold
        k = near[np.argmin(np.linalg.norm(points[near] - want, axis=1))]
        targets.append(ContactTarget(tip, _t(points[k]), _t(normals[k])))
    if len(targets) < 2:
        return None
    return HandProposal(wrist=wrist, q=hand.q.copy(), targets=tuple(targets))


def _t(v) -> Tuple[float, float, float]:
    return tuple(float(x) for x in v)
