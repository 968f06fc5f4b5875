"""RViz / Foxglove markers of a bank: the object, green validated and red rejected grasps."""
from __future__ import annotations

from typing import Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from aa_core.schema import Asset, Candidate
from aa_core.se3 import quat_to_matrix

GREEN = ColorRGBA(r=0.1, g=0.8, b=0.2, a=0.9)
RED = ColorRGBA(r=0.9, g=0.1, b=0.1, a=0.5)
GREY = ColorRGBA(r=0.7, g=0.7, b=0.75, a=0.6)
MAX_ARROWS = 300   # per colour: keeps the array small enough for a viewer


def _pt(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def bank_markers(asset: Asset, retained: Sequence[Candidate], rejected: Sequence[Candidate],
                 approach_axis, stamp) -> MarkerArray:
    frame = asset.frame_id
    out = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = frame
    out.markers.append(clear)
    mesh = Marker(type=Marker.TRIANGLE_LIST, action=Marker.ADD, ns="object", id=0, color=GREY)
    mesh.header.frame_id, mesh.header.stamp = frame, stamp
    mesh.pose.orientation.w = 1.0
    mesh.scale.x = mesh.scale.y = mesh.scale.z = 1.0
    tri = asset.surface.vertices[asset.surface.faces.reshape(-1)]
    mesh.points = [_pt(p) for p in tri]
    out.markers.append(mesh)
    for ns, colour, group in (("validated", GREEN, retained), ("rejected", RED, rejected)):
        for i, c in enumerate(group[:MAX_ARROWS]):
            m = Marker(type=Marker.ARROW, action=Marker.ADD, ns=ns, id=i, color=colour)
            m.header.frame_id, m.header.stamp = frame, stamp
            m.pose.orientation.w = 1.0
            m.scale.x, m.scale.y, m.scale.z = 0.002, 0.004, 0.006
            centre = np.asarray(c.target.frame.position)
            direction = quat_to_matrix(c.params.ee_poses[0].quat) @ np.asarray(approach_axis)
            # Arrow from 5 cm out along the approach to the grasp centre.
            m.points = [_pt(centre - 0.05 * direction), _pt(centre)]
            out.markers.append(m)
    return out
