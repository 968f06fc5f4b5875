"""Pure pieces of a rollout collection: which banks, part names for VQA, pruning, naming.

No ROS here: the node converts messages to core types (``aa_ros.conversions``)
and calls these.
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
import re
from typing import Dict, Iterable, List, Optional, Sequence

from aa_core.errors import ConfigError
from aa_core.schema import Anchor, AffordanceRegion, Bank, Keypoint, Part


def bank_key(bank) -> tuple:
    """What makes two banks the same bank: (asset, anchor, skill, embodiment).

    Works on :class:`aa_core.schema.Bank` and ``CandidateBank`` messages alike.
    """
    return (bank.asset_uri, bank.anchor_id, bank.skill, bank.embodiment)


def latest_banks(banks: Iterable) -> list:
    """One bank per :func:`bank_key`, the last one seen winning, in order of first appearance.

    A re-annotated asset, or a bank pruned by an earlier collection, replaces
    the bank it came from.
    """
    out: Dict[tuple, object] = {}
    for b in banks:
        out[bank_key(b)] = b
    return list(out.values())


def banks_for(banks: Iterable, skill: str, embodiment: str) -> list:
    """The banks of ``skill`` for ``embodiment`` (banks are per embodiment: poses are its ee_link's)."""
    return [b for b in banks if b.skill == skill and b.embodiment == embodiment]


# the note a pairwise bank names its partner by (aa_candidate_node.node.partner_note)
_PARTNER_NOTE = re.compile(r"^partner \(passive object\): (?P<rest>.*), asset_id (?P<asset_id>[^;]*); "
                           r"poses are in its frame (?P<frame>.*)$")
# in the note's "<name>, <uri>": a URI starts with a scheme or is an absolute path
_NAME_URI = re.compile(r"^(?P<name>.*?), (?P<uri>(?:/|[A-Za-z][A-Za-z0-9+.-]*://).*)$")


@dataclasses.dataclass(frozen=True)
class PartnerRef:
    """The passive object a pairwise bank's poses are in, as its note names it."""

    asset_id: str
    uri: str          # "" when the note's URI could not be told from the name
    frame_id: str


def partner_of(banks: Sequence, annotations: Sequence = ()) -> Optional[PartnerRef]:
    """The partner the pairwise ``banks`` name in their notes, or None when none does.

    The URI comes from the annotation of that asset_id among ``annotations``
    (``AssetAnnotation`` messages or anything with ``asset_id`` and
    ``asset_uri``) when there is one, else from the note itself.

    Raises
    ------
    ConfigError
        The banks name different partners.
    """
    found = {}
    for b in banks:
        for note in b.notes:
            m = _PARTNER_NOTE.match(note)
            if m:
                found[m["asset_id"]] = (m["rest"], m["frame"])
    if not found:
        return None
    if len(found) > 1:
        raise ConfigError(f"the banks name {len(found)} different partners ({', '.join(sorted(found))}); give one")
    asset_id, (rest, frame) = next(iter(found.items()))
    uri = next((a.asset_uri for a in annotations if a.asset_id == asset_id), "")
    if not uri:
        m = _NAME_URI.match(rest)
        uri = m["uri"] if m else ""
    return PartnerRef(asset_id=asset_id, uri=uri, frame_id=frame)


def annotation_of(annotations: Sequence, asset_id: str):
    """The annotation of ``asset_id`` among ``annotations`` (a pairwise bag holds the active's and the
    partner's), the last one of it; None when none is of it."""
    return next((a for a in reversed(list(annotations)) if a.asset_id == asset_id), None)


def part_names(anchors: Sequence[Anchor], parts: Sequence[Part], regions: Sequence[AffordanceRegion],
               keypoints: Sequence[Keypoint]) -> Dict[str, str]:
    """anchor_id -> name of the part it lies on, for VQA questions.

    Part and movable-part anchors are named by their label (a movable part's: its link); affordance-region and
    keypoint anchors by the part their region or keypoint belongs to (ids as
    :func:`aa_core.grounding.ground.make_anchors` builds them: ``<prefix>/region/<region_id>``,
    ``<prefix>/keypoint/<keypoint_id>``). Anchors on no known part are left
    out; :func:`complete_part_names` falls back to the anchor id.
    """
    label = {p.part_id: p.label for p in parts}
    region_part = {r.region_id: r.part_id for r in regions}
    keypoint_part = {k.keypoint_id: k.part_id for k in keypoints}
    out: Dict[str, str] = {}
    for a in anchors:
        if a.kind in ("part", "movable_part"):
            out[a.anchor_id] = a.label
            continue
        tail = a.anchor_id.rsplit("/", 1)[-1]
        part_id = None
        if a.kind == "affordance_region":
            part_id = region_part.get(tail)
        elif a.kind == "keypoint":
            part_id = keypoint_part.get(tail)
        if part_id in label:
            out[a.anchor_id] = label[part_id]
    return out


def complete_part_names(names: Dict[str, str], anchor_ids: Iterable[str]) -> Dict[str, str]:
    """``names`` plus every id of ``anchor_ids`` it lacks, named by itself."""
    out = dict(names)
    for a in anchor_ids:
        if a:
            out.setdefault(a, a)
    return out


def prune_bank(bank: Bank, dropped: Iterable[str], note: str) -> Optional[Bank]:
    """``bank`` without the candidates in ``dropped``, or None if it holds none of them.

    The retained count follows the candidates (retained = len(candidates) is
    an invariant of every bank); ``rollout_dropped`` is added to the metrics
    and ``note`` to the notes, so a reader sees the bank was pruned by execution.
    """
    gone = set(dropped)
    kept = tuple(c for c in bank.candidates if c.candidate_id not in gone)
    n = len(bank.candidates) - len(kept)
    if n == 0:
        return None
    metrics = tuple((k, v) for k, v in bank.metrics if k != "rollout_dropped") + (("rollout_dropped", float(n)),)
    return dataclasses.replace(bank, candidates=kept, funnel=dataclasses.replace(bank.funnel, retained=len(kept)),
                               notes=bank.notes + (note,), metrics=metrics)


def bag_name(asset_name: str, seed: int, stamp: str) -> str:
    """``<asset name>-rollouts-seed<seed>-<stamp>``, the asset name made safe for a path.

    Only ``[A-Za-z0-9_.-]`` survive, so no separator is left; ``..`` can
    remain but is never the whole name, which always ends in the suffix.
    """
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", asset_name)[:64] or "asset"
    return f"{safe}-rollouts-seed{seed}-{stamp}"


def new_bag_dir(output_dir: pathlib.Path, asset_name: str, seed: int, stamp: str) -> pathlib.Path:
    """A not yet existing folder directly in ``output_dir`` for a collection's bag.

    ``-1``, ``-2`` ... are appended to :func:`bag_name` until the name is
    free. ``output_dir`` is resolved; the result is checked to be its child,
    whatever the asset name (the names come from asset files and banks that
    clients send).

    Raises
    ------
    ConfigError
        The name would leave ``output_dir`` (not possible with
        :func:`bag_name`; a guard for its future edits).
    """
    root = pathlib.Path(output_dir).resolve()
    base = root / bag_name(asset_name, seed, stamp)
    if base.parent != root or base.name in (".", ".."):
        raise ConfigError(f"asset name {asset_name!r} gives a bag path {base} outside output_dir {root}")
    path, k = base, 1
    while path.exists():
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    return path


def vqa_lines(pairs: Sequence[dict], collection_id: str, rollout) -> List[str]:
    """JSON lines of one rollout's VQA pairs, each tagged with where it came from.

    The pair's own keys win; ``collection_id``, ``policy``, ``episode`` and
    ``seed`` are added when the pair does not carry them.
    """
    out = []
    for pair in pairs:
        row = dict(pair)
        for k, v in (("collection_id", collection_id), ("policy", rollout.policy),
                     ("episode", int(rollout.episode)), ("seed", int(rollout.seed))):
            row.setdefault(k, v)
        out.append(json.dumps(row, ensure_ascii=False, sort_keys=False))
    return out


class PlaybackClock:
    """Bag times of a collection's episodes, laid end to end for playback.

    Episodes run in parallel and faster than real time, so stamping each
    one's joint samples from the moment it was recorded would overlap them:
    a replay would show two arms at once. An episode starts when it is
    recorded, or ``gap`` seconds after the previous episode's last sample,
    whichever is later.
    """

    def __init__(self, gap: float = 1.0):
        self._gap_ns = int(round(gap * 1e9))
        self._free_ns = 0

    def start(self, now_ns: int, duration: float) -> int:
        """Start (ns) of an episode recorded at ``now_ns`` whose samples span ``duration`` s."""
        start = self.after(now_ns)
        self._free_ns = start + int(round(max(duration, 0.0) * 1e9)) + self._gap_ns
        return start

    def after(self, now_ns: int) -> int:
        """Bag time (ns) of any other message recorded at ``now_ns``: not before the episodes
        already laid out have played, so the bag's time order stays its recording order."""
        return max(int(now_ns), self._free_ns)
