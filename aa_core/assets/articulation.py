"""The movable joints of an articulated URDF and the geometry they move, at the initial state.

For every revolute or prismatic joint, :func:`load_articulation` gives the
paper's joint tuple ``J = (joint, type, world axis, pivot, q_min, q_max,
parent body, child body)`` (revolute limits in radians, prismatic in metres),
taken at the initial state ``q0``, with the opening direction: the way from
``q0`` towards the limit farther from it (a closed door or drawer sits at one
limit and opens towards the other). A URDF states no initial state; ``q0`` is
every joint at 0, clipped into its limits, as PyBullet loads it.

Each movable joint moves its child link and every link below it
(:attr:`JointModel.moving`); a moving part's collision elements keep the
names the file gives them, so a handle the asset names (``..._handle_...``, in
a collision element's or a link's name) is known by name
(:attr:`CollisionPiece.named_handle`); :func:`handle_pieces` finds handles
from the geometry alone (what stands out of the part's front), so an
annotation can say which way each was found.

The geometry is read with :mod:`aa_core.assets.loading`'s URDF readers (the
asset roots, file and triangle limits, missing meshes). What makes a joint
unusable is refused with its reason: no ``<limit>``, zero or inverted limits,
or a child that brings no collision geometry (nothing there to push or pull).
Continuous joints (knobs, wheels) have no open limit and are listed in
:attr:`Articulation.skipped`, as are fixed, floating and planar ones.
"""
from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from aa_core.assets.loading import (LoadLimits, _floats, _geometry, _parse_xml, _Reads, asset_path,
                                    urdf_origin)
from aa_core.assets.roots import ANY, AssetRoots
from aa_core.errors import AssetError
from aa_core.schema import MeshData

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
class JointModel:
    """A revolute or prismatic joint at the initial state (asset frame).

    Attributes
    ----------
    name, type : str
        ``type`` is ``"revolute"`` or ``"prismatic"``.
    axis : (3,) float
        Unit joint axis in the asset frame.
    pivot : (3,) float
        The joint frame's origin, a point on the axis.
    lower, upper : float
        Limits (rad or m).
    parent, child : str
        Link names.
    q0 : float
        Initial position.
    open_direction : float
        +1 or -1: the sign of ``q_open - q0``.
    moving : tuple of str
        The child and every link below it.
    """

    name: str
    type: str
    axis: Tuple[float, float, float]
    pivot: Tuple[float, float, float]
    lower: float
    upper: float
    parent: str
    child: str
    q0: float
    open_direction: float
    moving: Tuple[str, ...]

    @property
    def q_open(self) -> float:
        """The limit the part opens towards."""
        return self.upper if self.open_direction > 0 else self.lower

    @property
    def q_closed(self) -> float:
        return self.lower if self.open_direction > 0 else self.upper

    def motion(self, q: float) -> np.ndarray:
        """(4, 4) rigid map of the moving part from ``q0`` to ``q``, in the asset frame.

        Revolute: ``p -> c + G (p - c)``, ``G = Exp((q - q0) [a]x)`` about the pivot ``c``;
        prismatic: ``p -> p + (q - q0) a``.
        """
        a, c = np.asarray(self.axis), np.asarray(self.pivot)
        t = joint_motion(self.type, a, q - self.q0)
        if self.type == "revolute":
            t[:3, 3] = c - t[:3, :3] @ c
        return t

    def target(self, fraction: float = 0.7) -> float:
        """``clip(q0 + fraction (q_open - q0), lower, upper)``: how far an opening trajectory goes."""
        return float(np.clip(self.q0 + fraction * (self.q_open - self.q0), self.lower, self.upper))


@dataclass(frozen=True)
class Articulation:
    """The movable joints of one URDF and its links' collision pieces at ``q0``.

    ``frames`` maps every link to its (4, 4) pose in the asset frame (the root
    link's) at ``q0``; ``skipped`` says which joints are not movable parts and why.
    """

    path: str
    root: str
    joints: Tuple[JointModel, ...]
    pieces: Tuple[CollisionPiece, ...]
    frames: Dict[str, np.ndarray]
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


def load_articulation(uri: str, roots: AssetRoots = ANY, limits: LoadLimits = LoadLimits(),
                      logger: Optional[logging.Logger] = None) -> Articulation:
    """The movable joints and collision pieces of the URDF at ``uri`` (module docstring).

    Raises
    ------
    AssetError
        Not a URDF, unreadable, a missing mesh, no movable joint, or a movable
        joint that cannot move a part (its reason in the message).
    """
    path = asset_path(uri, roots)
    if path.suffix.lower() != ".urdf":
        raise AssetError(f"{path}: articulated assets are URDFs; got {path.suffix!r}")
    reads = _Reads(roots, limits)
    root, digest = _parse_xml(path, reads, "URDF")
    if root.tag != "robot":
        raise AssetError(f"{path}: root element is <{root.tag}>, expected <robot>")
    links = {l.get("name"): l for l in root.findall("link")}
    joints = root.findall("joint")
    children: Dict[str, list] = {}
    for j in joints:
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None or parent.get("link") not in links or child.get("link") not in links:
            raise AssetError(f"{path}: joint {j.get('name')!r} does not join two links of the file")
        children.setdefault(parent.get("link"), []).append(j)
    below = {j.find("child").get("link") for j in joints}
    tops = [name for name in links if name not in below]
    if len(tops) != 1:
        raise AssetError(f"{path}: expected one root link, found {tops}")

    movable, skipped, axes, q0s = [], [], {}, {}
    for j in joints:
        kind, name = j.get("type"), j.get("name")
        if kind not in MOVABLE:
            if kind != "fixed":
                skipped.append(f"{name}: {kind} joint (no open and closed limit)")
            continue
        axis = np.asarray(_floats(j.find("axis").get("xyz") if j.find("axis") is not None else None, 3,
                                  f"{path}: joint {name!r} axis", "1 0 0"), float)
        if not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
            raise AssetError(f"{path}: joint {name!r} has a zero or non-finite axis {axis.tolist()}")
        limit = j.find("limit")
        if limit is None:
            raise AssetError(f"{path}: {kind} joint {name!r} has no <limit>: it needs lower and upper limits")
        lo, hi = (_floats(limit.get(k), 1, f"{path}: joint {name!r} limit {k}", "0")[0] for k in ("lower", "upper"))
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise AssetError(f"{path}: joint {name!r} has non-finite limits [{lo}, {hi}]")
        if hi < lo:
            raise AssetError(f"{path}: joint {name!r} has inverted limits: lower {lo} > upper {hi}")
        if hi - lo < MIN_RANGE:
            raise AssetError(f"{path}: joint {name!r} has zero range [{lo}, {hi}]: the part cannot move")
        axes[name] = axis / np.linalg.norm(axis)
        q0s[name] = float(np.clip(0.0, lo, hi))
        movable.append((j, kind, lo, hi))

    # link poses at q0, from the root down
    frames = {tops[0]: np.eye(4)}
    joint_frames: Dict[str, np.ndarray] = {}
    stack = [tops[0]]
    while stack:
        parent = stack.pop()
        for j in children.get(parent, []):
            child = j.find("child").get("link")
            if child in frames:
                raise AssetError(f"{path}: link {child!r} has two parents or the joints form a loop")
            joint_frames[j.get("name")] = frames[parent] @ urdf_origin(j, path)
            motion = joint_motion(j.get("type"), axes.get(j.get("name"), np.zeros(3)), q0s.get(j.get("name"), 0.0))
            frames[child] = joint_frames[j.get("name")] @ motion
            stack.append(child)

    warnings: list = []
    pieces = []
    for name, link in links.items():
        for k, elem in enumerate(link.findall("collision")):
            mesh = _geometry(elem.find("geometry"), path, reads, digest, warnings, sdf=False)
            if mesh is None:
                continue
            mesh.apply_transform(frames[name] @ urdf_origin(elem, path))
            pieces.append(CollisionPiece(name, elem.get("name") or f"{name}_collision_{k}",
                                         MeshData(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))))

    out = []
    for j, kind, lo, hi in movable:
        name, child = j.get("name"), j.find("child").get("link")
        moving = _subtree(child, children)
        if not any(p.link in moving for p in pieces):
            raise AssetError(f"{path}: joint {name!r} moves link {child!r}, which has no collision geometry "
                             "(nothing there to push or pull)")
        q0 = q0s[name]
        # the axis and pivot are the joint frame's before its own motion, which leaves both where they are
        t = joint_frames[name]
        direction = 1.0 if hi - q0 >= q0 - lo else -1.0
        out.append(JointModel(name=name, type=kind, axis=_t(t[:3, :3] @ axes[name]), pivot=_t(t[:3, 3]),
                              lower=float(lo), upper=float(hi), parent=j.find("parent").get("link"), child=child,
                              q0=q0, open_direction=direction, moving=tuple(sorted(moving))))
    if not out:
        raise AssetError(f"{path}: no revolute or prismatic joint with limits: nothing to open or close"
                         + (f" ({'; '.join(skipped)})" if skipped else ""))
    for w in warnings:
        (logger or _LOG).info("%s: %s", path.name, w)
    return Articulation(path=str(path), root=tops[0], joints=tuple(out), pieces=tuple(pieces), frames=frames,
                        skipped=tuple(skipped))


def _subtree(link: str, children: Dict[str, list]) -> set:
    out, stack = set(), [link]
    while stack:
        name = stack.pop()
        out.add(name)
        stack.extend(j.find("child").get("link") for j in children.get(name, []))
    return out


def _t(v) -> Tuple[float, float, float]:
    return tuple(float(x) for x in v)
