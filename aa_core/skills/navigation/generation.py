"""Navigation candidates: approach poses for every object and movable part of a scene.

A target is a scene object (:func:`~aa_core.skills.navigation.maps.scene_objects`: a
subtree of the scene URDF's root that is no wall or floor) or one of its
movable parts (the links a joint moves: a door, a drawer), boxed by the
axis-aligned bounds of its collision pieces. The base starts where the
scene leaves it most room (:func:`start_pose`: the traversable cell farthest
from obstacles in the largest connected free region of the base map), and
each target gets the paper's approach poses from there
(:func:`~aa_core.skills.navigation.approach.approaches`: the face the ray
from the base enters, then the other sides; each standoff and yaw offset).
A goal that falls where the base cannot stand moves to the nearest
traversable point within ``max_shift`` or is refused with the reason
``goal_in_obstacle``. The arm's target point is in front of what a hand
would act on from that side: :data:`REACH_OFFSET` out from a movable part's
handle, :data:`REACH_OFFSET` above a support's top :data:`REACH_INSET` in
from the edge the base faces, else :data:`REACH_OFFSET` out from the face's
centre, its height clipped into the arm's working heights.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from collections import OrderedDict
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy import ndimage

from aa_core.schema import Asset, Candidate, Diversity, Params, Pose, Target, Validation
from aa_core.se3 import matrix_to_quat, quat_to_matrix, rotation_about
from aa_core.skills.navigation.approach import approaches
from aa_core.skills.navigation.config import NavView
from aa_core.skills.navigation.types import FREE, OCCUPIED, UNKNOWN, GridMap

SUB_SKILLS = {"face": "approach-face", "object": "approach-object"}
AFFORDANCE = "approach"
SCENE_KINDS = ("wall", "floor")
# m: the arm's target stands this far off the surface a hand would act on (a pre-grasp), and a support's
# this far in from its edge
REACH_OFFSET, REACH_INSET = 0.05, 0.15


@dataclass(frozen=True)
class NavTarget:
    """Something the base should be able to act on: its anchor, its box, its handle or its top, if any."""

    anchor_id: str
    label: str
    centre: np.ndarray
    half: np.ndarray
    handle: Optional[np.ndarray] = None
    top: float = float("nan")

    def reach(self, face: np.ndarray, normal: np.ndarray, gen) -> Tuple[np.ndarray, np.ndarray]:
        """The arm's target point when the base faces ``face`` (its centre) with outward ``normal`` (map frame),
        and the direction a hand acts along there: down onto a support's top, else into the face."""
        n = np.array([normal[0], normal[1], 0.0])
        n /= max(np.linalg.norm(n), 1e-9)
        if self.handle is not None:
            p = self.handle + REACH_OFFSET * n
        elif np.isfinite(self.top) and self.top + REACH_OFFSET <= gen.max_height:
            p = np.array([face[0], face[1], self.top + REACH_OFFSET]) - REACH_INSET * n
            return p, np.array([0.0, 0.0, -1.0])
        else:
            # a top above the arm's heights is acted on from the side, like any face: clipping the point's
            # height would put it inside the object
            p = np.asarray(face, float) + REACH_OFFSET * n
        return np.array([p[0], p[1], np.clip(p[2], gen.min_height, gen.max_height)]), -n


def yaw_pose(x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
    return Pose(position=(float(x), float(y), float(z)),
                quat=tuple(float(q) for q in matrix_to_quat(rotation_about(np.array([0.0, 0.0, 1.0]), yaw))))


def pose_yaw(p: Pose) -> float:
    m = quat_to_matrix(p.quat)
    return float(np.arctan2(m[1, 0], m[0, 0]))


_SCENES: "OrderedDict[tuple, tuple]" = OrderedDict()
SCENE_CACHE = 4


def scene_of(asset: Asset, view: NavView):
    """(objects, maps, base costmap) of ``asset`` for ``view``'s base, computed once per (asset, parameters):
    generation, the optimizer and the validator each ask for them per request."""
    from aa_core.skills.navigation.maps import scene_maps, scene_objects
    from aa_core.skills.navigation.planning import costmap

    m = view.maps
    key = (asset.asset_id, m, view.robot.base.radius)
    if key not in _SCENES:
        if len(_SCENES) >= SCENE_CACHE:
            _SCENES.popitem(last=False)
        maps = scene_maps(asset, resolution=m.resolution, bands=m.bands, subsamples=m.subsamples)
        _SCENES[key] = (scene_objects(asset), maps, costmap(body_map(maps, m.body), view.robot.base.radius,
                                                            m.inflation))
    return _SCENES[key]


def body_map(maps, bands) -> GridMap:
    """The occupancy of whatever the robot's body sweeps: a cell is occupied (unknown) in any of ``bands``'s maps."""
    grids = [np.asarray(maps[b].data) for b in bands]
    data = np.full(grids[0].shape, FREE, dtype=np.int8)
    for g in grids:
        data[g == UNKNOWN] = UNKNOWN
    for g in grids:
        data[g == OCCUPIED] = OCCUPIED
    first = maps[bands[0]]
    lows, highs = zip(*(maps[b].band for b in bands))
    return GridMap("body", data, first.resolution, first.origin, (min(lows), max(highs)))


def start_pose(cmap) -> np.ndarray:
    """(3,) ``(x, y, 0)``: the traversable cell farthest from obstacles in the largest connected free region."""
    free = ~np.asarray(cmap.lethal)
    # 4-connected, as the planner moves between cells: a region joined only through a corner is two
    labels, n = ndimage.label(free)
    if n == 0:
        raise ValueError("the scene leaves the base no free cell")
    sizes = ndimage.sum(free, labels, index=np.arange(1, n + 1))
    region = labels == 1 + int(np.argmax(sizes))
    dist = np.where(region, np.asarray(cmap.distance), -1.0)
    rc = np.unravel_index(int(np.argmax(dist)), dist.shape)
    x, y = cmap.grid.centre_of(np.array(rc))
    return np.array([x, y, 0.0])


def targets(asset: Asset, objects) -> List[NavTarget]:
    """Every object that is no wall or floor, then each of its movable parts; boxes and arm points (map frame)."""
    from aa_core.grounding.articulated import articulation_of, handle_source
    from aa_core.grounding.scene import scene_anchor_id

    art = articulation_of(asset) if asset.joints else None
    joints = {j.name: j for j in (art.joints if art else ())}
    out = []
    for obj in objects:
        if obj.kind in SCENE_KINDS:
            continue
        lo, hi = np.asarray(obj.bounds, float)
        out.append(_target(scene_anchor_id(asset, obj.name), obj.name, lo, hi, top=obj.top_height))
        for name in obj.movable_joints:
            j = joints[name]
            pieces = art.pieces_of(j.moving)
            if not pieces:
                continue
            v = np.vstack([np.asarray(pc.mesh.vertices, float) for pc in pieces])
            # the handle's centre (the articulation grounding's), if the part has one
            handles, _ = handle_source(art, j)
            handle = np.asarray(handles[0].mesh.vertices, float).mean(axis=0) if handles else None
            out.append(_target(scene_anchor_id(asset, obj.name, name), j.child, v.min(axis=0), v.max(axis=0),
                               handle=handle))
    return out


def _target(anchor_id, label, lo, hi, handle=None, top=float("nan")) -> NavTarget:
    return NavTarget(anchor_id, label, 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 1e-3), handle, float(top))


def generate_navigation(asset: Asset, view: NavView, budget: int, seed: int, anchor_ids, logger: logging.Logger
                        ) -> List[Candidate]:
    """The candidates (module docstring) on the targets ``anchor_ids`` names, at most ``budget``, shared
    across targets in turn; goals the base cannot stand on are returned refused (``goal_in_obstacle``)."""
    from aa_core.skills.navigation.planning import nearest_free
    from aa_core.skills.pairwise.candidates import interleaved

    gen = view.generation
    objects, maps, cmap = scene_of(asset, view)
    start = start_pose(cmap)
    wanted = set(anchor_ids)
    options: List[List[Candidate]] = []
    for t in targets(asset, objects):
        if t.anchor_id not in wanted:
            continue
        poses = approaches(start, t.centre, np.eye(3), t.half, gen.standoffs, gen.yaw_offsets)
        kept_sides = []
        own = []
        for a in poses:
            if a.side not in kept_sides:
                if len(kept_sides) >= gen.sides:
                    continue
                kept_sides.append(a.side)
            goal, shift, reason = a.goal.copy(), 0.0, ""
            if not cmap.free(goal[None, :2])[0]:
                moved = nearest_free(cmap, goal[:2], gen.max_shift)
                if moved is None:
                    reason = "goal_in_obstacle"
                else:
                    shift = float(np.linalg.norm(moved - goal[:2]))
                    goal[:2] = moved
            own.append((a, goal, shift, reason))
        # a small budget goes to goals the base can stand on first, refused ones last with their reason; and it
        # takes one pose a face in turn, the paper's primary one first: one face's standoffs and yaw offsets
        # pass or fail together far more often than different faces do
        own = _face_by_face(own)
        own.sort(key=lambda x: bool(x[3]))
        options.append([_candidate(asset, view, t, start, *x) for x in own])
    picked = interleaved(options, budget, seed)
    out = [c.replace(candidate_id=f"{c.candidate_id}-n{k:05d}") for k, c in enumerate(picked)]
    logger.info("navigation: %d candidates on %d targets from (%.2f, %.2f)", len(out), len(options), *start[:2])
    return out


def _face_by_face(own: list) -> list:
    """``own``'s (approach, goal, shift, reason) one face after the other, each face's unturned poses first."""
    faces: "OrderedDict[int, list]" = OrderedDict()
    for x in own:
        faces.setdefault(x[0].side, []).append(x)
    for poses in faces.values():
        poses.sort(key=lambda x: x[0].yaw_offset != 0.0)
    return [poses[k] for k in range(max(map(len, faces.values()), default=0)) for poses in faces.values()
            if k < len(poses)]


def _candidate(asset, view, t: NavTarget, start, a, goal, shift, reason) -> Candidate:
    values = (("standoff", a.standoff), ("yaw_offset", a.yaw_offset), ("side", float(a.side)),
              ("entered", float(a.entered)), ("shift", shift), ("start_x", float(start[0])),
              ("start_y", float(start[1])), ("start_yaw", float(start[2])), ("goal_x", float(a.goal[0])),
              ("goal_y", float(a.goal[1])), ("goal_yaw", float(a.goal[2])))
    point, approach = t.reach(a.face, a.normal, view.generation)
    c = Candidate(
        candidate_id=f"{asset.asset_id[:8]}-navigation-{t.label}", skill="navigation", object_id=asset.asset_id,
        anchor_id=t.anchor_id, affordance=AFFORDANCE,
        target=Target(kind=a.mode, points=(tuple(t.centre), tuple(a.face), tuple(map(float, point))),
                      normals=(tuple(a.normal), tuple(map(float, approach))), frame=yaw_pose(*goal)),
        params=Params(end_effectors=(view.effector,), ee_poses=(yaw_pose(*goal),), directions=(tuple(a.normal),),
                      values=values),
        trajectory_family=f"dwb-{view.robot.base.drive}",
        diversity=Diversity(approach_direction=tuple(-np.asarray(a.normal)), contact_mode=f"side-{a.side}",
                            trajectory_family=f"dwb-{view.robot.base.drive}", source="original"),
        sub_skill=SUB_SKILLS[a.mode])
    if reason:
        c = c.replace(validation=Validation(failure_reason=reason, embodiment=view.name))
    return c


def value(c: Candidate, name: str, default: float = float("nan")) -> float:
    return dict(c.params.values).get(name, default)


def goal_of(c: Candidate) -> np.ndarray:
    p = c.params.ee_poses[0]
    return np.array([p.position[0], p.position[1], pose_yaw(p)])


def start_of(c: Candidate) -> np.ndarray:
    return np.array([value(c, "start_x"), value(c, "start_y"), value(c, "start_yaw")])


def reach_of(c: Candidate):
    """(the arm's target point (3,), the direction a hand acts along there (3,) or None for older candidates)."""
    normals = c.target.normals
    return np.asarray(c.target.points[2], float), (np.asarray(normals[1], float) if len(normals) > 1 else None)


def path_poses(c: Candidate) -> np.ndarray:
    """(n, 3) the refined path's base poses ``(x, y, yaw)`` (empty before optimization)."""
    return np.array([[w.ee_poses[0].position[0], w.ee_poses[0].position[1], pose_yaw(w.ee_poses[0])]
                     for w in c.trajectory]).reshape(-1, 3)


def objective(c: Candidate) -> Dict[str, float]:
    return {k[len("critic_"):]: x for k, x in c.params.values if k.startswith("critic_")}
