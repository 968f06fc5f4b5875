"""Which anchor a point of the surface belongs to, so that candidates carry their part's function.

The grounding node segments the fused cloud into parts and gives every part
an anchor with a functional affordance (a mug's handle: grasp-for-use; its
body: grasp-for-stability). Generators look up the anchor of each contact
here and share their budget out across anchors, so a small part such as a
handle gets as many candidates as the large body next to it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple, Union

import numpy as np
from scipy.spatial import cKDTree

from aa_core.errors import ConfigError


@dataclass(frozen=True)
class AnchorLabels:
    """Anchors of a skill and the labelled points that say where each one is.

    Attributes
    ----------
    anchor_ids, affordances : tuple of str
        One entry per anchor; a candidate on anchor ``k`` gets ``anchor_ids[k]``
        and ``affordances[k]``.
    points : (n, 3) float, optional
        Labelled surface points (the fused cloud), asset frame; a query point
        takes the label of its nearest labelled point.
    labels : (n,) int, optional
        Anchor index of each of ``points``; -1 for points on no anchor of this
        skill (a query landing there keeps the nearest labelled anchor).
    piece_labels : (p,) int, optional
        Instead of points: the anchor index of each collision piece.
    """

    anchor_ids: Tuple[str, ...]
    affordances: Tuple[str, ...]
    points: Optional[np.ndarray] = None
    labels: Optional[np.ndarray] = None
    piece_labels: Optional[np.ndarray] = None
    _tree: Optional[cKDTree] = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if len(self.anchor_ids) != len(self.affordances) or not self.anchor_ids:
            raise ConfigError("AnchorLabels: need one affordance per anchor and at least one anchor")
        if self.points is not None:
            pts = np.asarray(self.points, dtype=float).reshape(-1, 3)
            lab = np.asarray(self.labels, dtype=np.int64).reshape(-1)
            if len(pts) != len(lab) or not np.any(lab >= 0):
                raise ConfigError("AnchorLabels: points and labels differ in length or label nothing")
            if lab.max() >= len(self.anchor_ids):
                raise ConfigError("AnchorLabels: a label names no anchor")
            keep = lab >= 0
            object.__setattr__(self, "points", pts[keep])
            object.__setattr__(self, "labels", lab[keep])
            object.__setattr__(self, "_tree", cKDTree(pts[keep]))
        elif self.piece_labels is None:
            raise ConfigError("AnchorLabels: give labelled points or piece labels")

    @classmethod
    def from_pieces(cls, piece_anchor_ids: Sequence[str],
                    affordance: str = "grasp-for-stability") -> "AnchorLabels":
        """One anchor per distinct id in ``piece_anchor_ids`` (an id per collision piece)."""
        ids = tuple(dict.fromkeys(piece_anchor_ids))
        index = {a: k for k, a in enumerate(ids)}
        return cls(ids, (affordance,) * len(ids),
                   piece_labels=np.array([index[a] for a in piece_anchor_ids], dtype=np.int64))

    def of(self, points: np.ndarray, pieces: np.ndarray) -> np.ndarray:
        """(k,) anchor index of contact ``points`` (k, 3) lying on collision ``pieces`` (k,)."""
        if self._tree is not None:
            pts = np.asarray(points, dtype=float).reshape(-1, 3)
            return self.labels[self._tree.query(pts)[1]] if len(pts) else np.zeros(0, dtype=np.int64)
        return self.piece_labels[np.asarray(pieces, dtype=np.int64)]


AnchorsLike = Union[AnchorLabels, Sequence[str]]


def as_anchor_labels(anchors: AnchorsLike) -> AnchorLabels:
    """``anchors`` itself, or the piece-wise labels of a sequence of per-piece anchor ids."""
    return anchors if isinstance(anchors, AnchorLabels) else AnchorLabels.from_pieces(list(anchors))


def share_budget(anchor_of: np.ndarray, budget: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of at most ``budget`` items, shared out as evenly as possible across anchors.

    Items are taken in one random order; each anchor gets its turn in
    rotation until it runs out (:func:`rotation_order`), so an anchor with
    few items keeps them all and the others share the rest. With one anchor
    this is the first ``budget`` items of the random order. Returned sorted.
    """
    return np.sort(rotation_order(anchor_of, rng)[:budget])


def rotation_order(groups: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Every item, each group taking its turn in rotation, a group's items in one random order."""
    groups = np.asarray(groups)
    n = len(groups)
    order = rng.permutation(n)
    rank = np.empty(n, dtype=np.int64)  # place of each item in its group's share of the order
    for g in np.unique(groups):
        members = order[groups[order] == g]
        rank[members] = np.arange(len(members))
    # by rank first (the rotation), then by the random order
    return order[np.lexsort((np.arange(n), rank[order]))]
