"""Scene language: the room type, functional zones, spatial relations, navigation structure and interaction
regions of a room-scale scene.

The same backends as object grounding answer (:mod:`aa_core.grounding.language`):

- :func:`offline_scene_language` states what the scene's object names and geometry say: the room type and
  zones from the words of the object names (``wall_cabinet_2`` is a wall cabinet: storage), relations from
  the objects' boxes (above, next to), the navigation structure from the connected regions of free floor,
  and each object's interaction region from the sides of its box with free floor in front of them. What the
  names do not say stays "unknown".
- An OpenAI-compatible VLM (:class:`~aa_core.grounding.language.OpenAIChatBackend`) is given the object
  list as facts, :data:`ROOM_VIEWS` in-room views (eye height, from the middle of the free regions, turning
  round) and the labelled top view (the layout map with each object named), and must answer one JSON object
  whose every object name is one of the list's. A malformed or ungrounded answer is rejected, counted, and
  the offline description is used instead (its backend then says so).
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from aa_core.schema import Asset, SceneLanguage

ROOM_VIEWS = 8
EYE_HEIGHT = 1.4                    # m: a person's (and a Fetch's raised head's) eye
VIEW_SIZE, VIEW_FOV = (320, 240), 70.0
# zone -> the words of object names it takes (an object goes to the zone of the first of its words one names)
ZONES = (("cooking", ("range", "oven", "cooktop", "stove", "microwave", "hob")),
         ("cleaning", ("sink", "dishwasher")),
         ("cold storage", ("refrigerator", "fridge", "freezer")),
         ("storage", ("cabinet", "cupboard", "drawer", "shelf", "pantry", "wardrobe")),
         ("preparation", ("countertop", "counter", "island", "table", "worktop")))
# room type -> words of object names only that room has
ROOM_WORDS = (("kitchen", ("range", "oven", "cooktop", "stove", "refrigerator", "fridge", "dishwasher",
                           "microwave", "sink")),
              ("bathroom", ("toilet", "bathtub", "shower")),
              ("bedroom", ("bed", "wardrobe", "nightstand")))
RELATIONS = ("above", "below", "next to", "in front of", "behind", "on", "near", "across from")
MAX_RELATIONS = 60
NEXT_TO_GAP = 0.05                  # m between two boxes that stand side by side
ABOVE_OVERLAP = 0.3                 # of the smaller footprint two boxes share when one is above the other
ABOVE_GAP = 1.2                     # m at most between the lower box's top and the upper one's bottom
REGION_OFFSET = 0.45                # m out from a face where the floor must be free for a base to stand
MIN_FREE_AREA = 0.5                 # m^2, as scene anchors' free regions
MAX_TEXT = 600

SCENE_PROMPT = """The first {n_views} image(s) are views inside a room-scale scene from eye height, turning round;
the last image is its top view (+y up), each object's area coloured and named.
The scene's objects (name, kind, centre x y z in m, size x y z in m):
{objects}
Free floor: {free}

Reply with one JSON object with exactly these keys, naming objects only by the names listed above:
{{
  "room_type": "<kitchen, bathroom, living room, office, ... or \\"unknown\\">",
  "zones": [{{"name": "<functional zone, e.g. cooking>", "objects": ["<object name>", ...]}}, ...],
  "relations": [{{"subject": "<object name>", "relation": "<one of {relations}>", "object": "<object name>"}}, ...],
  "navigation": "<one or two sentences: how the free floor is laid out, doorways, narrow passages>",
  "interaction_regions": [{{"object": "<object name>", "region": "<where a mobile robot stands to use it>"}}, ...]
}}"""


@dataclass(frozen=True)
class SceneRequest:
    """What a backend may use to describe one scene: its objects, free floor, in-room views and top view."""

    names: Tuple[str, ...]
    kinds: Tuple[str, ...]
    boxes: np.ndarray                       # (n, 2, 3) lower and upper corners, scene frame
    free_regions: Tuple[float, ...]         # m^2 of each connected region of free floor
    regions: Tuple[Tuple[str, str], ...]    # (object name, the sides of it with free floor in front)
    views: Tuple[np.ndarray, ...] = ()      # in-room RGB views
    top_view: Optional[np.ndarray] = None   # the labelled layout map, RGB


def words(name: str) -> List[str]:
    """The words of a scene object's name: ``room1_wall_cabinet_2`` -> ``["wall", "cabinet"]``."""
    name = re.sub(r"^room\d+_", "", name.lower())
    return [w for w in re.split(r"[^a-z]+", name) if w]


def scene_request(asset: Asset, objects, maps, views: bool = True) -> SceneRequest:
    """The request for ``asset`` from its scene objects and maps (:mod:`aa_core.skills.navigation.maps`)."""
    from scipy import ndimage

    kept = [o for o in objects if o.kind not in ("wall", "floor")]
    boxes = np.array([np.asarray(o.bounds, float) for o in kept]).reshape(-1, 2, 3)
    base = maps["base"]
    free = np.asarray(base.data) == 0
    labels, n = ndimage.label(free)
    cell = base.resolution ** 2
    areas = sorted((float((labels == k).sum() * cell) for k in range(1, n + 1)), reverse=True)
    areas = tuple(a for a in areas if a >= MIN_FREE_AREA)
    regions = tuple((o.name, _free_sides(box, base)) for o, box in zip(kept, boxes))
    rgb, top = (), None
    if views:
        rgb, top = _room_views(asset, labels, base), _top_view(maps, objects)
    return SceneRequest(names=tuple(o.name for o in kept), kinds=tuple(o.kind for o in kept), boxes=boxes,
                        free_regions=areas, regions=regions, views=rgb, top_view=top)


_SIDES = ((0, 1.0, "+x"), (0, -1.0, "-x"), (1, 1.0, "+y"), (1, -1.0, "-y"))


def _free_sides(box: np.ndarray, base) -> str:
    """The sides of ``box`` with free floor :data:`REGION_OFFSET` out from the middle of its face, as words."""
    lo, hi = box
    centre = 0.5 * (lo + hi)
    out = []
    for axis, sign, name in _SIDES:
        p = centre[:2].copy()
        p[axis] = (hi if sign > 0 else lo)[axis] + sign * REGION_OFFSET
        rc = base.cell_of(p[None])[0]
        if base.inside(rc[None])[0] and np.asarray(base.data)[rc[0], rc[1]] == 0:
            out.append(name)
    if not out:
        return "no free floor beside it"
    return "the free floor on its " + ", ".join(out) + " side" + ("s" if len(out) > 1 else "")


def _room_views(asset: Asset, labels: np.ndarray, base) -> Tuple[np.ndarray, ...]:
    """:data:`ROOM_VIEWS` views from the middle of the free regions (the largest first), turning round."""
    from aa_core.grounding.views import SurfaceRenderer

    sizes = [(int((labels == k).sum()), k) for k in range(1, int(labels.max()) + 1)]
    sizes = [k for n, k in sorted(sizes, reverse=True) if n * base.resolution ** 2 >= MIN_FREE_AREA]
    if not sizes:
        return ()
    eyes = []
    for k in sizes[:2]:
        rc = np.argwhere(labels == k)
        # the free cell nearest the region's centroid: a U-shaped region's centroid may be in furniture
        mid = rc[np.argmin(np.linalg.norm(rc - rc.mean(axis=0), axis=1))]
        x, y = base.centre_of(mid)
        eyes.append(np.array([x, y, EYE_HEIGHT]))
    renderer = SurfaceRenderer(asset)
    out = []
    for i in range(ROOM_VIEWS):
        eye = eyes[i % len(eyes)]
        yaw = 2.0 * math.pi * (i // len(eyes)) / math.ceil(ROOM_VIEWS / len(eyes)) + 0.3 * (i % len(eyes))
        target = eye + np.array([math.cos(yaw), math.sin(yaw), -0.35])
        out.append(renderer.render(eye, target, width=VIEW_SIZE[0], height=VIEW_SIZE[1], fov_deg=VIEW_FOV,
                                   name=f"room_{i}").rgb)
    return tuple(out)


def _top_view(maps, objects) -> np.ndarray:
    from aa_core.skills.navigation.maps import map_image

    return map_image("layout", maps["layout"], objects)[..., ::-1].copy()


# --------------------------------------------------------------------------- offline


def offline_scene_language(request: SceneRequest) -> SceneLanguage:
    """What the object names and the geometry say (module docstring)."""
    cats = {n: set(words(n)) for n in request.names}
    room = "unknown"
    for kind, keys in ROOM_WORDS:
        if any(cats[n] & set(keys) for n in request.names):
            room = kind
            break
    zones: Dict[str, List[str]] = {}
    zone_of = {w: zone for zone, keys in ZONES for w in keys}
    for n in request.names:
        # the first word that names a zone: countertop_base_cabinet is a countertop, sink_cabinet a sink's
        zone = next((zone_of[w] for w in words(n) if w in zone_of), None)
        if zone is not None:
            zones.setdefault(zone, []).append(n)
    relations = _box_relations(request.names, request.boxes)
    free = request.free_regions
    if not free:
        navigation = "No region of the floor free at base height is large enough for a robot to stand in."
    elif len(free) == 1:
        navigation = (f"The floor free at base height is one connected region of {free[0]:.1f} m^2: every "
                      "object beside it is reached from the same floor.")
    else:
        navigation = (f"The floor free at base height is {len(free)} separate regions ("
                      + ", ".join(f"{a:.1f}" for a in free) + " m^2) that no free path joins: a robot in one "
                      "cannot reach the objects beside the others.")
    return SceneLanguage(room_type=room, zones=tuple((z, tuple(zones[z])) for z, _ in ZONES if z in zones),
                         relations=tuple(relations), navigation=navigation,
                         interaction_regions=tuple(request.regions), backend="offline")


def _box_relations(names: Sequence[str], boxes: np.ndarray) -> List[Tuple[str, str, str]]:
    out = []
    for i in range(len(names)):
        for j in range(len(names)):
            if i == j:
                continue
            (alo, ahi), (blo, bhi) = boxes[i], boxes[j]
            overlap = np.maximum(0.0, np.minimum(ahi[:2], bhi[:2]) - np.maximum(alo[:2], blo[:2])).prod()
            smaller = min(np.prod(ahi[:2] - alo[:2]), np.prod(bhi[:2] - blo[:2]))
            if overlap >= ABOVE_OVERLAP * smaller > 0 and blo[2] < ahi[2] and 0 <= alo[2] - bhi[2] + 0.02 <= ABOVE_GAP:
                out.append((names[i], "above", names[j]))
            elif i < j:
                gap = np.maximum(0.0, np.maximum(alo[:2] - bhi[:2], blo[:2] - ahi[:2]))
                vertical = min(ahi[2], bhi[2]) - max(alo[2], blo[2])
                if gap.max() <= NEXT_TO_GAP and vertical > 0 and overlap < ABOVE_OVERLAP * smaller:
                    out.append((names[i], "next to", names[j]))
    return out[:MAX_RELATIONS]


# --------------------------------------------------------------------------- a VLM


def scene_language(asset: Asset, backend=None, geometry=None) -> SceneLanguage:
    """The scene language of ``asset`` (:func:`describe_scene`), or the empty default when it is no room-scale
    scene (walls, or several objects under its URDF's root). ``geometry``:
    :func:`~aa_core.grounding.scene.scene_geometry`'s, when the caller has it."""
    from aa_core.grounding import language as L
    from aa_core.grounding.scene import scene_geometry

    geometry = geometry or scene_geometry(asset)
    if geometry is None:
        return SceneLanguage()
    objects, maps = geometry
    if not any(o.kind == "wall" for o in objects) and sum(o.kind != "floor" for o in objects) < 2:
        return SceneLanguage()
    request = scene_request(asset, objects, maps(), views=isinstance(backend, L.OpenAIChatBackend))
    return describe_scene(request, backend)


def describe_scene(request: SceneRequest, backend=None) -> SceneLanguage:
    """The scene language from ``backend`` (offline when None or offline), falling back as the module says."""
    from aa_core.grounding import language as L

    offline = offline_scene_language(request)
    if not isinstance(backend, L.OpenAIChatBackend) or not request.views:
        return offline
    views = L._subsample(request.views, max(1, backend.max_images - 1))
    images = list(views) + ([request.top_view] if request.top_view is not None else [])
    text = SCENE_PROMPT.format(n_views=len(views), objects=_objects_table(request), relations=", ".join(RELATIONS),
                               free=offline.navigation)
    backend._counters.add("annotations")
    try:
        answer = _parse_scene(backend._chat(text, images), set(request.names))
    except L._Rejected as r:
        backend._counters.reject(r.category)
        reason = L._clean_text(f"scene: {r.category}: {r.detail}", 300, True)
        return dataclasses.replace(offline, backend=f"{backend.name}+offline", rejected=1, rejection_reasons=(reason,))
    backend._counters.add("accepted")
    return SceneLanguage(**answer, backend=backend.name)


def _objects_table(request: SceneRequest) -> str:
    rows = []
    for n, k, (lo, hi) in zip(request.names, request.kinds, request.boxes):
        c, s = 0.5 * (lo + hi), hi - lo
        rows.append(f"- {n} ({k}): centre {c[0]:.2f} {c[1]:.2f} {c[2]:.2f}, size {s[0]:.2f} {s[1]:.2f} {s[2]:.2f}")
    return "\n".join(rows) or "(none)"


def _parse_scene(reply: str, names: set) -> dict:
    """The answer's fields, or :class:`~aa_core.grounding.language._Rejected` (schema / ungrounded)."""
    from aa_core.grounding import language as L

    obj = L._parse_json_object(reply)
    keys = {"room_type", "zones", "relations", "navigation", "interaction_regions"}
    if set(obj) != keys:
        raise L._Rejected(L.REASON_SCHEMA, f"keys {sorted(obj)}, expected {sorted(keys)}")

    def name(x, where):
        if not isinstance(x, str):
            raise L._Rejected(L.REASON_SCHEMA, f"{where} is {L._json_type(x)}, not a string")
        if x not in names:
            raise L._Rejected(L.REASON_UNGROUNDED, f"{where} names {L._clean_text(x, 60, True)!r}, no object "
                                                   "of the scene")
        return x

    def items(key):
        v = obj[key]
        if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
            raise L._Rejected(L.REASON_SCHEMA, f"{key} must be a list of objects")
        return v

    zones = []
    for k, z in enumerate(items("zones")):
        if not isinstance(z.get("name"), str) or not isinstance(z.get("objects"), list):
            raise L._Rejected(L.REASON_SCHEMA, f"zones[{k}] needs a name and a list of objects")
        zones.append((L._clean_text(z["name"], L.MAX_NAME, True),
                      tuple(name(o, f"zones[{k}].objects") for o in z["objects"])))
    relations = []
    for k, r in enumerate(items("relations")[:MAX_RELATIONS]):
        rel = r.get("relation")
        if rel not in RELATIONS:
            raise L._Rejected(L.REASON_SCHEMA, f"relations[{k}].relation {json.dumps(rel)[:40]} is none of "
                                               f"{', '.join(RELATIONS)}")
        relations.append((name(r.get("subject"), f"relations[{k}].subject"), rel,
                          name(r.get("object"), f"relations[{k}].object")))
    regions = []
    for k, r in enumerate(items("interaction_regions")):
        if not isinstance(r.get("region"), str):
            raise L._Rejected(L.REASON_SCHEMA, f"interaction_regions[{k}].region must be a string")
        regions.append((name(r.get("object"), f"interaction_regions[{k}].object"),
                        L._clean_text(r["region"], MAX_TEXT, True)))
    for key in ("room_type", "navigation"):
        if not isinstance(obj[key], str):
            raise L._Rejected(L.REASON_SCHEMA, f"{key} must be a string")
    return dict(room_type=L._attribute_value(obj["room_type"]), zones=tuple(zones), relations=tuple(relations),
                navigation=L._clean_text(obj["navigation"], MAX_TEXT) or L.UNKNOWN,
                interaction_regions=tuple(regions))
