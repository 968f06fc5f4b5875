"""RViz / Foxglove markers of an annotation: the object, validated candidates graded by score, rejected ones.

* ``object``: one MESH_RESOURCE marker naming the asset's mesh file when a
  single file a viewer loads draws the asset (:mod:`aa_core.assets.mesh_resource`);
  otherwise (several meshes, primitives, PLY/OFF/glTF files) a TRIANGLE_LIST
  of the surface.
* ``<skill>/validated``: one LINE_LIST per bank (id = the bank's index), each
  retained candidate drawn as its skill's sketch (:meth:`aa_core.skills.skill.Skill.sketch`,
  the drawing the previews use too: for parallel-jaw hands the palm bar,
  whose direction is the roll, and the two fingers at the grasp width) and
  coloured by its score on a ramp over its bank, from yellow (the bank's
  lowest) to green (its best).
* ``<skill>/rejected``: one red LINE_LIST per skill.
* ``partner``: for a pairwise request, the passive object like ``object``, in
  its own frame; a pairwise skill's candidates are drawn in that frame, where
  their poses are.
"""
from __future__ import annotations

import logging
from typing import Optional, Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from aa_core.assets.mesh_resource import mesh_resource
from aa_core.errors import AnnotateError
from aa_core.schema import Asset

BEST = (0.0, 0.8, 0.2)        # RGB of a bank's best candidate
WORST = (1.0, 0.85, 0.0)      # and of its lowest-scored retained one: no red, that is rejected
VALIDATED_ALPHA = 0.9
RED = ColorRGBA(r=0.9, g=0.1, b=0.1, a=0.4)
GREY = ColorRGBA(r=0.7, g=0.7, b=0.75, a=0.8)
MAX_DRAWN = 300   # candidates per bank, and rejected per skill: keeps the array small enough for a viewer
LINE_WIDTH = 0.001            # m


def score_colours(scores: Sequence[float]) -> np.ndarray:
    """(n, 4) RGBA in [0, 1] of ``scores`` on the ramp WORST -> BEST over their own range.

    Equal scores (or one candidate) are all BEST.
    """
    s = np.asarray(scores, dtype=float).reshape(-1)
    if s.size == 0:
        return np.zeros((0, 4))
    span = float(s.max() - s.min())
    t = (s - s.min()) / span if span > 0 else np.ones_like(s)
    rgb = np.asarray(WORST)[None, :] * (1.0 - t[:, None]) + np.asarray(BEST)[None, :] * t[:, None]
    return np.column_stack([rgb, np.full(len(s), VALIDATED_ALPHA)])


def _pt(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _marker(kind: int, ns: str, marker_id: int, frame: str, stamp, colour: ColorRGBA) -> Marker:
    m = Marker(type=kind, action=Marker.ADD, ns=ns, id=marker_id, color=colour)
    m.header.frame_id, m.header.stamp = frame, stamp
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    return m


def object_marker(asset: Asset, stamp, logger: Optional[logging.Logger] = None, ns: str = "object") -> Marker:
    """The asset as a MESH_RESOURCE marker, or as a TRIANGLE_LIST where no single file draws it."""
    m = _marker(Marker.MESH_RESOURCE, ns, 0, asset.frame_id, stamp, GREY)
    try:
        resource, why_not = mesh_resource(asset)
    except (AnnotateError, OSError) as exc:  # the file changed or vanished since it was loaded
        resource, why_not = None, f"{asset.uri}: {exc}"
    if resource is not None:
        m.mesh_resource = resource.uri
        m.mesh_use_embedded_materials = False   # one colour: the candidates are what to look at
        p, q = resource.pose.position, resource.pose.quat
        m.pose.position = _pt(p)
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = map(float, q)
        m.scale.x, m.scale.y, m.scale.z = resource.scale
        return m
    if logger is not None:
        logger.info("%s: object drawn as %d triangles (%s)", asset.name, len(asset.surface.faces), why_not)
    m.type = Marker.TRIANGLE_LIST
    m.points = [_pt(p) for p in asset.surface.vertices[asset.surface.faces.reshape(-1)]]
    return m


def _spread(items: Sequence, n: int) -> list:
    """At most ``n`` of ``items``, evenly spaced (all kinds of rejection, not only the first)."""
    items = list(items)
    if len(items) <= n:
        return items
    return [items[i] for i in np.linspace(0, len(items) - 1, n).round().astype(int)]


def _lines(skill, emb, candidates, m: Marker, colours: Optional[np.ndarray] = None) -> None:
    """``candidates``' sketches as segments of the LINE_LIST ``m``, with per-point colours if given."""
    for k, c in enumerate(candidates):
        rgba = None if colours is None else ColorRGBA(r=float(colours[k, 0]), g=float(colours[k, 1]),
                                                      b=float(colours[k, 2]), a=float(colours[k, 3]))
        for line in skill.sketch(c, emb):
            for a, b in zip(line[:-1], line[1:]):
                m.points += [_pt(a), _pt(b)]
                if rgba is not None:
                    m.colors += [rgba, rgba]


def bank_markers(asset: Asset, drawn: Sequence[tuple], stamp,
                 logger: Optional[logging.Logger] = None, partner: Optional[Asset] = None) -> MarkerArray:
    """Markers of one annotation.

    Parameters
    ----------
    asset : Asset
    drawn : sequence of (skill, embodiment view, banks, rejected)
        Per skill, its :class:`~aa_core.skills.skill.Skill`, the view its
        candidates were made with, its banks (:class:`aa_core.schema.Bank`,
        candidates best first) and its rejected candidates.
    stamp : builtin_interfaces/Time
    logger : logging.Logger, optional
        Told when the object is drawn as triangles, and why.
    partner : Asset, optional
        The passive object of a pairwise request: drawn too, and the frame of
        the pairwise skills' candidates.

    Raises
    ------
    ValueError
        ``drawn`` holds a pairwise skill but no ``partner`` is given.
    """
    out = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = asset.frame_id
    out.markers.append(clear)
    out.markers.append(object_marker(asset, stamp, logger))
    if partner is not None:
        out.markers.append(object_marker(partner, stamp, logger, ns="partner"))
    for skill, emb, banks, rejected in drawn:
        if skill.pairwise and partner is None:
            raise ValueError(f"markers of pairwise skill {skill.name} need the partner whose frame they are in")
        frame = partner.frame_id if skill.pairwise else asset.frame_id
        for k, bank in enumerate(banks):
            best = list(bank.candidates)[:MAX_DRAWN]
            m = _marker(Marker.LINE_LIST, f"{skill.name}/validated", k, frame, stamp,
                        ColorRGBA(r=BEST[0], g=BEST[1], b=BEST[2], a=VALIDATED_ALPHA))
            m.scale.x = LINE_WIDTH
            _lines(skill, emb, best, m, score_colours([c.score for c in best]))
            if m.points:
                out.markers.append(m)
        m = _marker(Marker.LINE_LIST, f"{skill.name}/rejected", 0, frame, stamp, RED)
        m.scale.x = LINE_WIDTH
        _lines(skill, emb, _spread(rejected, MAX_DRAWN), m)
        if m.points:
            out.markers.append(m)
    return out
