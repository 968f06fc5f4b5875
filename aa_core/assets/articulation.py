"""The movable joints of an articulated URDF and the geometry they move, at the initial state.

For every revolute or prismatic joint, the URDF loader
(:func:`aa_core.assets.loading.load_asset`) stores in the asset the paper's
joint tuple ``J = (joint, type, world axis, pivot, q_min, q_max, parent body,
child body)`` (:class:`aa_core.schema.JointModel`; revolute limits in radians,
prismatic in metres), taken at the initial state ``q0``, with the opening
direction: the way from ``q0`` towards the limit farther from it (a closed
door or drawer sits at one limit and opens towards the other). A URDF states
no initial state; ``q0`` is every joint at 0, clipped into its limits, as
PyBullet loads it. The asset also says which link and ``<collision>`` element
each of its collision pieces comes from, so the articulation travels with
the asset (through the isolated loader and the graph's messages) and
:func:`articulation_of` rebuilds it anywhere.

Each movable joint moves its child link and every link below it
(:attr:`JointModel.moving`); a moving part's collision elements keep the
names the file gives them, so a handle the asset names (``..._handle_...``, in
a collision element's or a link's name) is known by name
(:attr:`CollisionPiece.named_handle`); :func:`handle_pieces` finds handles
from the geometry alone (what stands out of the part's front), so an
annotation can say which way each was found.

A joint that cannot be a movable part is listed, with its reason, in the
asset's ``skipped_joints``: no ``<limit>``, zero or inverted limits, a child
that brings no collision geometry (nothing there to push or pull);
continuous joints (knobs, wheels: no open limit), floating and planar ones.
An asset without a single movable part is refused by :func:`articulation_of`
with those reasons.
"""
from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from aa_core.assets.loading import LoadLimits, _floats, load_asset, urdf_origin
from aa_core.assets.roots import ANY, AssetRoots
from aa_core.errors import AssetError
from aa_core.schema import Asset, JointModel, MeshData

MOVABLE = ("revolute", "prismatic")
# limits closer than this (rad or m) are no range to move through
MIN_RANGE = 1e-4
# m a handle piece's middle may lie behind the front face it stands on (boards overlap, meshes are coarse)
FRONT_TOL = 0.005
# a collision element or link named with this word is a handle
HANDLE_WORD = re.compile(r"(^|[_\-\s.])(handle|knob|pull)s?([_\-\s.0-9]|$)", re.IGNORECASE)

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class CollisionPiece:
    """One ``<collision>`` element of a link, as a mesh in the asset frame at ``q0``."""

    link: str
    name: str
    mesh: MeshData

    @property
    def named_handle(self) -> bool:
        """Whether the file names this piece, or its link, a handle."""
        return bool(HANDLE_WORD.search(self.name) or HANDLE_WORD.search(self.link))


@dataclass(frozen=True)
class Articulation:
    """The movable joints of one asset and its collision pieces at ``q0``, by link.

    ``skipped`` says which joints are not movable parts and why.
    """

    name: str
    joints: Tuple[JointModel, ...]
    pieces: Tuple[CollisionPiece, ...]
    skipped: Tuple[str, ...] = ()

    def joint(self, name: str) -> JointModel:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no movable joint {name!r}; movable: {[j.name for j in self.joints]}")

    def pieces_of(self, links) -> Tuple[CollisionPiece, ...]:
        links = set(links)
        return tuple(p for p in self.pieces if p.link in links)


def panel_piece(pieces: Sequence[CollisionPiece]) -> CollisionPiece:
    """The piece with the largest box (a door's leaf, a drawer's front board)."""
    return max(pieces, key=lambda pc: float(np.prod(np.maximum(np.ptp(pc.mesh.vertices, axis=0), 1e-3))))


def outer_normal(art: Articulation, joint: JointModel) -> np.ndarray:
    """(3,) unit outward normal of the moving part's front at ``q0``: where its panel goes when it opens.

    A drawer's is its opening direction along the axis; a door's or lid's its
    panel's (:func:`panel_piece`) thinnest direction, turned the way the panel's
    middle moves when it opens (the hinge may sit behind the panel's middle
    plane, so that motion is a few degrees off the panel's normal).
    """
    a = np.asarray(joint.axis)
    if joint.type == "prismatic":
        return joint.open_direction * a
    verts = panel_piece(art.pieces_of(joint.moving)).mesh.vertices
    r = verts.mean(axis=0) - np.asarray(joint.pivot)
    moves = joint.open_direction * np.cross(a, r - (r @ a) * a)
    thin = np.linalg.eigh(np.cov((verts - verts.mean(axis=0)).T))[1][:, 0]
    return thin if thin @ moves > 0 else -thin


def handle_pieces(art: Articulation, joint: JointModel, min_protrusion: float = 0.01, max_protrusion: float = 0.10,
                  max_width: float = 0.08) -> Tuple[CollisionPiece, ...]:
    """The moving part's pieces that stand out of its front as a handle does, found from the geometry.

    The front face is the outer side (:func:`outer_normal`) of the part's
    panel (:func:`panel_piece`). A piece is a handle's when its vertices lie in
    front of that face on average (within :data:`FRONT_TOL`: a handle may sit
    in a recess of a thick panel), its far side stands ``min_protrusion`` to
    ``max_protrusion`` out of it, and its narrower side across the normal is
    at most ``max_width`` (a gripper closes across it). A basket's front wires
    qualify, as a hand pulls a basket by them.
    """
    n = outer_normal(art, joint)
    pieces = art.pieces_of(joint.moving)
    # two in-plane axes across the normal
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    panel = panel_piece(pieces)
    front = float(np.max(panel.mesh.vertices @ n))
    out = []
    for pc in pieces:
        if pc is panel:
            continue
        along = pc.mesh.vertices @ n
        across = sorted((np.ptp(pc.mesh.vertices @ u), np.ptp(pc.mesh.vertices @ w)))
        if (along.mean() >= front - FRONT_TOL and min_protrusion <= along.max() - front <= max_protrusion
                and across[0] <= max_width):
            out.append(pc)
    return tuple(out)


def joint_motion(kind: str, axis: np.ndarray, q: float) -> np.ndarray:
    """(4, 4) motion of a joint frame by ``q`` about (revolute) or along (prismatic) its local ``axis``."""
    t = np.eye(4)
    if kind == "prismatic":
        t[:3, 3] = q * axis
    elif kind in ("revolute", "continuous"):
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        t[:3, :3] = np.eye(3) + math.sin(q) * k + (1.0 - math.cos(q)) * (k @ k)
    return t


def joint_axis(j, path) -> np.ndarray:
    """The unit ``<axis>`` of a URDF joint element (URDF's default x), zero if it has none usable."""
    elem = j.find("axis")
    axis = np.asarray(_floats(elem.get("xyz") if elem is not None else None, 3,
                              f"{path}: joint {j.get('name')!r} axis", "1 0 0"), float)
    norm = np.linalg.norm(axis)
    return axis / norm if np.all(np.isfinite(axis)) and norm > 1e-9 else np.zeros(3)


def _limits(j) -> Optional[Tuple[float, float]]:
    limit = j.find("limit")
    if limit is None:
        return None
    try:
        return float(limit.get("lower", "0")), float(limit.get("upper", "0"))
    except ValueError:
        return None


def initial_position(j) -> float:
    """A URDF joint's initial state: 0, clipped into its limits when it has readable ones."""
    lim = _limits(j) if j.get("type") in MOVABLE else None
    if lim is None or not all(np.isfinite(lim)) or lim[1] < lim[0]:
        return 0.0
    return float(np.clip(0.0, *lim))


def urdf_joints(root, path, frames: Dict[str, np.ndarray],
                links_with_geometry: set) -> Tuple[Tuple[JointModel, ...], Tuple[str, ...]]:
    """(movable joints, skipped joints with their reasons) of a parsed URDF (module docstring).

    ``frames`` are the link poses at ``q0``; ``links_with_geometry`` the links
    some collision piece belongs to.
    """
    joints = root.findall("joint")
    children: Dict[str, list] = {}
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
    out, skipped = [], []
    for j in joints:
        kind, name = j.get("type"), j.get("name")
        if kind not in MOVABLE:
            if kind != "fixed":
                skipped.append(f"{name}: {kind} joint (no open and closed limit)")
            continue
        reason = _unusable(j, path)
        child = j.find("child").get("link")
        moving = _subtree(child, children)
        if not reason and not moving & links_with_geometry:
            reason = f"it moves link {child!r}, which has no collision geometry (nothing there to push or pull)"
        if reason:
            skipped.append(f"{name}: {reason}")
            continue
        lo, hi = _limits(j)
        q0 = initial_position(j)
        # the axis and pivot are the joint frame's before its own motion, which leaves both where they are
        t = frames[j.find("parent").get("link")] @ urdf_origin(j, path)
        direction = 1.0 if hi - q0 >= q0 - lo else -1.0
        out.append(JointModel(name=name, type=kind, axis=_t(t[:3, :3] @ joint_axis(j, path)), pivot=_t(t[:3, 3]),
                              lower=float(lo), upper=float(hi), parent=j.find("parent").get("link"), child=child,
                              q0=q0, open_direction=direction, moving=tuple(sorted(moving))))
    return tuple(out), tuple(skipped)


def _unusable(j, path) -> str:
    """Why a revolute or prismatic joint element cannot move a part ("" if it can)."""
    if not np.any(joint_axis(j, path)):
        return "zero or non-finite axis"
    lim = _limits(j)
    if j.find("limit") is None:
        return f"{j.get('type')} joint without <limit>: it needs lower and upper limits"
    if lim is None or not all(np.isfinite(lim)):
        return "non-finite or unreadable limits"
    lo, hi = lim
    if hi < lo:
        return f"inverted limits: lower {lo} > upper {hi}"
    if hi - lo < MIN_RANGE:
        return f"zero range [{lo}, {hi}]: the part cannot move"
    return ""


def articulation_of(asset: Asset) -> Articulation:
    """The movable parts of a loaded asset (module docstring).

    Raises
    ------
    AssetError
        The asset has no revolute or prismatic joint that can move a part.
    """
    if not asset.joints:
        why = f" ({'; '.join(asset.skipped_joints)})" if asset.skipped_joints else ""
        raise AssetError(f"{asset.uri}: no revolute or prismatic joint with limits: nothing to open or close{why}")
    pieces = tuple(CollisionPiece(link, name, mesh)
                   for link, name, mesh in zip(asset.part_links, asset.part_names, asset.collision_parts))
    return Articulation(name=asset.name, joints=asset.joints, pieces=pieces, skipped=asset.skipped_joints)


def load_articulation(uri: str, roots: AssetRoots = ANY, limits: LoadLimits = LoadLimits(),
                      logger: Optional[logging.Logger] = None) -> Articulation:
    """:func:`articulation_of` the asset at ``uri``, loaded in this process (trusted files)."""
    return articulation_of(load_asset(uri, logger, roots, limits))


def _subtree(link: str, children: Dict[str, list]) -> set:
    """``link`` and every link below it."""
    out, stack = set(), [link]
    while stack:
        name = stack.pop()
        out.add(name)
        stack.extend(j.find("child").get("link") for j in children.get(name, []))
    return out


def _t(v) -> Tuple[float, float, float]:
    return tuple(float(x) for x in v)
