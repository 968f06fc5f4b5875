"""Scene anchors: the objects and movable parts of a room-scale asset, and its free-space regions.

A scene is a URDF whose root holds several subtrees
(:func:`aa_core.skills.navigation.maps.scene_objects`): each subtree that is
no wall or floor is an object anchor (``<prefix>/scene/<object>``), each
movable part of it (a door, a drawer: the articulation's joints) a part
anchor (``<prefix>/scene/<object>/<joint>``); counters, tables and islands
carry the ``support`` kind. Both take the skills that act on
``approach`` (navigation). A scene with walls also gets one ``free_space``
anchor per connected region of floor the base map leaves free (no skills:
it says where a base can be, not what to act on).
"""
from __future__ import annotations

import functools
from typing import List, Optional

import numpy as np
from scipy import ndimage

from aa_core.schema import Anchor, Asset

# free regions smaller than this (m^2) are gaps between furniture, not places
MIN_FREE_AREA = 0.5


def scene_anchor_id(asset: Asset, obj: str, joint: Optional[str] = None) -> str:
    return f"{asset.asset_id[:8]}/scene/{obj}" + (f"/{joint}" if joint else "")


def scene_geometry(asset: Asset):
    """(scene objects, a lazily computed function of the scene maps) of ``asset``, None without a link tree; what
    the scene anchors and the scene language both read, computed once."""
    if not asset.link_parents:
        return None
    from aa_core.skills.navigation.maps import scene_maps, scene_objects   # the skills import grounding

    return scene_objects(asset), functools.cache(lambda: scene_maps(asset))


def scene_anchors(asset: Asset, geometry=None) -> List[Anchor]:
    """The anchors of the module docstring; empty for an asset without a link tree (a mesh, one link).
    ``geometry``: :func:`scene_geometry`'s, when the caller has it."""
    geometry = geometry or scene_geometry(asset)
    if geometry is None:
        return []
    from aa_core.grounding.affordances import affordance_skills

    objects, maps = geometry
    skills = affordance_skills("approach")
    joints = {j.name: j for j in asset.joints}
    out = []
    for obj in objects:
        if obj.kind in ("wall", "floor"):
            continue
        lo, hi = np.asarray(obj.bounds, float)
        out.append(Anchor(anchor_id=scene_anchor_id(asset, obj.name), kind="scene_object", label=obj.name,
                          affordance="approach", skills=skills, center=tuple(map(float, 0.5 * (lo + hi))),
                          area=float(np.prod((hi - lo)[:2])), description=f"{obj.kind}: {obj.name}"))
        for name in obj.movable_joints:
            j = joints[name]
            out.append(Anchor(anchor_id=scene_anchor_id(asset, obj.name, name), kind="scene_object",
                              label=j.child, affordance="approach", skills=skills, center=tuple(map(float, j.pivot)),
                              axis=tuple(map(float, j.axis)), description=f"movable part ({j.type}) of {obj.name}"))
    if any(o.kind == "wall" for o in objects):
        base = maps()["base"]
        free = np.asarray(base.data) == 0
        labels, n = ndimage.label(free)
        cell = base.resolution ** 2
        regions = [labels == k for k in range(1, n + 1)]
        for k, region in enumerate(r for r in regions if r.sum() * cell >= MIN_FREE_AREA):
            x, y = base.centre_of(np.argwhere(region).mean(axis=0))
            out.append(Anchor(anchor_id=f"{asset.asset_id[:8]}/free/{k}", kind="free_space", label="free floor",
                              affordance="", skills=(), center=(float(x), float(y), 0.0),
                              area=float(region.sum() * cell)))
    return out
