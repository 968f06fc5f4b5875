"""Two-hand dexterous grasps: side-hold proposals, pairing of single-hand proposals, and the pairing rules.

A bimanual grasp is a left hand and a right hand (mirror images, each with its
own :class:`~aa_core.hand.kinematics.HandKinematics`) on opposite sides of one
large object. Each hand is optimized on its own
(:class:`~aa_core.hand.optimizer.HandOptimizer`); what makes the two a pair is
decided here, before optimization (on the proposals) and after it (on the
optimized hands), by the same rules (:func:`pair_rejection`).

Proposals (the paper's categories, :data:`aa_core.hand.proposals.CATEGORIES`):

- **3, side holds** (:func:`side_holds`): each hand opened flat (fingers
  straight, the thumb kept off the side, :class:`FlatHand`) with its palm and fingertips on
  one of two opposite, roughly vertical, outward-facing side regions: the pair
  axis runs straight across the object (the single-hand rules' ``antipodal_cos``
  and ``axis_cos``), the two contacts lie at heights within ``height_tol``, and
  the flat patches the palms rest on have a similar cross-section (their extents
  within the palm footprint, ratio at least ``section_ratio``). The wrists stay
  outside, the palms face each other through the object, and both hands' fingers
  point the same way along the sides, horizontally or tilted by one of
  ``finger_tilts`` about the palm normal.
- **1 and 2, edge holds** (:func:`held_pairs`): each hand's own single-hand
  proposals of that category (:func:`aa_core.hand.proposals.propose`), paired
  across opposite edges: on opposite sides of the vertical axis through the
  centre of mass, outward directions opposite, at similar heights.
- **4, convex holds** (:func:`held_pairs`): each hand's own convex holds,
  paired at two places of a long object with the centre of mass between them
  (a slab, a bar, a hammer held at head and handle).

Left and right are named from the hands' point of view: the pair's front is the
horizontal mean of the two hands' finger directions, and the left hand must lie
on the left of the right one for someone facing that front (``UP x front``),
within 60 degrees (:data:`MIN_LATERAL`). Pairs whose hands point different
ways have no front and are crossed.

Pairing rules (:func:`pair_rejection`, each with its reason): the two hands'
axis-aligned boxes (sphere centres +- radii) overlap (``hands_overlap``), the
wrists are closer than ``min_wrist_separation`` (``wrists_too_close``), the
palms of a side hold do not face each other (``inconsistent_side_directions``),
the left hand is not on the left (``hands_crossed``), or the two hands' deepest
sphere penetrations add up to more than ``max_combined_penetration``
(``combined_penetration``).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

from aa_core.assets.sampling import non_maximum_suppression
from aa_core.embodiment import build_block
from aa_core.errors import ConfigError
from aa_core.hand.kinematics import HandKinematics
from aa_core.hand.optimizer import ContactTarget, HandProposal, relaxed_joints
from aa_core.hand.proposals import CATEGORIES, CategoryProposal, ProposalParams, _partner, _subset

SIDE_HOLD = 3
CONVEX_HOLD = 4
# the single-hand categories whose proposals pair into two-hand ones (held_pairs)
PAIRED_CATEGORIES = (1, 2, CONVEX_HOLD)
SIDES = ("left", "right")
REASONS = ("hands_overlap", "wrists_too_close", "inconsistent_side_directions", "hands_crossed",
           "combined_penetration")
UP = np.array([0.0, 0.0, 1.0])
PALM = "palm_support"
# a pair whose mean horizontal finger direction is shorter than this has no front:
# its hands point different ways, as crossed arms would hold them
MIN_FORWARD = 0.3
# the left hand lies at most acos(MIN_LATERAL) = 60 deg off straight left of the right
# one, seen from the front; beyond that one hand reaches round the other
MIN_LATERAL = 0.5
# a side patch sample lies within this of the contact's tangent plane (m) and its
# normal within acos(PATCH_DOT) of the contact's
PLANE_TOL = 0.005
PATCH_DOT = 0.9
# values per thumb joint in the grid the tucked thumb is chosen from (5^4 settings
# of the Allegro thumb: a fraction of a second, once per hand)
THUMB_GRID = 5
# side holds: hands are placed on this many times the pairs kept (most placements
# survive, but a side shorter than the hand loses its fingertips)
PLACE_RESERVE = 2
# a side-hold fingertip with no sample on the palm's plane curls at most this far (m) onto
# one whose normal is within acos(WRAP_COS) of the palm's
FINGER_REACH = 0.03
WRAP_COS = 0.5
# convex holds pair when the centre of mass lies at most this times their distance off the line
# between them: gravity turns the object about that line, and only the grips' torsion resists it
MAX_LEVER = 0.5
# m a side hold's thumb spheres stay off the sampled surface: its links reach
# millimetres beyond the spheres, and the samples lie up to a spacing apart
THUMB_MARGIN = 0.01


@dataclass(frozen=True)
class PairingParams:
    """The ``pairing`` block of ``bi_dex_grasp`` (see ``config/embodiments/allegro_right.yaml``); lengths in m.

    ``partner`` names the embodiment file of the other hand. ``finger_tilts``
    (rad) rotate a side hold's finger direction about the palm normal from
    horizontal, positive upwards. ``max_pairs`` bounds the pairs kept per
    category.
    """

    partner: str
    min_wrist_separation: float
    max_combined_penetration: float
    height_tol: float
    opposite_cos: float
    palm_facing_cos: float
    min_span: float
    max_span: float
    section_ratio: float
    min_section: float
    finger_tilts: Tuple[float, ...]
    max_pairs: int

    @classmethod
    def from_block(cls, block: dict, where: str = "pairing") -> "PairingParams":
        params = build_block(cls, block, where)
        tilts = params.finger_tilts
        # field -> (whether its value is usable, what a usable one is)
        rules = {"partner": (bool(params.partner), "the other hand's embodiment name"),
                 "min_span": (0 < params.min_span < params.max_span, "in (0, max_span)"),
                 "max_pairs": (params.max_pairs >= 1, ">= 1"),
                 "finger_tilts": (len(tilts) > 0 and all(abs(t) < math.pi / 2 for t in tilts),
                                  "one or more angles within (-pi/2, pi/2)")}
        rules.update({name: (getattr(params, name) >= 0, ">= 0") for name in (
            "min_wrist_separation", "max_combined_penetration", "height_tol", "min_section")})
        rules.update({name: (0 < getattr(params, name) <= 1, "in (0, 1]") for name in (
            "opposite_cos", "palm_facing_cos", "section_ratio")})
        bad = [name for name, (ok, _) in rules.items() if not ok]
        if bad:
            raise ConfigError(f"{where}.{bad[0]}: must be {rules[bad[0]][1]}, got {getattr(params, bad[0])}")
        return params


@dataclass(frozen=True)
class HandPair:
    """Starts of both hands of one bimanual grasp.

    Attributes
    ----------
    category : int
        Key of :data:`~aa_core.hand.proposals.CATEGORIES`.
    left, right : HandProposal
        Each for its own hand's kinematics, wrist poses in the object frame.
    score : float
        Rule score, higher is better.
    measures : tuple of (str, float)
        What the rules measured: :meth:`PairMeasures.values` and the category's own.
    """

    category: int
    left: HandProposal
    right: HandProposal
    score: float
    measures: Tuple[Tuple[str, float], ...] = ()

    @property
    def name(self) -> str:
        return CATEGORIES[self.category]


@dataclass(frozen=True)
class HandAxes:
    """Where a hand is, as the pairing rules see it (world frame).

    ``lo``, ``hi`` (3,) bound its spheres; ``wrist`` (3,) is the ee_link
    origin; ``palm`` (3,) the mean palm sphere centre; ``palm_normal`` and
    ``fingers`` (3,) unit vectors out of the palm and from the palm to the mean
    fingertip.
    """

    lo: np.ndarray
    hi: np.ndarray
    wrist: np.ndarray
    palm: np.ndarray
    palm_normal: np.ndarray
    fingers: np.ndarray


def hand_axes(kin: HandKinematics, wrist, q) -> HandAxes:
    """:class:`HandAxes` of ``kin``'s hand at ``wrist`` (4, 4) with joints ``q``."""
    hand = kin.hand
    centers = kin.sphere_centers(wrist, q)
    r = kin.sphere_radii
    labels = np.array(kin.sphere_labels)
    palm = centers[labels == PALM].mean(axis=0) if np.any(labels == PALM) else np.asarray(wrist)[:3, 3]
    tips = centers[labels == "finger_tip"]
    palm_rot = kin.link_poses(wrist, q)[kin.link_names.index(hand.palm_link)][:3, :3]
    fingers = (tips.mean(axis=0) if len(tips) else centers.mean(axis=0)) - palm
    return HandAxes(lo=(centers - r[:, None]).min(axis=0), hi=(centers + r[:, None]).max(axis=0),
                    wrist=np.asarray(wrist, float)[:3, 3].copy(), palm=palm,
                    palm_normal=palm_rot @ np.asarray(hand.palm_normal, float),
                    fingers=fingers / max(float(np.linalg.norm(fingers)), 1e-12))


@dataclass(frozen=True)
class PairMeasures:
    """The pairing rules' measurements of a left and a right hand.

    Attributes
    ----------
    box_overlap : float
        Smallest per-axis overlap of the two hands' boxes (m); > 0 only when the
        boxes overlap.
    wrist_separation : float
        m between the two ee_link origins.
    palm_dot : float
        Dot product of the two palm normals (-1: facing each other squarely).
    facing : float
        The smaller of each palm normal's component towards the other palm.
    forward : float
        Length of the horizontal mean finger direction (the pair's front).
    lateral : float
        How far left of the right palm the left palm is, for someone facing the
        front, over their horizontal distance (> 0: the left hand is on the left).
    combined_penetration : float
        Both hands' deepest sphere penetration, added (m).
    """

    box_overlap: float
    wrist_separation: float
    palm_dot: float
    facing: float
    forward: float
    lateral: float
    combined_penetration: float = 0.0

    def values(self) -> Tuple[Tuple[str, float], ...]:
        return tuple((f.name, float(getattr(self, f.name))) for f in dataclasses.fields(self))


def pair_measures(left: HandAxes, right: HandAxes, penetration: float = 0.0) -> PairMeasures:
    """:class:`PairMeasures` of two placed hands; ``penetration`` is their deepest spheres' depths added."""
    overlap = float(np.min(np.minimum(left.hi, right.hi) - np.maximum(left.lo, right.lo)))
    across = right.palm - left.palm
    dist = max(float(np.linalg.norm(across)), 1e-12)
    front = 0.5 * (left.fingers + right.fingers) * [1.0, 1.0, 0.0]
    forward = float(np.linalg.norm(front))
    flat = -across * [1.0, 1.0, 0.0]
    lateral = float(np.cross(UP, front / max(forward, 1e-12)) @ flat / max(float(np.linalg.norm(flat)), 1e-12))
    return PairMeasures(box_overlap=overlap, wrist_separation=float(np.linalg.norm(right.wrist - left.wrist)),
                        palm_dot=float(left.palm_normal @ right.palm_normal),
                        facing=float(min(left.palm_normal @ across, -(right.palm_normal @ across)) / dist),
                        forward=forward, lateral=lateral, combined_penetration=float(penetration))


def pair_rejection(m: PairMeasures, params: PairingParams, category: int) -> str:
    """Why the pair measured by ``m`` is no bimanual grasp (one of :data:`REASONS`), or ``""``."""
    if m.box_overlap > 0.0:
        return "hands_overlap"
    if m.wrist_separation < params.min_wrist_separation:
        return "wrists_too_close"
    if category == SIDE_HOLD and (m.palm_dot > -params.palm_facing_cos or m.facing <= 0.0):
        return "inconsistent_side_directions"
    if m.forward < MIN_FORWARD or m.lateral < MIN_LATERAL:
        return "hands_crossed"
    if m.combined_penetration > params.max_combined_penetration:
        return "combined_penetration"
    return ""


def handedness(kin: HandKinematics) -> str:
    """``"right"`` or ``"left"``: which hand ``kin`` is, from its relaxed shape.

    Palm facing away, fingers up, a right hand's thumb points left: the thumb
    lies on the side of ``fingers x palm normal``.
    """
    q = relaxed_joints(kin)
    axes = hand_axes(kin, np.eye(4), q)
    thumb = _moved_by(kin, kin.hand.fingers.get("thumb", ()))
    if not np.any(thumb):
        raise ConfigError(f"hand {kin.hand.name!r}: no thumb spheres to tell its handedness by")
    to_thumb = kin.sphere_centers(np.eye(4), q)[thumb].mean(axis=0) - axes.palm
    return "right" if np.cross(axes.fingers, axes.palm_normal) @ to_thumb > 0 else "left"


# -- category 3: side holds ------------------------------------------------------------------------


class FlatHand:
    """A hand opened flat for a side hold, in its wrist frame.

    Fingers straight (every joint but the thumb's at 0 within its limits). The
    thumb cannot lie flat in the palm plane (its links reach out of it by
    millimetres more than its spheres), so it must stay off the side: two
    settings are tried, tucked (of a :data:`THUMB_GRID` grid over its joints,
    the settings reaching least far out of the palm plane, to the millimetre,
    and of those the one farthest from the other fingers) and open (its joints
    at their lower limits, spread away from the palm).

    Attributes
    ----------
    thumbs : tuple of (m,) float
        The joint vectors, tucked thumb first.
    face_points : tuple of (3,) float
        Where the hand may meet a side's contact point, on the palm plane: the
        mean palm sphere centre, and midway from it to the mean fingertip (so
        that palm and fingertips both reach a side little longer than the
        hand's span between them).
    frame : (3, 3) float
        Columns: palm normal, finger direction, their cross product.
    targets : tuple of str
        Spheres a side hold wants on the object: the palm spheres
        (``n_palm``), then the fingertips of every finger but the thumb.
    local : (k, 3) float
        Their centres (the thumb does not move them).
    """

    def __init__(self, kin: HandKinematics):
        hand = kin.hand
        labels = np.array(kin.sphere_labels)
        palm = labels == PALM
        if not np.any(palm):
            raise ConfigError(f"side holds: hand {hand.name!r} has no {PALM} spheres")
        tips = [f"{f}_tip" for f in hand.fingers if f != "thumb" and f"{f}_tip" in kin.sphere_names]
        if not tips:
            raise ConfigError(f"side holds: hand {hand.name!r} has no fingertip spheres")
        q = np.clip(np.zeros(kin.n_joints), kin.lower, kin.upper)
        palm_rot = kin.link_poses(np.eye(4), q)[kin.link_names.index(hand.palm_link)][:3, :3]
        n = palm_rot @ np.asarray(hand.palm_normal, float)
        r = kin.sphere_radii
        centers = kin.sphere_centers(np.eye(4), q)
        face = float(np.max(centers[palm] @ n + r[palm]))
        thumb = [hand.joints.index(j) for j in hand.fingers.get("thumb", ())]
        self.on_thumb = _moved_by(kin, [hand.joints[j] for j in thumb])
        self.thumbs = (q,)
        self.thumb_local = (centers[self.on_thumb],)
        if thumb and np.any(self.on_thumb):
            fingers = ~self.on_thumb & ~palm & _moved_by(kin, hand.joints)
            best = None
            for vals in itertools.product(*(np.linspace(kin.lower[j], kin.upper[j], THUMB_GRID) for j in thumb)):
                trial = q.copy()
                trial[thumb] = vals
                c = kin.sphere_centers(np.eye(4), trial)
                reach = max(0.0, float(np.max(c[self.on_thumb] @ n + r[self.on_thumb])) - face)
                gap = float(np.min(np.linalg.norm(c[self.on_thumb][:, None] - c[fingers][None], axis=2)
                                   - r[self.on_thumb][:, None] - r[fingers][None])) if np.any(fingers) else 0.0
                key = (round(reach, 3), -gap)
                if best is None or key < best[0]:
                    best = (key, trial)
            spread = q.copy()
            spread[thumb] = kin.lower[thumb]
            self.thumbs = (best[1], spread)
            self.thumb_local = tuple(kin.sphere_centers(np.eye(4), t)[self.on_thumb] for t in self.thumbs)
        self.thumb_radii = r[self.on_thumb]
        centre = centers[palm].mean(axis=0)
        at = dict(zip(kin.sphere_names, centers))
        middle = 0.5 * (centre + np.mean([at[t] for t in tips], axis=0))
        self.face_points = tuple(x + (face - x @ n) * n for x in (centre, middle))
        f = np.mean([at[t] for t in tips], axis=0) - centre
        f -= (f @ n) * n
        f /= np.linalg.norm(f)
        self.frame = np.stack([n, f, np.cross(n, f)], axis=1)
        names = kin.sphere_names
        self.targets = tuple(names[i] for i in np.flatnonzero(palm)) + tuple(tips)
        self.local = np.array([at[t] for t in self.targets])
        self.n_palm = int(np.sum(palm))
        self._centers, self._radii, self._palm = centers, r, palm
        self._normal, self._tips = n, np.array([at[t] for t in tips])

    def axes(self, wrist: np.ndarray) -> HandAxes:
        """:func:`hand_axes` of the flat hand at ``wrist`` (the thumb as first tucked), without kinematics."""
        rot, t = wrist[:3, :3], wrist[:3, 3]
        c = self._centers @ rot.T + t
        fingers = (self._tips.mean(axis=0) @ rot.T + t) - c[self._palm].mean(axis=0)
        return HandAxes(lo=(c - self._radii[:, None]).min(axis=0), hi=(c + self._radii[:, None]).max(axis=0),
                        wrist=t.copy(), palm=c[self._palm].mean(axis=0), palm_normal=rot @ self._normal,
                        fingers=fingers / np.linalg.norm(fingers))


def _moved_by(kin: HandKinematics, joints: Sequence[str]) -> np.ndarray:
    """(n,) bool: spheres on links that any of ``joints`` moves."""
    import pinocchio as pin

    model, names = kin.model, set(joints)
    out = []
    for s in kin.hand.spheres:
        joint = model.frames[model.getFrameId(s.link, pin.FrameType.BODY)].parentJoint
        out.append(any(model.names[j] in names for j in model.supports[joint]))
    return np.array(out, dtype=bool)


def _section(points, normals, tree, i, radius) -> Tuple[float, float]:
    """(vertical, horizontal) extent of the flat patch around point ``i`` within ``radius`` (m)."""
    n = normals[i]
    near = np.asarray(tree.query_ball_point(points[i], radius), dtype=np.int64)
    rel = points[near] - points[i]
    near = near[(normals[near] @ n > PATCH_DOT) & (np.abs(rel @ n) <= PLANE_TOL)]
    if len(near) < 2:
        return 0.0, 0.0
    up = UP - (UP @ n) * n
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-6 else np.cross(n, [1.0, 0.0, 0.0])
    side = np.cross(n, up)
    rel = points[near] - points[i]
    return float(np.ptp(rel @ up)), float(np.ptp(rel @ side))


def _clear(points, normals, tree, centers, radii, margin) -> bool:
    """Spheres ``centers`` (k, 3) stand ``margin`` off the sampled surface and outside it.

    Outside is judged by the nearest sample's normal: a field of the samples, good
    enough to tell a thumb over a side from one beyond its edge.
    """
    dist, k = tree.query(centers)
    outside = np.einsum("ij,ij->i", centers - points[k], normals[k]) > 0
    return bool(np.all(outside) and np.all(dist >= radii + margin))


def _place_flat(shape: FlatHand, points, normals, tree, i, front, tilt, params: ProposalParams,
                ) -> Optional[HandProposal]:
    """The flat hand on point ``i``, fingers along ``front`` tilted up by ``tilt``: the first of its
    :attr:`FlatHand.face_points` there whose thumb stays clear and whose palm and fingertips find the side."""
    out = normals[i]
    f = front - (front @ out) * out
    f /= np.linalg.norm(f)
    up = np.cross(out, f)
    if up @ UP < 0:
        up = -up
    f = math.cos(tilt) * f + math.sin(tilt) * up
    obj = np.stack([-out, f, np.cross(-out, f)], axis=1)
    rot = obj @ shape.frame.T
    depth = (points - points[i]) @ out
    for face_point in shape.face_points:
        wrist = np.eye(4)
        wrist[:3, :3] = rot
        wrist[:3, 3] = points[i] + params.standoff * out - rot @ face_point
        # the thumb judged where the optimizer takes the hand: the palm on the side, not standing off
        touching = wrist[:3, 3] - params.standoff * out
        q = next((q for q, local in zip(shape.thumbs, shape.thumb_local) if _clear(
            points, normals, tree, local @ rot.T + touching, shape.thumb_radii, THUMB_MARGIN)), None)
        if q is None:
            continue   # the thumb would lie on the side or inside the object
        targets = _flat_targets(shape, points, normals, tree, i, depth, rot, wrist, params)
        palms = sum(t.sphere in shape.targets[:shape.n_palm] for t in targets)
        if palms and len(targets) > palms:   # a side hold rests both the palm and fingers on the side
            return HandProposal(wrist=wrist, q=q.copy(), targets=tuple(targets))
    return None


def _flat_targets(shape, points, normals, tree, i, depth, rot, wrist, params) -> List[ContactTarget]:
    """The placed flat hand's targets on the side of point ``i``.

    ``depth`` (n,) is every sample's height above that side's tangent plane.
    """
    # each target sphere straight onto the side's tangent plane, then onto a sample of that side;
    # a fingertip that finds none there may curl onto a side that bends away (a curved side)
    out = normals[i]
    at = shape.local @ rot.T + wrist[:3, 3]
    want = at - np.outer((at - points[i]) @ out, out)
    targets = []
    for k, (name, w, near) in enumerate(zip(shape.targets, want, tree.query_ball_point(want, params.finger_snap))):
        near = np.asarray(near, dtype=np.int64)
        near = near[(normals[near] @ out > PATCH_DOT) & (np.abs(depth[near]) <= PLANE_TOL)]
        if not len(near) and k >= shape.n_palm:
            near = np.asarray(tree.query_ball_point(at[k], FINGER_REACH), dtype=np.int64)
            near = near[(normals[near] @ out > WRAP_COS) & (depth[near] <= PLANE_TOL)]
            w = at[k]
        if len(near):
            best = near[np.argmin(np.linalg.norm(points[near] - w, axis=1))]
            targets.append(ContactTarget(name, _t(points[best]), _t(normals[best])))
    return targets


def side_holds(kin_left: HandKinematics, kin_right: HandKinematics, points: np.ndarray, normals: np.ndarray,
               center_of_mass, seed: int, params: ProposalParams, pairing: PairingParams,
               ) -> Tuple[HandPair, ...]:
    """Category 3 pairs from surface ``points`` (n, 3) with outward ``normals`` (n, 3) (module docstring).

    Deterministic for ``seed``. Opposite side points are found for
    ``params.candidates`` seeded samples and thinned by non-maximum
    suppression on the two contacts (radius ``params.nms_radius``); both hands
    are placed on the best :data:`PLACE_RESERVE` times ``pairing.max_pairs``
    of them, along either direction of the sides, with every tilt. At most
    ``pairing.max_pairs`` pairs are kept, shared out in turn over those finger
    directions.

    Measures (``HandPair.measures``, besides :class:`PairMeasures`'): ``span``
    (m between the contacts), ``height_gap`` (m), ``com_offset`` (m from the
    centre of mass to the pair axis, horizontally across it),
    ``section_left_v`` .. ``section_right_h`` (patch extents, m),
    ``targets_left``, ``targets_right``.
    """
    params.check()
    points = np.asarray(points, float).reshape(-1, 3)
    normals = np.asarray(normals, float).reshape(-1, 3)
    normals = normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-12)[:, None]
    com = np.asarray(center_of_mass, float)
    radial = (points - com) * [1.0, 1.0, 0.0]
    # roughly vertical sides that face away from the centre of mass: a tray's inner walls are no side
    sides = (np.abs(normals[:, 2]) < params.horizontal_tol) & (np.einsum("ij,ij->i", normals, radial) > 0)
    tree = cKDTree(points)
    across = dataclasses.replace(params, min_width=pairing.min_span)
    rng = np.random.default_rng(seed)

    hits = []
    for i in _subset(np.flatnonzero(sides), params.candidates, rng):
        hit = _partner(i, points, normals, tree, across, pairing.max_span, sides)
        if hit is None:
            continue
        j, alignment = hit
        gap = abs(points[i, 2] - points[j, 2])
        if gap > pairing.height_tol:
            continue
        sec = {k: _section(points, normals, tree, k, params.footprint) for k in (i, j)}
        if min(min(v) for v in sec.values()) < pairing.min_section or any(
                min(a, b) < pairing.section_ratio * max(a, b) for a, b in zip(sec[i], sec[j])):
            continue
        if np.linalg.norm(np.cross(UP, normals[i])) < 1e-6:
            continue
        mid = 0.5 * (points[i] + points[j])
        axis = (points[j] - points[i]) * [1.0, 1.0, 0.0]
        axis /= max(float(np.linalg.norm(axis)), 1e-12)
        # gravity turns the object about the pair axis by its lever across it
        off = (com - mid) * [1.0, 1.0, 0.0]
        com_offset = float(np.linalg.norm(off - (off @ axis) * axis))
        score = alignment - com_offset / params.footprint - gap / max(pairing.height_tol, 1e-9)
        hits.append((score, i, j, gap, com_offset, sec))
    if not hits:
        return ()
    # one order per pair of points, so (i, j) and (j, i) fall together
    ends = np.array([np.concatenate(sorted((points[h[1]], points[h[2]]), key=tuple)) for h in hits])
    keep = non_maximum_suppression(ends, np.array([h[0] for h in hits]), params.nms_radius,
                                   PLACE_RESERVE * pairing.max_pairs)

    shapes = (FlatHand(kin_left), FlatHand(kin_right))
    groups: Dict[Tuple[int, int], List[Tuple[float, np.ndarray, HandPair]]] = {}
    for score, i, j, gap, com_offset, sec in (hits[k] for k in keep):
        along = np.cross(UP, normals[i])
        along /= np.linalg.norm(along)
        for s, front in enumerate((along, -along)):
            # the left hand's side faces left for someone facing the front
            left, right = (i, j) if normals[i] @ np.cross(UP, front) > 0 else (j, i)
            for t, tilt in enumerate(pairing.finger_tilts):
                props = [_place_flat(shape, points, normals, tree, k, front, tilt, params)
                         for shape, k in zip(shapes, (left, right))]
                if props[0] is None or props[1] is None:
                    continue
                m = pair_measures(*(shape.axes(p.wrist) for shape, p in zip(shapes, props)))
                if pair_rejection(m, pairing, SIDE_HOLD):
                    continue
                reach = (len(props[0].targets) + len(props[1].targets)) / (2.0 * len(shapes[0].targets))
                measures = m.values() + (
                    ("span", float(np.linalg.norm(points[right] - points[left]))), ("height_gap", float(gap)),
                    ("com_offset", com_offset),
                    ("section_left_v", sec[left][0]), ("section_left_h", sec[left][1]),
                    ("section_right_v", sec[right][0]), ("section_right_h", sec[right][1]),
                    ("targets_left", float(len(props[0].targets))),
                    ("targets_right", float(len(props[1].targets))))
                groups.setdefault((s, t), []).append(
                    (score + reach, np.concatenate([points[left], points[right]]),
                     HandPair(SIDE_HOLD, props[0], props[1], float(score + reach), measures)))
    return _spread(groups, params.nms_radius, pairing.max_pairs)


def _spread(groups, radius: float, limit: int) -> Tuple[HandPair, ...]:
    """NMS within each group, then the groups' best in turn (rank first, score next), at most ``limit``."""
    ranked = []
    for members in groups.values():
        keep = non_maximum_suppression(np.array([m[1] for m in members]), np.array([m[0] for m in members]),
                                       radius, limit)
        ranked.extend((rank, -members[k][0], members[k][2]) for rank, k in enumerate(keep))
    ranked.sort(key=lambda r: (r[0], r[1]))
    return tuple(r[2] for r in ranked[:limit])


# -- categories 1, 2 and 4: single-hand holds paired ----------------------------------------------


def _edge_site(prop: HandProposal, com: np.ndarray):
    """(centroid (3,), horizontal radial unit (3,), outward unit (3,)) of an edge proposal, or None."""
    pts = np.array([t.point for t in prop.targets])
    nrm = np.array([t.normal for t in prop.targets]) * [1.0, 1.0, 0.0]
    site = pts.mean(axis=0)
    radial = (site - com) * [1.0, 1.0, 0.0]
    length = np.linalg.norm(nrm, axis=1)
    if np.linalg.norm(radial) < 1e-6 or not np.any(length > 1e-6):
        return None
    radial /= np.linalg.norm(radial)
    # the edge's outer face is the contact that faces away from the centre-of-mass axis
    unit = nrm[length > 1e-6] / length[length > 1e-6, None]
    return site, radial, unit[np.argmax(unit @ radial)]


def _edge_rule(a: HandProposal, b: HandProposal, com: np.ndarray, pairing: PairingParams):
    """(score bonus, measures) of two edge holds across opposite edges, or None (:func:`held_pairs`)."""
    sa, sb = _edge_site(a, com), _edge_site(b, com)
    if sa is None or sb is None:
        return None
    (ca, ra, oa), (cb, rb, ob) = sa, sb
    span = float(np.linalg.norm((cb - ca) * [1.0, 1.0, 0.0]))
    gap = abs(float(ca[2] - cb[2]))
    if (ra @ rb > -pairing.opposite_cos or oa @ ob > -pairing.opposite_cos or gap > pairing.height_tol
            or not pairing.min_span <= span <= pairing.max_span):
        return None
    return -float(ra @ rb) - float(oa @ ob), (("span", span), ("height_gap", gap))


def _hold_rule(a: HandProposal, b: HandProposal, com: np.ndarray, pairing: PairingParams):
    """(score bonus, measures) of two convex holds with the centre of mass between them, or None."""
    ca, cb = (np.mean([t.point for t in p.targets], axis=0) for p in (a, b))
    d = cb - ca
    span = float(np.linalg.norm(d))
    if not pairing.min_span <= span <= pairing.max_span:
        return None
    # where the centre of mass falls along the line between the holds: 0.5 shares the weight evenly
    share = float((com - ca) @ d) / span ** 2
    if not 0.0 <= share <= 1.0:
        return None
    lever = float(np.linalg.norm(np.cross(com - ca, d))) / span
    if lever > MAX_LEVER * span:
        return None
    measures = (("span", span), ("height_gap", abs(float(d[2]))), ("com_share", share), ("com_lever", lever))
    return -2.0 * abs(share - 0.5) - lever / span, measures


PAIR_RULES = {1: _edge_rule, 2: _edge_rule, CONVEX_HOLD: _hold_rule}


def held_pairs(left: Sequence[CategoryProposal], right: Sequence[CategoryProposal], kin_left: HandKinematics,
               kin_right: HandKinematics, center_of_mass, pairing: PairingParams, nms_radius: float,
               ) -> Tuple[HandPair, ...]:
    """Pairs of a left-hand and a right-hand proposal of the same category, by that category's rule.

    ``left`` and ``right`` come from :func:`~aa_core.hand.proposals.propose`
    with each hand's kinematics. Edge holds (1, 2) pair when their contact
    centroids lie on opposite sides of the vertical axis through the centre of
    mass and their outward edge directions are opposite (both dot products at
    most ``-opposite_cos``), at heights within ``height_tol``, between
    ``min_span`` and ``max_span`` apart horizontally. Convex holds (4) pair
    when their contact centroids lie between ``min_span`` and ``max_span``
    apart with the centre of mass between them along the line joining them
    (``com_share`` in [0, 1], best at 0.5) and near it (``com_lever`` at most
    :data:`MAX_LEVER` times their distance): two hands at the two ends of a
    long object. Every pair also passes :func:`pair_rejection`. Per category at
    most ``max_pairs``, spread by NMS on both centroids.
    """
    com = np.asarray(center_of_mass, float)
    axes_l = [hand_axes(kin_left, p.proposal.wrist, p.proposal.q) for p in left]
    axes_r = [hand_axes(kin_right, p.proposal.wrist, p.proposal.q) for p in right]
    groups: Dict[Tuple[int, int], list] = {}
    for (a, xa), (b, xb) in itertools.product(zip(left, axes_l), zip(right, axes_r)):
        rule = PAIR_RULES.get(a.category)
        if a.category != b.category or rule is None:
            continue
        found = rule(a.proposal, b.proposal, com, pairing)
        if found is None:
            continue
        m = pair_measures(xa, xb)
        if pair_rejection(m, pairing, a.category):
            continue
        score = 0.5 * (a.score + b.score) + found[0]
        sites = [np.mean([t.point for t in p.targets], axis=0) for p in (a.proposal, b.proposal)]
        groups.setdefault((a.category, 0), []).append(
            (score, np.concatenate(sites), HandPair(a.category, a.proposal, b.proposal, float(score),
                                                   m.values() + found[1])))
    out: List[HandPair] = []
    for key in sorted(groups):
        out.extend(_spread({key: groups[key]}, nms_radius, pairing.max_pairs))
    return tuple(out)


def _t(v) -> Tuple[float, float, float]:
    return tuple(float(x) for x in v)
