"""Geometric anchors: one per convex collision piece of the asset."""
from __future__ import annotations

from typing import List

import numpy as np
import trimesh

from aa_core.schema import Anchor, Asset


def part_anchors(asset: Asset) -> List[Anchor]:
    """One ``part`` anchor per collision piece, in ``asset.collision_parts`` order.

    The grasp generator maps a contact on piece ``j`` to anchor ``j``, so the
    order is part of the contract.
    """
    out = []
    for j, part in enumerate(asset.collision_parts):
        mesh = trimesh.Trimesh(part.vertices, part.faces, process=False)
        # Principal axis of the piece: the direction a handle or rim runs along.
        centred = part.vertices - part.vertices.mean(axis=0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        out.append(Anchor(
            anchor_id=f"{asset.asset_id[:8]}/part_{j}",
            kind="part", label=f"part_{j}", affordance="grasp", skills=("grasp",),
            center=tuple(float(c) for c in mesh.center_mass),
            axis=tuple(float(c) for c in axis), area=float(mesh.area), score=1.0,
            description=""))
    return out
